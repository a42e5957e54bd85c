"""**[SIMULATED]** a rover with a spinning 32-beam LiDAR driving over rough terrain (exact truth).

The terrain is :class:`posekit.mapping.terrain_sim.SimulatedTerrain` at a larger scale (hills
for slopes, rocks, roughness).  The rover follows a smooth closed path at constant speed; its
height and attitude follow the rock-free ground under it (roll and pitch from the terrain's
gradient), with the sensor ``sensor_height`` above it.  The LiDAR spins once per ``period``:
the ray at azimuth ``a`` leaves at ``stamp + (a / 2π − ½) · period`` from the pose the sensor
has *at that instant*, so a moving rover's scans are skewed exactly as a real sensor's are, and
every point carries its time relative to the scan's stamp (the middle of the sweep, KISS-ICP's
convention).  Returns are the first crossing of the surface (ray marching, then bisection) with
Gaussian range noise; rays that hit nothing within ``max_range`` are absent.

Each run also carries the rover's gyro-corrected wheel odometry with slip
(:mod:`posekit.sim.rover_odometry`, ``RoverRun.odometry``), sampled at its own rate from its own
random stream, so the scans of a seed do not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from posekit.errors import ConfigError, DependencyError
from posekit.geometry.se3 import se3_from_rotation_translation
from posekit.mapping.terrain_sim import SimulatedTerrain, TerrainConfig
from posekit.sim.rover_odometry import RoverOdometry, RoverOdometryConfig, simulate_rover_odometry
from posekit.util.progress import Progress, report

__all__ = ["RoverLidarConfig", "RoverRun", "SpinningLidarConfig", "cast_rays", "rover_pose", "rover_terrain",
           "simulate_rover_run", "simulate_scan"]


@dataclass(frozen=True)
class SpinningLidarConfig:
    """A spinning multi-beam LiDAR (defaults: a Velodyne HDL-32E-like sensor at 10 Hz).

    Attributes
    ----------
    channels, elevation_deg
        Beams, spread evenly between the lowest and highest elevation (deg).
    azimuth_steps
        Rays per beam and revolution.
    period
        Time of one revolution (s).
    max_range, range_noise
        No return beyond this (m); standard deviation of the range noise (m).
    march_step, bisection_steps
        Ray marching step (m) and bisection steps after it.
    """

    channels: int = 32
    elevation_deg: tuple[float, float] = (-30.67, 10.67)
    azimuth_steps: int = 900
    period: float = 0.1
    max_range: float = 40.0
    range_noise: float = 0.01
    march_step: float = 0.1
    bisection_steps: int = 18

    def __post_init__(self) -> None:
        if self.channels < 1 or self.azimuth_steps < 1 or not self.period > 0 or not self.max_range > 0:
            raise ConfigError("channels, azimuth_steps, period and max_range must be positive")


@dataclass(frozen=True)
class RoverLidarConfig:
    """The simulated run.

    Attributes
    ----------
    terrain
        Terrain settings (a 90 m square with 1.2 m hills, 20 m wavelength, 150 rocks).
    lidar
        :class:`SpinningLidarConfig`.
    speed
        Rover speed (m/s).
    path_radius, path_wobble
        The path is a closed curve of mean radius ``path_radius`` (m), its radius varying by
        ``path_wobble`` (fraction) three times per lap.
    scans
        Scans to simulate (one per LiDAR period).
    sensor_height
        Sensor above the ground under the rover (m).
    footprint
        Side of the square the chassis rests on (m): its attitude is the plane fitted to the ground
        there.
    odometry
        The wheel odometry, gyro and accelerometer (:class:`RoverOdometryConfig`).
    """

    terrain: TerrainConfig = field(default_factory=lambda: TerrainConfig(
        size=90.0, raster=0.1, undulation=1.2, wavelength=20.0, roughness=0.04, rocks=150,
        rock_radius=(0.3, 1.2), rock_height=(0.2, 0.8), rock_margin=4.0))
    lidar: SpinningLidarConfig = field(default_factory=SpinningLidarConfig)
    speed: float = 2.0
    path_radius: float = 22.0
    path_wobble: float = 0.2
    scans: int = 300
    sensor_height: float = 1.0
    footprint: float = 2.0
    odometry: RoverOdometryConfig = field(default_factory=RoverOdometryConfig)


@dataclass(frozen=True, kw_only=True)
class RoverRun:
    """A simulated run.

    Attributes
    ----------
    times
        ``(S,)`` scan stamps (s, the middle of each sweep).
    T_world_sensor
        ``(S, 4, 4)`` true sensor pose at each stamp.
    scans, point_times
        Per scan: ``(N_k, 3)`` returns in the sensor frame *at each ray's time* (m), and ``(N_k,)``
        those times relative to the stamp (s).
    terrain
        The terrain (its ``height`` is the exact surface).
    odometry
        The gyro-corrected wheel odometry with slip over the run (from half a period before the
        first stamp to half a period after the last), or ``None``.
    """

    times: np.ndarray
    T_world_sensor: np.ndarray
    scans: list[np.ndarray]
    point_times: list[np.ndarray]
    terrain: SimulatedTerrain
    odometry: RoverOdometry | None = None


def rover_terrain(config: RoverLidarConfig, seed: int) -> SimulatedTerrain:
    """The terrain of a run (reproducible from ``seed``)."""
    return SimulatedTerrain(config.terrain, np.random.default_rng(seed))


def _path_xy(s: np.ndarray, config: RoverLidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Path point and unit tangent at arc parameter ``s`` (rad around the loop)."""
    r = config.path_radius * (1.0 + config.path_wobble * np.sin(3.0 * s))
    dr = config.path_radius * config.path_wobble * 3.0 * np.cos(3.0 * s)
    xy = np.stack([r * np.cos(s), r * np.sin(s)], axis=-1)
    tangent = np.stack([dr * np.cos(s) - r * np.sin(s), dr * np.sin(s) + r * np.cos(s)], axis=-1)
    return xy, tangent / np.linalg.norm(tangent, axis=-1, keepdims=True)


