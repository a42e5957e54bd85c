"""2D laser logs: a time-ordered stream of records, lazily iterated or collected.

A log (CARMEN ``.clf``/``.log``, Mines Hokuyo ``.dat``, DP-SLAM ``.log``) is a sequence of
*records* in file order:

- :class:`ScanRecord` -- a :class:`~posekit.types.scan.LaserScan` with the laser pose and the
  robot's odometry pose logged with it (CARMEN ``FLASER`` / ``ROBOTLASER1``).
- :class:`OdometryRecord` -- a wheel-odometry pose ``x y theta`` with velocities (``ODOM``).
- :class:`WheelTicksRecord` -- raw encoder counts (Mines logs), left to a robot model to
  integrate (see the odometry module); the reader does not guess wheel geometry.
- :class:`ParamRecord` -- a ``PARAM name value`` pair.

Poses are ``(3,)`` float64 ``[x, y, theta]`` (m, m, rad) in the log's odometry frame, exactly as
logged (no re-wrapping).  Times are seconds: ``ipc_ts`` (when the message was published) for
CARMEN, the sensor time stamp for Mines, NaN when the format has none (DP-SLAM).

Reading is lazy: a :class:`RecordStream` re-reads its file on every iteration and holds at
most a few MiB; :meth:`RecordStream.collect` gathers everything into a :class:`LaserLog`,
which offers the array views (odometry trajectory, scan poses, a ranges matrix).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np

from posekit.errors import DataError
from posekit.types.scan import LaserScan, _is_frozen
from posekit.types.trajectory import Trajectory

__all__ = [
    "LaserLog",
    "OdometryRecord",
    "ParamRecord",
    "PoseRelations",
    "Record",
    "RecordStream",
    "ScanRecord",
    "WheelTicksRecord",
]

NAN = float("nan")

log = logging.getLogger(__name__)


_NO_EXTRA: Mapping[str, float] = MappingProxyType({})


def _pose(values: object | None, name: str) -> np.ndarray | None:
    if values is None:
        return None
    if _is_frozen(values) and values.shape == (3,):
        return values
    pose = np.array(values, dtype=np.float64, copy=True).reshape(-1)
    if pose.shape != (3,):
        raise DataError(f"{name} must be [x, y, theta], got shape {pose.shape}")
    pose.flags.writeable = False
    return pose


@dataclass(frozen=True, eq=False)
class ScanRecord:
    """A laser scan with the poses logged beside it.

    Attributes
    ----------
    scan
        The scan; ``scan.time`` equals ``ipc_ts``.
    laser_pose_xytheta
        ``(3,)`` pose of the laser (m, m, rad) in the odometry frame as logged, or ``None``.
        In GMapping-corrected Radish logs this is the *corrected* pose.
    odom_pose_xytheta
        ``(3,)`` odometry pose of the robot at scan time, or ``None``.
    ipc_ts, host, logger_ts
        CARMEN time stamp (s), host name and logger time (s); NaN / ``""`` when absent.
    message
        Message type it came from (``"FLASER"``, ``"ROBOTLASER1"``, ``"Laser"``, ``"HOKUYO"``).
    extra
        Further numeric fields of the message (``ROBOTLASER1``: ``laser_type``, ``accuracy``,
        ``remission_mode``, ``tv``, ``rv``, ``forward_safety_dist``, ``side_safety_dist``,
        ``turn_axis``).
    """

    scan: LaserScan
    laser_pose_xytheta: np.ndarray | None
    odom_pose_xytheta: np.ndarray | None
    ipc_ts: float
    host: str = ""
    logger_ts: float = NAN
    message: str = "FLASER"
    extra: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "laser_pose_xytheta", _pose(self.laser_pose_xytheta, "laser_pose_xytheta"))
        object.__setattr__(self, "odom_pose_xytheta", _pose(self.odom_pose_xytheta, "odom_pose_xytheta"))
        object.__setattr__(self, "extra", MappingProxyType(dict(self.extra)) if self.extra else _NO_EXTRA)

    def __repr__(self) -> str:
        pose = None if self.laser_pose_xytheta is None else self.laser_pose_xytheta.round(4).tolist()
        return f"ScanRecord({self.message}, t={self.ipc_ts!r}, {self.scan.beam_count} beams, laser pose {pose})"

    @property
    def time(self) -> float:
        return self.ipc_ts


@dataclass(frozen=True, eq=False)
class OdometryRecord:
    """One odometry reading (CARMEN ``ODOM``; DP-SLAM ``Odometry``).

    Attributes
    ----------
    pose_xytheta
        ``(3,)`` robot pose (m, m, rad) in the odometry frame.
    tv, rv, accel
        Translational (m/s) and rotational (rad/s) velocity and acceleration (m/s²); NaN if absent.
    message
        Message type it came from (``"ODOM"``, ``"Odometry"``).
    """

    pose_xytheta: np.ndarray
    ipc_ts: float
    tv: float = NAN
    rv: float = NAN
    accel: float = NAN
    host: str = ""
    logger_ts: float = NAN
    message: str = "ODOM"

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose_xytheta", _pose(self.pose_xytheta, "pose_xytheta"))

    @property
    def time(self) -> float:
        return self.ipc_ts


@dataclass(frozen=True)
class WheelTicksRecord:
    """Raw cumulative wheel-encoder counts at ``time`` (s), as the log has them."""

    time: float
    left: int
    right: int


@dataclass(frozen=True)
class ParamRecord:
    """``PARAM name value``; ``value`` is kept as text (CARMEN values are untyped)."""

    name: str
    value: str
    ipc_ts: float = NAN
    host: str = ""
    logger_ts: float = NAN

    @property
    def time(self) -> float:
        return self.ipc_ts


Record = ScanRecord | OdometryRecord | WheelTicksRecord | ParamRecord


class RecordStream:
    """A re-iterable, lazy stream of records read from one file.

    Parameters
    ----------
    produce
        ``produce(counter) -> iterator of records``; it adds to ``counter`` what it skipped
        (message types it does not understand, a truncated final line...).
    source
        The file, for messages and :attr:`LaserLog.source`.

    Each ``iter()`` reads the file again; :attr:`skipped` holds the counts of the latest
    complete or partial pass.
    """

    def __init__(self, produce: Callable[[Counter[str]], Iterator[Record]], source: str | None = None) -> None:
        self._produce = produce
        self.source = source
        self.skipped: Counter[str] = Counter()

    def __iter__(self) -> Iterator[Record]:
        self.skipped = Counter()
        return self._produce(self.skipped)

    def collect(self) -> LaserLog:
        """Read everything into a :class:`LaserLog`."""
        records = tuple(iter(self))
        return LaserLog(records=records, source=self.source, skipped=dict(self.skipped))


@dataclass(frozen=True, eq=False)
class LaserLog:
    """All records of a log, in file order, with array views.

    Attributes
    ----------
    records
        Every record in file order.
    source
        File it was read from (or ``None``).
    skipped
        ``{what: count}`` of lines the reader recognised but did not turn into records (e.g.
        ``{"NEFF": 910}``); empty when everything was used.
    """

    records: tuple[Record, ...]
    source: str | None = None
    skipped: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "records", tuple(self.records))
        object.__setattr__(self, "skipped", MappingProxyType(dict(self.skipped)))

    @classmethod
    def from_records(cls, records: Iterable[Record], *, source: str | None = None,
                     skipped: Mapping[str, int] | None = None) -> LaserLog:
        return cls(records=tuple(records), source=source, skipped=dict(skipped or {}))

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[Record]:
        return iter(self.records)

    def __repr__(self) -> str:  # one line: the records themselves can be hundreds of MB of text
        times = [r.ipc_ts for r in self.scans if np.isfinite(r.ipc_ts)]
        span = f", t=[{min(times):.3f}, {max(times):.3f}] s" if times else ""
        return (f"LaserLog(source={self.source!r}, {len(self.scans)} scans, {len(self.odometry)} odometry, "
                f"{len(self.wheel_ticks)} wheel ticks, {len(self.params)} params{span})")

    # -- record selections -------------------------------------------------------------
    @cached_property
    def scans(self) -> tuple[ScanRecord, ...]:
        """The ``ScanRecord`` records in file order."""
        return tuple(r for r in self.records if isinstance(r, ScanRecord))

    @cached_property
    def odometry(self) -> tuple[OdometryRecord, ...]:
        """The ``OdometryRecord`` records in file order."""
        return tuple(r for r in self.records if isinstance(r, OdometryRecord))

    @cached_property
    def wheel_ticks(self) -> tuple[WheelTicksRecord, ...]:
        """The ``WheelTicksRecord`` records in file order."""
        return tuple(r for r in self.records if isinstance(r, WheelTicksRecord))

    @property
    def params(self) -> dict[str, str]:
        """``{name: value}`` of the ``PARAM`` records (a later value wins)."""
        return {r.name: r.value for r in self.records if isinstance(r, ParamRecord)}

    # -- arrays ------------------------------------------------------------------------
    def odometry_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times (N,), xytheta (N, 3))`` of the odometry records, in file order.

        Raises
        ------
        DataError
            The log has no odometry records (use :meth:`scan_poses` with ``which="odom"``).
        """
        odom = self.odometry
        if not odom:
            raise DataError(f"{self.source or 'the log'} has no odometry records")
        times = np.array([r.ipc_ts for r in odom], dtype=np.float64)
        return times, np.stack([r.pose_xytheta for r in odom])

    def scan_poses(self, which: str = "laser") -> tuple[np.ndarray, np.ndarray]:
        """``(times (S,), xytheta (S, 3))`` of the scans' ``"laser"`` or ``"odom"`` poses.

        Raises
        ------
        DataError
            ``which`` is unknown, or some scan lacks that pose.
        """
        if which not in ("laser", "odom"):
            raise DataError(f"which must be 'laser' or 'odom', got {which!r}")
        scans = self.scans
        poses = [s.laser_pose_xytheta if which == "laser" else s.odom_pose_xytheta for s in scans]
        if not scans or any(p is None for p in poses):
            raise DataError(f"{self.source or 'the log'}: not every scan carries a {which} pose "
                            f"({sum(p is not None for p in poses)} of {len(scans)} do)")
        times = np.array([s.ipc_ts for s in scans], dtype=np.float64)
        return times, np.stack(poses)  # type: ignore[arg-type]

    def scan_times(self) -> np.ndarray:
        """``(S,)`` scan times (s)."""
        return np.array([s.ipc_ts for s in self.scans], dtype=np.float64)

    def ranges_array(self) -> np.ndarray:
        """``(S, N)`` REP-117 ranges of all scans (m).

        Raises
        ------
        DataError
            There are no scans, or the scans have different beam counts.
        """
        scans = self.scans
        if not scans:
            raise DataError(f"{self.source or 'the log'} has no scans")
        counts = sorted({s.scan.beam_count for s in scans})
        if len(counts) > 1:
            raise DataError(f"{self.source or 'the log'}: scans have different beam counts {counts}; "
                            "use the scans one by one")
        return np.stack([s.scan.ranges for s in scans])

    def trajectory(self, source: str = "auto"):
        """The log's odometry (or scan poses) as an SE(2) :class:`~posekit.types.trajectory.Trajectory`.

        Parameters
        ----------
        source
            ``"odom"``: the odometry records; ``"scan_odom"``: the odometry poses stored in
            the scan records; ``"laser"``: the laser poses of the scan records (the corrected
            poses in GMapping-corrected logs); ``"auto"``: ``"odom"`` if there are odometry
            records, else ``"scan_odom"``.

        Notes
        -----
        Log time stamps are not always monotonic (the Intel CARMEN log has 602 ``ODOM``
        messages stamped earlier than the one before them): poses are sorted by time (stable
        sort) and a pose whose time equals the previous one is dropped, with a warning giving
        the count.  A log without time stamps (DP-SLAM) gets the record indices 0, 1, 2, ...
        as times, with a warning.

        Raises
        ------
        DataError
            The requested poses are missing, or some are not finite.
        """

        if source not in ("auto", "odom", "scan_odom", "laser"):
            raise DataError(f"source must be 'auto', 'odom', 'scan_odom' or 'laser', got {source!r}")
        if source == "auto":
            source = "odom" if self.odometry else "scan_odom"
        if source == "odom":
            times, xyt = self.odometry_arrays()
        else:
            times, xyt = self.scan_poses("odom" if source == "scan_odom" else "laser")
        if np.isnan(times).all():
            log.warning("%s has no time stamps: trajectory times are the record indices 0, 1, 2, ...",
                        self.source or "the log")
            times = np.arange(len(times), dtype=np.float64)
        order = np.argsort(times, kind="stable")
        times, xyt = times[order], xyt[order]
        keep = np.concatenate(([True], np.diff(times) > 0))
        if not keep.all():
            log.warning("%s: dropped %d pose(s) whose time stamp repeats the previous one",
                        self.source or "the log", int((~keep).sum()))
        return Trajectory.from_xytheta(times[keep], xyt[keep])

    def wheel_ticks_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times (N,), ticks (N, 2) int64 [left, right])`` raw encoder counts."""
        ticks = self.wheel_ticks
        if not ticks:
            raise DataError(f"{self.source or 'the log'} has no wheel-encoder records")
        times = np.array([t.time for t in ticks], dtype=np.float64)
        return times, np.array([(t.left, t.right) for t in ticks], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class PoseRelations:
    """Relative poses between pairs of times (Kümmerle et al. 2009 ``.relations`` files).

    Relation ``k`` is the pose of the robot at ``t2[k]`` expressed in the robot frame at
    ``t1[k]`` (``T_{t1 t2}``); times match the ``ipc_ts`` of the log's laser messages.

    Attributes
    ----------
    t1, t2
        ``(K,)`` times (s).
    translation
        ``(K, 3)`` ``[x, y, z]`` (m).
    rpy
        ``(K, 3)`` ``[roll, pitch, yaw]`` (rad); 2D relations have roll = pitch = 0.
    """

    t1: np.ndarray
    t2: np.ndarray
    translation: np.ndarray
    rpy: np.ndarray

    def __post_init__(self) -> None:
        shapes = {"t1": (-1,), "t2": (-1,), "translation": (-1, 3), "rpy": (-1, 3)}
        arrays = {}
        for name, shape in shapes.items():
            a = np.array(getattr(self, name), dtype=np.float64, copy=True)
            if a.ndim != len(shape) or (len(shape) == 2 and a.shape[1] != 3):
                raise DataError(f"{name} must have shape {'(K,)' if len(shape) == 1 else '(K, 3)'}, got {a.shape}")
            a.flags.writeable = False
            arrays[name] = a
            object.__setattr__(self, name, a)
        sizes = {a.shape[0] for a in arrays.values()}
        if len(sizes) != 1:
            raise DataError(f"relations arrays have different lengths: { {k: v.shape[0] for k, v in arrays.items()} }")

    def __len__(self) -> int:
        return int(self.t1.shape[0])

    @property
    def xytheta(self) -> np.ndarray:
        """``(K, 3)`` planar relative poses ``[x, y, yaw]``."""
        return np.column_stack((self.translation[:, 0], self.translation[:, 1], self.rpy[:, 2]))
