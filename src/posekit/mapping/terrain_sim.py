"""**[SIMULATED]** rough terrain with known ground, scanned by a simulated 3D LiDAR.

The terrain is a height raster (default 2 cm) of smooth undulations plus rocks (spherical
caps); its bilinear interpolation *is* the true surface, so the truth of any cell is exact.
The LiDAR casts rays from a pose (channels x azimuth steps) and returns the first crossing of
the surface (marching, then bisection), with Gaussian range noise.  A fraction of returns can
be replaced by *spurious* points: returns from somewhere along the beam before it reaches the
surface (dust, vegetation, rain), which are therefore above the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import ConfigError

__all__ = ["LidarConfig", "LidarScan3D", "SimulatedTerrain", "TerrainConfig", "simulate_lidar_scan"]


@dataclass(frozen=True)
class TerrainConfig:
    """Terrain generation settings (m).

    Attributes
    ----------
    size
        Side of the square terrain (m).
    raster
        Cell of the height raster (m).
    undulation, wavelength, undulation_waves, wavelength_jitter
        The undulations: ``undulation_waves`` plane waves of amplitude ``undulation / undulation_waves``
        (m) in random directions, wavelength ``wavelength`` (m) divided by a uniform factor in
        ``wavelength_jitter``.
    roughness, roughness_waves, roughness_wavelength
        Small-scale roughness: ``roughness_waves`` waves of amplitude ``roughness / roughness_waves``
        (m), random wave vectors of scale ``2π / roughness_wavelength``.
    rocks, rock_radius, rock_height, rock_margin
        Number of rocks (spherical caps), their base radius and height ranges (m), and the margin
        (m) between the terrain's border and any rock centre.
    """

    size: float = 30.0
    raster: float = 0.02
    undulation: float = 0.4
    wavelength: float = 9.0
    undulation_waves: int = 4
    wavelength_jitter: tuple[float, float] = (0.6, 1.4)
    roughness: float = 0.03
    roughness_waves: int = 6
    roughness_wavelength: float = 1.0
    rocks: int = 25
    rock_radius: tuple[float, float] = (0.2, 0.8)
    rock_height: tuple[float, float] = (0.1, 0.5)
    rock_margin: float = 2.0


class SimulatedTerrain:
    """A square terrain ``[-size/2, size/2]^2`` with an exact bilinear height surface.

    Parameters
    ----------
    config
        :class:`TerrainConfig`.
    rng
        Random generator (``default_rng(0)`` if ``None``).
    """

    def __init__(self, config: TerrainConfig | None = None, rng: np.random.Generator | None = None) -> None:
        cfg = config or TerrainConfig()
        rng = rng if rng is not None else np.random.default_rng(0)
        self.config = cfg
        n = round(cfg.size / cfg.raster) + 1
        self.x0 = -cfg.size / 2
        self.step = cfg.raster
        xs = self.x0 + np.arange(n) * cfg.raster
        X, Y = np.meshgrid(xs, xs)
        z = np.zeros_like(X)
        for _ in range(cfg.undulation_waves):
            kx, ky = rng.normal(size=2)
            k = 2 * np.pi / cfg.wavelength * np.array([kx, ky]) / np.hypot(kx, ky) * rng.uniform(*cfg.wavelength_jitter)
            z += cfg.undulation / cfg.undulation_waves * np.sin(k[0] * X + k[1] * Y + rng.uniform(0, 2 * np.pi))
        for _ in range(cfg.roughness_waves):  # small-scale roughness
            k = rng.normal(size=2) * 2 * np.pi / cfg.roughness_wavelength
            z += cfg.roughness / cfg.roughness_waves * np.sin(k[0] * X + k[1] * Y + rng.uniform(0, 2 * np.pi))
        self.rock_centers = rng.uniform(-cfg.size / 2 + cfg.rock_margin, cfg.size / 2 - cfg.rock_margin,
                                        size=(cfg.rocks, 2))
        self.rock_radii = rng.uniform(*cfg.rock_radius, size=cfg.rocks)
        self.rock_heights = np.minimum(rng.uniform(*cfg.rock_height, size=cfg.rocks), self.rock_radii)
        ground = z.copy()
        for (cx, cy), r, h in zip(self.rock_centers, self.rock_radii, self.rock_heights):
            R = (r * r + h * h) / (2 * h)  # sphere radius of a cap with base radius r and height h
            d2 = (X - cx) ** 2 + (Y - cy) ** 2
            cap = np.sqrt(np.maximum(R * R - d2, 0.0)) - (R - h)
            z = np.where(d2 < r * r, np.maximum(z, ground + cap), z)
        self.ground_raster = ground  # the terrain without rocks
        self.raster = z

    def height(self, x: np.ndarray, y: np.ndarray, *, rocks: bool = True) -> np.ndarray:
        """True surface height at world ``(x, y)`` (bilinear in the raster; clamped at the border)."""
        r = self.raster if rocks else self.ground_raster
        n = r.shape[0]
        fx = np.clip((np.asarray(x) - self.x0) / self.step, 0, n - 1 - 1e-9)
        fy = np.clip((np.asarray(y) - self.x0) / self.step, 0, n - 1 - 1e-9)
        ix, iy = fx.astype(np.int64), fy.astype(np.int64)
        ax, ay = fx - ix, fy - iy
        z00, z10 = r[iy, ix], r[iy, ix + 1]
        z01, z11 = r[iy + 1, ix], r[iy + 1, ix + 1]
        return (1 - ay) * ((1 - ax) * z00 + ax * z10) + ay * ((1 - ax) * z01 + ax * z11)

    def cell_truth(self, origin_xy: np.ndarray, resolution: float, shape: tuple[int, int], *,
                   samples: int = 5, rocks: bool = True) -> np.ndarray:
        """``(ny, nx)`` mean true height over each cell of a grid (``samples^2`` points per cell)."""
        ny, nx = shape
        off = (np.arange(samples) + 0.5) / samples
        xs = origin_xy[0] + (np.arange(nx)[:, None] + off[None, :]).ravel() * resolution
        ys = origin_xy[1] + (np.arange(ny)[:, None] + off[None, :]).ravel() * resolution
        X, Y = np.meshgrid(xs, ys)
        h = self.height(X, Y, rocks=rocks)
        return h.reshape(ny, samples, nx, samples).mean(axis=(1, 3))


@dataclass(frozen=True)
class LidarConfig:
    """A spinning multi-beam LiDAR.

    Attributes
    ----------
    channels
        Number of elevation channels, spread evenly over ``elevation_deg``.
    elevation_deg
        Lowest and highest channel elevation (deg, negative = down).
    azimuth_steps
        Rays per revolution.
    max_range
        No return beyond this (m).
    range_noise
        Standard deviation of the range noise (m).
    march_step
        Ray-marching step before bisection (m).
    bisection_steps
        Bisection steps after the march (30 halve ``march_step`` to about 5e-11 m).
    spurious_range
        A spurious return lies at a uniform fraction in this range of its beam's true range.
    """

    channels: int = 32
    elevation_deg: tuple[float, float] = (-30.0, 0.0)
    azimuth_steps: int = 720
    max_range: float = 25.0
    range_noise: float = 0.01
    march_step: float = 0.05
    bisection_steps: int = 30
    spurious_range: tuple[float, float] = (0.2, 0.95)

    def __post_init__(self) -> None:
        if self.channels < 1 or self.azimuth_steps < 1:
            raise ConfigError("channels and azimuth_steps must be >= 1")


@dataclass(frozen=True, kw_only=True)
class LidarScan3D:
    """One simulated scan in the world frame.

    Attributes
    ----------
    points_world
        ``(N, 3)`` returns (m).
    origin_world
        ``(3,)`` the sensor position (m).
    spurious
        ``(N,)`` bool, True for spurious returns.
    """

    points_world: np.ndarray
    origin_world: np.ndarray
    spurious: np.ndarray


def simulate_lidar_scan(terrain: SimulatedTerrain, origin_world: np.ndarray, *, yaw: float = 0.0,
                        config: LidarConfig | None = None, spurious_fraction: float = 0.0,
                        rng: np.random.Generator | None = None) -> LidarScan3D:
    """Scan ``terrain`` from ``origin_world`` ``(3,)`` (level sensor, heading ``yaw`` rad).

    ``spurious_fraction`` of the returns are moved to a uniform fraction in ``config.spurious_range``
    (``[0.2, 0.95]`` by default) of their range along the beam (they stay above the surface).
    """
    cfg = config or LidarConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    o = np.asarray(origin_world, dtype=np.float64).reshape(3)
    el = np.deg2rad(np.linspace(cfg.elevation_deg[0], cfg.elevation_deg[1], cfg.channels))
    az = yaw + np.linspace(0, 2 * np.pi, cfg.azimuth_steps, endpoint=False)
    E, A = np.meshgrid(el, az)
    d = np.column_stack((np.cos(E.ravel()) * np.cos(A.ravel()), np.cos(E.ravel()) * np.sin(A.ravel()),
                         np.sin(E.ravel())))
    n = d.shape[0]
    hit_t = np.full(n, np.nan)
    active = np.arange(n)
    t = 0.0
    while active.size and t < cfg.max_range:
        t = min(t + cfg.march_step, cfg.max_range)
        p = o + t * d[active]
        below = p[:, 2] <= terrain.height(p[:, 0], p[:, 1])
        hit_t[active[below]] = t
        active = active[~below]
    found = np.flatnonzero(np.isfinite(hit_t))
    lo = np.maximum(hit_t[found] - cfg.march_step, 0.0)
    hi = hit_t[found]
    dd = d[found]
    for _ in range(cfg.bisection_steps):  # bisection to ~5e-11 m
        mid = 0.5 * (lo + hi)
        p = o + mid[:, None] * dd
        below = p[:, 2] <= terrain.height(p[:, 0], p[:, 1])
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    r = 0.5 * (lo + hi) + rng.normal(0.0, cfg.range_noise, found.size)
    spurious = rng.random(found.size) < spurious_fraction
    r = np.where(spurious, r * rng.uniform(*cfg.spurious_range, found.size), r)
    return LidarScan3D(points_world=o + r[:, None] * dd, origin_world=o, spurious=spurious)
