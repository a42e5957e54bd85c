"""CARMEN laser logs (``.clf``, ``.log``; plain, ``.gz`` or ``.bz2``): read, stream, write.

One message per line, fields separated by white space, ``#`` starts a comment line::

    PARAM name value ipc_ts host logger_ts
    ODOM x y theta tv rv accel ipc_ts host logger_ts
    FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_ts host logger_ts
    ROBOTLASER1 type start_angle fov angular_res max_range accuracy remission_mode
                n r_1..r_n nrem rem_1..rem_nrem laser_x laser_y laser_theta
                robot_x robot_y robot_theta tv rv forward_safety side_safety turn_axis
                ipc_ts host logger_ts

Fields are counted from ``n`` and ``nrem`` (header comments are not trusted).  Old logs write
``PARAM name value host logger_ts`` without ``ipc_ts``; both forms are read.

Any other message type (``NEFF``, ``TRUEPOS``, ``RAWLASER1``, ``RLASER``, ``SYNC``...) is
skipped: the reader counts each type, logs one warning per type at the end of a pass, and
reports the counts in :attr:`~posekit.types.laserlog.LaserLog.skipped` and in ``posekit info``.

``FLASER`` beam geometry is not in the message: posekit follows CARMEN's convention for the
SICK scanners -- the first beam at -90 deg and 1 deg (180/181 beams), 0.5 deg (360/361) or
0.25 deg (720/721) spacing; other counts spread 180 deg over ``n - 1`` gaps.  Pass
``angle_min``/``angle_increment`` to override.  Special ranges map to REP-117 as described in
:mod:`posekit.types.scan`.

Bad input raises :class:`~posekit.errors.FormatError` with file, line and expectation: wrong
field counts, non-numbers, non-finite poses or times, a cut-off compressed stream.  A final
line that the file ends in the middle of (no newline, too few fields) is by default dropped
with a warning and counted as ``"truncated last line"``; ``truncated_tail="error"`` raises.
"""

from __future__ import annotations

import logging
import math
import os
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from posekit.errors import ArgumentError, DataError, FormatError
from posekit.io._carmen_parse import (
    EXTRA_KEYS,
    FLASER_NO_RETURN_M,
    FLASER_WRITE_NO_RETURN_M,
    CarmenParser,
    flaser_beam_geometry,
)
from posekit.io._laserlog_summary import summarize_records
from posekit.io.registry import FormatSpec
from posekit.io.textlines import DEFAULT_CHUNK_BYTES, TRUNCATED_LAST_LINE, iter_line_chunks, parse_last_line
from posekit.types.laserlog import (
    LaserLog,
    OdometryRecord,
    ParamRecord,
    Record,
    RecordStream,
    ScanRecord,
    WheelTicksRecord,
)
from posekit.types.scan import raw_from_rep117
from posekit.util.atomic import atomic_write
from posekit.util.progress import Progress

__all__ = [
    "FLASER_NO_RETURN_M",
    "FORMATS",
    "flaser_beam_geometry",
    "read_carmen",
    "read_carmen_trajectory",
    "stream_carmen",
    "summarize_carmen",
    "write_carmen",
]

log = logging.getLogger(__name__)


def _stream(path: Path, skipped: Counter[str], *, no_return: float, angle_min: float | None,
            angle_increment: float | None, truncated_tail: str, progress: Progress | None,
            chunk_bytes: int) -> Iterator[Record]:
    parser = CarmenParser(path, no_return, angle_min, angle_increment, skipped)
    produced = 0
    for chunk in iter_line_chunks(path, progress=progress, chunk_bytes=chunk_bytes):
        lines = list(chunk.numbered())
        tail: tuple[int, bytes] | None = lines.pop() if chunk.unterminated_last else None
        for _, record in parser.records(lines):
            produced += 1
            yield record
        if tail is not None:
            for record in _last_line(parser, tail, truncated_tail):
                produced += 1
                yield record
    if not produced and not skipped:
        raise FormatError(path, "no CARMEN messages in the file (expected lines such as FLASER, ODOM, "
                                "PARAM; the file is empty or holds only comments)")
    for kind, count in sorted(skipped.items()):
        if kind == TRUNCATED_LAST_LINE:
            continue
        log.warning("%s: skipped %d %s line(s) (message type not read by posekit)", path, count, kind)


def _last_line(parser: CarmenParser, tail: tuple[int, bytes], truncated_tail: str) -> Iterator[Record]:
    records = parse_last_line(lambda: list(parser.records([tail])), truncated_tail, parser.skipped)
    for _, record in records:
        yield record