def _arc_parameter(t: np.ndarray, config: RoverLidarConfig) -> np.ndarray:
    """Loop parameter reached after ``t`` seconds at constant speed (numeric arc length)."""
    grid = np.linspace(0.0, 2 * np.pi, 20001)
    xy, _ = _path_xy(grid, config)
    length = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))))
    lap = length[-1]
    d = np.asarray(t, dtype=np.float64) * config.speed
    laps, rest = np.divmod(d, lap)
    return laps * 2 * np.pi + np.interp(rest, length, grid)


def rover_pose(t: np.ndarray, terrain: SimulatedTerrain, config: RoverLidarConfig) -> np.ndarray:
    """``(..., 4, 4)`` true sensor poses at times ``t`` (s): on the ground, heading along the path."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    xy, tangent = _path_xy(_arc_parameter(t, config), config)
    x, y = xy[:, 0], xy[:, 1]
    # the chassis rests on a plane fitted to the rock-free ground over its footprint (a 5 x 5
    # grid over footprint x footprint m), so its attitude follows the slopes, not the roughness
    g = np.linspace(-config.footprint / 2, config.footprint / 2, 5)
    u, v = [a.ravel() for a in np.meshgrid(g, g)]
    zs = terrain.height(x[:, None] + u[None, :], y[:, None] + v[None, :], rocks=False)  # (T, 25)
    A = np.column_stack([u, v, np.ones_like(u)])
    coef = np.linalg.lstsq(A, zs.T, rcond=None)[0]  # (3, T): slope x, slope y, height at the centre
    gx, gy, z = coef[0], coef[1], coef[2]
    up = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    fwd = np.concatenate([tangent, np.zeros((len(t), 1))], axis=-1)
    fwd -= np.sum(fwd * up, axis=-1, keepdims=True) * up
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    left = np.cross(up, fwd)
    R = np.stack([fwd, left, up], axis=-1)
    origin = np.stack([x, y, z], axis=-1) + config.sensor_height * up
    return se3_from_rotation_translation(R, origin)


try:  # numba is a core dependency; a broken install falls back to the numpy reference
    from posekit.sim._rover_raycast_kernels import cast_rays_kernel as _KERNEL
except ImportError:  # pragma: no cover - numba missing or broken
    _KERNEL = None  # type: ignore[assignment]

_SAFE = 0.3  # step fraction of the height above the surface (a steeper obstacle may be stepped over)


def cast_rays(terrain: SimulatedTerrain, o: np.ndarray, d: np.ndarray, lidar: SpinningLidarConfig,
              engine: str = "auto") -> np.ndarray:
    """``(N,)`` noise-free range of the first surface crossing of each ray ``o + r d`` (NaN: none).

    ``engine``: ``numpy`` (the reference), ``numba`` (the compiled kernel) or ``auto``.
    """
    if engine == "numba" and _KERNEL is None:
        raise DependencyError("numba", "fast", "the compiled ray caster")
    if engine != "numpy" and _KERNEL is not None:
        return _KERNEL(np.ascontiguousarray(o), np.ascontiguousarray(d), terrain.raster, float(terrain.x0),
                       float(terrain.step), terrain.config.size / 2, lidar.max_range, lidar.march_step, _SAFE,
                       lidar.bisection_steps)
    return _cast_numpy(terrain, o, d, lidar)


def _cast_numpy(terrain: SimulatedTerrain, o: np.ndarray, d: np.ndarray, lidar: SpinningLidarConfig) -> np.ndarray:
    """The numpy reference of :func:`cast_rays`."""
    n = d.shape[0]
    hit_t = np.full(n, np.nan)
    active = np.arange(n)
    t = np.zeros(n)
    prev = np.zeros(n)
    gap = np.full(n, lidar.march_step)
    top = float(terrain.raster.max())
    half = terrain.config.size / 2
    while active.size:
        prev[active] = t[active]
        # step by the march step, or by a fraction of the height above the surface when that is larger
        t[active] = np.minimum(t[active] + np.maximum(lidar.march_step, _SAFE * gap[active]), lidar.max_range)
        p = o[active] + t[active, None] * d[active]
        h = terrain.height(p[:, 0], p[:, 1])
        below = p[:, 2] <= h
        hit_t[active[below]] = t[active[below]]
        gap[active] = p[:, 2] - h
        gone = (t[active] >= lidar.max_range) | (np.abs(p[:, 0]) > half) | (np.abs(p[:, 1]) > half) \
            | ((p[:, 2] > top) & (d[active, 2] >= 0))
        active = active[~below & ~gone]
    found = np.flatnonzero(np.isfinite(hit_t))
    lo = prev[found]
    hi = hit_t[found]
    oo, dd = o[found], d[found]
    for _ in range(lidar.bisection_steps):
        mid = 0.5 * (lo + hi)
        p = oo + mid[:, None] * dd
        below = p[:, 2] <= terrain.height(p[:, 0], p[:, 1])
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    out = np.full(n, np.nan)
    out[found] = 0.5 * (lo + hi)
    return out


def simulate_scan(terrain: SimulatedTerrain, stamp: float, config: RoverLidarConfig,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One sweep centred on ``stamp`` (s): ``(N, 3)`` sensor-frame points at their ray times, and
    ``(N,)`` those times relative to ``stamp`` (s)."""
    lidar = config.lidar
    frac = np.arange(lidar.azimuth_steps) / lidar.azimuth_steps
    rel_t = (frac - 0.5) * lidar.period
    poses = rover_pose(stamp + rel_t, terrain, config)  # (A, 4, 4)
    el = np.deg2rad(np.linspace(lidar.elevation_deg[0], lidar.elevation_deg[1], lidar.channels))
    az = 2 * np.pi * frac
    A, E = np.meshgrid(az, el, indexing="ij")  # (A, C): ray (azimuth a, channel c)
    d_sensor = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    ray_az = np.repeat(np.arange(lidar.azimuth_steps), lidar.channels)
    R = poses[ray_az, :3, :3]
    d_world = np.einsum("nij,nj->ni", R, d_sensor)
    o_world = poses[ray_az, :3, 3]
    ranges = cast_rays(terrain, o_world, d_world, lidar)
    found = np.flatnonzero(np.isfinite(ranges))
    r = ranges[found] + rng.normal(0.0, lidar.range_noise, found.size)
    return d_sensor[found] * r[:, None], rel_t[ray_az[found]]


