"""Open a page in headless Chromium over the DevTools protocol (``--remote-debugging-pipe``: JSON
messages ending in NUL on fds 3 (to the browser) and 4 (from it)), with the standard library only.

:func:`load_page` returns what a test checks: every ``<img>``'s natural size, the console errors,
the exceptions thrown and the requests that went to the network.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")


def chromium_path() -> str | None:
    """The Chromium binary of this machine, or None."""
    env = os.environ.get("POSEKIT_CHROMIUM")
    for candidate in ((env,) if env else ()) + CHROMIUM_CANDIDATES:
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return shutil.which("chromium")


REQUIRE_VARIABLE = "POSEKIT_REQUIRE_CHROMIUM"
"""Set (non-empty, not ``0``) by ``.ci/run``: a missing Chromium fails the rendering tests instead of skipping them."""


def require_chromium() -> str:
    """The Chromium binary; without one the test skips, or fails when :data:`REQUIRE_VARIABLE` is set."""
    import pytest

    path = chromium_path()
    if path is not None:
        return path
    reason = "chromium is absent (Debian's chromium package; .ci/run installs it)"
    if os.environ.get(REQUIRE_VARIABLE, "") not in ("", "0"):
        pytest.fail(f"{reason}, and {REQUIRE_VARIABLE} is set: the report.html rendering test must run")
    pytest.skip(reason)


@dataclass
class PageReport:
    images: list[dict[str, Any]] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    title: str = ""


class _Pipe:
    def __init__(self, write_fd: int, read_fd: int) -> None:
        self.write_fd, self.read_fd = write_fd, read_fd
        self.buffer = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> int:
        self.next_id += 1
        message: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self.write_fd, json.dumps(message).encode() + b"\0")
        return self.next_id

    def read(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self.buffer:
            if time.monotonic() > deadline:
                raise TimeoutError("no answer from chromium")
            chunk = os.read(self.read_fd, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buffer += chunk
        raw, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict[str, Any] | None = None, session: str | None = None,
             deadline: float = 0.0) -> dict[str, Any]:
        wanted = self.send(method, params, session)
        while True:
            message = self.read(deadline)
            if message.get("id") == wanted:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def wait_event(self, method: str, deadline: float) -> dict[str, Any]:
        for i, event in enumerate(self.events):
            if event.get("method") == method:
                return self.events.pop(i)
        while True:
            message = self.read(deadline)
            if message.get("method") == method:
                return message
            self.events.append(message)


_IMAGES_JS = ("JSON.stringify(Array.from(document.images).map(i => ({src: i.src.slice(0, 40), complete: i.complete, "
              "width: i.naturalWidth, height: i.naturalHeight})))")


def load_page(page: Path, *, timeout: float = 20.0) -> PageReport:
    """Load ``page`` (a local HTML file) in headless Chromium and report on it (see the module notes)."""
    binary = chromium_path()
    if binary is None:
        raise FileNotFoundError("chromium not found")
    deadline = time.monotonic() + timeout
    profile = tempfile.mkdtemp(prefix="posekit-chromium-")
    to_browser_r, to_browser_w = os.pipe()
    from_browser_r, from_browser_w = os.pipe()
    args = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", "--remote-debugging-pipe", f"--user-data-dir={profile}", "about:blank"]

    def child_fds() -> None:  # fd 3: commands in, fd 4: answers out
        os.dup2(to_browser_r, 3)
        os.dup2(from_browser_w, 4)

    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            pass_fds=(3, 4), preexec_fn=child_fds)  # noqa: PLW1509 (fds 3/4 must be these pipes)
    os.close(to_browser_r)
    os.close(from_browser_w)
    pipe = _Pipe(to_browser_w, from_browser_r)
    try:
        return _drive(pipe, page, deadline)
    finally:
        os.close(to_browser_w)
        os.close(from_browser_r)
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _drive(pipe: _Pipe, page: Path, deadline: float) -> PageReport:
    target = pipe.call("Target.createTarget", {"url": "about:blank"}, deadline=deadline)["targetId"]
    session = pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True}, deadline=deadline)["sessionId"]
    for domain in ("Page", "Runtime", "Log", "Network"):
        pipe.call(f"{domain}.enable", session=session, deadline=deadline)
    pipe.events.clear()
    pipe.call("Page.navigate", {"url": page.resolve().as_uri()}, session=session, deadline=deadline)
    pipe.wait_event("Page.loadEventFired", deadline)
    value = pipe.call("Runtime.evaluate", {"expression": _IMAGES_JS, "returnByValue": True}, session=session,
                      deadline=deadline)["result"]["value"]
    title = pipe.call("Runtime.evaluate", {"expression": "document.title", "returnByValue": True}, session=session,
                      deadline=deadline)["result"]["value"]
    report = PageReport(images=json.loads(value), title=title)
    for event in pipe.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            report.console_errors.append(json.dumps(params.get("args"))[:300])
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            report.console_errors.append(params["entry"].get("text", "")[:300])
        elif method == "Runtime.exceptionThrown":
            report.exceptions.append(json.dumps(params.get("exceptionDetails"))[:300])
        elif method == "Network.requestWillBeSent":
            url = params.get("request", {}).get("url", "")
            if not url.startswith(("data:", "file:", "about:")):
                report.requests.append(url)
    return report