def stream_carmen(path: str | os.PathLike[str], *, no_return_range: float = FLASER_NO_RETURN_M,
                  angle_min: float | None = None, angle_increment: float | None = None,
                  truncated_tail: str = "warn", progress: Progress | None = None,
                  chunk_bytes: int = DEFAULT_CHUNK_BYTES) -> RecordStream:
    """A lazy, re-iterable stream of the records of a CARMEN log.

    Parameters
    ----------
    path
        ``.clf``/``.log`` file, optionally ``.gz``/``.bz2`` compressed.
    no_return_range
        FLASER readings ``>=`` this (m) are "no return" (``+inf``); also the scans' ``range_max``.
    angle_min, angle_increment
        Override the FLASER beam geometry (rad); default :func:`flaser_beam_geometry`.
    truncated_tail
        ``"warn"`` drops an incomplete final line without newline (counted in ``skipped``);
        ``"error"`` raises.
    progress
        Receives compressed bytes read / file size.
    chunk_bytes
        Decompressed bytes parsed at a time (memory use is a small multiple of this).

    Returns
    -------
    RecordStream
        Iterate for :class:`~posekit.types.laserlog.ScanRecord`, ``OdometryRecord`` and
        ``ParamRecord`` in file order; ``.collect()`` for a :class:`LaserLog`.
    """
    if truncated_tail not in ("warn", "error"):
        raise ArgumentError(f"truncated_tail must be 'warn' or 'error', got {truncated_tail!r}")
    path = Path(path)

    def produce(skipped: Counter[str]) -> Iterator[Record]:
        return _stream(path, skipped, no_return=no_return_range, angle_min=angle_min,
                       angle_increment=angle_increment, truncated_tail=truncated_tail, progress=progress,
                       chunk_bytes=chunk_bytes)

    return RecordStream(produce, source=str(path))


def read_carmen(path: str | os.PathLike[str], *, progress: Progress | None = None, **options: Any) -> LaserLog:
    """Read a whole CARMEN log into a :class:`LaserLog` (options as :func:`stream_carmen`)."""
    return stream_carmen(path, progress=progress, **options).collect()


def read_carmen_trajectory(path: str | os.PathLike[str], *, source: str = "auto",
                           progress: Progress | None = None, **options: Any):
    """The odometry of a CARMEN log as an SE(2) :class:`~posekit.types.trajectory.Trajectory`.

    ``source`` is ``"auto"`` (``ODOM`` messages if any, else the odometry poses inside the laser
    messages), ``"odom"``, ``"scan_odom"`` or ``"laser"`` (the laser poses: the corrected ones
    in GMapping-corrected logs); see :meth:`LaserLog.trajectory` for sorting and duplicates.
    """
    return read_carmen(path, progress=progress, **options).trajectory(source=source)


# -- writing ---------------------------------------------------------------------------------
def _num(value: float) -> str:
    return repr(float(value))


def _nums(values: Iterable[float]) -> str:
    return " ".join(map(repr, values))


def _host(host: str) -> str:
    return host if host and not any(c.isspace() for c in host) else "nohost"


def _time_tail(ipc_ts: float, host: str, logger_ts: float, index: int) -> str:
    if not math.isfinite(ipc_ts):
        raise DataError(f"record {index}: CARMEN messages need a finite ipc_ts, this one has {ipc_ts} "
                        "(logs without time stamps, such as DP-SLAM's, cannot be written as CARMEN)")
    return f"{_num(ipc_ts)} {_host(host)} {_num(logger_ts)}"


def _scan_line(rec: ScanRecord, index: int) -> str:
    scan = rec.scan
    laser = rec.laser_pose_xytheta if rec.laser_pose_xytheta is not None else rec.odom_pose_xytheta
    odom = rec.odom_pose_xytheta if rec.odom_pose_xytheta is not None else rec.laser_pose_xytheta
    if laser is None or odom is None:
        raise DataError(f"record {index}: a CARMEN laser message needs a laser or odometry pose; "
                        "this scan has neither")
    time_tail = _time_tail(rec.ipc_ts, rec.host, rec.logger_ts, index)
    n = scan.beam_count
    a0, da = flaser_beam_geometry(n)
    as_flaser = (rec.message == "FLASER" and scan.intensities is None and math.isclose(scan.angle_min, a0)
                 and math.isclose(scan.angle_increment, da) and scan.range_max == FLASER_NO_RETURN_M
                 and scan.range_min == 0.0)
    if as_flaser:
        raw = raw_from_rep117(scan.ranges, no_return_value=FLASER_WRITE_NO_RETURN_M, invalid_value=0.0)
        return (f"FLASER {n} {_nums(raw.tolist())} {_nums(laser.tolist())} {_nums(odom.tolist())} "
                f"{time_tail}")
    max_range = scan.range_max if math.isfinite(scan.range_max) else FLASER_WRITE_NO_RETURN_M
    raw = raw_from_rep117(scan.ranges, no_return_value=max_range, invalid_value=0.0)
    extra = {key: rec.extra.get(key, 0.0) for key in EXTRA_KEYS}
    fov = rec.extra.get("fov", scan.angle_increment * max(n - 1, 0))
    rem = scan.intensities.tolist() if scan.intensities is not None else []
    head = [extra["laser_type"], scan.angle_min, fov, scan.angle_increment, max_range, extra["accuracy"],
            extra["remission_mode"]]
    tail = [extra[k] for k in ("tv", "rv", "forward_safety_dist", "side_safety_dist", "turn_axis")]
    parts = ["ROBOTLASER1", _nums(head), str(n), _nums(raw.tolist()), str(len(rem)), _nums(rem),
             _nums(laser.tolist()), _nums(odom.tolist()), _nums(tail), time_tail]
    return " ".join(p for p in parts if p)


