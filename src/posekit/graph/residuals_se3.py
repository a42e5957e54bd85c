"""SE(3) relative-pose residuals and analytic Jacobians, batched over all edges.

State: translations ``t`` ``(N, 3)`` and rotations ``R`` ``(N, 3, 3)`` (a unit quaternion
in the rover design; a rotation matrix here, which is the same manifold).  The local
parametrisation is the right perturbation ``delta = (rho, phi)``::

    t <- t + R rho,     R <- R Exp(phi)      (q <- q * exp(phi / 2) on S^3)

For an edge ``i -> j`` with measurement ``z = (t_z, R_z)``, let ``t_ij = R_i^T (t_j - t_i)``,
``R_ij = R_i^T R_j`` and ``E = R_z^T R_ij``.  Three residual conventions (choose with
``mode``):

``"geodesic"`` (default; GTSAM, Ceres and SE-Sync weight rotations this way)
    ``e = (R_z^T (t_ij - t_z), log(E))``.
``"g2o"`` (g2o's ``EdgeSE3``: the quaternion's vector part, about theta / 2)
    ``e = (R_z^T (t_ij - t_z), vec(q(E)))`` with ``q_w >= 0``.
``"boxminus"`` (the rover design: ``h_ij(x) [-] z_ij`` with
``(t1, q1) [-] (t2, q2) = (t1 - t2, log(q2^-1 q1))``)
    ``e = (t_ij - t_z, log(E))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.geometry.quaternion import quaternion_wxyz_from_matrix
from posekit.geometry.so3 import (
    so3_exp,
    so3_hat,
    so3_log,
    so3_right_jacobian_inverse,
)

__all__ = ["RESIDUAL_MODES", "EdgesSE3", "edge_residuals_se3", "prior_residuals_se3", "retract_se3"]

RESIDUAL_MODES = ("geodesic", "g2o", "boxminus")


@dataclass(frozen=True)
class EdgesSE3:
    """Pre-processed measurements: node indices and ``t_z`` (M, 3), ``R_z^T`` (M, 3, 3)."""

    i: np.ndarray
    j: np.ndarray
    tz: np.ndarray
    RzT: np.ndarray

    @classmethod
    def from_graph(cls, edges: np.ndarray, measurements: np.ndarray) -> EdgesSE3:
        return cls(edges[:, 0].copy(), edges[:, 1].copy(), measurements[:, :3, 3].copy(),
                   np.ascontiguousarray(np.swapaxes(measurements[:, :3, :3], 1, 2)))


def _rotation_part(E: np.ndarray, mode: str):
    """Rotation residual of ``E`` and its derivative w.r.t. a right perturbation of ``E``."""
    if mode == "g2o":
        q = quaternion_wxyz_from_matrix(E)
        q = np.where(q[:, :1] < 0, -q, q)
        G = 0.5 * (q[:, 0, None, None] * np.eye(3) + so3_hat(q[:, 1:]))
        return q[:, 1:].copy(), G
    w = so3_log(E)
    return w, so3_right_jacobian_inverse(w)


def edge_residuals_se3(state: tuple[np.ndarray, np.ndarray], e: EdgesSE3, mode: str = "geodesic",
                       jacobians: bool = True):
    """Residuals ``(M, 6)`` and Jacobians ``A_i, A_j`` ``(M, 6, 6)`` w.r.t. ``(rho, phi)``."""
    t, R = state
    RiT = np.swapaxes(R[e.i], 1, 2)
    tij = np.einsum("mij,mj->mi", RiT, t[e.j] - t[e.i])
    Rij = np.matmul(RiT, R[e.j])  # matmul beats einsum ~3x on stacks of 3x3
    E = np.matmul(e.RzT, Rij)
    m = len(e.i)
    res = np.empty((m, 6))
    if mode == "boxminus":
        res[:, :3] = tij - e.tz
    else:
        res[:, :3] = np.einsum("mij,mj->mi", e.RzT, tij - e.tz)
    rot, G = _rotation_part(E, mode)
    res[:, 3:] = rot
    if not jacobians:
        return res
    Ai = np.zeros((m, 6, 6))
    Aj = np.zeros((m, 6, 6))
    hat_tij = so3_hat(tij)
    if mode == "boxminus":
        Ai[:, [0, 1, 2], [0, 1, 2]] = -1.0
        Ai[:, :3, 3:] = hat_tij
        Aj[:, :3, :3] = Rij
    else:
        Ai[:, :3, :3] = -e.RzT
        Ai[:, :3, 3:] = np.matmul(e.RzT, hat_tij)
        Aj[:, :3, :3] = E
    Aj[:, 3:, 3:] = G
    Ai[:, 3:, 3:] = -np.matmul(G, np.swapaxes(Rij, 1, 2))
    return res, Ai, Aj


def prior_residuals_se3(state: tuple[np.ndarray, np.ndarray], nodes: np.ndarray, prior_poses: np.ndarray,
                        jacobians: bool = True):
    """Prior residuals ``(R_p^T (t - t_p), log(R_p^T R))`` and Jacobians ``(K, 6, 6)``."""
    t, R = state
    RpT = np.swapaxes(prior_poses[:, :3, :3], 1, 2)
    E = np.matmul(RpT, R[nodes])
    w = so3_log(E)
    res = np.column_stack([np.einsum("mij,mj->mi", RpT, t[nodes] - prior_poses[:, :3, 3]), w])
    if not jacobians:
        return res
    A = np.zeros((len(nodes), 6, 6))
    A[:, :3, :3] = E
    A[:, 3:, 3:] = so3_right_jacobian_inverse(w)
    return res, A


def retract_se3(state: tuple[np.ndarray, np.ndarray], delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``t + R rho``, ``R Exp(phi)`` for ``delta`` ``(N, 6)``."""
    t, R = state
    t_new = t + np.einsum("nij,nj->ni", R, delta[:, :3])
    R_new = np.matmul(R, so3_exp(delta[:, 3:]))
    return t_new, R_new
