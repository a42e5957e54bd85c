"""Atomic file output: a file appears complete or not at all.

Writers open a temporary file beside the target and rename it into place only when the
``with`` block ends without an exception, so an error or Ctrl-C never leaves a partial file.
The file gets the permissions a plain ``open`` would give it (``0o666`` less the umask), or
keeps those of the file it replaces -- not the owner-only mode of the temporary file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from posekit.errors import ArgumentError

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text"]

_UMASK: int | None = None


def _file_mode(target: Path) -> int:
    """Permission bits for ``target``: those of the existing file, else ``0o666`` less the umask."""
    global _UMASK
    try:
        return target.stat().st_mode & 0o7777
    except FileNotFoundError:
        pass
    if _UMASK is None:  # reading the umask means setting it; done once
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return 0o666 & ~_UMASK


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open ``path`` for writing through a temporary file renamed into place on success.

    Parameters
    ----------
    path
        Final file path; its parent directory is created if needed.
    mode
        ``"w"`` (text) or ``"wb"`` (binary).
    """
    if mode not in ("w", "wb"):
        raise ArgumentError(f"atomic_write supports modes 'w' and 'wb', not {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    try:
        if "b" not in mode:
            open_kwargs.setdefault("encoding", "utf-8")
            open_kwargs.setdefault("newline", "\n")
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
        os.chmod(tmp_name, _file_mode(target))
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as handle:
        handle.write(data)
