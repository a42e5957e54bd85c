"""Colorado School of Mines Hokuyo logs (``.dat``): scans plus raw wheel-encoder ticks.

One scan per line, white-space separated numbers, in one of two layouts (told apart by the
number of fields; pass ``layout`` to insist):

``"ticks707"`` (``exp1.dat``, ``exp2.dat``, ``test_lab2.dat``), 707 fields:
    timestamp (µs), 1 ignored, left ticks, right ticks, 21 ignored, 682 ranges (mm).
``"ticks695"`` (``test_lab.dat``), 695 fields:
    timestamp (µs), q1 (left ticks), q2 (right ticks, stored negated), 10 ignored, 682 ranges.

Each line becomes a :class:`~posekit.types.laserlog.WheelTicksRecord` (left, right; the
``ticks695`` right count is negated back so that forward motion increases both counts in both
layouts) followed by a :class:`~posekit.types.laserlog.ScanRecord` without poses
(``message="HOKUYO"``) with the same time.  The reader does not integrate ticks: the odometry
module does that with the robot model (``posekit.odometry.wheel.MINES_ROBOT``: wheel radius
77 mm, half axle 165 mm, 2000 ticks per wheel turn, laser 145 mm ahead of the axle).

Ranges: mm -> m; 0 -> ``+inf`` (no return); 1..19 mm (Hokuyo error codes below the 20 mm
minimum) -> ``nan``.  Scan geometry: 682 beams from -120 deg to +120 deg (counter-clockwise),
``range_min`` 0.02 m, ``range_max`` 5.6 m (the URG-04LX's largest reading; ~4 m is its
specified range, and the logs contain readings up to 5.58 m).
"""

from __future__ import annotations

import functools
import math
import os
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import ArgumentError, FormatError
from posekit.io._laserlog_summary import summarize_records
from posekit.io.registry import FormatSpec, read_head
from posekit.io.textlines import TokenBatch, iter_line_chunks, parse_last_line
from posekit.types.laserlog import LaserLog, Record, RecordStream, ScanRecord, WheelTicksRecord
from posekit.types.scan import LaserScan, rep117_from_raw
from posekit.util.progress import Progress

__all__ = ["FORMATS", "LAYOUTS", "read_mines", "stream_mines", "summarize_mines"]


BEAMS = 682
ANGLE_MIN = -math.radians(120.0)
ANGLE_INCREMENT = math.radians(240.0) / (BEAMS - 1)
RANGE_MIN_M = 0.02
RANGE_MAX_M = 5.6

#: layout -> (field count, column of left ticks, column of right ticks, right sign, first range column)
LAYOUTS: dict[str, tuple[int, int, int, int, int]] = {
    "ticks707": (707, 2, 3, +1, 25),
    "ticks695": (695, 1, 2, -1, 13),
}
_BY_COUNT = {spec[0]: name for name, spec in LAYOUTS.items()}


def _layout_of(path: Path, line: int, count: int, layout: str | None) -> str:
    if layout is not None:
        return layout
    if count not in _BY_COUNT:
        raise FormatError(path, f"expected a Mines Hokuyo line of 707 or 695 numbers (timestamp, ticks, "
                                f"..., {BEAMS} ranges), got {count}", line=line)
    return _BY_COUNT[count]


def _field_name(k: int, first: int) -> str:
    """Error-message name of token ``k`` of a line whose ranges start at column ``first``."""
    return "timestamp" if k == 0 else f"range {k - first + 1}" if k >= first else f"field {k + 1}"