def _record_line(rec: Record, index: int) -> str:
    if isinstance(rec, ScanRecord):
        return _scan_line(rec, index)
    if isinstance(rec, OdometryRecord):
        return (f"ODOM {_nums(rec.pose_xytheta.tolist())} {_nums([rec.tv, rec.rv, rec.accel])} "
                f"{_time_tail(rec.ipc_ts, rec.host, rec.logger_ts, index)}")
    if isinstance(rec, ParamRecord):
        if not rec.name or any(c.isspace() for c in rec.name) or not rec.value.strip():
            raise DataError(f"record {index}: PARAM name {rec.name!r} / value {rec.value!r} cannot be "
                            "written (name without spaces and a non-empty value needed)")
        return f"PARAM {rec.name} {rec.value} {_num(rec.ipc_ts)} {_host(rec.host)} {_num(rec.logger_ts)}"
    if isinstance(rec, WheelTicksRecord):
        raise DataError(f"record {index}: CARMEN has no message for raw wheel-encoder ticks; integrate "
                        "them to odometry first")
    raise DataError(f"record {index}: cannot write a {type(rec).__name__} to a CARMEN log")


def write_carmen(records: LaserLog | Iterable[Record], path: str | os.PathLike[str]) -> None:
    """Write records (a :class:`LaserLog` or any iterable, e.g. a stream) as a CARMEN log.

    Scans read from ``FLASER`` with the standard geometry and limits are written as
    ``FLASER``; any other scan (intensities, other angles or ``range_max``) as
    ``ROBOTLASER1``, which keeps angles, ``max_range`` and intensities (not ``range_min``:
    it reads back as 0).  ``+inf`` is written as the no-return code (81.91 m, or
    ``max_range``), ``nan`` and ``-inf`` as 0.  Floats are written with ``repr`` so they read
    back bit-identical; a host name that is empty or contains spaces becomes ``nohost``.
    A ``.gz``/``.bz2`` name compresses.  The file appears atomically (nothing on error).

    Raises
    ------
    DataError
        A record CARMEN cannot hold: wheel ticks, a scan without any pose, a NaN time stamp.
    """
    import bz2
    import gzip

    path = Path(path)
    name = path.name.lower()
    with atomic_write(path, "wb") as raw:
        if name.endswith(".gz"):
            stream: Any = gzip.GzipFile(fileobj=raw, mode="wb", mtime=0)
        elif name.endswith(".bz2"):
            stream = bz2.BZ2File(raw, mode="wb")
        else:
            stream = raw
        try:
            stream.write(b"# CARMEN Logfile (written by posekit)\n"
                         b"# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n")
            batch: list[str] = []
            for index, rec in enumerate(records):
                batch.append(_record_line(rec, index))
                if len(batch) >= 2048:
                    stream.write(("\n".join(batch) + "\n").encode())
                    batch.clear()
            if batch:
                stream.write(("\n".join(batch) + "\n").encode())
        finally:
            if stream is not raw:
                stream.close()


# -- summary and registration ----------------------------------------------------------------
_FIELD_TEXT = {
    "FLASER": "n, n ranges (m), laser x y theta, odom x y theta, ipc_ts host logger_ts",
    "ROBOTLASER1": "laser settings, n ranges, nrem remissions, laser pose, robot pose, velocities, "
                   "safety distances, ipc_ts host logger_ts",
    "ODOM": "x y theta tv rv accel ipc_ts host logger_ts",
    "PARAM": "name value [ipc_ts] host logger_ts",
}


def summarize_carmen(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """Counts, beam counts, time span and pose bounds of a CARMEN log (for ``posekit info``)."""
    return summarize_records(stream_carmen(path, progress=progress), fields=_FIELD_TEXT)


_CARMEN_STARTS = (b"FLASER ", b"ODOM ", b"PARAM ", b"ROBOTLASER1 ", b"RAWLASER", b"TRUEPOS ", b"NEFF ",
                  b"SYNC ", b"RLASER ")


def _sniff(path: Path, head: bytes) -> bool:
    lines = head.split(b"\n")[:-1] or head.split(b"\n")
    for line in lines:
        if line.startswith(b"#"):
            if b"CARMEN" in line or b"message_name" in line:
                return True
            continue
        if line.strip():
            return line.startswith(_CARMEN_STARTS)
    return False


FORMATS = [
    FormatSpec(
        name="carmen",
        description="CARMEN laser log (FLASER, ROBOTLASER1, ODOM, PARAM; plain, .gz or .bz2)",
        suffixes=(".clf", ".clf.gz", ".clf.bz2", ".log", ".log.gz", ".log.bz2", ".carmen"),
        summarize=summarize_carmen,
        sniff=_sniff,
        readers={"laserlog": read_carmen, "trajectory": read_carmen_trajectory},
        writers={"laserlog": write_carmen},
        priority=1,
    )
]
