"""Numba kernels of the pose EKF's per-scan work (:mod:`posekit.uav.pose_ekf`).

The strapdown integration of the IMU samples between two scans, the covariance propagation of
the interval and the Kalman update: the numpy methods of :class:`~posekit.uav.pose_ekf.PoseEkf`
operation for operation, without Python overhead per IMU sample (the filter spent ≈ 3 s CPU of
13 s on a 120 s flight in that overhead).  ``PoseEkfConfig.engine`` chooses; the numpy code is
the reference (``tests/unit/test_uav_ekf_kernels.py`` checks that both agree to rounding).
Compiled on first use, cached on disk.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["kalman_update", "propagate_covariance", "strapdown"]


@njit(cache=True, nogil=True)
def _rodrigues_into(x: float, y: float, z: float, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """exp of the rotation vector ``(x, y, z)`` into ``out (3, 3)`` (as ``pose_ekf._rodrigues``)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[0, 1] = -a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[1, 0] = a * z + b * x * y
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[1, 2] = -a * x + b * y * z
    out[2, 0] = -a * y + b * x * z
    out[2, 1] = a * x + b * y * z
    out[2, 2] = 1.0 - b * (x * x + y * y)


@njit(cache=True, nogil=True)
def strapdown(imu: np.ndarray, t_prev: float, p: np.ndarray, v: np.ndarray, R: np.ndarray,
              b_g: np.ndarray, b_a: np.ndarray, gravity: float,
              sums: np.ndarray) -> float:  # pragma: no cover - compiled
    """Integrate IMU rows ``(n, 7)`` (t s, gyro rad/s, accel m/s², body frame) after ``t_prev``.

    Updates in place ``p``, ``v`` ``(3,)`` (world, m, m/s), ``R`` ``(3, 3)`` (``R_world_body``)
    and ``sums`` ``(8,)``: Σ f·dt (3), Σ ω·dt (3), Σ dt, sample count.  Returns the last time.
    """
    t_last = t_prev
    E = np.empty((3, 3))
    Rn = np.empty((3, 3))
    a = np.empty(3)
    for k in range(imu.shape[0]):
        dt = imu[k, 0] - t_last
        if dt <= 0:
            continue
        wx, wy, wz = imu[k, 1] - b_g[0], imu[k, 2] - b_g[1], imu[k, 3] - b_g[2]
        fx, fy, fz = imu[k, 4] - b_a[0], imu[k, 5] - b_a[1], imu[k, 6] - b_a[2]
        for i in range(3):
            a[i] = R[i, 0] * fx + R[i, 1] * fy + R[i, 2] * fz
        a[2] -= gravity
        for i in range(3):
            p[i] = p[i] + v[i] * dt + 0.5 * a[i] * dt * dt
            v[i] = v[i] + a[i] * dt
        _rodrigues_into(wx * dt, wy * dt, wz * dt, E)
        for i in range(3):
            for j in range(3):
                Rn[i, j] = R[i, 0] * E[0, j] + R[i, 1] * E[1, j] + R[i, 2] * E[2, j]
        R[:, :] = Rn
        sums[0] += fx * dt
        sums[1] += fy * dt
        sums[2] += fz * dt
        sums[3] += wx * dt
        sums[4] += wy * dt
        sums[5] += wz * dt
        sums[6] += dt
        sums[7] += 1.0
        t_last = imu[k, 0]
    return t_last


@njit(cache=True, nogil=True)
def propagate_covariance(P: np.ndarray, R: np.ndarray, f: np.ndarray, w: np.ndarray, dt: float,
                         q: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``F P Fᵀ + diag(q)`` of the 15-D error state over one interval ``dt`` (s) with the mean
    specific force ``f`` and rate ``w`` (body, bias removed); ``q`` ``(15,)`` the noise."""
    F = np.eye(15)
    for i in range(3):
        F[i, 3 + i] = dt
    # -R · hat(f) · dt
    hf = np.array([[0.0, -f[2], f[1]], [f[2], 0.0, -f[0]], [-f[1], f[0], 0.0]])
    for i in range(3):
        for j in range(3):
            F[3 + i, 6 + j] = -(R[i, 0] * hf[0, j] + R[i, 1] * hf[1, j] + R[i, 2] * hf[2, j]) * dt
            F[3 + i, 9 + j] = -R[i, j] * dt
    E = np.empty((3, 3))
    _rodrigues_into(-w[0] * dt, -w[1] * dt, -w[2] * dt, E)
    for i in range(3):
        for j in range(3):
            F[6 + i, 6 + j] = E[i, j]
        F[6 + i, 12 + i] = -dt
    out = F @ P @ F.T
    for i in range(15):
        out[i, i] += q[i]
    return out


@njit(cache=True, nogil=True)
def kalman_update(P: np.ndarray, H: np.ndarray, residual: np.ndarray,
                  Rm: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Mahalanobis distance², state correction ``dx`` ``(15,)`` and Joseph-form ``P`` of a
    measurement ``residual`` ``(m,)`` with Jacobian ``H`` ``(m, 15)`` and noise ``Rm`` ``(m, m)``."""
    S = H @ P @ H.T + Rm
    PHt = P @ H.T
    d2 = float(residual @ np.linalg.solve(S, residual))
    K = np.linalg.solve(S, PHt.T).T  # P Hᵀ S⁻¹ (S symmetric)
    dx = K @ residual
    IKH = np.eye(15) - K @ H
    P_new = IKH @ P @ IKH.T + K @ Rm @ K.T
    return d2, dx, P_new
