"""Paths written inside list files (a ``train`` model list, an ``objpose`` views file), kept in
the list's folder.

A relative path in a list file means a file beside the list.  One that leaves the folder --
``../``, an absolute path elsewhere, or a symlink inside the folder that points out of it -- is
refused unless the caller allows it (``--allow-outside``), so a list received from someone else
cannot make posekit read files it was never pointed at.
"""

from __future__ import annotations

import os
from pathlib import Path

from posekit.errors import DataError

__all__ = ["listed_path"]


def listed_path(folder: str | os.PathLike[str], written: str, *, source: str | os.PathLike[str],
                line: int | None = None, allow_outside: bool = False) -> Path:
    """The file that ``written`` (a path as it appears in a list file) names.

    Parameters
    ----------
    folder
        The list file's folder: relative paths are resolved from it.
    written
        The path as written on the line.
    source, line
        The list file and the 1-based line (for the message).
    allow_outside
        Accept a path that leaves ``folder``.

    Returns
    -------
    Path
        ``folder / written`` (absolute when ``folder`` is), not resolved further.

    Raises
    ------
    DataError
        The path leaves ``folder`` and ``allow_outside`` is False.
    """
    base = Path(folder)
    path = base / written
    if allow_outside:
        return path
    root = base.resolve()
    if not path.resolve().is_relative_to(root):
        shown = written if len(written) <= 80 else written[:80] + "…"
        where = f"{source}:{line}" if line is not None else str(source)
        raise DataError(f"{where}: {shown!r} lies outside the list's folder {root} (a '../', an absolute path "
                        "or a symlink out of it); move the file beside the list, or pass --allow-outside")
    return path