def simulate_rover_run(config: RoverLidarConfig | None = None, seed: int = 0,
                       progress: Progress | None = None) -> RoverRun:
    """Simulate ``config.scans`` sweeps of a rover run (terrain and noise from ``seed``), reporting
    each sweep to ``progress``."""
    cfg = config or RoverLidarConfig()
    terrain = rover_terrain(cfg, seed)
    rng = np.random.default_rng(seed + 1000)
    times = (np.arange(cfg.scans) + 0.5) * cfg.lidar.period
    scans, point_times = [], []
    for stamp in times:
        pts, rel = simulate_scan(terrain, float(stamp), cfg, rng)
        scans.append(pts)
        point_times.append(rel)
        report(progress, len(scans), cfg.scans)
    rate = cfg.odometry.rate
    odo_times = np.arange(int(np.ceil(cfg.scans * cfg.lidar.period * rate - 1e-9)) + 1) / rate
    odometry = simulate_rover_odometry(odo_times, rover_pose(odo_times, terrain, cfg), cfg.sensor_height,
                                       cfg.odometry, np.random.default_rng(seed + 2000))
    return RoverRun(times=times, T_world_sensor=rover_pose(times, terrain, cfg), scans=scans,
                    point_times=point_times, terrain=terrain, odometry=odometry)