def _records(path: Path, rows: list[tuple[int, list[bytes]]], layout: str) -> list[Record]:
    count, left_col, right_col, right_sign, first = LAYOUTS[layout]
    batch = TokenBatch(path)
    for line, tokens in rows:
        if len(tokens) != count:
            raise FormatError(path, f"expected {count} numbers ({layout} layout: timestamp, ticks, ..., "
                                    f"{BEAMS} ranges in mm), got {len(tokens)}", line=line)
        batch.add(line, tokens, label=f"Mines {layout} line", fields=functools.partial(_field_name, first=first))
    values = batch.floats().reshape(len(rows), count)
    lines = batch.line_numbers
    ticks = values[:, [left_col, right_col]]
    stamp = values[:, 0]
    bad = ~np.isfinite(values[:, [0, left_col, right_col]]).all(axis=1) | (ticks != np.rint(ticks)).any(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise FormatError(path, f"expected a finite timestamp and integer wheel ticks, got timestamp "
                                f"{stamp[i]!r}, ticks {ticks[i].tolist()}", line=lines[i])
    raw_mm = values[:, first:first + BEAMS]
    ranges = rep117_from_raw(raw_mm / 1000.0, no_return_values=(0.0,), invalid_below=RANGE_MIN_M)
    times = (stamp * 1e-6).tolist()
    left = ticks[:, 0].astype(np.int64).tolist()
    right = (right_sign * ticks[:, 1]).astype(np.int64).tolist()
    out: list[Record] = []
    for i, t in enumerate(times):
        out.append(WheelTicksRecord(t, left[i], right[i]))
        scan = LaserScan(ranges[i], ANGLE_MIN, ANGLE_INCREMENT, t, RANGE_MIN_M, RANGE_MAX_M)
        out.append(ScanRecord(scan, None, None, t, message="HOKUYO"))
    return out


def _stream(path: Path, skipped: Counter[str], layout: str | None, truncated_tail: str,
            progress: Progress | None) -> Iterator[Record]:
    chosen = layout
    produced = 0
    for chunk in iter_line_chunks(path, progress=progress):
        rows = [(n, line.split()) for n, line in chunk.numbered()]
        tail = rows.pop() if chunk.unterminated_last else None
        rows = [(n, t) for n, t in rows if t]
        if rows:
            chosen = _layout_of(path, rows[0][0], len(rows[0][1]), chosen)
            for record in _records(path, rows, chosen):
                produced += 1
                yield record
        if tail is not None and tail[1]:
            chosen = chosen or _BY_COUNT.get(len(tail[1]))

            def parse_tail(chosen=chosen, tail=tail):
                if chosen is None:
                    raise FormatError(path, f"expected 707 or 695 numbers, got {len(tail[1])}", line=tail[0])
                return list(_records(path, [tail], chosen))

            last = parse_last_line(parse_tail, truncated_tail, skipped)
            for record in last:
                produced += 1
                yield record
    if not produced:
        raise FormatError(path, "no scans in the file (expected lines of 707 or 695 numbers)")


def stream_mines(path: str | os.PathLike[str], *, layout: str | None = None, truncated_tail: str = "warn",
                 progress: Progress | None = None) -> RecordStream:
    """Lazy stream of a Mines Hokuyo ``.dat`` log (see the module docstring).

    Parameters
    ----------
    layout
        ``"ticks707"`` or ``"ticks695"``; ``None`` decides from the first line.
    truncated_tail
        ``"warn"``: an incomplete final line without newline (``test_lab.dat`` and
        ``test_lab2.dat`` end that way) is dropped and counted in ``skipped``; ``"error"`` raises.
    """
    if layout is not None and layout not in LAYOUTS:
        raise ArgumentError(f"layout must be one of {sorted(LAYOUTS)}, got {layout!r}")
    if truncated_tail not in ("warn", "error"):
        raise ArgumentError(f"truncated_tail must be 'warn' or 'error', got {truncated_tail!r}")
    path = Path(path)
    return RecordStream(lambda skipped: _stream(path, skipped, layout, truncated_tail, progress), str(path))


def read_mines(path: str | os.PathLike[str], *, progress: Progress | None = None, **options: Any) -> LaserLog:
    """Read a whole Mines Hokuyo log (options as :func:`stream_mines`)."""
    return stream_mines(path, progress=progress, **options).collect()


def summarize_mines(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    laserlog = read_mines(path, progress=progress)
    summary = summarize_records(laserlog, fields={
        "HOKUYO": "timestamp (µs), left ticks, right ticks, ignored fields, 682 ranges (mm)"})
    first = read_head(path, 16384).split(b"\n", 1)[0].split()
    summary["layout"] = _BY_COUNT.get(len(first), "unknown")
    _, ticks = laserlog.wheel_ticks_arrays()
    summary["wheel ticks left"] = [int(ticks[:, 0].min()), int(ticks[:, 0].max())]
    summary["wheel ticks right"] = [int(ticks[:, 1].min()), int(ticks[:, 1].max())]
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    first = head.split(b"\n", 1)[0].split()
    if len(first) < 30:
        return False
    try:
        [float(t) for t in first[:30]]
    except ValueError:
        return False
    return True


FORMATS = [
    FormatSpec(
        name="mines",
        description="Colorado School of Mines Hokuyo URG-04LX log (.dat: ticks + 682 ranges in mm)",
        suffixes=(".dat",),
        summarize=summarize_mines,
        sniff=_sniff,
        readers={"laserlog": read_mines},
    )
]
