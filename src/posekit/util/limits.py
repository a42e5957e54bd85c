"""Limits that keep hostile or broken input files cheap to refuse.

Readers check what a file claims against what it holds *before* they allocate, and the few
knobs below bound what no header can be checked against:

``POSEKIT_MAX_DECOMPRESSED_BYTES`` (environment, bytes; default 4 GiB)
    The most a ``.gz``/``.bz2`` stream or an LZF block may decompress to.  A larger stream is a
    :class:`~posekit.errors.FormatError` ("decompresses to more than ..."), not a machine out of
    memory.  Raise it for bigger legitimate files (e.g. ``POSEKIT_MAX_DECOMPRESSED_BYTES=16G``;
    suffixes ``K``, ``M``, ``G``, ``T`` are powers of 1024).
:data:`MAX_NESTING_DEPTH`
    The deepest nesting of JSON/YAML/XML containers a reader follows (every posekit format needs
    fewer than 10 levels); deeper input is refused instead of exhausting the interpreter stack.

:func:`require_regular_file` refuses devices, FIFOs and sockets (``imu.txt -> /dev/zero`` would
otherwise be read forever) and :func:`require_inside` refuses a symbolic link that leads out of
the folder a multi-file format lives in.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

from posekit.errors import FormatError

__all__ = [
    "DEFAULT_MAX_DECOMPRESSED_BYTES",
    "ENV_MAX_DECOMPRESSED_BYTES",
    "MAX_NESTING_DEPTH",
    "check_plain_tree",
    "max_decompressed_bytes",
    "require_inside",
    "require_regular_file",
]

#: Default cap of decompressed bytes per stream (4 GiB).
DEFAULT_MAX_DECOMPRESSED_BYTES = 4 << 30
#: Environment variable that overrides :data:`DEFAULT_MAX_DECOMPRESSED_BYTES`.
ENV_MAX_DECOMPRESSED_BYTES = "POSEKIT_MAX_DECOMPRESSED_BYTES"
#: Deepest container nesting a JSON/YAML/XML reader follows.
MAX_NESTING_DEPTH = 100

_SUFFIX = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def max_decompressed_bytes() -> int:
    """The decompressed-size cap in bytes (from ``POSEKIT_MAX_DECOMPRESSED_BYTES`` or the default).

    Raises
    ------
    FormatError
        The variable is set to something that is not a positive size.
    """
    text = os.environ.get(ENV_MAX_DECOMPRESSED_BYTES, "").strip()
    if not text:
        return DEFAULT_MAX_DECOMPRESSED_BYTES
    match = re.fullmatch(r"(\d+)\s*([KMGT]?)(?:i?B)?", text, flags=re.IGNORECASE)
    if match is None or int(match.group(1)) <= 0:
        raise FormatError(None, f"environment variable {ENV_MAX_DECOMPRESSED_BYTES}={text!r}: expected a positive "
                                "number of bytes such as 4294967296 or 4G")
    return int(match.group(1)) * _SUFFIX[match.group(2).upper()]


def require_regular_file(path: str | os.PathLike[str], *, verb: str = "read") -> os.stat_result:
    """``os.stat(path)`` when ``path`` is a regular file (after symbolic links), else FormatError.

    A device (``/dev/zero``), FIFO or socket has no end and no size to check against, so a
    reader would block or run forever; a folder is not a file.  ``verb`` words the message for a
    file that cannot be reached at all ("cannot read file (No such file or directory)").
    """
    try:
        info = os.stat(path)
    except OSError as exc:
        raise FormatError(path, f"cannot {verb} file ({exc.strerror or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        what = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file (a device, FIFO or socket)"
        raise FormatError(path, f"is {what}; expected a regular file")
    return info


def require_inside(folder: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """``path`` resolved, refusing a symbolic link (or ``..``) that leads out of ``folder``."""
    root = Path(folder).resolve()
    resolved = Path(path).resolve()
    if resolved != root and root not in resolved.parents:
        raise FormatError(path, f"leads out of its folder {Path(folder)} (to {resolved}); "
                                "files of a multi-file format must lie inside it")
    return resolved


def check_plain_tree(value: Any, path: str | os.PathLike[str] | None, *, max_depth: int = MAX_NESTING_DEPTH) -> None:
    """Refuse a parsed YAML/JSON value whose containers are shared or nested too deeply.

    A YAML alias (``*name``) makes the loader return the *same* list or dict at several places;
    code that walks or copies the tree then does work exponential in the file size (the "billion
    laughs": 0.5 KB of nested aliases name 10^11 values).  posekit's formats need no aliases, so
    any container met twice is a :class:`FormatError`, as is nesting deeper than ``max_depth``.
    The walk is iterative and visits each container once.
    """
    seen: set[int] = set()
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if not isinstance(item, dict | list):
            continue
        if id(item) in seen:
            raise FormatError(path, "uses a YAML alias (*name) to repeat a list or mapping; aliases are not "
                                    "supported (write the values out)")
        seen.add(id(item))
        if depth >= max_depth:
            raise FormatError(path, f"nested more than {max_depth} levels deep")
        children = item.values() if isinstance(item, dict) else item
        stack.extend((child, depth + 1) for child in children)
