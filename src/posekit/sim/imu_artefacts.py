"""IMU and barometer effects of a flying quadrotor indoors, beyond white noise and random walks.

- **rotor vibration**: sinusoids at the rotor frequency (with a slow wobble of the frequency and
  its first harmonic) on the accelerometer and gyro while airborne; sampled at 200 Hz a 150 Hz
  rotor aliases to 50 Hz, as on a real IMU without an anti-aliasing filter;
- **temperature-like bias drift**: as the electronics warm up the biases move exponentially
  (time constant ``warmup_tau``) from their initial value by a random offset;
- **barometer**: pressure jumps when a door opens or closes (a step of apparent altitude that
  decays back), and ground effect near the floor (rotor downwash raises the static pressure
  under the vehicle: the barometer reads low, most on take-off and landing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["BaroEffects", "ImuVibration", "baro_effects", "imu_vibration"]


@dataclass(frozen=True)
class ImuVibration:
    """Rotor vibration (Hz, m/s², rad/s) and warm-up bias drift (s, rad/s, m/s²)."""

    rotor_hz: float = 150.0
    rotor_hz_wobble: float = 8.0
    accel_amplitude: float = 0.6
    gyro_amplitude: float = 0.015
    harmonic_ratio: float = 0.3
    airborne_height: float = 0.3  # m above the take-off height: the rotors are at flight speed
    warmup_tau: float = 120.0
    warmup_gyro: float = 0.002
    warmup_accel: float = 0.04


@dataclass(frozen=True)
class BaroEffects:
    """Door pressure events (per minute, m of apparent altitude, s to decay) and ground effect (m)."""

    door_events_per_minute: float = 1.0
    door_step: float = 0.4
    door_decay: float = 4.0
    ground_effect: float = 0.15  # apparent altitude lost at the floor ...
    ground_effect_height: float = 0.6  # ... fading to nothing at this height above it


def imu_vibration(t: NDArray[np.float64], height: NDArray[np.float64], cfg: ImuVibration,
                  rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gyro and accelerometer additions ``(N, 3)`` each at IMU times ``t`` ``(N,)``.

    ``height`` ``(N,)`` is the height above the take-off height (m): vibration only when airborne.
    """
    airborne = (height > cfg.airborne_height).astype(np.float64)
    freq = cfg.rotor_hz + cfg.rotor_hz_wobble * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 2 * np.pi))
    phase = 2 * np.pi * np.cumsum(freq) * (t[1] - t[0] if len(t) > 1 else 0.0)
    ph = rng.uniform(0, 2 * np.pi, size=(2, 3))
    wave_a = np.sin(phase[:, None] + ph[0]) + cfg.harmonic_ratio * np.sin(2 * phase[:, None] + ph[1])
    wave_g = np.sin(phase[:, None] + ph[1]) + cfg.harmonic_ratio * np.sin(2 * phase[:, None] + ph[0])
    scale_a = rng.uniform(0.5, 1.0, size=3) * np.array([1.0, 1.0, 1.5])
    warm = 1.0 - np.exp(-t / cfg.warmup_tau)
    gyro = (cfg.gyro_amplitude * wave_g * airborne[:, None]
            + warm[:, None] * rng.normal(0.0, cfg.warmup_gyro, size=3))
    accel = (cfg.accel_amplitude * scale_a * wave_a * airborne[:, None]
             + warm[:, None] * rng.normal(0.0, cfg.warmup_accel, size=3))
    return gyro, accel


def baro_effects(t: NDArray[np.float64], height: NDArray[np.float64], cfg: BaroEffects,
                 rng: np.random.Generator) -> NDArray[np.float64]:
    """Error of apparent altitude ``(N,)`` (m) at barometer times ``t``, ``height`` above the floor below."""
    out = -cfg.ground_effect * np.clip(1.0 - height / cfg.ground_effect_height, 0.0, 1.0)
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    n = rng.poisson(cfg.door_events_per_minute * duration / 60.0)
    for t0, sign in zip(rng.uniform(t[0], t[-1], size=n), rng.choice([-1.0, 1.0], size=n)):
        after = t >= t0
        out[after] += sign * cfg.door_step * np.exp(-(t[after] - t0) / cfg.door_decay)
    return out
