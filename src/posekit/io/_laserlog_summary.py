"""The ``posekit info`` summary shared by the laser-log formats (CARMEN, Mines, DP-SLAM).

Not a format module: the leading underscore keeps the format registry from loading it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from datetime import UTC, datetime
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.types.laserlog import OdometryRecord, Record, ScanRecord, WheelTicksRecord

__all__ = ["summarize_records"]


def _bounds(xy: list[np.ndarray]) -> list[float] | None:
    if not xy:
        return None
    a = np.stack(xy)[:, :2]
    return [float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 0].max()), float(a[:, 1].max())]


def summarize_records(stream: Iterable[Record], fields: dict[str, str] | None = None) -> dict[str, Any]:
    """Summary dict of any laser-log record stream (shared by the laser formats).

    ``fields`` maps message types to a description of their fields; the entries for the
    message types present are included.
    """
    kinds: Counter[str] = Counter()
    beams: Counter[int] = Counter()
    times: list[float] = []
    odom_xy: list[np.ndarray] = []
    laser_xy: list[np.ndarray] = []
    counts = {"no_return": 0, "valid": 0, "total": 0}
    geometry: set[tuple[float, float, int]] = set()
    # ranges are counted in batches of scans with equal beam count and limits (one numpy call
    # per batch instead of several per scan)
    pending: dict[tuple[int, float, float], list[np.ndarray]] = {}

    def flush(key: tuple[int, float, float]) -> None:
        rows = pending.pop(key)
        r = np.stack(rows)
        with np.errstate(invalid="ignore"):
            counts["valid"] += int(np.count_nonzero(np.isfinite(r) & (r >= key[1]) & (r <= key[2])))
        counts["no_return"] += int(np.count_nonzero(np.isposinf(r)))
        counts["total"] += r.size

    for rec in stream:
        if isinstance(rec, ScanRecord):
            scan = rec.scan
            kinds[rec.message] += 1
            beams[scan.beam_count] += 1
            key = (scan.beam_count, scan.range_min, scan.range_max)
            batch = pending.setdefault(key, [])
            batch.append(scan.ranges)
            if len(batch) >= 4096:
                flush(key)
            geometry.add((scan.angle_min, scan.angle_increment, scan.beam_count))
            if rec.laser_pose_xytheta is not None:
                laser_xy.append(rec.laser_pose_xytheta)
            times.append(rec.ipc_ts)
        elif isinstance(rec, OdometryRecord):
            kinds[rec.message] += 1
            odom_xy.append(rec.pose_xytheta)
            times.append(rec.ipc_ts)
        elif isinstance(rec, WheelTicksRecord):
            kinds["wheel ticks"] += 1
            times.append(rec.time)
        else:
            kinds["PARAM"] += 1
    for key in list(pending):
        flush(key)
    no_return, valid, total = counts["no_return"], counts["valid"], counts["total"]
    scans = sum(beams.values())
    if not kinds:
        raise FormatError(getattr(stream, "source", None), "no laser-log records found")
    t = np.array(times, dtype=np.float64)
    t = t[np.isfinite(t)]
    summary: dict[str, Any] = {"scans": scans}
    summary["beams per scan"] = (next(iter(beams)) if len(beams) == 1 else dict(sorted(beams.items()))) \
        if beams else 0
    summary["odometry"] = len(odom_xy)
    summary["messages"] = dict(sorted(kinds.items()))
    if fields:
        present = {k: v for k, v in fields.items() if k in kinds}
        if present:
            summary["fields"] = present
    fov = {(round(math.degrees(a0), 3), round(math.degrees(a0 + da * max(n - 1, 0)), 3))
           for a0, da, n in geometry}
    if fov:
        summary["scan angles deg"] = min(fov) if len(fov) == 1 else sorted(fov)
    if total:
        summary["valid beams"] = f"{valid / total:.1%}"
        summary["no-return beams"] = f"{no_return / total:.1%}"
    if t.size:
        summary["time span s"] = [float(t.min()), float(t.max())]
        summary["duration s"] = float(t.max() - t.min())
        if 1e8 < t.min() < 2.5e11:  # Unix time stamps (1973 to 9999): say when, readably
            start = datetime.fromtimestamp(float(t.min()), tz=UTC)
            summary["start (UTC)"] = start.isoformat(timespec="milliseconds")
    if odom_xy:
        summary["odometry bounds xy m"] = _bounds(odom_xy)
    if laser_xy:
        summary["laser pose bounds xy m"] = _bounds(laser_xy)
    skipped = dict(getattr(stream, "skipped", {}))
    if skipped:
        summary["skipped"] = skipped
    return summary
