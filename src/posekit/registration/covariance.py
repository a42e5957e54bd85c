"""Covariance of an ICP estimate after Censi (2007), "An accurate closed-form estimate of ICP's
covariance" (ICRA), as the service-robot design uses it.

With ``J(x, z)`` the ICP cost at pose ``x`` given the measurements ``z``, the estimate
``x̂(z) = argmin J`` moves with the measurement noise as
``Δx = -(∂²J/∂x²)⁻¹ (∂²J/∂z∂x) Δz``, so

    cov(x̂) = (∂²J/∂x²)⁻¹ (∂²J/∂z∂x) Σ_z (∂²J/∂z∂x)ᵀ (∂²J/∂x²)⁻¹,   Σ_z = σ² I.

Here ``J = Σ_i w_i ‖e_i‖²`` over the final pairs (held fixed), ``∂²J/∂x² ≈ 2 Σ w Jᵀ J``
(Gauss–Newton; the dropped term is proportional to the residuals, which vanish at a good
match) and ``∂²J/∂z∂x`` is exact for the errors of :mod:`~posekit.registration.residuals`
with fixed normals. ``z`` holds every source and target measurement used by a pair: its range
(``noise_model="range"``: the point moves along its beam from the sensor at the frame origin)
or its coordinates (``"isotropic"``). A target point matched by several source points is one
measurement, so their errors are correlated, as in Censi's derivation.

Ordering: (x, y, θ) in 2D; (tx, ty, tz, rx, ry, rz) in 3D, translation first, for the left
increment ``T ← exp(δ) T`` of the registration (target frame).
"""

from __future__ import annotations

import numpy as np

from posekit.registration.residuals import linearize

__all__ = ["censi_covariance", "inflate_degenerate"]


def _directions(points: np.ndarray, model: str) -> np.ndarray:
    """Unit noise directions ``(K, s, d)`` of each point (its beam, or the coordinate axes)."""
    k, d = points.shape
    if model == "range":
        norm = np.linalg.norm(points, axis=1, keepdims=True)
        u = points / np.maximum(norm, 1e-12)
        return u[:, None, :]
    return np.broadcast_to(np.eye(d), (k, d, d))


def _perp(v: np.ndarray) -> np.ndarray:
    out = np.empty_like(v)
    out[..., 0] = -v[..., 1]
    out[..., 1] = v[..., 0]
    return out


def censi_covariance(
    metric: str,
    p: np.ndarray,
    p_source: np.ndarray,
    R: np.ndarray,
    q: np.ndarray,
    n: np.ndarray | None,
    target_index: np.ndarray,
    weights: np.ndarray | None,
    sigma: float,
    noise_model: str = "range",
) -> tuple[np.ndarray, np.ndarray]:
    """Censi's covariance of the pose and the Hessian of the cost.

    Parameters
    ----------
    metric
        ``point_to_point``, ``point_to_line`` or ``point_to_plane``.
    p
        ``(K, d)`` paired source points moved into the target frame by the estimate (m).
    p_source
        ``(K, d)`` the same points in the source frame (m).
    R
        ``(d, d)`` rotation of the estimate ``T_target_source``.
    q, n
        ``(K, d)`` paired target points and their unit normals (target frame).
    target_index
        ``(K,)`` index of each paired target point (pairs sharing one share its noise).
    weights
        ``(K,)`` pair weights or ``None``.
    sigma
        Measurement noise (m, 1σ).
    noise_model
        ``range`` or ``isotropic``.

    Returns
    -------
    covariance : (dof, dof) ndarray
        Covariance of (x, y, θ) or (t, rotation vector) (m², rad²).
    hessian : (dof, dof) ndarray
        ``∂²J/∂x²`` (Gauss–Newton).

    Raises
    ------
    numpy.linalg.LinAlgError
        If the Hessian is singular.
    """
    w = np.ones(len(p)) if weights is None else weights
    r, J = linearize(metric, p, q, n)
    if metric != "point_to_point" and noise_model == "range":
        return _line_plane_range(r, J, w, p_source, R, q, n, target_index, sigma)
    return _censi_general(metric, p, p_source, R, q, n, target_index, w, sigma, noise_model, r, J)


