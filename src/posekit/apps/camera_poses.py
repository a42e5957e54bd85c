"""Camera poses from a TUM file of body or camera poses (``posekit obstacles``, ``posekit signs``)."""

from __future__ import annotations

import os
from typing import Literal

import numpy as np

from posekit.io.tum import read_tum
from posekit.vision.sim_camera import R_BODY_CAMERA

__all__ = ["PoseFrame", "read_camera_poses"]

#: What a TUM pose file holds: ``body`` poses (REP-103, x forward; the camera looks along the
#: body's x axis) or OpenCV ``camera`` poses (z forward).
PoseFrame = Literal["body", "camera"]


def read_camera_poses(path: str | os.PathLike[str], frame: PoseFrame) -> np.ndarray:
    """``(N, 4, 4)`` poses ``T_world_camera`` of the OpenCV camera from a TUM file of ``frame`` poses."""
    poses = np.array(read_tum(path).poses, dtype=np.float64)
    if frame == "body" and len(poses):
        T_body_camera = np.eye(4)
        T_body_camera[:3, :3] = R_BODY_CAMERA
        poses = poses @ T_body_camera
    return poses
