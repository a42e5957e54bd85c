"""ICP step 6: minimisation — closed-form Umeyama/Kabsch and robust Gauss–Newton.

* :func:`closed_form_step` solves weighted point-to-point exactly (Umeyama 1991 without scale;
  in 2D the optimal angle is ``atan2(Σ w (p×q), Σ w (p·q))`` of the centred points, which is
  the same SVD solution in closed form).
* :func:`gauss_newton_step` takes one iteratively-reweighted Gauss–Newton step on the stacked
  residuals of :mod:`~posekit.registration.residuals` with a robust kernel
  (:func:`kernel_weights`: Huber, Cauchy, Tukey's biweight).
* :func:`apply_increment` applies a left increment ``δ`` to a pose.
"""

from __future__ import annotations

import math

import numpy as np

from posekit.errors import ArgumentError
from posekit.geometry.so3 import so3_exp

__all__ = [
    "apply_increment",
    "closed_form_step",
    "gauss_newton_step",
    "kernel_weights",
    "remap_degenerate",
    "solve_small",
]


def kernel_weights(kind: str, residuals: np.ndarray, scale: float) -> np.ndarray | None:
    """IRLS weights ``ρ'(r)/r`` of a robust kernel (``None`` for ``kind="none"``: all 1).

    ``huber``: 1 for ``|r| ≤ k``, ``k/|r|`` beyond. ``cauchy``: ``1 / (1 + (r/k)²)``.
    ``tukey``: ``(1 - (r/k)²)²`` for ``|r| ≤ k``, 0 beyond. ``k = scale`` (m).
    """
    if kind == "none":
        return None
    if kind == "cauchy":
        return 1.0 / (1.0 + residuals * residuals * (1.0 / (scale * scale)))
    a = np.abs(residuals)
    if kind == "huber":
        return np.minimum(1.0, scale / np.maximum(a, 1e-300))
    if kind == "tukey":
        u = np.minimum(a / scale, 1.0)
        return (1.0 - u * u) ** 2
    raise ArgumentError(f"unknown robust kernel {kind!r}")


def gauss_newton_step(
    r: np.ndarray, J: np.ndarray, w: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """One weighted Gauss–Newton step.

    Parameters
    ----------
    r
        ``(m,)`` residuals.
    J
        ``(m, dof)`` Jacobian of ``r`` with respect to the left increment.
    w
        ``(m,)`` weights or ``None`` (all 1).

    Returns
    -------
    delta : (dof,) ndarray
        The increment minimising ``Σ w (r + J δ)²``.
    H : (dof, dof) ndarray
        ``Jᵀ W J`` (half the Hessian of the cost).
    g : (dof,) ndarray
        ``Jᵀ W r`` (half the gradient).
    cost : float
        ``Σ w r²`` before the step.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``H`` is singular.
    """
    Jw = J if w is None else J * w[:, None]
    H = Jw.T @ J
    g = Jw.T @ r
    cost = float(r @ r) if w is None else float(r @ (w * r))
    delta = -solve_small(H, g)
    return delta, H, g, cost


def solve_small(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``H⁻¹ g`` for the (3, 3) / (6, 6) normal equations; 3×3 by Cramer's rule in floats
    (an order of magnitude less overhead than ``np.linalg.solve`` at this size).

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``H`` is singular (relative to its scale).
    """
    if H.shape != (3, 3):
        return np.linalg.solve(H, g)
    (a, b, c), (d, e, f), (gg, h, i) = H.tolist()
    x, y, z = g.tolist()
    A, B, C = e * i - f * h, f * gg - d * i, d * h - e * gg
    det = a * A + b * B + c * C
    scale = abs(a) + abs(e) + abs(i)
    if not abs(det) > 1e-14 * scale**3:
        raise np.linalg.LinAlgError("singular normal equations")
    inv = 1.0 / det
    return np.array([(A * x + (c * h - b * i) * y + (b * f - c * e) * z) * inv,
                     (B * x + (a * i - c * gg) * y + (c * d - a * f) * z) * inv,
                     (C * x + (b * gg - a * h) * y + (a * e - b * d) * z) * inv])


def remap_degenerate(H: np.ndarray, g: np.ndarray, scale: np.ndarray, ratio: float) -> tuple[np.ndarray, int]:
    """Gauss–Newton step restricted to the well-constrained directions (Zhang et al. 2016).

    ``H`` is scaled by ``diag(scale)`` (rotations to metres); eigen-directions with eigenvalue
    below ``ratio`` × the largest get no update, so the pose stays at its initial value along
    an unobservable direction (a corridor) instead of drifting with the noise.

    Returns
    -------
    delta : (dof,) ndarray
        The step ``-H⁺ g`` in the strong subspace.
    weak : int
        Number of directions left out (0: ``delta`` is the plain Gauss–Newton step).
    """
    Hs = H * scale[:, None] * scale[None, :]
    evals, evecs = np.linalg.eigh(Hs)
    strong = evals >= ratio * evals[-1]
    weak = int(len(evals) - strong.sum())
    if weak == 0:
        return -np.linalg.solve(H, g), 0
    V = evecs[:, strong]
    step_s = -V @ ((V.T @ (g * scale)) / evals[strong])
    return step_s * scale, weak


def closed_form_step(p: np.ndarray, q: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """The rigid transform ``T`` ((3, 3) or (4, 4)) minimising ``Σ w ‖T p - q‖²`` (Umeyama, no scale).

    Parameters
    ----------
    p, q
        ``(K, d)`` paired points (m), both in the target frame.
    w
        ``(K,)`` weights or ``None``.
    """
    d = p.shape[1]
    if w is None:
        cp, cq = p.mean(axis=0), q.mean(axis=0)
        a, b = p - cp, q - cq
    else:
        s = w.sum()
        cp, cq = (w @ p) / s, (w @ q) / s
        a, b = (p - cp) * w[:, None], q - cq
    T = np.eye(d + 1)
    if d == 2:
        sxx = float(a[:, 0] @ b[:, 0] + a[:, 1] @ b[:, 1])
        sxy = float(a[:, 0] @ b[:, 1] - a[:, 1] @ b[:, 0])
        th = math.atan2(sxy, sxx)
        c, s_ = math.cos(th), math.sin(th)
        R = np.array([[c, -s_], [s_, c]])
    else:
        U, _, Vt = np.linalg.svd(a.T @ b)
        D = np.eye(3)
        D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
        R = Vt.T @ D @ U.T
    T[:d, :d] = R
    T[:d, d] = cq - R @ cp
    return T


def apply_increment(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``[exp(δ)] T``: left increment by rotation ``δθ`` / rotation vector ``φ`` and translation.

    ``δ = (δx, δy, δθ)`` for a (3, 3) pose, ``(ρ, φ)`` for a (4, 4) pose; the increment rotates
    about the target-frame origin, then translates by ``δx, δy`` / ``ρ``.
    """
    if T.shape[0] == 3:
        dx, dy, dth = (float(v) for v in delta)
        c, s = math.cos(dth), math.sin(dth)
        return np.array([[c, -s, dx], [s, c, dy], [0.0, 0.0, 1.0]]) @ T
    out = np.empty_like(T)
    dR = so3_exp(delta[3:])
    out[:3, :3] = dR @ T[:3, :3]
    out[:3, 3] = dR @ T[:3, 3] + delta[:3]
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out