def _censi_general(metric, p, p_source, R, q, n, target_index, w, sigma, noise_model, r, J):
    """Every metric and noise model (the fast path covers line/plane with range noise)."""
    k, d = p.shape
    dof = 3 if d == 2 else 6
    if metric == "point_to_point":
        r = r.reshape(k, d)
        J = J.reshape(k, d, dof)
        H = 2.0 * np.einsum("k,kai,kaj->ij", w, J, J)
    else:
        H = 2.0 * (J * w[:, None]).T @ J
    cols = []
    # Source measurements: each moves its point by R u (target frame).
    U = _directions(p_source, noise_model) @ R.T  # (K, s, d)
    if metric == "point_to_point":
        dJ = np.zeros((k, U.shape[1], d, dof))
        dJ[..., :, :d] = 0.0
        if d == 2:
            dJ[..., 0, 2] = -U[..., 1]
            dJ[..., 1, 2] = U[..., 0]
        else:
            ux, uy, uz = U[..., 0], U[..., 1], U[..., 2]
            dJ[..., 0, 4], dJ[..., 0, 5] = uz, -uy
            dJ[..., 1, 3], dJ[..., 1, 5] = -uz, ux
            dJ[..., 2, 3], dJ[..., 2, 4] = uy, -ux
        src = np.einsum("kai,ksa->ksi", J, U) + np.einsum("ksai,ka->ksi", dJ, r)
    else:
        dr = np.einsum("ksd,kd->ks", U, n)
        if d == 2:
            drot = np.einsum("ksd,kd->ks", _perp(U), n)[..., None]
        else:
            drot = np.cross(U, n[:, None, :])
        dJ = np.concatenate([np.zeros((k, U.shape[1], d)), drot], axis=2)
        src = dr[..., None] * J[:, None, :] + r[:, None, None] * dJ
    cols.append((2.0 * w[:, None, None] * src).reshape(-1, dof))
    # Target measurements: each moves its point by v; pairs sharing a target point add up.
    V = _directions(q, noise_model)  # (K, s, d); rows of one target point are identical
    if metric == "point_to_point":
        tgt = -np.einsum("kai,ksa->ksi", J, V)
    else:
        tgt = -np.einsum("ksd,kd->ks", V, n)[..., None] * J[:, None, :]
    tgt = (2.0 * w[:, None, None] * tgt).reshape(-1, dof)
    ns = V.shape[1]
    key = (np.asarray(target_index, dtype=np.int64)[:, None] * ns + np.arange(ns)).ravel()
    key -= key.min()
    size = int(key.max()) + 1
    acc = np.column_stack([np.bincount(key, weights=tgt[:, c], minlength=size) for c in range(dof)])
    cols.append(acc)
    Z = np.concatenate(cols, axis=0)  # (n_measurements, dof): rows are ∂²J/∂z_k∂x
    Hinv = np.linalg.inv(H)
    cov = sigma**2 * Hinv @ (Z.T @ Z) @ Hinv
    return 0.5 * (cov + cov.T), H


def inflate_degenerate(covariance: np.ndarray, hessian: np.ndarray, length: float, ratio: float,
                       variance: float) -> tuple[np.ndarray, int]:
    """Add ``variance`` along the unobservable directions of ``hessian``.

    Parameters
    ----------
    covariance, hessian
        ``(dof, dof)`` in the (translation, rotation) ordering.
    length
        Length (m) that turns rotations into distances (the RMS range of the points).
    ratio
        A direction whose eigenvalue of the scaled Hessian is below ``ratio`` × the largest is
        unobservable.
    variance
        Variance (m², in the scaled coordinates) added along each such direction.

    Returns
    -------
    covariance : (dof, dof) ndarray
        The inflated covariance.
    count : int
        Number of unobservable directions.
    """
    dof = hessian.shape[0]
    d = 2 if dof == 3 else 3
    s = np.ones(dof)
    s[d:] = 1.0 / max(length, 1e-9)
    Hs = hessian * s[:, None] * s[None, :]
    if dof == 3:
        # Cheap sufficient test that no direction is weak: Hs is positive semi-definite, so
        # λ_min ≥ 4 det / tr² (λ_mid λ_max ≤ (tr/2)²) and λ_max ≤ tr; with a margin far above
        # rounding, the eigen-decomposition below would find nothing weak either (ratio ≤ 0,
        # no inflation: λ_min above 1e-9 tr is far from the eigenvalue rounding, ~1e-16 tr).
        (a, b, c), (_, e, f), (_, _, i) = Hs.tolist()
        tr = a + e + i
        det = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c)
        if tr > 0 and 4.0 * det > max(ratio, 1e-9) * tr**3 * (1.0 + 1e-6):
            return covariance, 0
    evals, evecs = np.linalg.eigh(Hs)
    weak = evals < ratio * evals[-1]
    if not weak.any():
        return covariance, 0
    V = evecs[:, weak] * s[:, None]
    out = covariance + variance * V @ V.T
    return 0.5 * (out + out.T), int(weak.sum())


def _line_plane_range(r, J, w, p_source, R, q, n, target_index, sigma):
    """Fast path of :func:`censi_covariance`: point-to-line/plane errors, range noise."""
    d = q.shape[1]
    H = 2.0 * (J * w[:, None]).T @ J
    U = (p_source / np.sqrt(np.einsum("kd,kd->k", p_source, p_source))[:, None]) @ R.T  # source beams
    dr = np.einsum("kd,kd->k", U, n)
    src = J * dr[:, None]
    if d == 2:
        src[:, 2] += r * (U[:, 0] * n[:, 1] - U[:, 1] * n[:, 0])
    else:
        src[:, 3:] += r[:, None] * np.cross(U, n)
    src *= 2.0 * w[:, None]
    V = q / np.sqrt(np.einsum("kd,kd->k", q, q))[:, None]  # target beams
    coef = -2.0 * w * np.einsum("kd,kd->k", V, n)
    key = np.asarray(target_index, dtype=np.int64)
    key = key - key.min()
    size = int(key.max()) + 1
    acc = np.column_stack([np.bincount(key, weights=coef * J[:, c], minlength=size) for c in range(J.shape[1])])
    Hinv = np.linalg.inv(H)
    cov = sigma**2 * Hinv @ (src.T @ src + acc.T @ acc) @ Hinv
    return 0.5 * (cov + cov.T), H
