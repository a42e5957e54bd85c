"""**[SIMULATED]** the rover's gyro-corrected wheel odometry (``designs/003`` §3.1), with slip.

The design drives a skid-steered rover: the wheels measure the driven distance fairly well, but
slip (worst when turning) makes them poor for rotation, so the heading comes from the gyro.  The
simulated sensors, sampled at ``rate`` along the true run of :mod:`posekit.sim.rover_lidar`:

- **wheels**: the distance the chassis centre (the point ``sensor_height`` below the sensor,
  along its up axis) drives per sample, times ``1 + slip``; the slip is a constant bias
  ``wheel_scale_bias`` (wheels spinning on loose ground over-count), a slowly varying
  Gauss–Markov part of standard deviation ``wheel_slip_noise`` and time constant
  ``slip_time_constant``, and ``turn_slip`` per rad/s of yaw rate (skid steering);
- **gyro**: the yaw rate (rate of the ZYX yaw) plus a constant bias drawn per run (standard
  deviation ``gyro_bias``) and white noise of density ``gyro_noise``;
- **accelerometer**: roll and pitch (the gravity direction) with a slowly varying error of
  standard deviation ``tilt_noise`` and time constant ``tilt_time_constant``.

The dead-reckoned sensor pose ``T_odom_sensor`` starts at the true first pose; per sample the
attitude is ``R_z(yaw) R_y(pitch) R_x(roll)`` from the integrated gyro yaw and the measured
tilt, and the chassis centre advances by the wheel distance along the forward axis.  Only its
increments are meant to be used (as a scan-matcher's initial guess and for deskewing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from posekit.errors import ConfigError
from posekit.geometry.euler import euler_zyx_from_matrix, matrix_from_euler_zyx
from posekit.geometry.se3 import se3_from_rotation_translation

__all__ = ["RoverOdometry", "RoverOdometryConfig", "simulate_rover_odometry"]


@dataclass(frozen=True)
class RoverOdometryConfig:
    """The simulated wheel odometry, gyro and accelerometer.

    Attributes
    ----------
    rate
        Sample rate of the odometry (Hz).
    wheel_scale_bias
        Constant slip: the wheels over-count the distance by this fraction.
    wheel_slip_noise, slip_time_constant
        Standard deviation (fraction of the distance) and time constant (s) of the varying slip.
    turn_slip
        Extra slip (fraction) per rad/s of yaw rate.
    gyro_bias
        Standard deviation of the run's constant yaw-rate bias (rad/s).
    gyro_noise
        Yaw-rate white noise density (rad/s/√Hz).
    tilt_noise, tilt_time_constant
        Standard deviation (rad) and time constant (s) of the roll and pitch errors.
    """

    rate: float = 100.0
    wheel_scale_bias: float = 0.03
    wheel_slip_noise: float = 0.05
    slip_time_constant: float = 1.0
    turn_slip: float = 0.2
    gyro_bias: float = math.radians(0.05)
    gyro_noise: float = math.radians(0.02)
    tilt_noise: float = math.radians(0.1)
    tilt_time_constant: float = 2.0

    def __post_init__(self) -> None:
        if not self.rate > 0 or self.slip_time_constant <= 0 or self.tilt_time_constant <= 0:
            raise ConfigError("rate and the time constants must be positive")
        if min(self.wheel_slip_noise, self.turn_slip, self.gyro_bias, self.gyro_noise, self.tilt_noise) < 0:
            raise ConfigError("noise levels must be >= 0")


@dataclass(frozen=True, kw_only=True)
class RoverOdometry:
    """The dead-reckoned odometry of a run.

    Attributes
    ----------
    times
        ``(M,)`` sample times (s).
    T_odom_sensor
        ``(M, 4, 4)`` dead-reckoned sensor poses (odometry frame = world frame at the first sample).
    wheel_distance, yaw_rate, roll, pitch
        ``(M - 1,)`` measured distance per sample (m) and yaw rate (rad/s); ``(M,)`` measured roll
        and pitch (rad).
    """

    times: np.ndarray
    T_odom_sensor: np.ndarray
    wheel_distance: np.ndarray
    yaw_rate: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray


def _gauss_markov(n: int, sigma: float, tau: float, dt: float, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` a first-order Gauss–Markov process (stationary standard deviation ``sigma``)."""
    a = math.exp(-dt / tau)
    w = rng.normal(0.0, sigma * math.sqrt(1.0 - a * a), n)
    out = np.empty(n)
    x = rng.normal(0.0, sigma)
    for k in range(n):
        x = a * x + w[k]
        out[k] = x
    return out


def simulate_rover_odometry(times: np.ndarray, T_world_sensor: np.ndarray, sensor_height: float,
                            config: RoverOdometryConfig, rng: np.random.Generator) -> RoverOdometry:
    """Wheel odometry with slip, gyro and accelerometer along a true trajectory.

    Parameters
    ----------
    times
        ``(M,)`` sample times (s), increasing, spaced ``1 / config.rate``.
    T_world_sensor
        ``(M, 4, 4)`` true sensor poses at those times.
    sensor_height
        Sensor above the chassis centre, along its up axis (m).
    config, rng
        Noise settings and the random generator.
    """
    m = len(times)
    dt = np.diff(times)
    R = T_world_sensor[:, :3, :3]
    base = T_world_sensor[:, :3, 3] - sensor_height * R[:, :, 2]
    roll, pitch, yaw = euler_zyx_from_matrix(R)
    yaw_rate = np.diff(np.unwrap(yaw)) / dt
    step = float(np.median(dt)) if m > 1 else 1.0 / config.rate
    slip = config.wheel_scale_bias + _gauss_markov(m - 1, config.wheel_slip_noise, config.slip_time_constant,
                                                   step, rng) + config.turn_slip * np.abs(yaw_rate)
    distance = np.linalg.norm(np.diff(base, axis=0), axis=1) * (1.0 + slip)
    gyro = yaw_rate + rng.normal(0.0, config.gyro_bias) + rng.normal(0.0, config.gyro_noise / math.sqrt(step), m - 1)
    roll_m = roll + _gauss_markov(m, config.tilt_noise, config.tilt_time_constant, step, rng)
    pitch_m = pitch + _gauss_markov(m, config.tilt_noise, config.tilt_time_constant, step, rng)
    yaw_m = yaw[0] + np.concatenate(([0.0], np.cumsum(gyro * dt)))
    R_m = matrix_from_euler_zyx(roll_m, pitch_m, yaw_m)
    fwd = 0.5 * (R_m[:-1, :, 0] + R_m[1:, :, 0])
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    base_m = base[0] + np.concatenate((np.zeros((1, 3)), np.cumsum(distance[:, None] * fwd, axis=0)))
    T = se3_from_rotation_translation(R_m, base_m + sensor_height * R_m[:, :, 2])
    return RoverOdometry(times=np.asarray(times, dtype=np.float64), T_odom_sensor=T, wheel_distance=distance,
                         yaw_rate=gyro, roll=roll_m, pitch=pitch_m)
