"""The sensor frame a scene is recognised in: optical axis +z, sensor at the origin.

Recognition (occlusion cells, normals oriented to the viewpoint, the view-ray roll axis, the
overlay) assumes the scene is seen from the origin along +z, the OpenCV / PCL-grabber
convention. Clouds come in other frames too: a PCD ``VIEWPOINT`` that is not the identity,
a sensor pose the user knows (``--sensor-pose``), or the OpenGL / PCL-visualiser convention
in which the camera looks along −z (PCL's ``correspondence_grouping`` scene: every point has
z < 0). :func:`resolve_sensor_frame` decides ``T_scene_sensor`` (4, 4), the pose of that
sensor frame in the scene cloud's frame; the recogniser works on ``T_scene_sensor⁻¹ · p`` and
reports every pose back in the scene cloud's frame.

Order of evidence: an explicit sensor pose, else a non-identity ``VIEWPOINT``, else the
identity; then ``optical_axis``: ``plus_z`` keeps it, ``minus_z`` turns it 180° about x
(``diag(1, −1, −1)``), ``auto`` turns it only when no pose was given and (almost) every
point lies at z < 0 (share at least ``min_axis_fraction``), and says so in the log.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from posekit.errors import DataError
from posekit.geometry.quaternion import matrix_from_quaternion_wxyz
from posekit.types.cloud import PointCloud

__all__ = ["R_MINUS_Z", "SensorFrame", "pose_from_viewpoint", "resolve_sensor_frame", "viewpoint_pose"]

log = logging.getLogger(__name__)

#: 180° about x: the frame of a sensor looking along −z, as one looking along +z (y and z negated)
R_MINUS_Z = np.diag([1.0, -1.0, -1.0])

#: a point nearer the sensor plane than this (m) is not "in front" of it
_FRONT_EPS = 1e-6


@dataclass(frozen=True, kw_only=True)
class SensorFrame:
    """Where the sensor is in the scene cloud's frame.

    Attributes
    ----------
    T_scene_sensor
        ``(4, 4)`` pose of the sensor frame (optical axis +z, x right, y down) in the scene
        cloud's frame; a point ``p_scene = T_scene_sensor · p_sensor``.
    source
        What set it: ``"sensor_pose"``, ``"viewpoint"`` or ``"identity"``, with
        ``"+minus_z"`` appended when the optical axis was turned from −z.
    note
        One sentence for the log and ``detections.json`` (empty when nothing was changed).
    """

    T_scene_sensor: np.ndarray
    source: str
    note: str

    def to_sensor(self, points_scene: np.ndarray) -> np.ndarray:
        """``(N, 3)`` scene-frame points (m) in the sensor frame."""
        R, t = self.T_scene_sensor[:3, :3], self.T_scene_sensor[:3, 3]
        return (np.asarray(points_scene, dtype=np.float64) - t) @ R

    def to_scene_pose(self, T_sensor_object: np.ndarray) -> np.ndarray:
        """``(4, 4)`` ``T_scene_object`` of a pose ``T_sensor_object`` found in the sensor frame."""
        return self.T_scene_sensor @ T_sensor_object

    @property
    def is_identity(self) -> bool:
        return bool(np.array_equal(self.T_scene_sensor, np.eye(4)))


def pose_from_viewpoint(values: object) -> np.ndarray:
    """``(4, 4)`` ``T_scene_sensor`` of seven numbers ``tx ty tz qw qx qy qz`` (m; the PCD
    ``VIEWPOINT`` order, quaternion w first); DataError unless seven finite numbers with a
    non-zero quaternion."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape != (7,) or not np.isfinite(v).all() or np.linalg.norm(v[3:]) < 1e-9:
        raise DataError(f"a sensor pose is seven finite numbers tx ty tz qw qx qy qz (non-zero quaternion), got {v}")
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion_wxyz(v[3:] / np.linalg.norm(v[3:]))
    T[:3, 3] = v[:3]
    return T


def viewpoint_pose(cloud: PointCloud) -> np.ndarray | None:
    """The cloud's ``VIEWPOINT`` as ``T_scene_sensor``; ``None`` when it is the identity (says nothing)."""
    vp = cloud.viewpoint
    if vp.is_identity:
        return None
    return pose_from_viewpoint(np.r_[vp.origin, vp.quat_wxyz])


def _check_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise DataError(f"{what} must be a finite (4, 4) matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise DataError(f"{what} has a rotation block that is not a proper rotation (RᵀR ≠ I or det < 0)")
    return T


def resolve_sensor_frame(points_scene: np.ndarray, *, sensor_pose: np.ndarray | None = None,
                         viewpoint: np.ndarray | None = None,
                         optical_axis: Literal["auto", "plus_z", "minus_z"] = "auto",
                         min_axis_fraction: float = 0.95) -> SensorFrame:
    """Decide the sensor frame of a scene and check that it sees some of the points.

    Parameters
    ----------
    points_scene
        ``(N, 3)`` finite scene points in the cloud's frame (m).
    sensor_pose
        ``(4, 4)`` ``T_scene_sensor`` the user gave (``--sensor-pose``); wins over ``viewpoint``.
    viewpoint
        ``(4, 4)`` the cloud's own ``VIEWPOINT`` (PCD), or ``None`` / identity when it says nothing.
    optical_axis
        ``plus_z``, ``minus_z`` or ``auto`` (−z only when no pose was given and at least
        ``min_axis_fraction`` of the points lie at z < 0).
    min_axis_fraction
        The share of points at z < 0 from which ``auto`` takes the axis as −z.

    Returns
    -------
    SensorFrame

    Raises
    ------
    DataError
        A pose that is not a rigid transform, or no point in front of the sensor (z > 0 in
        its frame).
    """
    p = np.asarray(points_scene, dtype=np.float64).reshape(-1, 3)
    if sensor_pose is not None:
        T, source = _check_pose(sensor_pose, "the sensor pose"), "sensor_pose"
    elif viewpoint is not None and not np.array_equal(np.asarray(viewpoint), np.eye(4)):
        T, source = _check_pose(viewpoint, "the cloud's VIEWPOINT"), "viewpoint"
    else:
        T, source = np.eye(4), "identity"
    note = ""
    z = (p - T[:3, 3]) @ T[:3, 2]  # depth along the frame's +z
    flip = optical_axis == "minus_z"
    if optical_axis == "auto" and source == "identity" and len(z):
        behind = float(np.mean(z < -_FRONT_EPS))
        if behind >= min_axis_fraction:
            flip = True
            note = (f"{100 * behind:.1f}% of the scene points have z < 0 and no sensor pose was given: the optical "
                    "axis is taken as -z (the scene is turned 180° about x; poses are reported in the cloud's frame)")
    if flip:
        T = T.copy()
        T[:3, :3] = T[:3, :3] @ R_MINUS_Z
        source += "+minus_z"
        z = -z
    n_front = int(np.count_nonzero(z > _FRONT_EPS))
    if n_front == 0:
        raise DataError(f"no scene point lies in front of the sensor (z > 0 in the sensor frame; sensor from "
                        f"{source}, {len(p)} points): give the sensor's pose with --sensor-pose, or the optical "
                        "axis with --set optical_axis=plus_z|minus_z")
    if note:
        log.info("%s", note)
    return SensorFrame(T_scene_sensor=T, source=source, note=note)
