"""SE-Sync's isotropic chordal cost as a least-squares problem (2D and 3D), batched.

Minimising it gives the poses whose SE-Sync objective ``F`` (Rosen et al., IJRR 2019) is
smallest, for comparison with SE-Sync's published global optima::

    F = sum_k kappa_k ||R_j - R_i R_z||_F^2 + tau_k ||t_j - t_i - R_i t_z||^2

Residual of an edge: ``sqrt(kappa) vec(R_j - R_i R_z)`` and ``sqrt(tau) (t_j - t_i - R_i t_z)``
(weights applied through a diagonal weight matrix ``W``).  In 2D ``R_j - R_i R_z`` is
``[[a, -b], [b, a]]`` so the rotation residual is ``sqrt(2) (a, b)``.  States and
retractions are the ones of :mod:`residuals_se2` (additive x, y, theta) and
:mod:`residuals_se3` (right perturbation).
"""

from __future__ import annotations

import numpy as np

from posekit.geometry.so3 import so3_hat
from posekit.types.posegraph import PoseGraph

__all__ = ["sesync_precisions", "sesync_residuals_se2", "sesync_residuals_se3", "sesync_weights"]


def sesync_precisions(graph: PoseGraph) -> tuple[np.ndarray, np.ndarray]:
    """SE-Sync's isotropic precisions ``(kappa, tau)`` ``(M,)`` of every edge: ``tau = d / tr(Σ_tt)``,
    ``kappa = Ω_θθ`` in 2D and ``3 / (2 tr(Σ_RR))`` in 3D (``Σ`` the edge covariance)."""
    d = graph.dim
    cov = np.linalg.inv(graph.information)
    tau = d / np.trace(cov[:, :d, :d], axis1=1, axis2=2)
    if d == 2:
        kappa = graph.information[:, 2, 2].astype(np.float64)
    else:
        kappa = 3.0 / (2.0 * np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))
    return kappa, tau


def sesync_weights(graph: PoseGraph) -> np.ndarray:
    """Diagonal weight matrices ``(M, r, r)``: kappa on rotation rows, tau on translation rows."""
    d = graph.dim
    kappa, tau = sesync_precisions(graph)
    if d == 2:
        diag = np.column_stack([2 * kappa, 2 * kappa, tau, tau])
    else:
        diag = np.column_stack([np.repeat(kappa[:, None], 9, axis=1), np.repeat(tau[:, None], 3, axis=1)])
    W = np.zeros(diag.shape + (diag.shape[1],))
    idx = np.arange(diag.shape[1])
    W[:, idx, idx] = diag
    return W


def sesync_residuals_se2(x: np.ndarray, i: np.ndarray, j: np.ndarray, z: np.ndarray, jacobians: bool = True):
    """Residuals ``(M, 4)`` = (a, b, translation) and Jacobians ``(M, 4, 3)`` w.r.t. (x, y, theta)."""
    xi, xj = x[i], x[j]
    phi = xi[:, 2] + z[:, 2]
    ci, si = np.cos(xi[:, 2]), np.sin(xi[:, 2])
    res = np.empty((len(i), 4))
    res[:, 0] = np.cos(xj[:, 2]) - np.cos(phi)
    res[:, 1] = np.sin(xj[:, 2]) - np.sin(phi)
    res[:, 2] = xj[:, 0] - xi[:, 0] - (ci * z[:, 0] - si * z[:, 1])
    res[:, 3] = xj[:, 1] - xi[:, 1] - (si * z[:, 0] + ci * z[:, 1])
    if not jacobians:
        return res
    m = len(i)
    Ai = np.zeros((m, 4, 3))
    Aj = np.zeros((m, 4, 3))
    Aj[:, 0, 2] = -np.sin(xj[:, 2])
    Aj[:, 1, 2] = np.cos(xj[:, 2])
    Ai[:, 0, 2] = np.sin(phi)
    Ai[:, 1, 2] = -np.cos(phi)
    Aj[:, 2, 0] = Aj[:, 3, 1] = 1.0
    Ai[:, 2, 0] = Ai[:, 3, 1] = -1.0
    Ai[:, 2, 2] = si * z[:, 0] + ci * z[:, 1]
    Ai[:, 3, 2] = -(ci * z[:, 0] - si * z[:, 1])
    return res, Ai, Aj


def sesync_residuals_se3(state, i: np.ndarray, j: np.ndarray, Rz: np.ndarray, tz: np.ndarray,
                         jacobians: bool = True):
    """Residuals ``(M, 12)`` (column-major ``vec`` of the rotation difference, then translation)."""
    t, R = state
    Ri, Rj = R[i], R[j]
    RiRz = np.matmul(Ri, Rz)
    m = len(i)
    res = np.empty((m, 12))
    res[:, :9] = np.swapaxes(Rj - RiRz, 1, 2).reshape(m, 9)  # column k at rows 3k..3k+2
    res[:, 9:] = t[j] - t[i] - np.einsum("mij,mj->mi", Ri, tz)
    if not jacobians:
        return res
    Ai = np.zeros((m, 12, 6))
    Aj = np.zeros((m, 12, 6))
    eye = np.eye(3)
    for k in range(3):
        Aj[:, 3 * k:3 * k + 3, 3:] = -np.matmul(Rj, so3_hat(np.broadcast_to(eye[k], (m, 3))))
        Ai[:, 3 * k:3 * k + 3, 3:] = np.matmul(Ri, so3_hat(Rz[:, :, k]))
    Aj[:, 9:, :3] = Rj
    Ai[:, 9:, :3] = -Ri
    Ai[:, 9:, 3:] = np.matmul(Ri, so3_hat(tz))
    return res, Ai, Aj
