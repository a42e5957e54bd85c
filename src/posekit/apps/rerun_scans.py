"""The scans of a ``slam`` / ``odometry`` / ``lidar-odometry`` run at their estimated poses, for the
rerun viewer.

The run's ``metrics.json`` names its log (``log``, ``format``); the scans are read again and each
one whose stamp has a pose in ``trajectory_laser.tum`` (slam: the laser's poses) or else
``trajectory.tum`` (odometry: the laser's poses; a log without stamps is timed by scan index, as
the jobs do) is moved into the world frame at that pose and
logged as ``world/scan`` on the ``time`` and ``frame`` lines (``frame`` = the pose's index).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from posekit.apps.lidar_inputs import open_lidar_input
from posekit.apps.rerun_entities import log_scans
from posekit.errors import DataError
from posekit.io.registry import detect, get_format
from posekit.io.tum import read_tum

if TYPE_CHECKING:
    import rerun as rr

    from posekit.apps.view import ViewSettings

__all__ = ["log_lidar_scans", "log_log_scans", "match_stamps"]

log = logging.getLogger(__name__)


def match_stamps(pose_stamps_s: np.ndarray, scan_stamps_s: np.ndarray, tolerance_s: float) -> np.ndarray:
    """For each pose stamp ``(N,)`` the index of the scan with the nearest stamp ``(M,)``, or -1
    when none is within ``tolerance_s`` (s).  Scan stamps need not be sorted."""
    order = np.argsort(scan_stamps_s, kind="stable")
    sorted_stamps = scan_stamps_s[order]
    if len(sorted_stamps) == 0:
        return np.full(len(pose_stamps_s), -1, dtype=np.int64)
    right = np.clip(np.searchsorted(sorted_stamps, pose_stamps_s), 0, len(sorted_stamps) - 1)
    left = np.clip(right - 1, 0, len(sorted_stamps) - 1)
    pick = np.where(np.abs(sorted_stamps[left] - pose_stamps_s) <= np.abs(sorted_stamps[right] - pose_stamps_s),
                    left, right)
    found = np.abs(sorted_stamps[pick] - pose_stamps_s) <= tolerance_s
    return np.where(found, order[pick], -1)


def log_log_scans(rec: rr.RecordingStream, folder: Path, log_path: Path, fmt: str | None,
                  settings: ViewSettings) -> int:
    """Log the scans of ``log_path`` at the poses of the run in ``folder`` as ``world/scan``.

    At most ``settings.max_scan_points`` points in all: every k-th scan is kept when there are more.

    Returns
    -------
    int
        The scans logged (rows on ``world/scan``).

    Raises
    ------
    DataError
        The folder has no trajectory, the log holds no scans, or no scan stamp matches a pose.
    """
    poses_file = folder / "trajectory_laser.tum"
    if not poses_file.is_file():
        poses_file = folder / "trajectory.tum"
    if not poses_file.is_file():
        raise DataError(f"{folder}: no trajectory_laser.tum or trajectory.tum to place the scans at")
    traj = read_tum(poses_file)
    spec = get_format(fmt) if fmt else detect(log_path, kind="laserlog")
    if "laserlog" not in spec.readers:
        raise DataError(f"{log_path}: format {spec.name} holds no laser scans")
    records = spec.readers["laserlog"](log_path).scans
    stamps = np.array([r.time for r in records], dtype=np.float64)
    if np.isnan(stamps).any():  # a log without stamps (DP-SLAM): the jobs time scan k at k seconds
        stamps = np.arange(len(records), dtype=np.float64)
    match = match_stamps(np.asarray(traj.timestamps), stamps, settings.scan_match_tolerance_s)
    poses = np.flatnonzero(match >= 0)
    if len(poses) == 0:
        raise DataError(f"{log_path}: no scan stamp within {settings.scan_match_tolerance_s} s of a pose "
                        f"of {poses_file}")
    beams = np.array([records[match[i]].scan.beam_count for i in poses])
    step = max(1, int(np.ceil(beams.sum() / max(1, settings.max_scan_points))))
    poses = poses[::step]
    T = np.asarray(traj.as_se3().poses)
    world: list[np.ndarray] = []
    for i in poses:
        local = records[match[i]].scan.points()
        xyz = np.column_stack([local, np.zeros(len(local))])
        world.append(xyz @ T[i, :3, :3].T + T[i, :3, 3])
    if step > 1:
        log.info("world/scan: every %d-th scan (%d of %d) to stay under %d points", step, len(poses),
                 int((match >= 0).sum()), settings.max_scan_points)
    return log_scans(rec, "world/scan", np.asarray(traj.timestamps)[poses], world, frames=poses)


def log_lidar_scans(rec: rr.RecordingStream, folder: Path, input_path: Path, fmt: str | None, topic: str | None,
                    settings: ViewSettings) -> int:
    """Log the 3D scans of a ``lidar-odometry`` input at the poses of ``folder/trajectory.tum`` as
    ``world/scan`` (every k-th scan to stay under ``settings.max_scan_points`` points in all).

    Returns
    -------
    int
        The scans logged.

    Raises
    ------
    DataError
        No trajectory in the folder, or no scan stamp matches a pose.
    """
    poses_file = folder / "trajectory.tum"
    if not poses_file.is_file():
        raise DataError(f"{folder}: no trajectory.tum to place the scans at")
    traj = read_tum(poses_file).as_se3()
    source = open_lidar_input(input_path, fmt=fmt, topic=topic)
    per_scan = max(1, settings.max_points_per_scan)
    stride = max(1, int(np.ceil(len(traj) * per_scan / max(1, settings.max_scan_points))))
    stamps = np.asarray(traj.timestamps)
    T = np.asarray(traj.poses)
    kept: list[int] = []
    world: list[np.ndarray] = []
    for frame in source.frames(0):
        if frame.time > stamps[-1] + settings.scan_match_tolerance_s:  # a run cut by --limit: the rest unread
            break
        i = int(match_stamps(np.array([frame.time]), stamps, settings.scan_match_tolerance_s)[0])
        if i < 0 or i % stride:
            continue
        points = frame.points[np.all(np.isfinite(frame.points), axis=1)]
        points = points[:: max(1, int(np.ceil(len(points) / per_scan)))]
        world.append(points @ T[i, :3, :3].T + T[i, :3, 3])
        kept.append(i)
    if not kept:
        raise DataError(f"{input_path}: no scan stamp within {settings.scan_match_tolerance_s} s of a pose of "
                        f"{poses_file}")
    order = np.argsort(kept, kind="stable")
    frames = np.asarray(kept)[order]
    return log_scans(rec, "world/scan", stamps[frames], [world[k] for k in order], frames=frames)
