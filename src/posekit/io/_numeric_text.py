"""Shared parsing of whitespace-separated numeric text files (TUM, KITTI, times files).

Not a format module (the leading underscore keeps the registry from loading it).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import SupportsIndex, TypeAlias

import numpy as np

from posekit.errors import FormatError
from posekit.util.limits import require_regular_file
from posekit.util.progress import Progress, report

__all__ = ["LineLookup", "LineNumbers", "head_rows", "numeric_rows", "read_numeric_table"]


def numeric_rows(path: Path, *, progress: Progress | None = None,
                 comment: str = "#") -> Iterator[tuple[int, list[float]]]:
    """Yield ``(line_number, values)`` for every non-blank, non-comment line.

    ``#`` starts a comment, on its own line or after the numbers.

    Raises FormatError naming file and line for a token that is not a number, for a trailing
    delimiter (``,``/``;``) and for non-UTF-8 bytes.
    """
    total = require_regular_file(path).st_size
    try:
        handle = path.open("rb")
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from None
    done = 0
    with handle:
        for number, raw in enumerate(handle, start=1):
            done += len(raw)
            if number % 4096 == 0:
                report(progress, done, total)
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise FormatError(path, "line is not UTF-8 text", line=number) from None
            text = line.split(comment, 1)[0].strip()
            if not text:
                continue
            try:
                values = [float(tok) for tok in text.split()]
            except ValueError:
                bad = next(tok for tok in text.split() if not _is_float(tok))
                raise FormatError(path, f"expected numbers separated by spaces, found {bad!r}",
                                  line=number) from None
            yield number, values
    report(progress, total, total)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


class LineNumbers:
    """1-based file line of each data row, computed on first use (only error messages need it)."""

    def __init__(self, path: Path) -> None:
        self._path = path
        self._lines: list[int] | None = None

    def __getitem__(self, row: SupportsIndex) -> int:
        if self._lines is None:
            with self._path.open("rb") as handle:
                self._lines = [number for number, raw in enumerate(handle, start=1)
                               if raw.split(b"#", 1)[0].strip()]
        return self._lines[row]


#: The file line of each data row, by row index: a lazy :class:`LineNumbers` or an int array.
LineLookup: TypeAlias = LineNumbers | np.ndarray


def _fast_table(path: Path) -> np.ndarray | None:
    """The whole file through numpy's C parser, or None when anything is unusual."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "input contained no data" -> slow path
            values = np.loadtxt(path, dtype=np.float64, comments="#", ndmin=2, encoding="utf-8")
    except (ValueError, UserWarning, UnicodeDecodeError, OSError):
        return None
    return values if values.size else None


def read_numeric_table(path: Path, columns: tuple[int, ...], what: str, *,
                       progress: Progress | None = None) -> tuple[np.ndarray, LineLookup]:
    """All numeric rows as ``(values (N, C), line_numbers)``; ``line_numbers[i]`` is row i's line.

    Every row must have the same count, one of ``columns`` (the first row decides).  NaN/Inf
    values are rejected with the line.  An empty file (no data rows) is a FormatError.  Well-formed
    files go through ``numpy.loadtxt``; anything it rejects is re-read line by line to name the
    offending line.
    """
    report(progress, 0, None)
    require_regular_file(path)
    fast = _fast_table(path)
    if fast is not None and fast.shape[1] in columns and np.all(np.isfinite(fast)):
        size = path.stat().st_size
        report(progress, size, size)
        return fast, LineNumbers(path)
    rows: list[list[float]] = []
    lines: list[int] = []
    width: int | None = None
    for number, values in numeric_rows(path, progress=progress):
        if width is None:
            if len(values) not in columns:
                raise FormatError(path, f"expected {_counts(columns)} numbers per line ({what}), "
                                        f"got {len(values)}", line=number)
            width = len(values)
        elif len(values) != width:
            raise FormatError(path, f"expected {width} numbers per line ({what}), got {len(values)}",
                              line=number)
        if not all(math.isfinite(v) for v in values):
            raise FormatError(path, f"non-finite value (NaN/Inf) in {what}", line=number)
        rows.append(values)
        lines.append(number)
    if width is None:
        raise FormatError(path, f"file holds no data lines (expected {what})")
    return np.asarray(rows, dtype=np.float64), np.asarray(lines, dtype=np.int64)


def _counts(columns: tuple[int, ...]) -> str:
    return " or ".join(str(c) for c in columns)


def head_rows(path: Path, head: bytes, max_rows: int = 20) -> list[list[float]] | None:
    """Numeric rows of a file's first bytes (a last line cut by the head is ignored).

    ``None`` when a complete non-comment line is not numeric or there are no rows.
    """
    text = head.decode("utf-8", errors="replace")
    lines = text.split("\n")
    try:
        truncated = path.stat().st_size > len(head)
    except OSError:
        truncated = True
    if truncated:
        lines = lines[:-1]
    rows: list[list[float]] = []
    for line in lines:
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            rows.append([float(tok) for tok in line.split()])
        except ValueError:
            return None
        if len(rows) >= max_rows:
            break
    return rows or None
