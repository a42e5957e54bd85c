"""Keyframes of a 3D LiDAR odometry run, their submap clouds and the odometry edges between them.

A registered scan becomes a keyframe when the odometry moved it more than
``keyframe_translation`` or turned it more than ``keyframe_rotation`` from the last keyframe.  Its
*submap* is the nearby registered scans (at most ``submap_scans`` positions and
``submap_distance`` metres of path away), moved into the keyframe's frame with the odometry's
relative poses and voxel-downsampled: one cloud dense enough to register a revisit against.

Odometry edges get a documented per-metre model (not the registration's Hessian, which is
over-confident on the thousands of correlated pairs of a LiDAR scan): each translation component
has a standard deviation ``odom_sigma_translation × d`` and each rotation component
``odom_sigma_rotation × d`` (``d`` the path length between the two keyframes), with floors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse, transform_points
from posekit.registration.preprocess import voxel_downsample
from posekit.slam.lidar3d_config import Lidar3dMappingConfig

__all__ = ["Keyframe", "build_keyframes", "odometry_information", "path_lengths", "rotation_angle",
           "select_keyframes", "submap_cloud"]


@dataclass(frozen=True, kw_only=True)
class Keyframe:
    """One keyframe.

    Attributes
    ----------
    number
        Position in the keyframe list (the pose graph's node id).
    scan
        Position of its scan in the run's scan list.
    time
        Its scan's time (s).
    T_odom_sensor
        ``(4, 4)`` its odometry pose (odometry frame = the first scan's sensor frame).
    distance
        Path length of the odometry from the first scan to it (m).
    cloud
        ``(K, 3)`` its submap in its own sensor frame (m).
    """

    number: int
    scan: int
    time: float
    T_odom_sensor: np.ndarray
    distance: float
    cloud: np.ndarray


def rotation_angle(T: np.ndarray) -> float:
    """Rotation angle (rad) of the ``(4, 4)`` pose ``T``."""
    return math.acos(min(1.0, max(-1.0, (float(np.trace(T[:3, :3])) - 1.0) / 2.0)))


def path_lengths(poses: np.ndarray) -> np.ndarray:
    """``(S,)`` cumulative path length (m) of ``(S, 4, 4)`` poses, 0 at the first."""
    p = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    return np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))))


def select_keyframes(poses: np.ndarray, usable: np.ndarray, translation: float, rotation: float) -> np.ndarray:
    """Positions of the keyframe scans.

    Parameters
    ----------
    poses
        ``(S, 4, 4)`` odometry poses ``T_odom_sensor``.
    usable
        ``(S,)`` bool: scans that were registered (failed or skipped scans never become keyframes).
    translation, rotation
        The keyframe spacing (m, rad).

    Returns
    -------
    ndarray
        ``(K,)`` int64 increasing scan positions; the first usable scan is always one.

    Raises
    ------
    DataError
        No scan is usable.
    """
    usable = np.asarray(usable, dtype=bool)
    if not usable.any():
        raise DataError("no registered scan: the run has nothing to build a map from")
    chosen = [int(np.flatnonzero(usable)[0])]
    for k in range(chosen[0] + 1, len(poses)):
        if not usable[k]:
            continue
        rel = se3_inverse(poses[chosen[-1]]) @ poses[k]
        if np.linalg.norm(rel[:3, 3]) > translation or rotation_angle(rel) > rotation:
            chosen.append(k)
    return np.asarray(chosen, dtype=np.int64)


def submap_cloud(scans: list[np.ndarray], poses: np.ndarray, usable: np.ndarray, distances: np.ndarray,
                 centre: int, config: Lidar3dMappingConfig) -> np.ndarray:
    """The submap of the keyframe at scan position ``centre`` (module notes).

    Parameters
    ----------
    scans
        Per scan the ``(N_k, 3)`` (deskewed) points in its sensor frame (m).
    poses
        ``(S, 4, 4)`` odometry poses.
    usable, distances
        ``(S,)`` registered scans and their path lengths (m).
    centre
        Scan position of the keyframe.
    config
        ``submap_scans``, ``submap_distance``, ``submap_range`` and ``submap_voxel`` are used.

    Returns
    -------
    ndarray
        ``(K, 3)`` the submap in the keyframe's sensor frame (m).
    """
    lo, hi = max(0, centre - config.submap_scans), min(len(scans), centre + config.submap_scans + 1)
    inv = se3_inverse(poses[centre])
    parts = []
    for k in range(lo, hi):
        if k != centre and (not usable[k] or abs(distances[k] - distances[centre]) > config.submap_distance):
            continue
        pts = scans[k]
        pts = pts[np.linalg.norm(pts, axis=1) <= config.submap_range]
        parts.append(transform_points(inv @ poses[k], voxel_downsample(pts, config.submap_voxel)))
    return voxel_downsample(np.concatenate(parts), config.submap_voxel)


def build_keyframes(scans: list[np.ndarray], times: np.ndarray, poses: np.ndarray, usable: np.ndarray,
                    config: Lidar3dMappingConfig) -> list[Keyframe]:
    """The keyframes of a run with their submaps (see :func:`select_keyframes`, :func:`submap_cloud`)."""
    poses = np.asarray(poses, dtype=np.float64)
    distances = path_lengths(poses)
    chosen = select_keyframes(poses, usable, config.keyframe_translation, config.keyframe_rotation)
    return [Keyframe(number=n, scan=int(k), time=float(times[k]), T_odom_sensor=poses[k].copy(),
                     distance=float(distances[k]), cloud=submap_cloud(scans, poses, usable, distances, int(k), config))
            for n, k in enumerate(chosen)]


def odometry_information(distance: float, config: Lidar3dMappingConfig) -> np.ndarray:
    """``(6, 6)`` information of an odometry edge over ``distance`` m of path (module notes),
    tangent order (x, y, z, rx, ry, rz)."""
    st = max(config.odom_sigma_translation * distance, config.odom_min_sigma_translation)
    sr = max(config.odom_sigma_rotation * distance, config.odom_min_sigma_rotation)
    return np.diag([st ** -2] * 3 + [sr ** -2] * 3)
