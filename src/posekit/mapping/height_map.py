"""Height map with per-cell ground level estimation (the rover design, §4.4, Algorithm 2).

Every 3D point that falls into a cell contributes its height ``z`` and a weight
``w(d) = (1 + d / 8)^-0.5`` of its distance ``d`` to the scan origin (near points are more
trustworthy; Fig. 4).  Per cell, with the points sorted by ``z`` upward (Algorithm 2)::

    for i = 1..n:
        if i > n/2 and z_i - z_hat > k: break      # above the lower half, a jump ends the ground
        sum_z += w_i z_i;  sum_w += w_i;  z_hat = sum_z / sum_w

The lower half of the points always counts; above it, the first point more than ``k`` above
the running estimate and everything above it are taken as non-ground (spurious returns,
overhanging parts, misregistered scans).  The sum of the ground weights is the cell's
confidence (Fig. 5).  Cells are classified for planning from the ground surface: drivable,
steep slope, obstacle (a slope or a step between neighbours too large to drive), uncertain
(too little confidence) and unknown (no point).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt

from posekit.errors import ConfigError, DataError
from posekit.geometry.se3 import transform_points
from posekit.mapping.map_io import encode_png
from posekit.util.atomic import atomic_write_bytes

__all__ = [
    "CLASS_NAMES",
    "DRIVABLE",
    "OBSTACLE",
    "STEEP",
    "UNCERTAIN",
    "UNKNOWN",
    "HeightMap",
    "HeightMapConfig",
    "HeightMapEstimate",
    "distance_weight",
    "ground_levels",
]

UNKNOWN, DRIVABLE, STEEP, OBSTACLE, UNCERTAIN = 0, 1, 2, 3, 4
CLASS_NAMES = {UNKNOWN: "unknown", DRIVABLE: "drivable", STEEP: "steep", OBSTACLE: "obstacle",
               UNCERTAIN: "uncertain"}


@dataclass(frozen=True)
class HeightMapConfig:
    """Settings of the height map.

    Attributes
    ----------
    resolution
        Cell side (m).
    ground_threshold
        ``k`` of Algorithm 2 (m): a point above the lower half more than this above the running
        ground estimate ends the ground.
    weight_distance
        Distance scale of ``w(d) = (1 + d / weight_distance)^-0.5`` (m; 8 in the design).
    min_confidence
        Cells whose ground weight sum is below this are ``UNCERTAIN``.
    max_drivable_slope
        Steeper cells (rad) are ``STEEP``.
    max_slope
        Steeper cells (rad) are ``OBSTACLE``.
    max_step
        A height step to any known 8-neighbour larger than this (m) makes the cell an ``OBSTACLE``.
    """

    resolution: float = 0.1
    ground_threshold: float = 0.1
    weight_distance: float = 8.0
    min_confidence: float = 3.0
    max_drivable_slope: float = float(np.deg2rad(15.0))
    max_slope: float = float(np.deg2rad(35.0))
    max_step: float = 0.15

    def __post_init__(self) -> None:
        if not (self.resolution > 0 and self.ground_threshold > 0 and self.weight_distance > 0):
            raise ConfigError("resolution, ground_threshold and weight_distance must be > 0, got "
                              f"{self.resolution}, {self.ground_threshold}, {self.weight_distance}")
        if not self.max_drivable_slope <= self.max_slope:
            raise ConfigError("need max_drivable_slope <= max_slope")


def distance_weight(distance: np.ndarray, scale: float = HeightMapConfig.weight_distance) -> np.ndarray:
    """``w(d) = (1 + d / scale)^-0.5`` (Fig. 4 of the rover design)."""
    return (1.0 + np.asarray(distance, dtype=np.float64) / scale) ** -0.5


def ground_levels(cell: np.ndarray, z: np.ndarray, w: np.ndarray, k: float) -> tuple[np.ndarray, ...]:
    """Algorithm 2 for many cells at once.

    Parameters
    ----------
    cell
        ``(N,)`` int64 cell id of every point.
    z, w
        ``(N,)`` heights (m) and weights.
    k
        Ground association threshold (m).

    Returns
    -------
    cells, ground, confidence, count, ground_count, top
        Per distinct cell (ascending id): the id, the estimated ground level ``z_hat`` (m), the
        sum of the ground points' weights, the number of points, the number of ground points and
        the highest point (m).
    """
    order = np.lexsort((z, cell))
    c, zz, ww = cell[order], z[order], w[order]
    n_pts = c.shape[0]
    if n_pts == 0:
        empty = np.zeros(0)
        return np.zeros(0, dtype=np.int64), empty, empty, np.zeros(0, np.int64), np.zeros(0, np.int64), empty
    starts = np.flatnonzero(np.concatenate(([True], c[1:] != c[:-1])))
    counts = cast(npt.NDArray[np.intp], np.diff(np.append(starts, n_pts)))
    group = np.repeat(np.arange(starts.shape[0]), counts)
    rank = np.arange(n_pts) - starts[group] + 1  # 1-based i of Algorithm 2
    cw = np.cumsum(ww)
    cwz = np.cumsum(ww * zz)
    base_w = np.concatenate(([0.0], cw))[starts][group]
    base_wz = np.concatenate(([0.0], cwz))[starts][group]
    # running estimate before point i: prefix through i - 1 (undefined for i = 1, never tested)
    prev_w = np.concatenate(([0.0], cw[:-1])) - base_w
    prev_wz = np.concatenate(([0.0], cwz[:-1])) - base_wz
    with np.errstate(invalid="ignore", divide="ignore"):
        prev_est = prev_wz / prev_w
    n_of = counts[group]
    stop = (rank > 1) & (2 * rank > n_of) & (zz - prev_est > k)
    cut = np.minimum.reduceat(np.where(stop, rank, n_of + 1), starts)  # first breaking rank
    last = starts + cut - 2  # index of the last ground point
    sum_w = cw[last] - base_w[starts]
    sum_wz = cwz[last] - base_wz[starts]
    top = zz[starts + counts - 1]
    return c[starts], sum_wz / sum_w, sum_w, counts, cut - 1, top


@dataclass(frozen=True, kw_only=True)
class HeightMapEstimate:
    """The height map on a regular grid (row 0 = smallest y, like the occupancy grid).

    Attributes
    ----------
    origin_xy
        World ``(x, y)`` of the lower-left corner of cell ``[0, 0]`` (m).
    resolution
        Cell side (m).
    ground
        ``(ny, nx)`` ground level (m), NaN where no point fell.
    confidence
        ``(ny, nx)`` sum of the ground points' weights (0 where unknown).
    count, ground_count
        ``(ny, nx)`` number of points and of ground points.
    top
        ``(ny, nx)`` highest point (m), NaN where unknown.
    slope
        ``(ny, nx)`` ground slope (rad), NaN where it cannot be computed.
    step
        ``(ny, nx)`` largest height difference to a known 8-neighbour (m).
    classes
        ``(ny, nx)`` uint8 class codes (``UNKNOWN``, ``DRIVABLE``, ``STEEP``, ``OBSTACLE``, ``UNCERTAIN``).
    """

    origin_xy: np.ndarray
    resolution: float
    ground: np.ndarray
    confidence: np.ndarray
    count: np.ndarray
    ground_count: np.ndarray
    top: np.ndarray
    slope: np.ndarray
    step: np.ndarray
    classes: np.ndarray

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ny, nx)`` world x and y of the cell centres (m)."""
        ny, nx = self.ground.shape
        xs = self.origin_xy[0] + (np.arange(nx) + 0.5) * self.resolution
        ys = self.origin_xy[1] + (np.arange(ny) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    def class_fractions(self) -> dict[str, float]:
        """Fraction of the known (non-``UNKNOWN``) cells in each class."""
        known = self.classes != UNKNOWN
        total = max(int(known.sum()), 1)
        return {CLASS_NAMES[c]: float(np.sum(self.classes == c) / total)
                for c in (DRIVABLE, STEEP, OBSTACLE, UNCERTAIN)}


def _slope_and_step(z: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """Slope from central (or one-sided) differences of known neighbours, and the largest step."""
    ny, nx = z.shape
    pad = np.pad(z, 1, constant_values=np.nan)

    def shifted(dy: int, dx: int) -> np.ndarray:
        return pad[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]

    def derivative(plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
        central = (plus - minus) / (2 * res)
        forward = (plus - z) / res
        backward = (z - minus) / res
        return np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward))

    gx = derivative(shifted(0, 1), shifted(0, -1))
    gy = derivative(shifted(1, 0), shifted(-1, 0))
    slope = np.arctan(np.hypot(gx, gy))
    steps = [np.abs(shifted(dy, dx) - z) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    with np.errstate(invalid="ignore"):
        stack = np.stack(steps)
        step = np.where(np.all(np.isnan(stack), axis=0), 0.0, np.nanmax(np.where(np.isnan(stack), -np.inf, stack), axis=0))
    return slope, np.where(np.isfinite(z), step, np.nan)


class HeightMap:
    """Accumulates 3D points with their scan origins; :meth:`estimate` runs Algorithm 2 per cell.

    Parameters
    ----------
    config
        :class:`HeightMapConfig`.
    """

    def __init__(self, config: HeightMapConfig | None = None) -> None:
        self.config = config or HeightMapConfig()
        self._cells: list[np.ndarray] = []  # (N, 2) int64 (ix, iy) on the global lattice
        self._z: list[np.ndarray] = []
        self._w: list[np.ndarray] = []
        self.scans = 0

    @property
    def point_count(self) -> int:
        return int(sum(z.shape[0] for z in self._z))

    def add_points(self, points_world: np.ndarray, origin_world: np.ndarray) -> None:
        """Add ``(N, 3)`` world points measured from the scan origin ``(3,)`` (both in m)."""
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise DataError(f"points must have shape (N, 3), got {pts.shape}")
        origin = np.asarray(origin_world, dtype=np.float64).reshape(3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        d = np.linalg.norm(pts - origin, axis=1)
        self._cells.append(np.floor(pts[:, :2] / self.config.resolution).astype(np.int64))
        self._z.append(pts[:, 2].copy())
        self._w.append(distance_weight(d, self.config.weight_distance))
        self.scans += 1

    def add_scan(self, points_sensor: np.ndarray, T_world_sensor: np.ndarray) -> None:
        """Add a scan given in the sensor frame with its ``(4, 4)`` pose ``T_world_sensor``."""
        T = np.asarray(T_world_sensor, dtype=np.float64)
        if T.shape != (4, 4):
            raise DataError(f"T_world_sensor must be (4, 4), got {T.shape}")
        self.add_points(transform_points(T, np.asarray(points_sensor, dtype=np.float64)), T[:3, 3])

    def estimate(self) -> HeightMapEstimate:
        """Ground level, confidence and classes of every cell.

        Raises
        ------
        DataError
            No point was added.
        """
        cfg = self.config
        if self.point_count == 0:
            raise DataError("the height map has no points: add scans before estimating")
        cells = np.concatenate(self._cells)
        lo = cells.min(axis=0)
        hi = cells.max(axis=0)
        nx, ny = (hi - lo + 1).astype(int)
        flat = (cells[:, 1] - lo[1]) * nx + (cells[:, 0] - lo[0])
        ids, ground, conf, count, gcount, top = ground_levels(
            flat, np.concatenate(self._z), np.concatenate(self._w), cfg.ground_threshold)
        shape = (int(ny), int(nx))

        def full(values: np.ndarray, fill: float, dtype: type = np.float64) -> np.ndarray:
            out: np.ndarray = np.full(shape[0] * shape[1], fill, dtype=dtype)
            out[ids] = values
            return out.reshape(shape)

        g = full(ground, np.nan)
        slope, step = _slope_and_step(g, cfg.resolution)
        conf_grid = full(conf, 0.0)
        classes = np.full(shape, UNKNOWN, dtype=np.uint8)
        known = np.isfinite(g)
        classes[known] = DRIVABLE
        steep = known & (slope > cfg.max_drivable_slope)
        classes[steep] = STEEP
        obstacle = known & ((slope > cfg.max_slope) | (step > cfg.max_step))
        classes[obstacle] = OBSTACLE
        classes[known & (conf_grid < cfg.min_confidence)] = UNCERTAIN
        return HeightMapEstimate(
            origin_xy=lo.astype(np.float64) * cfg.resolution, resolution=cfg.resolution, ground=g,
            confidence=conf_grid, count=full(count, 0, np.int64), ground_count=full(gcount, 0, np.int64),
            top=full(top, np.nan), slope=slope, step=step, classes=classes)


def height_map_image(estimate: HeightMapEstimate, *, max_confidence: float | None = None,
                     max_slope: float = HeightMapConfig.max_slope,
                     min_confidence: float = HeightMapConfig.min_confidence) -> np.ndarray:
    """``(ny, nx, 3)`` uint8 RGB picture, north up, in the colours of the design's Fig. 5.

    Drivable and steep cells run from green (flat) to orange (at the obstacle slope ``max_slope``,
    rad), with brightness growing with confidence (full at ``max_confidence``; default: the 95th
    percentile); obstacles are red, uncertain cells cyan (confidence near ``min_confidence``) to
    purple (hardly any), unknown cells black.
    """
    cls = estimate.classes
    conf = estimate.confidence
    cmax = max_confidence if max_confidence is not None else float(np.nanpercentile(conf[conf > 0], 95)) \
        if np.any(conf > 0) else 1.0
    bright = 0.45 + 0.55 * np.clip(conf / max(cmax, 1e-12), 0.0, 1.0)
    slope = np.nan_to_num(estimate.slope, nan=0.0)
    s = np.clip(slope / max_slope, 0.0, 1.0)
    green = np.array([40, 200, 60], dtype=np.float64)
    orange = np.array([255, 150, 0], dtype=np.float64)
    rgb = (1 - s)[..., None] * green + s[..., None] * orange
    rgb *= bright[..., None]
    rgb[cls == OBSTACLE] = (220, 20, 20)
    u = cls == UNCERTAIN
    frac = np.clip(conf / min_confidence, 0, 1)[..., None]
    rgb[u] = ((1 - frac) * np.array([150, 60, 200]) + frac * np.array([0, 200, 220]))[u]
    rgb[cls == UNKNOWN] = 0
    return np.ascontiguousarray(np.round(rgb).astype(np.uint8)[::-1])


def write_height_map_png(estimate: HeightMapEstimate, path, **options: object) -> None:
    """Write :func:`height_map_image` as PNG (atomically)."""
    atomic_write_bytes(path, encode_png(height_map_image(estimate, **options)))  # type: ignore[arg-type]


__all__ += ["height_map_image", "write_height_map_png"]
