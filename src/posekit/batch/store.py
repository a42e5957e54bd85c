"""Where a batch keeps finished task results, so that a stopped batch resumes (``--resume``).

A :class:`TaskStore` is a folder: ``batch.json`` (what the batch is: command, fingerprint of its
inputs and settings, task count), one ``<key>.npz`` per finished task, and ``failures.json``.
Results are written atomically as they arrive, so a killed driver loses only the tasks in
flight, and a half-written result is never read as a finished one.  Values are dicts whose
numpy-array items go into the ``.npz`` and whose other items go into a JSON member — no pickle,
``np.load(..., allow_pickle=False)``.

Resuming a folder made for different inputs or settings is refused (:class:`ConfigError`), so
results of two configurations are never mixed.  A folder without a finished task (a batch
refused at its start: no cluster, a bad input) holds nothing to resume: the next run of the same
command takes it over without ``--resume``.  A non-empty folder whose ``batch.json`` is missing
or names another command is never taken over.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.results import to_jsonable
from posekit.util.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["TaskStore", "decode_value", "encode_value", "file_identity", "fingerprint"]

_META = "__json__"


def fingerprint(data: Any) -> str:
    """A stable hash of JSON-able ``data`` (inputs + settings of a batch)."""
    text = json.dumps(to_jsonable(data), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def file_identity(path: str | os.PathLike[str] | None) -> list | None:
    """``[absolute path, size, mtime_ns]`` of a file (size and time ``None`` when it is missing):
    task keys hash it, so a changed input is recomputed on ``--resume``."""
    if path is None:
        return None
    p = Path(path)
    try:
        st = p.stat()
        return [str(p.resolve()), st.st_size, st.st_mtime_ns]
    except OSError:
        return [str(p), None, None]


def encode_value(value: dict[str, Any]) -> bytes:
    if not isinstance(value, dict):
        raise DataError(f"a task result must be a dict, got {type(value).__name__}")
    arrays = {k: v for k, v in value.items() if isinstance(v, np.ndarray)}
    if _META in arrays:
        raise DataError(f"{_META} is reserved in task results")
    for k, a in arrays.items():
        if a.dtype == object:
            raise DataError(f"task result {k!r}: object arrays cannot be stored without pickle")
    meta = {k: v for k, v in value.items() if not isinstance(v, np.ndarray)}
    buf = io.BytesIO()
    members: dict[str, Any] = {**arrays, _META: np.frombuffer(json.dumps(to_jsonable(meta)).encode(), dtype=np.uint8)}
    np.savez(buf, **members)
    return buf.getvalue()


def decode_value(data: bytes | str | os.PathLike[str]) -> dict[str, Any]:
    source = io.BytesIO(data) if isinstance(data, bytes) else data
    with np.load(source, allow_pickle=False) as z:
        out: dict[str, Any] = json.loads(z[_META].tobytes().decode()) if _META in z.files else {}
        for k in z.files:
            if k != _META:
                out[k] = z[k]
    return out


class TaskStore:
    """Finished results of one batch, in ``root``; see the module notes."""

    def __init__(self, root: str | os.PathLike[str], *, command: str, fingerprint: str, resume: bool = False) -> None:
        self.root = Path(root)
        manifest = self.root / "batch.json"
        if self.root.exists() and any(self.root.glob("*.npz")):
            if not resume:
                raise ConfigError(f"{self.root}: holds results of an earlier batch; pass --resume to continue it, "
                                  "or choose another folder")
            info = self._manifest(manifest)
            if info.get("fingerprint") != fingerprint or info.get("command") != command:
                raise ConfigError(f"{self.root}: was made by `{info.get('command')}` with other inputs or settings "
                                  f"(fingerprint {info.get('fingerprint')} != {fingerprint}); resuming would mix "
                                  "results — use a new folder")
        elif self.root.exists() and any(self.root.iterdir()):  # no finished task: nothing to resume
            info = self._manifest(manifest)
            if info.get("command") != command:
                raise ConfigError(f"{self.root}: a folder of `{info.get('command')}`, not of `{command}`; "
                                  "choose another folder")
        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(manifest, json.dumps({"command": command, "fingerprint": fingerprint}, indent=2) + "\n")
        self.command = command

    def _manifest(self, manifest: Path) -> dict[str, Any]:
        """The ``batch.json`` of a non-empty folder; :class:`ConfigError` when it is not a batch folder."""
        if not manifest.exists():
            raise ConfigError(f"{self.root}: not empty and not a posekit batch folder (no batch.json); "
                              "refusing to use it")
        try:
            info = json.loads(manifest.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{manifest}:{exc.lineno}: not valid JSON ({exc.msg})") from exc
        if not isinstance(info, dict):
            raise ConfigError(f"{manifest}:1: not a posekit batch manifest (a JSON object)")
        return info

    def _path(self, key: str) -> Path:
        return self.root / f"{key}.npz"

    def has(self, key: str) -> bool:
        return self._path(key).exists()

    def save(self, key: str, value: dict[str, Any]) -> None:
        self.save_bytes(key, encode_value(value))

    def save_bytes(self, key: str, data: bytes) -> None:
        atomic_write_bytes(self._path(key), data)

    def load(self, key: str) -> dict[str, Any]:
        try:
            return decode_value(self._path(key))
        except (OSError, ValueError, KeyError) as exc:
            raise DataError(f"{self._path(key)}: unreadable task result ({exc}); delete it and --resume") from exc

    def write_failures(self, failures: list[dict[str, Any]]) -> None:
        path = self.root / "failures.json"
        if failures:
            atomic_write_text(path, json.dumps(to_jsonable(failures), indent=2) + "\n")
        elif path.exists():
            path.unlink()
