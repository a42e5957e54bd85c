"""Names short enough for an 80-column summary table and still unique.

``freiburg-079-corrected.log.gz``, ``freiburg-101-corrected.log.gz`` and
``freiburg-campus-corrected.log.gz`` become ``freiburg-079``, ``freiburg-101`` and
``freiburg-campus``: the extensions and the part every name ends with go first; when a name is
still too long, the part every name starts with (cut at a separator: ``obj_000001`` and
``obj_000012`` → ``000001``, ``000012``, and the common leading zeros of numbers: ``01``,
``12``), then a name still too long keeps its head and its tail
around an ellipsis (``freibu…campus``), never the head alone (three ``freib…`` say nothing).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["TERMINAL_COLUMNS", "short_names"]

#: The width the summary tables are made to fit.
TERMINAL_COLUMNS = 80
_SEPARATORS = "-_. "


def _stem(name: str) -> str:
    """The file name without its extensions (``intel.clf.bz2`` → ``intel``)."""
    base = os.path.basename(name.rstrip("/")) or name
    stem = base.split(".", 1)[0]
    return stem or base


def _common_suffix(names: Sequence[str]) -> str:
    """The longest tail every name ends with, cut at a separator (``-corrected``)."""
    if len(names) < 2:
        return ""
    tail = os.path.commonprefix([n[::-1] for n in names])[::-1]
    cut = next((i for i, c in enumerate(tail) if c in _SEPARATORS), None)
    return "" if cut is None else tail[cut:]


def _squeeze(name: str, width: int) -> str:
    """``name`` in at most ``width`` characters: head and tail around an ellipsis."""
    if len(name) <= width:
        return name
    if width <= 1:
        return name[:width]
    tail = (width - 1) // 2
    head = width - 1 - tail
    return name[:head] + "…" + name[len(name) - tail:]


def short_names(names: Sequence[str], width: int) -> list[str]:
    """Unique names of at most ``width`` characters for ``names`` (see the module notes).

    Parameters
    ----------
    names
        File names or paths (unique).
    width
        The most characters a name may take (≥ 3).

    Returns
    -------
    list of str
        One per name, in order; unique whenever ``names`` are (at worst ``#k`` numbers).
    """
    width = max(width, 3)
    stems = [_stem(n) for n in names]
    if len(set(stems)) < len(stems):
        stems = [os.path.basename(n) or n for n in names]
    suffix = _common_suffix(stems)
    if suffix and all(len(s) > len(suffix) for s in stems):
        trimmed = [s[: len(s) - len(suffix)] for s in stems]
        if len(set(trimmed)) == len(trimmed):
            stems = trimmed
    if any(len(s) > width for s in stems):  # too long still: the head every name starts with goes too
        head = os.path.commonprefix(stems) if len(stems) > 1 else ""
        cut = max((i + 1 for i, c in enumerate(head) if c in _SEPARATORS), default=0)
        trimmed = [s[cut:] for s in stems]
        if cut and all(trimmed) and len(set(trimmed)) == len(trimmed):
            stems = trimmed
        if all(s.isdigit() for s in stems):  # numbers: their common leading zeros go (000001 → 01)
            zeros = min(len(s) - len(s.lstrip("0")) for s in stems)
            keep = max(len(s) for s in stems) - zeros
            stems = [s[zeros:].rjust(min(keep, len(s)), "0") for s in stems]
    short = [_squeeze(s, width) for s in stems]
    if len(set(short)) == len(short):
        return short
    return [_squeeze(f"#{k + 1} {s}", width) if len(f"#{k + 1}") < width else f"#{k + 1}"
            for k, s in enumerate(stems)]
