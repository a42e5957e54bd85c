"""SE(2): planar poses as ``(3, 3)`` matrices or ``[x, y, theta]`` vectors.

Tangent vectors are ``xi = [v_x, v_y, omega]`` (translation first).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import ArgumentError
from posekit.geometry.so2 import wrap_angle

__all__ = [
    "se2_adjoint",
    "se2_exp",
    "se2_from_xytheta",
    "se2_interpolate",
    "se2_inverse",
    "se2_log",
    "transform_points_2d",
    "xytheta_between",
    "xytheta_compose",
    "xytheta_from_se2",
    "xytheta_inverse",
]

_SMALL = 1e-9


def se2_from_xytheta(xytheta: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous matrices ``(..., 3, 3)`` from poses ``(..., 3)`` = ``[x, y, theta]``."""
    p = np.asarray(xytheta, dtype=np.float64)
    if p.shape[-1] != 3:
        raise ArgumentError(f"expected [..., 3] x, y, theta, got shape {p.shape}")
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    T = np.zeros(p.shape[:-1] + (3, 3))
    T[..., 0, 0] = c
    T[..., 0, 1] = -s
    T[..., 1, 0] = s
    T[..., 1, 1] = c
    T[..., 0, 2] = p[..., 0]
    T[..., 1, 2] = p[..., 1]
    T[..., 2, 2] = 1.0
    return T


def xytheta_from_se2(T: ArrayLike) -> NDArray[np.float64]:
    """Poses ``(..., 3)`` = ``[x, y, theta]`` (theta in ``[-pi, pi]``) from matrices ``(..., 3, 3)``."""
    T = np.asarray(T, dtype=np.float64)
    return np.stack([T[..., 0, 2], T[..., 1, 2], np.arctan2(T[..., 1, 0], T[..., 0, 0])], axis=-1)


def se2_inverse(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of SE(2) matrices ``(..., 3, 3)`` (exact, using the rotation transpose)."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :2, :2], -1, -2)
    out = np.zeros_like(T)
    out[..., :2, :2] = R_t
    out[..., :2, 2] = -np.einsum("...ij,...j->...i", R_t, T[..., :2, 2])
    out[..., 2, 2] = 1.0
    return out


def _v_coefficients(theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """a = sin(t)/t, b = (1 - cos t)/t with series near zero."""
    small = np.abs(theta) < 1e-6
    safe = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, theta / 2.0 - theta * t2 / 24.0, (1.0 - np.cos(safe)) / safe)
    return a, b


def se2_exp(xi: ArrayLike) -> NDArray[np.float64]:
    """Exponential map: tangent ``(..., 3)`` = ``[v_x, v_y, omega]`` to SE(2) ``(..., 3, 3)``."""
    xi = np.asarray(xi, dtype=np.float64)
    theta = xi[..., 2]
    a, b = _v_coefficients(theta)
    x = a * xi[..., 0] - b * xi[..., 1]
    y = b * xi[..., 0] + a * xi[..., 1]
    return se2_from_xytheta(np.stack([x, y, theta], axis=-1))


def se2_log(T: ArrayLike) -> NDArray[np.float64]:
    """Logarithm map: SE(2) ``(..., 3, 3)`` to tangent ``(..., 3)``; inverse of :func:`se2_exp`."""
    p = xytheta_from_se2(T)
    theta = p[..., 2]
    a, b = _v_coefficients(theta)
    det = a * a + b * b
    vx = (a * p[..., 0] + b * p[..., 1]) / det
    vy = (-b * p[..., 0] + a * p[..., 1]) / det
    return np.stack([vx, vy, theta], axis=-1)


def se2_adjoint(T: ArrayLike) -> NDArray[np.float64]:
    """Adjoint ``(..., 3, 3)``: ``T · exp(xi) = exp(Ad_T xi) · T``."""
    T = np.asarray(T, dtype=np.float64)
    Ad = np.zeros(T.shape[:-2] + (3, 3))
    Ad[..., :2, :2] = T[..., :2, :2]
    Ad[..., 0, 2] = T[..., 1, 2]
    Ad[..., 1, 2] = -T[..., 0, 2]
    Ad[..., 2, 2] = 1.0
    return Ad


def se2_interpolate(T0: ArrayLike, T1: ArrayLike, s: ArrayLike) -> NDArray[np.float64]:
    """Geodesic interpolation ``T0 · exp(s · log(T0⁻¹ T1))``; ``s`` in [0, 1] (broadcasts)."""
    T0 = np.asarray(T0, dtype=np.float64)
    delta = se2_log(se2_inverse(T0) @ np.asarray(T1, dtype=np.float64))
    s = np.asarray(s, dtype=np.float64)[..., None]
    return T0 @ se2_exp(s * delta)


def xytheta_compose(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a ⊕ b`` on ``[x, y, theta]`` vectors ``(..., 3)`` (theta wrapped)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def xytheta_inverse(a: ArrayLike) -> NDArray[np.float64]:
    """``a⁻¹`` on ``[x, y, theta]`` vectors ``(..., 3)``."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def xytheta_between(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Relative pose ``a⁻¹ ⊕ b`` (pose of ``b`` in the frame of ``a``), ``(..., 3)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1)


def transform_points_2d(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply ``T_a_b`` ``(3, 3)`` to points ``(N, 2)`` in frame b, giving ``(N, 2)`` in frame a."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:2, :2].T + T[:2, 2]
