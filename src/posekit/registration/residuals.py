"""ICP step 5: the error of each pair and its Jacobian.

Poses are updated by a *left* increment ``T ← [exp(δ)] T`` with ``δ = (δx, δy, δθ)`` in 2D and
``δ = (ρ, φ)`` (translation then rotation) in 3D, so every Jacobian is taken at the source
points already moved into the target frame, ``p = R p_src + t``:

* point-to-point: ``e = p - q`` (d rows per pair); ``∂e/∂δ = [I, perp(p)]`` (2D,
  ``perp(x, y) = (-y, x)``) or ``[I, -[p]×]`` (3D);
* point-to-line (2D, Censi's PL-ICP error): ``e = nᵀ(p - q)`` with ``n`` the normal of the
  target's local line at ``q``; ``∂e/∂δ = [nᵀ, nᵀ perp(p)]``;
* point-to-plane (3D): ``e = nᵀ(p - q)``; ``∂e/∂δ = [nᵀ, (p × n)ᵀ]``.

* GICP (3D, Segal et al. 2009, plane-regularised as small_gicp): ``e = p - q`` weighted by
  ``M = (C_q + R C_p Rᵀ)⁻¹`` with ``C = I - (1 - ε) n nᵀ`` (eigenvalues ε, 1, 1 about the local
  plane's normal ``n``); ``∂e/∂δ = [I, -[p]×]``. :func:`gicp_normal_equations` returns the
  normal equations directly.

Returned as a stacked residual vector ``r (m,)`` and Jacobian ``J (m, dof)`` (point-to-point has
``m = d·K``, rows ordered pair-major).
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError

__all__ = ["gicp_normal_equations", "linearize", "pair_residuals", "plane_covariances"]


def _require_normals(metric: str, n: np.ndarray | None) -> np.ndarray:
    """The target normals of a line/plane metric; a :class:`DataError` when none were given."""
    if n is None:
        raise DataError(f"the {metric} metric needs target normals, got None")
    return n


def pair_residuals(metric: str, p: np.ndarray, q: np.ndarray, n: np.ndarray | None) -> np.ndarray:
    """Scalar error per pair ``(K,)``: the distance (point-to-point) or the signed normal distance."""
    diff = p - q
    if metric == "point_to_point":
        return np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return np.einsum("ij,ij->i", diff, _require_normals(metric, n))


def linearize(metric: str, p: np.ndarray, q: np.ndarray, n: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Residuals ``r (m,)`` and Jacobian ``J (m, dof)`` of K pairs.

    Parameters
    ----------
    metric
        ``point_to_point``, ``point_to_line`` (2D) or ``point_to_plane`` (3D).
    p
        ``(K, d)`` source points in the target frame (m).
    q
        ``(K, d)`` paired target points (m).
    n
        ``(K, d)`` unit target normals (for the line/plane metrics).
    """
    k, d = p.shape
    diff = p - q
    if metric == "point_to_point":
        if d == 2:
            J = np.zeros((k, 2, 3))
            J[:, 0, 0] = 1.0
            J[:, 1, 1] = 1.0
            J[:, 0, 2] = -p[:, 1]
            J[:, 1, 2] = p[:, 0]
            return diff.reshape(-1), J.reshape(-1, 3)
        J = np.zeros((k, 3, 6))
        J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 2] = 1.0
        # -[p]x
        J[:, 0, 4], J[:, 0, 5] = p[:, 2], -p[:, 1]
        J[:, 1, 3], J[:, 1, 5] = -p[:, 2], p[:, 0]
        J[:, 2, 3], J[:, 2, 4] = p[:, 1], -p[:, 0]
        return diff.reshape(-1), J.reshape(-1, 6)
    n = _require_normals(metric, n)
    r = np.einsum("ij,ij->i", diff, n)
    if d == 2:
        J = np.empty((k, 3))
        J[:, :2] = n
        J[:, 2] = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
        return r, J
    J = np.empty((k, 6))
    J[:, :3] = n
    J[:, 3:] = np.cross(p, n)
    return r, J


def plane_covariances(normals: np.ndarray, epsilon: float = 1e-3) -> np.ndarray:
    """Plane-regularised covariances ``(K, 3, 3)``: ``I - (1 - ε) n nᵀ`` (eigenvalues ε, 1, 1)."""
    C = -(1.0 - epsilon) * normals[:, :, None] * normals[:, None, :]
    C[:, 0, 0] += 1.0
    C[:, 1, 1] += 1.0
    C[:, 2, 2] += 1.0
    return C


def _inverse_3x3(A: np.ndarray) -> np.ndarray:
    """Batched inverse of ``(K, 3, 3)`` matrices by the adjugate (fast for many small ones)."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    co = np.empty_like(A)
    co[:, 0, 0] = e * i - f * h
    co[:, 0, 1] = c * h - b * i
    co[:, 0, 2] = b * f - c * e
    co[:, 1, 0] = f * g - d * i
    co[:, 1, 1] = a * i - c * g
    co[:, 1, 2] = c * d - a * f
    co[:, 2, 0] = d * h - e * g
    co[:, 2, 1] = b * g - a * h
    co[:, 2, 2] = a * e - b * d
    det = a * co[:, 0, 0] + b * co[:, 1, 0] + c * co[:, 2, 0]
    return co / det[:, None, None]


def gicp_normal_equations(p: np.ndarray, q: np.ndarray, C_source_rotated: np.ndarray, C_target: np.ndarray,
                          w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """GICP normal equations of K pairs.

    Parameters
    ----------
    p, q
        ``(K, 3)`` source points in the target frame and their partners (m).
    C_source_rotated
        ``(K, 3, 3)`` source covariances rotated into the target frame (``R C Rᵀ``).
    C_target
        ``(K, 3, 3)`` covariances of the partners.
    w
        ``(K,)`` pair weights or ``None``.

    Returns
    -------
    H : (6, 6) ndarray
        ``Σ w Jᵀ M J``.
    g : (6,) ndarray
        ``Σ w Jᵀ M e``.
    cost : float
        ``Σ w eᵀ M e``.
    mahalanobis : (K,) ndarray
        ``sqrt(eᵀ M e)`` per pair (for robust kernels).
    """
    M = _inverse_3x3(C_source_rotated + C_target)
    e = p - q
    Me = np.matmul(M, e[:, :, None])[:, :, 0]
    m2 = np.einsum("ki,ki->k", e, Me)
    if w is not None:
        M = M * w[:, None, None]
        Me = Me * w[:, None]
    k = len(p)
    J = np.zeros((k, 3, 6))
    J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 2] = 1.0
    J[:, 0, 4], J[:, 0, 5] = p[:, 2], -p[:, 1]
    J[:, 1, 3], J[:, 1, 5] = -p[:, 2], p[:, 0]
    J[:, 2, 3], J[:, 2, 4] = p[:, 1], -p[:, 0]
    MJ = np.matmul(M, J)
    H = J.reshape(-1, 6).T @ MJ.reshape(-1, 6)
    g = J.reshape(-1, 6).T @ Me.reshape(-1)
    cost = float(m2.sum() if w is None else w @ m2)
    return H, g, cost, np.sqrt(np.maximum(m2, 0.0))
