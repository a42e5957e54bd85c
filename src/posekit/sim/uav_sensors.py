"""Simulated sensors of the indoor UAV: the mirrored laser, the IMU and the barometer.

Noise models (defaults in :class:`SensorConfig`):

- laser: 40 Hz, Gaussian range noise σ (1.5 cm), independent dropouts (NaN, 1 %), +inf beyond
  the maximum range; a scan is taken at one instant (no motion during the 25 ms sweep).
- IMU: 200 Hz, gyro and accelerometer white noise plus biases that start random and drift
  as random walks; the accelerometer measures specific force ``R^T (a + g e_z)``.
- barometer: 20 Hz, ISA pressure of the true altitude plus a drifting offset and white noise.

Faults (:class:`Faults`) inject the cases the estimator must survive: laser dropouts, an
occluded mirror, a barometer step and an IMU gyro-bias step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from posekit.geometry.quaternion import quaternion_xyzw_from_matrix
from posekit.geometry.se3 import se3_from_rotation_translation
from posekit.sim.flight import FlightPath
from posekit.sim.imu_artefacts import BaroEffects, ImuVibration, baro_effects, imu_vibration
from posekit.sim.laser_artefacts import LaserArtefacts, apply_laser_artefacts
from posekit.sim.pedestrians import PedestrianTracks, cylinder_hits
from posekit.sim.raycast import HIT_PERSON, cast_rays, cast_rays_detailed
from posekit.sim.world import World
from posekit.types.constants import GRAVITY
from posekit.types.laser_geometry import LaserGeometry
from posekit.types.trajectory import Trajectory
from posekit.types.uav_log import UavLog, pressure_from_altitude
from posekit.util.progress import Progress, report

__all__ = ["Faults", "SensorConfig", "simulate_sensors"]


@dataclass(frozen=True)
class Faults:
    """Fault windows ``(t_start, t_end)`` in seconds (``None``: no fault)."""

    laser_dropout: tuple[float, float] | None = None
    mirror_occluded: tuple[float, float] | None = None  # the downward mirror
    occluded_mirror: str = "down"
    baro_step: tuple[float, float] | None = None  # (time, step in m of apparent altitude)
    gyro_bias_step: tuple[float, float] | None = None  # (time, step in rad/s about z)


@dataclass(frozen=True)
class SensorConfig:
    laser_rate: float = 40.0
    laser_sigma: float = 0.015
    laser_dropout: float = 0.01
    imu_rate: float = 200.0
    gyro_sigma: float = 0.01  # rad/s per sample
    accel_sigma: float = 0.05  # m/s^2 per sample
    gyro_bias_sigma: float = 0.003  # initial bias, rad/s
    accel_bias_sigma: float = 0.03  # initial bias, m/s^2
    gyro_bias_walk: float = 1e-4  # rad/s/sqrt(s)
    accel_bias_walk: float = 1e-3  # m/s^2/sqrt(s)
    baro_rate: float = 20.0
    baro_sigma: float = 0.3  # m of apparent altitude
    baro_drift: float = 0.02  # m/sqrt(s)
    faults: Faults = field(default_factory=Faults)
    # real-sensor artefacts (None: off, as in the built-in worlds; worlds from floor plans turn them on)
    laser_artefacts: LaserArtefacts | None = None  # replaces laser_sigma's noise when set
    imu_vibration: ImuVibration | None = None
    baro_effects: BaroEffects | None = None


def _random_walk(rng: np.random.Generator, n: int, dt: float, sigma0: float, walk: float, dim: int) -> NDArray:
    start = rng.normal(0.0, sigma0, size=dim)
    steps = rng.normal(0.0, walk * np.sqrt(dt), size=(n, dim))
    steps[0] = 0.0
    return start + np.cumsum(steps, axis=0)


def _scan_batch(world: World, o: NDArray, d: NDArray, laser: LaserGeometry, cfg: SensorConfig,
                people: NDArray | None, tracks: PedestrianTracks | None, rng: np.random.Generator) -> NDArray:
    """Ranges ``(K, B)`` of a batch of scans with people and the laser artefacts."""
    hits = cast_rays_detailed(world, o, d, max_range=laser.max_range)
    ranges, material, cos_inc = hits.ranges, hits.material, hits.cos_incidence
    if people is not None and tracks is not None:
        centres = np.repeat(people, laser.n_beams, axis=0)
        t_p = cylinder_hits(o, d, centres, tracks.z_floor, tracks.radius, tracks.height)
        closer = t_p < ranges
        ranges = np.where(closer, t_p, ranges)
        material = np.where(closer, HIT_PERSON, material).astype(np.int8)
        cos_inc = np.where(closer, 1.0, cos_inc)
    shape = (-1, laser.n_beams)
    ranges, material, cos_inc = ranges.reshape(shape), material.reshape(shape), cos_inc.reshape(shape)
    if cfg.laser_artefacts is not None:
        horizontal = np.zeros(laser.n_beams, dtype=bool)
        horizontal[laser.horizontal_indices()] = True
        ranges = apply_laser_artefacts(ranges, material, cos_inc, cfg.laser_artefacts, rng, horizontal=horizontal)
    return ranges


def simulate_sensors(world: World, flight: FlightPath, laser: LaserGeometry | None = None,
                     config: SensorConfig | None = None, *, seed: int = 0,
                     progress: Progress | None = None, pedestrians: PedestrianTracks | None = None) -> UavLog:
    """Fly ``flight`` through ``world`` and record the sensors (deterministic for a seed).

    ``pedestrians``: people walking through the world, seen by the laser (ground truth in
    ``meta["pedestrians"]``: how many).
    """
    laser = laser or LaserGeometry()
    cfg = config or SensorConfig()
    faults = cfg.faults
    rng = np.random.default_rng(seed)
    duration = flight.duration

    # IMU
    t_imu = np.arange(0.0, duration, 1.0 / cfg.imu_rate)
    states = flight.sample(t_imu)
    R = states.R_world_body
    dt = 1.0 / cfg.imu_rate
    b_g = _random_walk(rng, len(t_imu), dt, cfg.gyro_bias_sigma, cfg.gyro_bias_walk, 3)
    b_a = _random_walk(rng, len(t_imu), dt, cfg.accel_bias_sigma, cfg.accel_bias_walk, 3)
    if faults.gyro_bias_step is not None:
        t0, step = faults.gyro_bias_step
        b_g[t_imu >= t0, 2] += step
    f_world = states.acceleration + np.array([0.0, 0.0, GRAVITY])
    f_body = np.einsum("nji,nj->ni", R, f_world)
    gyro = states.omega_body + b_g + rng.normal(0.0, cfg.gyro_sigma, size=(len(t_imu), 3))
    accel = f_body + b_a + rng.normal(0.0, cfg.accel_sigma, size=(len(t_imu), 3))
    art_rng = np.random.default_rng([seed, 24])  # artefacts draw from their own stream
    if cfg.imu_vibration is not None:
        g_vib, a_vib = imu_vibration(t_imu, states.position[:, 2] - states.position[0, 2], cfg.imu_vibration,
                                     art_rng)
        gyro, accel = gyro + g_vib, accel + a_vib
    imu = np.column_stack([t_imu, gyro, accel])

    # barometer
    t_baro = np.arange(0.0, duration, 1.0 / cfg.baro_rate)
    z_baro = flight.sample(t_baro).position[:, 2]
    drift = _random_walk(rng, len(t_baro), 1.0 / cfg.baro_rate, 0.0, cfg.baro_drift, 1)[:, 0]
    apparent = z_baro + drift + rng.normal(0.0, cfg.baro_sigma, size=len(t_baro))
    if cfg.baro_effects is not None:
        p_baro = flight.sample(t_baro).position
        above = p_baro[:, 2] - np.array([world.floor_height_at(x, y, z) for x, y, z in p_baro])
        apparent = apparent + baro_effects(t_baro, above, cfg.baro_effects, art_rng)
    if faults.baro_step is not None:
        apparent[t_baro >= faults.baro_step[0]] += faults.baro_step[1]
    baro = np.column_stack([t_baro, pressure_from_altitude(apparent)])

    # laser
    t_scan = np.arange(0.5 / cfg.laser_rate, duration, 1.0 / cfg.laser_rate)
    t_scan = t_scan[t_scan <= t_imu[-1]]  # within the ground truth (sampled at the IMU times)
    scan_states = flight.sample(t_scan)
    origins_b, dirs_b = laser.rays_body()
    n_beams = laser.n_beams
    ranges = np.empty((len(t_scan), n_beams), dtype=np.float32)
    batch = 64
    for start in range(0, len(t_scan), batch):
        sl = slice(start, min(start + batch, len(t_scan)))
        Rb = scan_states.R_world_body[sl]
        pb = scan_states.position[sl]
        o = (np.einsum("kij,bj->kbi", Rb, origins_b) + pb[:, None, :]).reshape(-1, 3)
        d = np.einsum("kij,bj->kbi", Rb, dirs_b).reshape(-1, 3)
        if cfg.laser_artefacts is None and pedestrians is None:
            ranges[sl] = cast_rays(world, o, d, max_range=laser.max_range).reshape(-1, n_beams)
        else:
            people = pedestrians.at(t_scan[sl]) if pedestrians is not None else None
            ranges[sl] = _scan_batch(world, o, d, laser, cfg, people, pedestrians, art_rng)
        report(progress, sl.stop, len(t_scan))
    finite = np.isfinite(ranges)
    sigma = cfg.laser_sigma if cfg.laser_artefacts is None else 0.0  # the artefact model has its own noise
    ranges[finite] += rng.normal(0.0, sigma, size=int(finite.sum())).astype(np.float32)
    ranges[rng.random(ranges.shape) < cfg.laser_dropout] = np.nan
    if faults.laser_dropout is not None:
        a, b = faults.laser_dropout
        ranges[(t_scan >= a) & (t_scan < b)] = np.nan
    if faults.mirror_occluded is not None:
        a, b = faults.mirror_occluded
        mirror = laser.mirror_down if faults.occluded_mirror == "down" else laser.mirror_up
        if mirror is not None:
            rows = (t_scan >= a) & (t_scan < b)
            cols = slice(mirror.first, mirror.last + 1)
            n_rows = int(rows.sum())
            # something (dust, a cable) in front of the mirror: short, scattered returns
            ranges[rows, cols] = rng.uniform(0.08, 1.5, size=(n_rows, mirror.last - mirror.first + 1))

    T = se3_from_rotation_translation(R, states.position)
    truth = Trajectory(t_imu, T)
    meta = {"world": world.name, "seed": seed, "simulated": True,
            "pedestrians": 0 if pedestrians is None else int(pedestrians.xy.shape[1]),
            "artefacts": cfg.laser_artefacts is not None,
            "levels": [level.z_floor for level in world.levels],
            "faults": {k: v for k, v in vars(faults).items()
                       if v is not None and not (k == "occluded_mirror" and faults.mirror_occluded is None)}}
    return UavLog(laser=laser, scan_times=t_scan, ranges=ranges.astype(np.float64), imu=imu, baro=baro,
                  ground_truth=truth, meta=meta)


def quat_xyzw_of(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions ``[x, y, z, w]`` of SE(3) matrices (helper for writers)."""
    return quaternion_xyzw_from_matrix(T[..., :3, :3])
