"""Unit quaternions with the component order in every name.

``quat_wxyz = [w, x, y, z]`` (scalar first, the maths convention used inside posekit) and
``quat_xyzw = [x, y, z, w]`` (scalar last: ROS, TUM, g2o, scipy).  A quaternion ``q`` and
``-q`` are the same rotation; :func:`canonical_quaternion_wxyz` picks ``w >= 0``.
All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import ArgumentError

__all__ = [
    "canonical_quaternion_wxyz",
    "matrix_from_quaternion_wxyz",
    "matrix_from_quaternion_xyzw",
    "normalize_quaternion",
    "quaternion_conjugate_wxyz",
    "quaternion_multiply_wxyz",
    "quaternion_slerp_wxyz",
    "quaternion_wxyz_from_matrix",
    "quaternion_wxyz_from_rotvec",
    "quaternion_wxyz_from_xyzw",
    "quaternion_xyzw_from_matrix",
    "quaternion_xyzw_from_wxyz",
    "rotvec_from_quaternion_wxyz",
]


def _as4(q: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ArgumentError(f"expected quaternions of shape (..., 4), got {q.shape}")
    return q


def quaternion_wxyz_from_xyzw(quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Reorder ``[x, y, z, w]`` to ``[w, x, y, z]``."""
    q = _as4(quat_xyzw)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def quaternion_xyzw_from_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Reorder ``[w, x, y, z]`` to ``[x, y, z, w]``."""
    q = _as4(quat_wxyz)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def normalize_quaternion(quat: ArrayLike) -> NDArray[np.float64]:
    """Scale quaternions (either order) to unit norm; raises ValueError on a zero quaternion."""
    q = _as4(quat)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(n)):
        raise ArgumentError("cannot normalise a zero or non-finite quaternion")
    return q / n


def canonical_quaternion_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion with ``w >= 0`` (for ``w == 0``: first non-zero of x, y, z positive)."""
    q = normalize_quaternion(quat_wxyz)
    sign = np.sign(q[..., 0])
    for k in (1, 2, 3):
        sign = np.where(sign == 0, np.sign(q[..., k]), sign)
    sign = np.where(sign == 0, 1.0, sign)
    return q * sign[..., None]


def quaternion_multiply_wxyz(a_wxyz: ArrayLike, b_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``a ⊗ b`` (rotation ``b`` first, then ``a``)."""
    a = _as4(a_wxyz)
    b = _as4(b_wxyz)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quaternion_conjugate_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Conjugate ``[w, -x, -y, -z]`` (the inverse of a unit quaternion)."""
    q = _as4(quat_wxyz).copy()
    q[..., 1:] *= -1.0
    return q


def matrix_from_quaternion_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (normalised first)."""
    w, x, y, z = np.moveaxis(normalize_quaternion(quat_wxyz), -1, 0)
    R = np.empty(w.shape + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_from_quaternion_xyzw(quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` of ``[x, y, z, w]`` quaternions."""
    return matrix_from_quaternion_wxyz(quaternion_wxyz_from_xyzw(quat_xyzw))


def quaternion_wxyz_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """Canonical (``w >= 0``) unit quaternions ``(..., 4)`` of rotation matrices ``(..., 3, 3)``.

    Shepperd's method: the largest of ``w, x, y, z`` is computed from the diagonal, the others
    from off-diagonal sums, so precision is uniform over all rotations.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ArgumentError(f"expected rotation matrices (..., 3, 3), got {R.shape}")
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    candidates = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(candidates, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack([0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s,
                   (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 1e-300)) * 2.0
    qx = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s,
                   (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1e-300)) * 2.0
    qy = np.stack([(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s,
                   (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1], 1e-300)) * 2.0
    qz = np.stack([(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s,
                   (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s], axis=1)
    for case, values in enumerate((qw, qx, qy, qz)):
        sel = k == case
        q[sel] = values[sel]
    return canonical_quaternion_wxyz(q.reshape(R.shape[:-2] + (4,)))


def quaternion_xyzw_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """Canonical ``[x, y, z, w]`` quaternions of rotation matrices."""
    return quaternion_xyzw_from_wxyz(quaternion_wxyz_from_matrix(R))


def quaternion_wxyz_from_rotvec(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions of rotation vectors ``(..., 3)`` (axis × angle, rad)."""
    phi = np.asarray(rotvec, dtype=np.float64)
    theta = np.linalg.norm(phi, axis=-1)
    half = 0.5 * theta
    small = theta < 1e-6
    k = np.where(small, 0.5 - theta * theta / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    return np.concatenate([np.cos(half)[..., None], phi * k[..., None]], axis=-1)


def rotvec_from_quaternion_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Rotation vectors ``(..., 3)`` with angle in [0, pi] of unit quaternions (``q`` ≡ ``-q``)."""
    q = canonical_quaternion_wxyz(quat_wxyz)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    small = s < 1e-8
    k = np.where(small, 2.0 / np.where(small, q[..., 0], 1.0), angle / np.where(small, 1.0, s))
    return v * k[..., None]


def quaternion_slerp_wxyz(q0_wxyz: ArrayLike, q1_wxyz: ArrayLike, s: ArrayLike) -> NDArray[np.float64]:
    """Spherical linear interpolation along the shorter arc; ``s`` in [0, 1] (broadcasts)."""
    q0 = normalize_quaternion(q0_wxyz)
    q1 = normalize_quaternion(q1_wxyz)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where((dot < 0)[..., None], -q1, q1)
    rel = quaternion_multiply_wxyz(quaternion_conjugate_wxyz(q0), q1)
    s = np.asarray(s, dtype=np.float64)
    step = quaternion_wxyz_from_rotvec(rotvec_from_quaternion_wxyz(rel) * s[..., None])
    return quaternion_multiply_wxyz(q0, step)
