"""The pose EKF: IMU prediction at IMU rate, laser pose and altitude updates at laser rate.

An error-state Kalman filter (Solà 2017, "Quaternion kinematics for the error-state KF"):
the nominal state is position ``p`` (world), velocity ``v`` (world), attitude ``R_world_body``,
accelerometer bias ``b_a`` and gyro bias ``b_g``; the 15-D error state is
``[δp, δv, δθ, δb_a, δb_g]`` with the attitude error in the body frame
(``R_true = R · exp(δθ)``).

Roll and pitch come from the IMU: they are the strapdown integration of the gyro, kept
consistent with gravity through the filter.  (On a quadrotor the accelerometer measures
thrust, which is parallel to the body z axis whatever the tilt, so an accelerometer-levelled
AHRS cannot observe tilt in flight; the tilt is observable here because a wrong tilt makes the
IMU-predicted horizontal motion disagree with the laser.)  The laser gives ``x, y, ψ`` (ICP)
and the altitude module gives ``z``.

Covariance propagation is done once per laser interval with the mean IMU input of the
interval (the nominal state is integrated at full IMU rate); this keeps the filter at
≥ 10× real time in Python at a negligible loss (the interval is 25 ms).  With
``PoseEkfConfig.engine`` ``"auto"`` (numba imports) or ``"numba"`` the strapdown loop, the
covariance propagation and the Kalman update run as the kernels of :mod:`._ekf_kernels`
(the same operations; the numpy methods here are the reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError, DependencyError
from posekit.geometry.so3 import so3_hat
from posekit.types.constants import GRAVITY
from posekit.util.optional import require

__all__ = ["PoseEkf", "PoseEkfConfig"]


def _rodrigues(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp of one small rotation vector (scalar fast path of :func:`so3_exp` for the IMU loop)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array([[1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
                     [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
                     [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)]])

_G = np.array([0.0, 0.0, -GRAVITY])

_KERNELS: list[ModuleType | None] = []


def _kernels(engine: str) -> ModuleType | None:
    """The kernel module for ``engine`` (``None``: the numpy reference)."""
    if engine == "numpy":
        return None
    if engine not in ("auto", "numba"):
        raise ConfigError(f"ekf.engine: '{engine}' is not one of auto, numba, numpy")
    if not _KERNELS:
        try:
            require("numba", extra="fast", purpose="the compiled pose EKF (ekf.engine='numba')")
        except DependencyError:
            _KERNELS.append(None)
        else:
            from posekit.uav import _ekf_kernels

            _KERNELS.append(_ekf_kernels)
    if _KERNELS[0] is None and engine == "numba":
        raise DependencyError("numba", "fast", "the compiled pose EKF (ekf.engine='numba')")
    return _KERNELS[0]


@dataclass(frozen=True)
class PoseEkfConfig:
    """Noise densities of the IMU model and initial uncertainties."""

    accel_noise: float = 0.2  # m/s^2 per sample (white; covers rotor vibration, issue 24: 0.05 trusted a vibrating IMU too much)
    gyro_noise: float = 0.01  # rad/s per sample
    accel_bias_walk: float = 1e-3  # m/s^2/sqrt(s)
    gyro_bias_walk: float = 5e-4  # rad/s/sqrt(s): 5x the simulated walk, so a bias step is learnt in seconds
    imu_rate: float = 200.0
    init_pos_sigma: float = 0.01
    init_vel_sigma: float = 0.01  # m/s: the UAV rests on the ground at the start
    init_att_sigma: float = 0.02  # rad
    init_accel_bias_sigma: float = 0.05
    init_gyro_bias_sigma: float = 0.005
    gate_chi2: float = 25.0  # laser pose updates with a larger Mahalanobis distance are rejected
    reset_vel_sigma: float = 0.5  # m/s: horizontal velocity uncertainty after a reset to the scan match
    engine: Literal["auto", "numba", "numpy"] = "auto"  # auto: the numba kernels when numba imports


class PoseEkf:
    """Error-state EKF of the UAV pose (see module docstring)."""

    def __init__(self, p: NDArray, R: NDArray, b_g: NDArray | None = None, config: PoseEkfConfig | None = None):
        self.cfg = config or PoseEkfConfig()
        c = self.cfg
        self.p = np.asarray(p, dtype=np.float64).copy()
        self.v = np.zeros(3)
        self.R = np.asarray(R, dtype=np.float64).copy()
        self.b_a = np.zeros(3)
        self.b_g = np.zeros(3) if b_g is None else np.asarray(b_g, dtype=np.float64).copy()
        self.P = np.diag(np.r_[np.full(3, c.init_pos_sigma**2), np.full(3, c.init_vel_sigma**2),
                               np.full(3, c.init_att_sigma**2), np.full(3, c.init_accel_bias_sigma**2),
                               np.full(3, c.init_gyro_bias_sigma**2)])
        self._acc_sum = np.zeros(3)
        self._gyro_sum = np.zeros(3)
        self._dt_sum = 0.0
        self._n = 0
        self.rejected_updates = 0
        self._k = _kernels(self.cfg.engine)
        self._sums = np.zeros(8)  # the kernels' Σ f·dt, Σ ω·dt, Σ dt, count

    # -- prediction -------------------------------------------------------------------------
    def propagate(self, imu: NDArray[np.float64], t_prev: float) -> float:
        """Integrate IMU rows ``(n, 7)`` (t, gyro, accel) after ``t_prev``; returns the last time."""
        if self._k is not None:
            R_before = self.R
            self._sums[:] = 0.0
            self.p, self.v, self.R = self.p.copy(), self.v.copy(), np.ascontiguousarray(self.R, dtype=np.float64)
            if self.R is R_before:  # the kernel writes in place: never into an array someone else holds
                self.R = self.R.copy()
            t_out = float(self._k.strapdown(np.ascontiguousarray(imu, dtype=np.float64), float(t_prev), self.p,
                                            self.v, self.R, np.ascontiguousarray(self.b_g, dtype=np.float64),
                                            np.ascontiguousarray(self.b_a, dtype=np.float64), GRAVITY, self._sums))
            self._acc_sum += self._sums[0:3]
            self._gyro_sum += self._sums[3:6]
            self._dt_sum += self._sums[6]
            self._n += int(self._sums[7])
            return t_out
        t_last = t_prev
        p, v, R = self.p, self.v, self.R
        for row in imu:
            dt = row[0] - t_last
            if dt <= 0:
                continue
            w = row[1:4] - self.b_g
            f = row[4:7] - self.b_a
            a = R @ f + _G
            p = p + v * dt + 0.5 * a * dt * dt
            v = v + a * dt
            R = R @ _rodrigues(w * dt)
            self._acc_sum += f * dt
            self._gyro_sum += w * dt
            self._dt_sum += dt
            self._n += 1
            t_last = row[0]
        self.p, self.v, self.R = p, v, R
        return t_last

    def propagate_covariance(self) -> None:
        """Propagate ``P`` over the IMU samples integrated since the last call."""
        dt = self._dt_sum
        if dt <= 0:
            return
        c = self.cfg
        f = self._acc_sum / dt
        w = self._gyro_sum / dt
        sample_dt = 1.0 / c.imu_rate
        q = np.r_[np.zeros(3), np.full(3, c.accel_noise**2 * sample_dt * dt),
                  np.full(3, c.gyro_noise**2 * sample_dt * dt), np.full(3, c.accel_bias_walk**2 * dt),
                  np.full(3, c.gyro_bias_walk**2 * dt)]
        if self._k is not None:
            self.P = self._k.propagate_covariance(self.P, self.R, f, w, dt, q)
        else:
            F = self._transition(f, w, dt)
            self.P = F @ self.P @ F.T + np.diag(q)
        self._acc_sum[:] = 0.0
        self._gyro_sum[:] = 0.0
        self._dt_sum = 0.0
        self._n = 0

    def _transition(self, f: NDArray[np.float64], w: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """``(15, 15)`` error-state transition over ``dt`` (s) with mean force ``f`` and rate ``w`` (body)."""
        F = np.eye(15)
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -self.R @ so3_hat(f) * dt
        F[3:6, 9:12] = -self.R * dt
        F[6:9, 6:9] = _rodrigues(-w * dt)
        F[6:9, 12:15] = -np.eye(3) * dt
        return F

    # -- updates ----------------------------------------------------------------------------
    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def _update(self, residual: NDArray, H: NDArray, Rm: NDArray, gate: bool) -> bool:
        if self._k is not None:
            d2, dx, P_new = self._k.kalman_update(self.P, H, residual, np.ascontiguousarray(Rm, dtype=np.float64))
            if gate and d2 > self.cfg.gate_chi2:
                self.rejected_updates += 1
                return False
            self.P = P_new
            self._correct(dx)
            return True
        S = H @ self.P @ H.T + Rm
        if gate:
            d2 = float(residual @ np.linalg.solve(S, residual))
            if d2 > self.cfg.gate_chi2:
                self.rejected_updates += 1
                return False
        K = self.P @ H.T @ np.linalg.inv(S)
        dx = K @ residual
        IKH = np.eye(15) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ Rm @ K.T  # Joseph form
        self._correct(dx)
        return True

    def _correct(self, dx: NDArray[np.float64]) -> None:
        """Apply the error-state correction ``dx`` ``(15,)`` to the nominal state."""
        self.p = self.p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.R = self.R @ _rodrigues(dx[6:9])
        self.b_a = self.b_a + dx[9:12]
        self.b_g = self.b_g + dx[12:15]

    def reset_pose_2d(self, x: float, y: float, yaw: float, cov: NDArray) -> None:
        """Take ``(x, y, ψ)`` as the state (recovery after a run of rejected laser updates)."""
        dyaw = (yaw - self.yaw + np.pi) % (2 * np.pi) - np.pi
        self.p[:2] = (x, y)
        self.R = np.array([[np.cos(dyaw), -np.sin(dyaw), 0.0], [np.sin(dyaw), np.cos(dyaw), 0.0], [0, 0, 1.0]]) @ self.R
        self.v[:2] = 0.0
        self.P[0:2, 0:2] = np.asarray(cov)[:2, :2]
        self.P[3:5, 3:5] = np.eye(2) * self.cfg.reset_vel_sigma**2
        self.P[8, 8] = max(self.P[8, 8], float(np.asarray(cov)[2, 2]))

    def update_pose_2d(self, x: float, y: float, yaw: float, cov: NDArray, *, gate: bool = True,
                       keep: NDArray | None = None) -> bool:
        """Laser pose update with ``(x, y, ψ)`` and its 3×3 covariance; False if gated out.

        ``keep`` ``(m, 3)``: use only these combinations of the ``(x, y, ψ)`` residual (e.g. the
        across-corridor component and yaw of a degenerate match); the covariance is projected
        with them.
        """
        H = np.zeros((3, 15))
        H[0, 0] = 1.0
        H[1, 1] = 1.0
        H[2, 6:9] = self.R[2, :]  # yaw change of a body-frame rotation error (small tilt)
        dyaw = (yaw - self.yaw + np.pi) % (2 * np.pi) - np.pi
        residual = np.array([x - self.p[0], y - self.p[1], dyaw])
        Rm = np.asarray(cov, dtype=np.float64)
        if keep is not None:
            A = np.asarray(keep, dtype=np.float64)
            H, residual, Rm = A @ H, A @ residual, A @ Rm @ A.T
        return self._update(residual, H, Rm, gate)

    def update_altitude(self, z: float, var: float) -> bool:
        """Altitude update (world z of the body origin)."""
        H = np.zeros((1, 15))
        H[0, 2] = 1.0
        return self._update(np.array([z - self.p[2]]), H, np.array([[var]]), gate=False)

    def update_zero_velocity(self, var: float = 1e-4) -> None:
        """A zero-velocity update (used while resting on the ground before take-off)."""
        H = np.zeros((3, 15))
        H[:, 3:6] = np.eye(3)
        self._update(-self.v, H, np.eye(3) * var, gate=False)

    def mean_vertical_acceleration(self) -> float:
        """World vertical acceleration (m/s²) of the mean specific force of the samples integrated
        since the last :meth:`propagate_covariance` (bias removed; 0 when there are none)."""
        if self._dt_sum <= 0:
            return 0.0
        return float(self.R[2] @ (self._acc_sum / self._dt_sum) - GRAVITY)

    def vertical_acceleration(self, f_body: NDArray) -> float:
        """World vertical acceleration implied by a specific-force sample (bias removed)."""
        return float((self.R @ (f_body - self.b_a))[2] - GRAVITY)
