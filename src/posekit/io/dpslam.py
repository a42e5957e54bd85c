"""Duke DP-SLAM logs (``loop5.log``): alternating ``Odometry`` and ``Laser`` lines.

::

    Odometry x y theta          (m, m, rad)
    Laser 181 r_1 .. r_181      (m; 1 deg steps from -90 deg to +90 deg, counter-clockwise)

Each ``Odometry`` line becomes an :class:`~posekit.types.laserlog.OdometryRecord`; each
``Laser`` line a :class:`~posekit.types.laserlog.ScanRecord` (``message="Laser"``) whose
``odom_pose_xytheta`` is the latest odometry pose before it.  The format has no time stamps:
``ipc_ts``/``time`` are NaN, and a trajectory made from the log uses the record index.

The SICK ran in millimetre mode: readings ``>= 8.18`` m are its no-return status codes
(8.183 / 8.187 / 8.191 m) and become ``+inf`` (REP-117); see :mod:`posekit.types.scan`.
A ``Laser`` line before any ``Odometry`` line, a beam count that disagrees with the numbers
on the line, or any other line is a :class:`~posekit.errors.FormatError`.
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
from posekit.io.registry import FormatSpec
from posekit.io.textlines import TokenBatch, iter_line_chunks, parse_last_line
from posekit.types.laserlog import LaserLog, OdometryRecord, Record, RecordStream, ScanRecord
from posekit.types.scan import LaserScan, rep117_from_raw
from posekit.util.progress import Progress

__all__ = ["FORMATS", "read_dpslam", "read_dpslam_trajectory", "stream_dpslam", "summarize_dpslam"]


NO_RETURN_M = 8.18
ANGLE_MIN = -math.pi / 2


def _range_name(k: int, count: int) -> str:
    """Error-message name of token ``k`` of a ``Laser`` line with ``count`` ranges."""
    return f"range {k + 1} of {count}"


def _parse(path: Path, rows: list[tuple[int, list[bytes]]], last_pose: list[np.ndarray | None]) -> list[Record]:
    batch = TokenBatch(path)
    layout: list[tuple[int, int]] = []  # (kind 0 odometry / 1 laser, count)
    for line, tokens in rows:
        kind = tokens[0]
        if kind == b"Odometry":
            if len(tokens) != 4:
                raise FormatError(path, f"Odometry needs 3 numbers (x y theta), got {len(tokens) - 1}", line=line)
            batch.add(line, tokens[1:], label="Odometry", fields=("x", "y", "theta"))
            layout.append((0, 3))
        elif kind == b"Laser":
            if len(tokens) < 2:
                raise FormatError(path, "Laser needs a beam count and the ranges", line=line)
            try:
                n = int(tokens[1])
            except ValueError:
                raise FormatError(path, f"expected an integer beam count after Laser, got "
                                        f"{tokens[1].decode('utf-8', 'replace')!r}", line=line) from None
            if n < 1 or len(tokens) != n + 2:
                raise FormatError(path, f"Laser with n = {n} needs {n} ranges, got {len(tokens) - 2}", line=line)
            batch.add(line, tokens[2:], label="Laser", fields=functools.partial(_range_name, count=n))
            layout.append((1, n))
        else:
            raise FormatError(path, "expected an 'Odometry' or 'Laser' line, got "
                                    f"{kind.decode('utf-8', 'replace')[:40]!r}", line=line)
    values = batch.floats()
    out: list[Record] = []
    at = 0
    for (record_kind, count), line in zip(layout, batch.line_numbers):
        v = values[at:at + count]
        at += count
        if record_kind == 0:
            if not np.isfinite(v).all():
                raise FormatError(path, f"Odometry pose {v.tolist()} is not finite", line=line)
            last_pose[0] = v
            out.append(OdometryRecord(v, math.nan, message="Odometry"))
        else:
            if last_pose[0] is None:
                raise FormatError(path, "Laser line before any Odometry line (expected pairs "
                                        "'Odometry x y theta' then 'Laser n r...')", line=line)
            ranges = rep117_from_raw(v, no_return_at_or_above=NO_RETURN_M, invalid_below=0.0, invalid_values=(0.0,))
            scan = LaserScan(ranges, ANGLE_MIN, math.pi / (count - 1) if count > 1 else 0.0, math.nan, 0.0, NO_RETURN_M)
            out.append(ScanRecord(scan, None, last_pose[0], math.nan, message="Laser"))
    return out


def _stream(path: Path, skipped: Counter[str], truncated_tail: str, progress: Progress | None) -> Iterator[Record]:
    last_pose: list[np.ndarray | None] = [None]
    produced = 0
    for chunk in iter_line_chunks(path, progress=progress):
        rows = [(n, line.split()) for n, line in chunk.numbered()]
        tail = rows.pop() if chunk.unterminated_last else None
        rows = [(n, t) for n, t in rows if t]
        for record in _parse(path, rows, last_pose):
            produced += 1
            yield record
        if tail is not None and tail[1]:
            last = parse_last_line(functools.partial(_parse, path, [tail], last_pose), truncated_tail, skipped)
            for record in last:
                produced += 1
                yield record
    if not produced:
        raise FormatError(path, "no records in the file (expected 'Odometry x y theta' / 'Laser n r...' lines)")


def stream_dpslam(path: str | os.PathLike[str], *, truncated_tail: str = "warn",
                  progress: Progress | None = None) -> RecordStream:
    """Lazy stream of a DP-SLAM log (see the module docstring)."""
    if truncated_tail not in ("warn", "error"):
        raise ArgumentError(f"truncated_tail must be 'warn' or 'error', got {truncated_tail!r}")
    path = Path(path)
    return RecordStream(lambda skipped: _stream(path, skipped, truncated_tail, progress), str(path))


def read_dpslam(path: str | os.PathLike[str], *, progress: Progress | None = None, **options: Any) -> LaserLog:
    """Read a whole DP-SLAM log into a :class:`LaserLog`."""
    return stream_dpslam(path, progress=progress, **options).collect()


def read_dpslam_trajectory(path: str | os.PathLike[str], *, progress: Progress | None = None):
    """The ``Odometry`` poses as an SE(2) trajectory; times are the record indices 0, 1, 2, ..."""
    return read_dpslam(path, progress=progress).trajectory(source="odom")


def summarize_dpslam(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    summary = summarize_records(stream_dpslam(path, progress=progress), fields={
        "Odometry": "x y theta (m, m, rad)", "Laser": "n, n ranges (m)"})
    summary["time stamps"] = "none in this format"
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    for line in head.split(b"\n"):
        if line.strip():
            return line.startswith((b"Odometry ", b"Laser "))
    return False


FORMATS = [
    FormatSpec(
        name="dpslam",
        description="Duke DP-SLAM log (Odometry x y theta / Laser n ranges)",
        suffixes=(".log",),
        summarize=summarize_dpslam,
        sniff=_sniff,
        readers={"laserlog": read_dpslam, "trajectory": read_dpslam_trajectory},
    )
]
