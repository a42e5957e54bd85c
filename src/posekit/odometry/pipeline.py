"""Run laser odometry over a whole log: inputs from a :class:`LaserLog`, the loop, the result.

:func:`odometry_inputs` turns a log into what the estimators need: one time, one scan and one
odometry pose per scan (laser frame, odometry world frame).  Where the odometry comes from:

* raw CARMEN logs: the laser pose logged inside each ``FLASER`` record (the odometry at the
  scan's time, mount included); DP-SLAM logs: the ``Odometry`` pose before each scan;
* GMapping-corrected Radish logs, whose ``FLASER`` lines carry *corrected* poses (recognised by
  the ``ODOM`` record after each keyframe that jumps to the keyframe's pose): the last ``ODOM``
  pose before each scan in file order, chained across those resets (see
  :func:`_odom_in_file_order`), moved to the laser by ``PARAM robot_frontlaser_offset``;
* logs with wheel ticks (Mines): integrated with :data:`~posekit.odometry.wheel.MINES_ROBOT`
  and moved to the laser 145 mm ahead of the axle;
* otherwise ``None`` (then the estimators predict with a constant-velocity model).

:func:`run_odometry` then feeds the scans one by one to
:class:`~posekit.odometry.local_map.LocalMapOdometry` or
:class:`~posekit.odometry.scan_to_scan.ScanToScanOdometry`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import xytheta_between, xytheta_compose
from posekit.odometry.config import OdometryConfig
from posekit.odometry.local_map import LocalMapOdometry
from posekit.odometry.result import OdometryResult, StepDiagnostics
from posekit.odometry.scan_to_scan import ScanToScanOdometry
from posekit.odometry.wheel import (
    MINES_ROBOT,
    integrate_wheel_ticks,
    laser_poses_from_robot,
    odometry_at_times,
)
from posekit.types.laserlog import OdometryRecord, ScanRecord
from posekit.types.scan import LaserScan
from posekit.util.progress import Progress, report

__all__ = ["OdometryInputs", "odometry_inputs", "run_odometry"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OdometryInputs:
    """Per-scan inputs of laser odometry.

    Attributes
    ----------
    times
        ``(N,)`` scan times (s; indices when the log has none).
    scans
        ``N`` scans.
    odometry_xytheta
        ``(N, 3)`` laser poses from odometry in the odometry frame, or ``None``.
    odometry_source
        Where the odometry came from (``"ODOM"``, ``"wheel ticks"``, ``"scan records"``, ``"none"``).
    laser_in_base_xytheta
        ``(3,)`` pose of the laser in the robot's base frame (``T_base_laser``, REP-105
        ``base_link``) as the log gives it (CARMEN ``robot_frontlaser_offset`` or the difference of
        the laser and odometry poses in ``FLASER`` records; the Mines robot's mount); zeros when
        the log says nothing.  Trajectories of the robot (what ground truth such as the Kümmerle
        relations describes) are the laser poses composed with its inverse.
    """

    times: np.ndarray
    scans: tuple[LaserScan, ...]
    odometry_xytheta: np.ndarray | None
    odometry_source: str
    laser_in_base_xytheta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.scans)

    def subset(self, start: int = 0, stop: int | None = None) -> OdometryInputs:
        odo = None if self.odometry_xytheta is None else self.odometry_xytheta[start:stop]
        return replace(self, times=self.times[start:stop], scans=self.scans[start:stop], odometry_xytheta=odo)

    def without_backward_times(self, tolerance: float = 5.0) -> OdometryInputs:
        """These inputs without the scans whose time lies more than ``tolerance`` seconds before an
        earlier scan's (a clock reset or a corrupt stamp); each dropped scan is named in
        :attr:`notes` (the first three) with the count.  Smaller steps back are jitter of the
        logger (intel.clf has 1,612 of up to 0.9 s: its messages are in file order, not in
        ``ipc_ts`` order) and stay, processed in file order, with a note."""
        t = np.asarray(self.times, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            latest = np.maximum.accumulate(np.where(np.isfinite(t), t, -np.inf))
        behind = np.zeros(len(t))
        behind[1:] = latest[:-1] - t[1:]
        with np.errstate(invalid="ignore"):
            back = behind > tolerance
            jitter = (behind > 0) & ~back
        notes = list(self.notes)
        if jitter.any():
            notes.append(f"{int(jitter.sum())} scan(s) are stamped up to {behind[jitter].max():.3f} s before an "
                         "earlier scan: processed in file order, trajectories sorted by time")
        if not back.any():
            return replace(self, notes=tuple(notes)) if jitter.any() else self
        keep = np.flatnonzero(~back)
        idx = np.flatnonzero(back)
        named = ", ".join(f"scan {k} (t={t[k]:.3f} s, {latest[k - 1] - t[k]:.3f} s before scan {k - 1}'s)"
                          for k in idx[:3])
        note = (f"{len(idx)} scan(s) whose time goes backwards were skipped: {named}"
                + (", ..." if len(idx) > 3 else ""))
        odo = None if self.odometry_xytheta is None else self.odometry_xytheta[keep]
        return replace(self, times=t[keep], scans=tuple(self.scans[k] for k in keep), odometry_xytheta=odo,
                       notes=(*notes, note))


def _frontlaser_offset(params: dict[str, str]) -> np.ndarray:
    value = params.get("robot_frontlaser_offset")
    try:
        return np.array([float(value), 0.0, 0.0]) if value is not None else np.zeros(3)
    except ValueError:
        log.warning("PARAM robot_frontlaser_offset=%r is not a number; using 0", value)
        return np.zeros(3)


def _laser_mount(laserlog) -> np.ndarray:
    """``(3,)`` ``T_base_laser`` of a log: the median difference of the laser and odometry poses of its
    ``FLASER``/``ROBOTLASER1`` records when they carry both, else ``PARAM robot_frontlaser_offset``."""
    pairs = [(r.odom_pose_xytheta, r.laser_pose_xytheta) for r in laserlog.scans
             if r.odom_pose_xytheta is not None and r.laser_pose_xytheta is not None
             and r.message in ("FLASER", "ROBOTLASER1", "LaserScan")]
    if pairs:
        odom = np.array([p[0] for p in pairs], dtype=np.float64)
        laser = np.array([p[1] for p in pairs], dtype=np.float64)
        mount = np.median(xytheta_between(odom, laser), axis=0)
        if np.all(np.isfinite(mount)) and np.hypot(mount[0], mount[1]) < 5.0:
            return np.where(np.abs(mount) < 1e-6, 0.0, mount)
    return _frontlaser_offset(laserlog.params)


def _odom_in_file_order(laserlog) -> np.ndarray:
    """Odometry robot pose at each scan from the ``ODOM`` records, in file order.

    Each scan takes the pose of the last ``ODOM`` record before it in the file (CARMEN writes
    the odometry reading of a scan just before it; time stamps are not used because some logs
    have out-of-order or zero stamps).  The pose is chained from the increments between
    consecutive ``ODOM`` records, and an increment *into* a record that repeats the preceding
    scan's laser pose exactly is dropped: GMapping-corrected logs reset the odometry to the
    corrected pose after every keyframe that way, and chaining across the reset would mix the
    raw and the corrected frames.
    """
    chained = None
    last_raw = None
    last_scan_pose = None
    after_scan = False
    out = []
    for rec in laserlog.records:
        if isinstance(rec, OdometryRecord):
            pose = rec.pose_xytheta
            if chained is None or last_raw is None:  # the first ODOM record (both are set together)
                chained = np.array(pose, dtype=np.float64)
            elif not (after_scan and last_scan_pose is not None and np.array_equal(pose, last_scan_pose)):
                chained = xytheta_compose(chained, xytheta_between(last_raw, pose))
            last_raw = pose
            after_scan = False
        elif isinstance(rec, ScanRecord):
            out.append(np.zeros(3) if chained is None else chained.copy())
            last_scan_pose = rec.laser_pose_xytheta
            after_scan = True
    if chained is None:
        raise DataError(f"{laserlog.source or 'the log'} has no ODOM records")
    first = next((i for i, r in enumerate(laserlog.records) if isinstance(r, OdometryRecord)), 0)
    # scans before the first ODOM take the first reading
    poses = np.stack(out)
    n_before = sum(1 for r in laserlog.records[:first] if isinstance(r, ScanRecord))
    if n_before:
        poses[:n_before] = poses[n_before] if n_before < len(poses) else 0.0
    return poses


def _has_gmapping_resets(laserlog) -> bool:
    """True when an ``ODOM`` record right after a scan jumps to that scan's pose (a corrected log)."""
    last_raw = None
    scan_pose = None
    for rec in laserlog.records:
        if isinstance(rec, OdometryRecord):
            pose = rec.pose_xytheta
            if (scan_pose is not None and last_raw is not None and np.array_equal(pose, scan_pose)
                    and not np.array_equal(pose, last_raw)):
                return True
            last_raw, scan_pose = pose, None
        elif isinstance(rec, ScanRecord):
            scan_pose = rec.laser_pose_xytheta
    return False


def odometry_inputs(laserlog, *, odometry: str = "auto") -> OdometryInputs:
    """Per-scan times, scans and odometry laser poses of a :class:`~posekit.types.laserlog.LaserLog`.

    Parameters
    ----------
    laserlog
        The log (any reader's).
    odometry
        ``"auto"`` (see the module text), ``"odom"`` (``ODOM`` / ``Odometry`` records),
        ``"ticks"`` (wheel encoders), ``"scan"`` (the pose in each scan record), ``"none"``.

    Raises
    ------
    DataError
        The log has no scans, or the requested odometry source is missing.
    """
    records = laserlog.scans
    if not records:
        raise DataError(f"{laserlog.source or 'the log'} has no laser scans")
    times = np.array([r.ipc_ts for r in records], dtype=np.float64)
    if np.isnan(times).all():
        times = np.arange(len(records), dtype=np.float64)
    scans = tuple(r.scan for r in records)
    mount = _laser_mount(laserlog)
    if odometry == "auto":
        has_scan_poses = all(r.odom_pose_xytheta is not None or r.laser_pose_xytheta is not None for r in records)
        if laserlog.odometry and (_has_gmapping_resets(laserlog) or not has_scan_poses):
            odometry = "odom"
        elif has_scan_poses:
            odometry = "scan"
        elif laserlog.wheel_ticks:
            odometry = "ticks"
        elif laserlog.odometry:
            odometry = "odom"
        else:
            odometry = "none"
    if odometry == "odom":
        robot = _odom_in_file_order(laserlog)
        return OdometryInputs(times, scans, xytheta_compose(robot, mount), "ODOM", mount)
    if odometry == "ticks":
        tick_times, ticks = laserlog.wheel_ticks_arrays()
        robot = integrate_wheel_ticks(ticks[:, 0], ticks[:, 1], MINES_ROBOT)
        laser = laser_poses_from_robot(robot, MINES_ROBOT)
        scan_times = np.array([r.scan.time for r in records], dtype=np.float64)
        if np.isnan(scan_times).any() or len(tick_times) != len(records):
            raise DataError(f"{laserlog.source or 'the log'}: cannot pair {len(tick_times)} tick readings "
                            f"with {len(records)} scans")
        return OdometryInputs(times, scans, odometry_at_times(scan_times, tick_times, laser), "wheel ticks",
                              MINES_ROBOT.laser_xytheta)
    if odometry == "scan":
        poses: list[np.ndarray] = []
        for r in records:
            if r.odom_pose_xytheta is not None:
                if r.laser_pose_xytheta is not None and r.message in ("FLASER", "ROBOTLASER1", "LaserScan"):
                    # raw CARMEN: laser pose = odometry pose ⊕ mount; the mount is their difference
                    poses.append(r.laser_pose_xytheta)
                else:
                    poses.append(r.odom_pose_xytheta)
            elif r.laser_pose_xytheta is not None:
                poses.append(r.laser_pose_xytheta)
            else:
                raise DataError(f"{laserlog.source or 'the log'}: a scan record at t={r.ipc_ts} has no pose")
        return OdometryInputs(times, scans, np.stack(poses), "scan records", mount)
    if odometry == "none":
        return OdometryInputs(times, scans, None, "none", mount)
    raise DataError(f"unknown odometry source {odometry!r}; expected auto, odom, ticks, scan or none")


def run_odometry(
    inputs: OdometryInputs | Sequence[LaserScan],
    config: OdometryConfig | None = None,
    *,
    odometry_xytheta: np.ndarray | None = None,
    times: np.ndarray | None = None,
    progress: Progress | None = None,
    stop: Callable[[], bool] | None = None,
) -> OdometryResult:
    """Laser odometry over a sequence of scans.

    Parameters
    ----------
    inputs
        :class:`OdometryInputs`, or a sequence of scans (then ``odometry_xytheta`` / ``times``
        may be given separately).
    config
        Settings (default :class:`~posekit.odometry.config.OdometryConfig`: scan-to-local-map,
        point-to-line, boxing search).
    odometry_xytheta
        ``(N, 3)`` odometry laser poses when ``inputs`` is a plain sequence; ``None``:
        constant-velocity prediction.
    times
        ``(N,)`` scan times when ``inputs`` is a plain sequence (default: scan times, else indices).
    progress
        Receives (scans done, total).
    stop
        Asked before every scan after the first; True ends the run there and the result covers
        the scans so far (e.g. the flag of :func:`posekit.util.interrupt.graceful_interrupt`).

    Returns
    -------
    OdometryResult
        Poses in the frame of the first scan's odometry pose, and one diagnostics row per scan.

    Raises
    ------
    DataError
        No scans, odometry of the wrong shape or with NaN/Inf.
    """
    config = config or OdometryConfig()
    if not isinstance(inputs, OdometryInputs):
        scans = tuple(inputs)
        if times is None:
            times = np.array([s.time for s in scans], dtype=np.float64)
            if np.isnan(times).any():
                times = np.arange(len(scans), dtype=np.float64)
        inputs = OdometryInputs(np.asarray(times, dtype=np.float64), scans,
                                None if odometry_xytheta is None else np.asarray(odometry_xytheta, dtype=np.float64),
                                "given" if odometry_xytheta is not None else "none")
    n = len(inputs)
    if n == 0:
        raise DataError("laser odometry needs at least one scan, got none")
    if inputs.times.shape != (n,):
        raise DataError(f"{n} scans but {inputs.times.shape} time stamps")
    odo = inputs.odometry_xytheta
    if odo is not None:
        if odo.shape != (n, 3):
            raise DataError(f"{n} scans but odometry of shape {odo.shape}; expected ({n}, 3)")
        if not np.all(np.isfinite(odo)):
            raise DataError("odometry poses hold NaN or Inf")
    estimator = LocalMapOdometry(config) if config.mode == "scan_to_map" else ScanToScanOdometry(config)
    steps: list[StepDiagnostics] = []
    last_motion = np.zeros(3)
    first_beams = inputs.scans[0].beam_count
    for k, scan in enumerate(inputs.scans):
        if stop is not None and k and stop():
            log.warning("odometry stopped on request after %d of %d scans", k, n)
            break
        if odo is not None:
            increment = xytheta_between(odo[k - 1], odo[k]) if k else np.zeros(3)
        else:
            increment = last_motion  # constant velocity
        prev_pose = estimator.pose
        step = estimator.step(k, float(inputs.times[k]), scan.points(), increment)
        if scan.beam_count != first_beams:
            note = f"beam count {scan.beam_count} differs from the first scan's {first_beams}"
            step = replace(step, reason=f"{step.reason}; {note}" if step.reason else note)
        new_pose = estimator.pose  # set by every step
        if prev_pose is not None and new_pose is not None:
            last_motion = xytheta_between(prev_pose, new_pose)
        steps.append(step)
        report(progress, k + 1, n)
    poses = np.array([[s.x, s.y, s.theta] for s in steps])
    if odo is not None:  # express in the odometry frame of the first scan
        poses = xytheta_compose(odo[0], poses)
        steps = [replace(s, x=p[0], y=p[1], theta=p[2]) for s, p in zip(steps, poses)]
    return OdometryResult(times=inputs.times[: len(steps)].copy(), poses_xytheta=poses, steps=tuple(steps))
