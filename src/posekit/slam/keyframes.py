"""Keyframes: which scans become pose-graph nodes, the noise of the odometry edges between them, and
the poses of the scans between keyframes once the graph is optimised."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.geometry.se2 import (
    se2_exp,
    se2_from_xytheta,
    se2_log,
    xytheta_between,
    xytheta_compose,
    xytheta_from_se2,
)
from posekit.geometry.so2 import wrap_angle
from posekit.slam.config import KeyframeConfig

__all__ = ["Keyframe", "KeyframeSelector", "odometry_edge_information", "scan_poses"]


@dataclass(frozen=True)
class Keyframe:
    """One pose-graph node.

    Attributes
    ----------
    node
        Node id (0, 1, 2, ... in the order of the scans).
    scan_index
        Index of its scan in the input.
    time
        Scan time (s).
    odometry_pose
        ``(3,)`` ``[x, y, θ]`` laser pose from the local-map odometry (odometry frame).
    points
        ``(M, 2)`` valid scan end points in the laser frame (m).
    path_length
        Distance travelled (m) along the odometry from the first scan to this one.
    """

    node: int
    scan_index: int
    time: float
    odometry_pose: np.ndarray
    points: np.ndarray
    path_length: float


class KeyframeSelector:
    """Decides per scan whether it starts a new keyframe (motion since the last one)."""

    def __init__(self, config: KeyframeConfig) -> None:
        self.config = config
        self.last_pose: np.ndarray | None = None

    def is_keyframe(self, odometry_pose: np.ndarray, n_valid: int) -> bool:
        """True when ``odometry_pose`` ``(3,)`` moved enough since the last keyframe (which it becomes)."""
        cfg = self.config
        if n_valid < cfg.min_valid_points:
            return False
        if self.last_pose is not None:
            d = xytheta_between(self.last_pose, odometry_pose)
            if np.hypot(d[0], d[1]) <= cfg.translation and abs(float(wrap_angle(d[2]))) <= cfg.rotation:
                return False
        self.last_pose = np.asarray(odometry_pose, dtype=np.float64).copy()
        return True


def odometry_edge_information(delta_xytheta: np.ndarray, config: KeyframeConfig) -> np.ndarray:
    """``(3, 3)`` information of an odometry edge with relative pose ``delta_xytheta`` ``(3,)``.

    Standard deviations grow linearly with the distance and the turn (see
    :class:`~posekit.slam.config.KeyframeConfig`); the matrix is diagonal in (x, y, θ).
    """
    d = float(np.hypot(delta_xytheta[0], delta_xytheta[1]))
    turn = abs(float(wrap_angle(delta_xytheta[2])))
    s_xy = config.sigma_xy_base + config.sigma_xy_per_m * d
    s_th = config.sigma_theta_base + config.sigma_theta_per_rad * turn + config.sigma_theta_per_m * d
    return np.diag([1.0 / s_xy**2, 1.0 / s_xy**2, 1.0 / s_th**2])


def scan_poses(odometry_xytheta: np.ndarray, scan_keyframe: np.ndarray, keyframes: list[Keyframe],
               key_poses_xytheta: np.ndarray, *, interpolate: bool = True,
               rotation_weight: float = KeyframeConfig.interpolation_rotation_weight) -> np.ndarray:
    """``(N, 3)`` pose of every scan from the optimised keyframe poses.

    A scan ``s`` after keyframe ``k`` gets ``P_k ⊕ (O_k⁻¹ O_s) ⊕ exp(α log R_k)`` with ``P`` the
    optimised and ``O`` the odometry poses, ``R_k = (O_k⁻¹ O_{k+1})⁻¹ (P_k⁻¹ P_{k+1})`` the
    correction of the edge to the next keyframe and ``α`` the fraction of that edge's odometry
    path (translation + ``rotation_weight`` m per rad of rotation, 0.5 by default) already travelled; ``α = 0`` after the last keyframe,
    or everywhere when ``interpolate`` is False.

    Parameters
    ----------
    odometry_xytheta
        ``(N, 3)`` odometry poses of the scans.
    scan_keyframe
        ``(N,)`` index of the last keyframe at or before each scan (-1 before the first).
    keyframes
        The keyframes (their ``scan_index`` and ``odometry_pose``).
    key_poses_xytheta
        ``(K, 3)`` optimised keyframe poses.
    interpolate
        Share the edge corrections out (False: ``α = 0`` everywhere).
    rotation_weight
        Metres of path per radian of rotation in ``α``
        (:attr:`~posekit.slam.config.KeyframeConfig.interpolation_rotation_weight`).
    """
    odo = np.asarray(odometry_xytheta, dtype=np.float64)
    anchor = np.maximum(np.asarray(scan_keyframe, dtype=np.int64), 0)
    kf_odo = np.array([k.odometry_pose for k in keyframes])
    since = xytheta_between(kf_odo[anchor], odo)
    poses = xytheta_compose(key_poses_xytheta[anchor], since)
    if not interpolate or len(keyframes) < 2:
        return poses
    step = np.zeros(len(odo))
    if len(odo) > 1:
        inc = xytheta_between(odo[:-1], odo[1:])
        step[1:] = np.hypot(inc[:, 0], inc[:, 1]) + rotation_weight * np.abs(inc[:, 2])
    path = np.cumsum(step)
    kf_scan = np.array([k.scan_index for k in keyframes])
    k = anchor
    has_next = (k + 1 < len(keyframes)) & (np.asarray(scan_keyframe) >= 0)
    nxt = np.minimum(k + 1, len(keyframes) - 1)
    span = path[kf_scan[nxt]] - path[kf_scan[k]]
    alpha = np.where(has_next & (span > 1e-9), (path - path[kf_scan[k]]) / np.where(span > 1e-9, span, 1.0), 0.0)
    alpha = np.clip(alpha, 0.0, 1.0)
    edge_odo = xytheta_between(kf_odo[:-1], kf_odo[1:])
    edge_opt = xytheta_between(key_poses_xytheta[:-1], key_poses_xytheta[1:])
    R = np.linalg.inv(se2_from_xytheta(edge_odo)) @ se2_from_xytheta(edge_opt)  # (K-1, 3, 3)
    xi = se2_log(R)
    corr = se2_exp(alpha[:, None] * xi[np.minimum(k, len(keyframes) - 2)])
    return xytheta_from_se2(se2_from_xytheta(poses) @ corr)
