"""The Ray implementation of :class:`~posekit.batch.executor.Executor` (extra ``ray``).

``RayExecutor(address=None)`` joins the cluster named by ``address`` (``auto``, ``HOST:PORT``
or ``ray://HOST:PORT``), else ``RAY_ADDRESS``, else starts a private local one with
``workers`` CPUs; when Ray is already initialised in this process (a test fixture, a notebook)
it uses that.  Each task is one Ray task (``num_cpus=1``) running
:func:`~posekit.batch.executor.execute_task`; Ray's own retries are off so that a dead worker
and a failing task go through the same bounded retry loop.  Large read-only values are put once
in the object store with :meth:`RayExecutor.put` and passed by reference.
"""

from __future__ import annotations

import logging
import os
import socket
from typing import Any

from posekit.batch.executor import THREAD_ENV, Executor, ExecutorError, Task, execute_task
from posekit.util.optional import require

__all__ = ["RayExecutor", "check_reachable"]

log = logging.getLogger(__name__)


def check_reachable(address: str, timeout: float = 3.0) -> None:
    """Raise :class:`ExecutorError` unless ``HOST:PORT`` accepts a TCP connection within ``timeout``."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ExecutorError(f"Ray address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ExecutorError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc} "
                            f"(is `ray start --head` running there, and the port open?)") from exc


class RayExecutor(Executor):
    """Tasks on a Ray cluster; see the module notes."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        ray = require("ray", extra="ray", purpose="the Ray executor (--executor ray)")
        self._ray = ray
        address = address or os.environ.get("RAY_ADDRESS") or None
        self._owns = False
        if not ray.is_initialized():
            if address and address != "auto":
                check_reachable(address)
            kwargs: dict[str, Any] = {"address": address, "include_dashboard": False, "log_to_driver": False,
                                      "runtime_env": {"env_vars": dict(THREAD_ENV)}, "logging_level": logging.WARNING}
            if address is None:
                kwargs["num_cpus"] = workers or os.cpu_count() or 1
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ExecutorError(f"cannot connect to a Ray cluster at {address!r}: {exc}") from exc
            self._owns = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = min(workers, cpus) if workers else cpus
        self._remote = ray.remote(num_cpus=1, max_retries=0)(execute_task)
        log.info("ray executor: %d CPUs in the cluster, %d tasks at a time", cpus, self.workers)

    def put(self, value: Any) -> Any:
        return self._ray.put(value)

    def _submit(self, task: Task) -> Any:
        return self._remote.remote(task.fn, task.kwargs)

    def _wait(self, handles, timeout):
        ray = self._ray
        ready, _ = ray.wait(handles, num_returns=1, timeout=timeout)
        if ready:  # collect everything else that is already done too
            more, _ = ray.wait([h for h in handles if h not in ready], num_returns=len(handles) - len(ready),
                               timeout=0) if len(handles) > len(ready) else ([], [])
            ready = ready + more
        out: list[tuple[Any, Any, str | None]] = []
        for ref in ready:
            try:
                out.append((ref, ray.get(ref), None))
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                    ray.exceptions.ObjectLostError, ray.exceptions.RayTaskError,
                    ray.exceptions.RaySystemError) as exc:
                out.append((ref, None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"))
        return out

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False
