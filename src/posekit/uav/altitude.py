"""Altitude from the mirror-deflected beams, with Kalman filters and a barometer fallback.

Following ``designs/000`` §1 and Grzonka et al. (2009, §V.E):

- The downward virtual laser measures the vertical distance ``h_down`` from the body to the
  surface below; the upward one ``h_up`` to the surface above (both levelled with the IMU's
  roll/pitch).  Floor and ceiling are piecewise constant: ``z = floor_level + h_down`` and
  ``z = ceiling_level − h_up``.
- Each has a Kalman filter on ``[z, v_z]`` with the IMU's vertical acceleration as the process
  model (the IMU runs faster than the laser) and the laser as the measurement.
- A jump of a measurement that the IMU-predicted motion cannot explain is a step of the floor
  (flying over a table) or ceiling: after ``confirm_scans`` consistent scans the level is moved,
  not the altitude.
- The variance of each beam group, as a moving average over ``variance_window`` scans, is
  compared with ``max_variance``: a noisy group (an occluded mirror, a footprint straddling an
  edge) is disregarded.  When both are disregarded the barometer gives the altitude, through
  an offset learnt while the laser altitude was good.  Short gaps (``baro_delay``, e.g. both
  footprints crossing the edge of a shaft at once) are bridged by the IMU prediction alone,
  and the barometer never resets the laser filters (its noise would end up in the floor level).
- A floor step larger than ``storey_min_height`` to a level not seen before, stable for
  ``storey_confirm_s``, is a *floor transition*: the caller starts a new map level.  The caller
  may also register a storey early (:meth:`AltitudeEstimator.register_storey`, provisional),
  when the UAV rises through a shaft above the ceiling of its storey; the floor transition
  then only fixes that storey's floor height.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError
from posekit.types.laser_geometry import LaserGeometry, VirtualLaser

__all__ = ["AltitudeConfig", "AltitudeEstimate", "AltitudeEstimator", "LevelKalman"]


@dataclass(frozen=True)
class AltitudeConfig:
    """Settings of the altitude filters: laser noise, the variance gate, the barometer fallback."""

    range_sigma: float = 0.015  # m, laser range noise
    max_variance: float = 0.004  # m^2: MaxVariance of the design (σ ≈ 6 cm)
    variance_window: int = 5  # scans in the moving average
    min_beams: int = 5
    step_gate: float = 0.12  # m: innovations beyond this (and 5σ) are steps, not motion
    confirm_scans: int = 4
    accel_sigma: float = 0.3  # m/s^2, vertical acceleration uncertainty in the KF process
    baro_sigma: float = 0.35  # m
    baro_offset_rate: float = 0.02  # EMA weight per scan for the barometer offset
    baro_delay: float = 0.5  # s without laser altitude before the barometer takes over (IMU prediction until then)
    storey_min_height: float = 1.5  # m
    storey_confirm_s: float = 0.5
    min_mirror_range: float = 0.05  # m: shorter mirror-beam returns are the mirror itself, not a surface
    step_gate_sigmas: float = 5.0  # innovations beyond this many σ (and step_gate) are steps of the level
    median_variance_factor: float = 2.0  # variance of the median height over range_sigma² / beams
    max_independent_beams: int = 10  # beams of one mirror counted as independent in that variance
    init_sigma: float = 0.01  # m: altitude uncertainty at the first scan (resting on the floor)
    reset_velocity_var: float = 0.05  # (m/s)²: vertical velocity variance when a level filter is reset


@dataclass(frozen=True, kw_only=True)
class AltitudeEstimate:
    """Result for one scan."""

    z: float
    var: float
    source: str  # "floor", "ceiling", "floor+ceiling", "baro", "predicted"
    h_down: float
    h_up: float
    floor_level: float
    ceiling_level: float
    down_gated: bool
    up_gated: bool
    new_storey: float | None  # floor level of a storey seen for the first time


class LevelKalman:
    """A Kalman filter on ``[z, v_z]`` measuring ``z = level ± h`` with a piecewise-constant level."""

    def __init__(self, sign: float, cfg: AltitudeConfig):
        self.sign = sign  # +1: z = level + h (floor); -1: z = level - h (ceiling)
        self.cfg = cfg
        self.x = np.zeros(2)
        self.P = np.diag([1.0, 1.0])
        self.level: float | None = None
        self._pending: list[float] = []

    @property
    def known_level(self) -> float:
        """The level, once measured or set (the floor filter has one from the first scan on).

        Raises
        ------
        DataError
            If the filter has no level yet.
        """
        if self.level is None:
            raise DataError("the level filter has no level yet: it has not measured a surface")
        return self.level

    def reset(self, z: float, vz: float, var: float) -> None:
        self.x = np.array([z, vz])
        self.P = np.diag([var, self.cfg.reset_velocity_var])

    def predict(self, a_z: float, dt: float) -> None:
        """Constant-acceleration step over ``dt`` (s) with the IMU's vertical acceleration ``a_z``
        (m/s²): ``x = F x + G a_z``, ``P = F P Fᵀ + Q`` written out for the 2-state filter."""
        z, vz = float(self.x[0]), float(self.x[1])
        self.x = np.array([z + dt * vz + 0.5 * dt * dt * a_z, vz + dt * a_z])
        q = self.cfg.accel_sigma**2
        p00, p01, p10, p11 = (float(v) for v in self.P.ravel())
        a00, a01 = p00 + dt * p10, p01 + dt * p11  # F P
        self.P = np.array([[a00 + dt * a01 + q * dt**4 / 4, a01 + q * dt**3 / 2],
                           [p10 + dt * p11 + q * dt**3 / 2, p11 + q * dt * dt]])

    def update(self, h: float, h_var: float) -> tuple[bool, float | None]:
        """Measure ``h``; returns (used, level_step) where level_step is a confirmed new level."""
        implied_level = self.x[0] - self.sign * h
        if self.level is None:
            self.level = implied_level
        z_meas = self.level + self.sign * h
        nu = z_meas - self.x[0]
        S = self.P[0, 0] + h_var
        if abs(nu) > max(self.cfg.step_gate, self.cfg.step_gate_sigmas * np.sqrt(S)):
            # a step of the level: confirm over several consistent scans
            if self._pending and abs(implied_level - np.median(self._pending)) > self.cfg.step_gate:
                self._pending = []
            self._pending.append(implied_level)
            if len(self._pending) >= self.cfg.confirm_scans:
                self.level = float(np.median(self._pending))
                self._pending = []
                return self._correct(self.level + self.sign * h, h_var), self.level
            return False, None
        self._pending = []
        return self._correct(z_meas, h_var), None

    def _correct(self, z_meas: float, var: float) -> bool:
        S = self.P[0, 0] + var
        K = self.P[:, 0] / S
        self.x = self.x + K * (z_meas - self.x[0])
        self.P = self.P - np.outer(K, self.P[0, :])
        return True


class AltitudeEstimator:
    """Floor/ceiling Kalman filters, the variance gate and the barometer fallback."""

    def __init__(self, geometry: LaserGeometry, config: AltitudeConfig | None = None):
        self.cfg = config or AltitudeConfig()
        self.geometry = geometry
        self.down = geometry.virtual_laser("down")
        self.up = geometry.virtual_laser("up")
        self.kf_floor = LevelKalman(+1.0, self.cfg)
        self.kf_ceiling = LevelKalman(-1.0, self.cfg)
        self._var_down: deque[float] = deque(maxlen=self.cfg.variance_window)
        self._var_up: deque[float] = deque(maxlen=self.cfg.variance_window)
        self.baro_offset: float | None = None
        self.storeys: list[float] = []
        self._provisional: set[int] = set()  # indices into storeys
        self._storey_candidate: tuple[float, float] | None = None  # (level, since)
        self._initialised = False
        self._last_t: float | None = None
        self._blind_since: float | None = None

    @property
    def z(self) -> float:
        return float(self.kf_floor.x[0])

    def _heights(self, ranges: NDArray, virtual: VirtualLaser | None, R_tilt: NDArray, sign: float) -> NDArray:
        if virtual is None:
            return np.empty(0)
        r = ranges[virtual.indices]
        ok = np.isfinite(r) & (r > self.cfg.min_mirror_range)
        pts = virtual.endpoints(r[ok], ok) + np.asarray(self.geometry.t_body_laser)
        vertical = (pts @ R_tilt.T)[:, 2]
        return -sign * vertical  # distance below (floor) or above (ceiling), positive

    @staticmethod
    def _gate(values: NDArray, window: deque, cfg: AltitudeConfig) -> tuple[float, float, bool]:
        if len(values) < cfg.min_beams:
            window.append(np.inf)
            return np.nan, np.inf, True
        ordered = np.sort(values)
        k = len(ordered)
        med = float(ordered[k // 2] if k % 2 else 0.5 * (ordered[k // 2 - 1] + ordered[k // 2]))
        dev = values - values.mean()
        var = float(dev @ dev) / k
        window.append(var)
        gated = sum(window) / len(window) > cfg.max_variance
        return med, var, gated

    def initialise(self, z: float) -> None:
        for kf in (self.kf_floor, self.kf_ceiling):
            kf.reset(z, 0.0, self.cfg.init_sigma**2)
        self._initialised = True

    def update(self, t: float, ranges: NDArray, R_tilt: NDArray, a_z: float, baro_altitude: float | None) -> AltitudeEstimate:
        """One scan: ``R_tilt`` levels the body (roll/pitch), ``a_z`` is the IMU vertical acceleration."""
        cfg = self.cfg
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        h_down, _, down_gated = self._gate(self._heights(ranges, self.down, R_tilt, +1.0), self._var_down, cfg)
        h_up, _, up_gated = self._gate(self._heights(ranges, self.up, R_tilt, -1.0), self._var_up, cfg)
        if not self._initialised:
            if down_gated:
                raise DataError("the downward beams give no floor distance at the first scan; "
                                "the estimator starts on the ground with the floor in view")
            self.initialise(h_down)
            self.kf_floor.level = 0.0
            self.storeys.append(0.0)
        for kf in (self.kf_floor, self.kf_ceiling):
            kf.predict(a_z, dt)
        n_down = max(len(self.down.indices) if self.down else 1, 1)
        h_var = cfg.range_sigma**2 * cfg.median_variance_factor / min(n_down, cfg.max_independent_beams)
        used_floor = used_ceiling = False
        new_storey = None
        if not down_gated:
            used_floor, step = self.kf_floor.update(h_down, h_var)
            if step is not None:
                new_storey = self._storey_step(step, t)
            elif self._storey_candidate is not None:
                new_storey = self._storey_step(self.kf_floor.known_level, t)
        if not up_gated:
            used_ceiling, _ = self.kf_ceiling.update(h_up, h_var)
        # fuse the two filters (inverse variance) or fall back to the barometer
        if used_floor and used_ceiling:
            w_f, w_c = 1.0 / self.kf_floor.P[0, 0], 1.0 / self.kf_ceiling.P[0, 0]
            z = (w_f * self.kf_floor.x[0] + w_c * self.kf_ceiling.x[0]) / (w_f + w_c)
            var = 1.0 / (w_f + w_c)
            source = "floor+ceiling"
        elif used_floor:
            z, var, source = self.kf_floor.x[0], self.kf_floor.P[0, 0], "floor"
        elif used_ceiling:
            z, var, source = self.kf_ceiling.x[0], self.kf_ceiling.P[0, 0], "ceiling"
        else:
            if self._blind_since is None:
                self._blind_since = t
            blind_for = t - self._blind_since
            if blind_for >= cfg.baro_delay and baro_altitude is not None and self.baro_offset is not None:
                z, var, source = baro_altitude - self.baro_offset, cfg.baro_sigma**2, "baro"
            else:
                z, var, source = self.kf_floor.x[0], self.kf_floor.P[0, 0], "predicted"
        if used_floor or used_ceiling:
            self._blind_since = None
        if source in ("floor", "ceiling", "floor+ceiling") and baro_altitude is not None:
            offset = baro_altitude - z
            self.baro_offset = offset if self.baro_offset is None else (
                (1 - cfg.baro_offset_rate) * self.baro_offset + cfg.baro_offset_rate * offset)
        # keep a filter that could not measure in step with the other, laser-measured one
        if used_floor != used_ceiling:
            for kf, used in ((self.kf_floor, used_floor), (self.kf_ceiling, used_ceiling)):
                if not used:
                    kf.x[0] = z
                    kf.P[0, 0] = max(kf.P[0, 0], var)
        return AltitudeEstimate(z=float(z), var=float(var), source=source, h_down=h_down, h_up=h_up,
                                floor_level=float(self.kf_floor.known_level), ceiling_level=float(
                                    self.kf_ceiling.level if self.kf_ceiling.level is not None else np.nan),
                                down_gated=down_gated, up_gated=up_gated, new_storey=new_storey)

    def is_provisional(self, z_floor: float) -> bool:
        """Whether the storey at ``z_floor`` was registered early and its floor not yet measured."""
        return any(abs(self.storeys[k] - z_floor) < 1e-9 for k in self._provisional)

    def register_storey(self, z_floor: float) -> int:
        """Add a provisional storey (floor height to be confirmed by a floor transition)."""
        self.storeys.append(float(z_floor))
        self._provisional.add(len(self.storeys) - 1)
        return len(self.storeys) - 1

    def _storey_step(self, level: float, t: float) -> float | None:
        cfg = self.cfg
        near = [k for k, s in enumerate(self.storeys) if abs(level - s) < cfg.storey_min_height]
        provisional = [k for k in near if k in self._provisional]
        if provisional:
            # the floor of a storey entered through a shaft: now its height is measured
            k = provisional[0]
            self.storeys[k] = float(level)
            self._provisional.discard(k)
            self._storey_candidate = None
            return None
        if near:
            self._storey_candidate = None
            return None
        if self._storey_candidate is None or abs(self._storey_candidate[0] - level) > cfg.step_gate:
            self._storey_candidate = (level, t)
            return None
        if t - self._storey_candidate[1] >= cfg.storey_confirm_s:
            self.storeys.append(level)
            self._storey_candidate = None
            return level
        return None
