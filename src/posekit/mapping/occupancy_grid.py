"""Log-odds occupancy grid built by vectorised ray casting of 2D laser scans.

Each beam of a scan marks the cells it crosses as *free* (a miss) and the cell of its end
point as *occupied* (a hit).  The cells of a ray are those of Bresenham's line between the
sensor cell and the end cell, generated for all beams of a batch of scans at once in numpy
(no Python loop over beams).  As in hector_mapping and Cartographer, a cell is updated at
most once per scan, and a hit wins over a miss in the same scan.  Log-odds values are clamped
to ``[log_odds_min, log_odds_max]`` after every scan; the batched code reproduces the
scan-by-scan clamped sum exactly (see :meth:`OccupancyGrid._apply_batch`).

Coordinates: the grid stores ``log_odds[iy, ix]``; cell ``(ix, iy)`` covers world
``x in [origin_x + ix*res, origin_x + (ix+1)*res)`` and likewise for ``y``, so row 0 is the
*bottom* of the map (smallest y).  Image writers flip rows (see :mod:`posekit.mapping.map_io`).
The grid grows (in whole cells, keeping the lattice) when a scan reaches outside it.

Ranges follow REP-117 (:mod:`posekit.types.scan`): finite values in ``[range_min, range_max]``
are returns, ``+inf`` is "no return", ``nan``/``-inf`` are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.types.scan import LaserScan
from posekit.util.progress import Progress, report

__all__ = [
    "OccupancyGrid",
    "OccupancyGridConfig",
    "bresenham_cells",
    "log_odds_from_probability",
    "probability_from_log_odds",
    "render_occupancy_grid",
]


def log_odds_from_probability(p: float | np.ndarray) -> float | np.ndarray:
    """``log(p / (1 - p))``."""
    return np.log(p) - np.log1p(-np.asarray(p)) if isinstance(p, np.ndarray) else math.log(p / (1.0 - p))


def probability_from_log_odds(log_odds: np.ndarray) -> np.ndarray:
    """``1 - 1 / (1 + exp(l))``, elementwise (float64)."""
    return 1.0 / (1.0 + np.exp(-np.asarray(log_odds, dtype=np.float64)))


@dataclass(frozen=True)
class OccupancyGridConfig:
    """Settings of an occupancy grid.

    Attributes
    ----------
    resolution
        Cell side (m).
    prob_hit, prob_miss
        Inverse sensor model: occupancy probability given to the end cell of a return and to
        the cells a beam crosses (log-odds increments ``log(p/(1-p))``).
    log_odds_min, log_odds_max
        Clamping bounds of the log-odds value of a cell.
    usable_range
        Returns farther than this (m) are cut: the beam clears cells up to this distance and
        marks no hit (GMapping's ``maxUrange``).
    no_return_ray_length
        Length (m) of free space cleared along a "no return" (``+inf``) beam; 0 clears nothing.
    grow_margin
        Extra border (m) added on each side when the grid grows.
    scans_per_batch
        Scans ray-cast together in one vectorised batch (speed only; results are identical).
        1 (one scan per pass) measured fastest on intel.clf: 3,068 vs 2,736 scans/s at 32.
    max_cells
        Growing the grid beyond this many cells raises :class:`~posekit.errors.DataError` (poses or
        ranges gone wrong; 400 M cells hold 1.6 GB of float32 log-odds).
    """

    resolution: float = 0.05
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    usable_range: float = 40.0
    no_return_ray_length: float = 0.0
    grow_margin: float = 5.0
    scans_per_batch: int = 1
    max_cells: int = 400_000_000

    def __post_init__(self) -> None:
        if not self.resolution > 0:
            raise ConfigError(f"resolution must be > 0 m, got {self.resolution}")
        if not (0.5 < self.prob_hit < 1.0):
            raise ConfigError(f"prob_hit must lie in (0.5, 1), got {self.prob_hit}")
        if not (0.0 < self.prob_miss < 0.5):
            raise ConfigError(f"prob_miss must lie in (0, 0.5), got {self.prob_miss}")
        if not self.log_odds_min < 0 < self.log_odds_max:
            raise ConfigError(f"need log_odds_min < 0 < log_odds_max, got {self.log_odds_min}, "
                              f"{self.log_odds_max}")
        if self.scans_per_batch < 1:
            raise ConfigError(f"scans_per_batch must be >= 1, got {self.scans_per_batch}")

    @property
    def hit(self) -> float:
        """Log-odds increment of a hit."""
        return float(log_odds_from_probability(self.prob_hit))

    @property
    def miss(self) -> float:
        """Log-odds increment of a miss (negative)."""
        return float(log_odds_from_probability(self.prob_miss))


_BIG = float(2**22)  # shift that makes every stepped coordinate positive, so truncation = floor
_TIE = 0.5 + 1e-9  # round half up; exact ties t*d/n = k + 1/2 sit >= 1/(2n) away from other values


def _ray_steps(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-step integer offsets of Bresenham rays (see :func:`bresenham_cells`).

    Returns ``(n, ray, off_x, off_y)``: steps per ray, the ray of every step and the step's cell
    offset from the ray's start cell plus ``_BIG`` (int64).
    """
    d = (end - start).astype(np.float64)
    n = np.abs(end - start).max(axis=1) if d.size else np.zeros(0, dtype=np.int64)
    if n.size and n.max() >= _BIG:
        raise DataError(f"a ray crosses {int(n.max())} cells (limit {int(_BIG)}): lower usable_range "
                        "or coarsen the resolution")
    total = int(n.sum())
    first = np.cumsum(n) - n
    t = (np.arange(total, dtype=np.int64) - np.repeat(first, n)).astype(np.float64)
    safe = np.maximum(n, 1).astype(np.float64)
    off_x = (t * np.repeat(d[:, 0] / safe, n) + (_TIE + _BIG)).astype(np.int64)
    off_y = (t * np.repeat(d[:, 1] / safe, n) + (_TIE + _BIG)).astype(np.int64)
    return n, np.repeat(np.arange(n.shape[0]), n), off_x, off_y


def bresenham_cells(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells of Bresenham lines from ``start`` to ``end``, end cell excluded, for many rays at once.

    Parameters
    ----------
    start, end
        ``(R, 2)`` int64 cell indices ``(ix, iy)``.

    Returns
    -------
    ray, cells
        ``(T,)`` ray index of every generated cell and ``(T, 2)`` int64 cells, ray by ray in
        order from the start cell.  A ray whose start and end cells coincide gives no cell.

    Step ``t`` of a ray with ``n = max(|dx|, |dy|)`` steps is ``start + round(t * d / n)`` (the
    integer-rounding form of Bresenham's algorithm, ties rounded up), so consecutive cells are
    8-connected and each lies within half a cell of the exact line along the minor axis.
    """
    start = np.asarray(start, dtype=np.int64).reshape(-1, 2)
    end = np.asarray(end, dtype=np.int64).reshape(-1, 2)
    _, ray, off_x, off_y = _ray_steps(start, end)
    big = int(_BIG)
    cells = np.column_stack((start[ray, 0] + off_x - big, start[ray, 1] + off_y - big))
    return ray, cells


class _BoxKey:
    """Flat grid index (grid width ``nx``) -> index inside the box of cells ``lo..hi`` (inclusive)."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, nx: int) -> None:
        self.nx = nx
        self.width = int(hi[0] - lo[0]) + 1
        self.size = self.width * (int(hi[1] - lo[1]) + 1)
        self.base = int(lo[1]) * nx + int(lo[0])

    def __call__(self, cells: np.ndarray) -> np.ndarray:
        rows = (cells - self.base) // self.nx
        return cells - self.base - rows * (self.nx - self.width)


class OccupancyGrid:
    """A growing 2D log-odds occupancy grid.

    Parameters
    ----------
    config
        :class:`OccupancyGridConfig`; defaults if ``None``.
    bounds
        Optional initial world extent ``(x_min, y_min, x_max, y_max)`` in metres.
    """

    def __init__(self, config: OccupancyGridConfig | None = None,
                 bounds: tuple[float, float, float, float] | None = None) -> None:
        self.config = config or OccupancyGridConfig()
        self.resolution = float(self.config.resolution)
        self._hit, self._miss = self.config.hit, self.config.miss
        # the lattice: cell (ix, iy) of the array is lattice cell (ix, iy) + _origin_cell, and
        # lattice cell (0, 0) starts at _anchor; growing changes only _origin_cell, so a point's
        # cell never depends on how the grid grew
        self._anchor = np.zeros(2)
        self._origin_cell = np.zeros(2, dtype=np.int64)
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        self.observed = np.zeros((0, 0), dtype=bool)
        self.scans_inserted = 0
        self._stamp = np.empty(0, dtype=np.int32)
        self._arange = np.empty(0, dtype=np.int32)
        if bounds is not None:
            x0, y0, x1, y1 = (float(b) for b in bounds)
            if not (x1 > x0 and y1 > y0):
                raise DataError(f"bounds must be (x_min, y_min, x_max, y_max) with max > min, got {bounds}")
            self._anchor = np.array([x0, y0])
            nx = math.ceil((x1 - x0) / self.resolution)
            ny = math.ceil((y1 - y0) / self.resolution)
            self.log_odds = np.zeros((ny, nx), dtype=np.float32)
            self.observed = np.zeros((ny, nx), dtype=bool)

    # ------------------------------------------------------------------ geometry
    @property
    def origin_xy(self) -> np.ndarray:
        """World ``(x, y)`` of the lower-left corner of array cell ``[0, 0]`` (m)."""
        return self._anchor + self._origin_cell * self.resolution

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` cells."""
        return self.log_odds.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World extent ``(x_min, y_min, x_max, y_max)`` (m)."""
        ny, nx = self.shape
        x0, y0 = self.origin_xy
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    def cell_of(self, points_world: np.ndarray) -> np.ndarray:
        """``(N, 2)`` int64 cells ``(ix, iy)`` holding world points ``(N, 2)`` (may be outside the grid)."""
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 2)
        return np.floor((pts - self._anchor) / self.resolution).astype(np.int64) - self._origin_cell

    def cell_center(self, cells: np.ndarray) -> np.ndarray:
        """``(N, 2)`` world centres (m) of cells ``(N, 2)`` ``(ix, iy)``."""
        c = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        return self.origin_xy + (c + 0.5) * self.resolution

    def probability(self) -> np.ndarray:
        """``(ny, nx)`` float64 occupancy probability; 0.5 where nothing was observed."""
        return probability_from_log_odds(self.log_odds)

    def copy(self) -> OccupancyGrid:
        """An independent copy."""
        other = OccupancyGrid(self.config)
        other._anchor = self._anchor.copy()
        other._origin_cell = self._origin_cell.copy()
        other.log_odds = self.log_odds.copy()
        other.observed = self.observed.copy()
        other.scans_inserted = self.scans_inserted
        return other

    def _ensure_contains(self, cell_min: np.ndarray, cell_max: np.ndarray) -> None:
        """Grow so that cells ``cell_min..cell_max`` (inclusive, current lattice) exist."""
        ny, nx = self.shape
        if nx > 0 and ny > 0 and cell_min[0] >= 0 and cell_min[1] >= 0 and cell_max[0] < nx \
                and cell_max[1] < ny:
            return
        margin = math.ceil(self.config.grow_margin / self.resolution)
        if nx == 0 or ny == 0:
            lo = cell_min - margin
            hi = cell_max + margin + 1
        else:
            lo = np.minimum(cell_min - margin * (cell_min < 0), 0)
            hi = np.maximum(cell_max + 1 + margin * (cell_max >= np.array([nx, ny])), [nx, ny])
        new_nx, new_ny = int(hi[0] - lo[0]), int(hi[1] - lo[1])
        if new_nx * new_ny > self.config.max_cells:
            raise DataError(f"occupancy grid would grow to {new_nx} x {new_ny} cells at "
                            f"{self.resolution} m: check the poses and ranges (or the resolution)")
        log_odds = np.zeros((new_ny, new_nx), dtype=np.float32)
        observed = np.zeros((new_ny, new_nx), dtype=bool)
        if nx and ny:
            ox, oy = int(-lo[0]), int(-lo[1])
            log_odds[oy:oy + ny, ox:ox + nx] = self.log_odds
            observed[oy:oy + ny, ox:ox + nx] = self.observed
        self._origin_cell = self._origin_cell + lo.astype(np.int64)
        self.log_odds, self.observed = log_odds, observed

    # ------------------------------------------------------------------ updates
    def insert_scan(self, pose_world_sensor: np.ndarray, ranges: np.ndarray, angles: np.ndarray, *,
                    range_min: float = 0.0, range_max: float = float("inf")) -> None:
        """Ray-cast one scan.

        Parameters
        ----------
        pose_world_sensor
            ``(3,)`` sensor pose ``(x, y, theta)`` in the world frame (m, rad).
        ranges
            ``(B,)`` REP-117 ranges (m).
        angles
            ``(B,)`` beam angles in the sensor frame (rad).
        range_min, range_max
            Valid return interval (m).
        """
        self.insert_scans(np.asarray(pose_world_sensor, dtype=np.float64).reshape(1, 3),
                          np.asarray(ranges, dtype=np.float64).reshape(1, -1), angles,
                          range_min=range_min, range_max=range_max)

    def insert_laser_scan(self, pose_world_sensor: np.ndarray, scan: LaserScan) -> None:
        """Ray-cast a :class:`~posekit.types.scan.LaserScan` from the sensor pose ``(x, y, theta)``."""
        self.insert_scan(pose_world_sensor, scan.ranges, scan.angles, range_min=scan.range_min,
                         range_max=scan.range_max)

    def insert_scans(self, poses_world_sensor: np.ndarray, ranges: np.ndarray, angles: np.ndarray, *,
                     range_min: float = 0.0, range_max: float = float("inf"),
                     progress: Progress | None = None) -> None:
        """Ray-cast many scans of the same beam layout, in order.

        Parameters
        ----------
        poses_world_sensor
            ``(N, 3)`` sensor poses ``(x, y, theta)`` in the world frame (m, rad).
        ranges
            ``(N, B)`` REP-117 ranges (m).
        angles
            ``(B,)`` beam angles (rad), or ``(N, B)`` per scan.
        range_min, range_max
            Valid return interval (m).
        progress
            Receives ``(scans done, N)``.
        """
        poses = np.asarray(poses_world_sensor, dtype=np.float64)
        ranges = np.asarray(ranges, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise DataError(f"poses must have shape (N, 3), got {poses.shape}")
        if ranges.ndim != 2 or ranges.shape[0] != poses.shape[0]:
            raise DataError(f"ranges must have shape (N, B) with N = {poses.shape[0]}, got {ranges.shape}")
        angles = np.asarray(angles, dtype=np.float64)
        if angles.shape not in (ranges.shape[1:], ranges.shape):
            raise DataError(f"angles must have shape ({ranges.shape[1]},) or {ranges.shape}, got {angles.shape}")
        if not np.all(np.isfinite(poses)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(poses), axis=1))[0])
            raise DataError(f"pose {bad} is not finite: {poses[bad]}")
        n = poses.shape[0]
        self._grow_for(poses, ranges, angles, range_min, range_max)
        step = self.config.scans_per_batch
        for s0 in range(0, n, step):
            s1 = min(n, s0 + step)
            a = angles if angles.ndim == 1 else angles[s0:s1]
            self._insert_batch(poses[s0:s1], ranges[s0:s1], a, range_min, range_max)
            report(progress, s1, n)

    def _grow_for(self, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray, range_min: float,
                  range_max: float, chunk: int = 256) -> None:
        """Grow once to hold every ray of the scans: growing batch by batch copies the whole map
        each time the path leaves it (a 400 x 200 m map peaked at 3x its size)."""
        lo = np.full(2, np.iinfo(np.int64).max)
        hi = np.full(2, np.iinfo(np.int64).min)
        for s0 in range(0, poses.shape[0], chunk):
            a = angles if angles.ndim == 1 else angles[s0:s0 + chunk]
            scan_idx, ends, _ = self._rays(poses[s0:s0 + chunk], ranges[s0:s0 + chunk], a, range_min, range_max)
            if len(ends) == 0:  # as _insert_batch: scans that cast no ray do not grow the grid
                continue
            cells = self.cell_of(np.concatenate([ends, poses[s0:s0 + chunk, :2][np.unique(scan_idx)]]))
            lo = np.minimum(lo, cells.min(axis=0))
            hi = np.maximum(hi, cells.max(axis=0))
        if np.all(lo <= hi):
            self._ensure_contains(lo, hi)

    def _rays(self, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray, range_min: float,
              range_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scan index, end point (world) and hit flag of every ray that is cast."""
        cfg = self.config
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges >= range_min) & (ranges <= range_max)
        is_hit = valid & (ranges <= cfg.usable_range)
        length = np.where(valid, np.minimum(ranges, cfg.usable_range), 0.0)
        if cfg.no_return_ray_length > 0:
            no_return = np.isposinf(ranges)
            length = np.where(no_return, min(cfg.no_return_ray_length, cfg.usable_range), length)
            cast = valid | no_return
        else:
            cast = valid
        scan_idx, beam_idx = np.nonzero(cast)
        ang = poses[scan_idx, 2] + (angles[beam_idx] if angles.ndim == 1 else angles[scan_idx, beam_idx])
        lengths = length[scan_idx, beam_idx]
        ends = poses[scan_idx, :2] + lengths[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
        return scan_idx, ends, is_hit[scan_idx, beam_idx]

    def _insert_batch(self, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                      range_min: float, range_max: float) -> None:
        S = ranges.shape[0]
        scan_idx, ends, hit = self._rays(poses, ranges, angles, range_min, range_max)
        self.scans_inserted += S
        if ends.shape[0] == 0:
            return
        origin_cells = self.cell_of(poses[:, :2])
        end_cells = self.cell_of(ends)
        lo = np.minimum(end_cells.min(axis=0), origin_cells.min(axis=0))
        hi = np.maximum(end_cells.max(axis=0), origin_cells.max(axis=0))
        shift = self._origin_cell.copy()
        self._ensure_contains(lo, hi)
        shift -= self._origin_cell  # the grid grew: re-express the cells in the shifted array
        if shift.any():
            origin_cells = origin_cells + shift
            end_cells = end_cells + shift
        nx = self.shape[1]
        start = origin_cells[scan_idx]
        n, ray, off_x, off_y = _ray_steps(start, end_cells)
        big = int(_BIG)
        # flat grid index iy * nx + ix of every ray step and of every hit
        free_cells = off_y * nx
        free_cells += off_x
        free_cells += np.repeat((start[:, 1] - big) * nx + (start[:, 0] - big), n)
        hit_cells = end_cells[hit, 1] * nx + end_cells[hit, 0]
        free_bounds = np.searchsorted(scan_idx[ray], np.arange(S + 1))
        hit_bounds = np.searchsorted(scan_idx[hit], np.arange(S + 1))
        self._apply_batch(S, free_cells, free_bounds, hit_cells, hit_bounds, lo + shift, hi + shift)

    def _apply_batch(self, S: int, free_cells: np.ndarray, free_bounds: np.ndarray,
                     hit_cells: np.ndarray, hit_bounds: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Add a batch's updates: once per (scan, cell), hits over misses, clamped per scan.

        ``free_cells``/``hit_cells`` are flat grid indices, scan by scan; scan ``s`` owns
        ``free_cells[free_bounds[s]:free_bounds[s + 1]]``.  De-duplication uses a stamp array
        the size of the grid (never cleared): every element writes its own position into
        ``stamp[cell]`` (numpy keeps the last of repeated writes), so exactly one element per
        distinct cell reads its own position back; hit cells then overwrite the stamp with -1,
        so a hit wins over a miss.  The work is proportional to the number of ray cells, not
        to the area of the map.  A cell that receives both hits and misses in the batch and
        could reach a clamping bound is replayed scan by scan, so the result is identical to
        inserting the scans one at a time.

        The stamp array covers only the batch's bounding box ``lo..hi`` (cells ``(ix, iy)``, every
        ray step lies inside it), so its size is bounded by the usable range, not by the map:
        ``stamp[key(c)]`` with ``key`` the cell's index inside that box.
        """
        key = _BoxKey(lo, hi, self.shape[1])
        if self._stamp.shape[0] < key.size:
            self._stamp = np.empty(key.size, dtype=np.int32)
        longest = int(max(np.diff(free_bounds).max(initial=0), np.diff(hit_bounds).max(initial=0)))
        if self._arange.shape[0] < longest:
            self._arange = np.arange(max(longest, 2 * self._arange.shape[0]), dtype=np.int32)
        parts, kinds, per_scan = self._distinct_per_scan(S, free_cells, free_bounds, hit_cells, hit_bounds, key)
        if S == 1:
            self._apply_single(*parts)
            return
        cells = np.concatenate(parts)
        if cells.size == 0:
            return
        self._apply_merged(cells, np.concatenate(kinds), per_scan, key)

    def _distinct_per_scan(self, S: int, free_cells: np.ndarray, free_bounds: np.ndarray, hit_cells: np.ndarray,
                           hit_bounds: np.ndarray, key: _BoxKey
                           ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """Per scan, its distinct free cells (those it also hits removed) and its distinct hit cells.

        Returns ``parts`` (free, hit, free, hit, ... flat indices), ``kinds`` (their hit flags) and
        ``(S,)`` cells per scan.
        """
        stamp, ar = self._stamp, self._arange
        parts: list[np.ndarray] = []
        kinds: list[np.ndarray] = []  # True = hit
        per_scan = np.zeros(S, dtype=np.int64)
        for s in range(S):
            fc = free_cells[free_bounds[s]:free_bounds[s + 1]]
            hc = hit_cells[hit_bounds[s]:hit_bounds[s + 1]]
            kh = key(hc)
            if hc.size:
                stamp[kh] = ar[:hc.size]
                first = stamp[kh] == ar[:hc.size]
                hc, kh = hc[first], kh[first]
            if fc.size:
                kf = key(fc)
                stamp[kf] = ar[:fc.size]
                stamp[kh] = -1
                fc = fc[stamp[kf] == ar[:fc.size]]
            parts += (fc, hc)
            kinds += (np.zeros(fc.size, dtype=bool), np.ones(hc.size, dtype=bool))
            per_scan[s] = fc.size + hc.size
        return parts, kinds, per_scan

    def _apply_single(self, fc: np.ndarray, hc: np.ndarray) -> None:
        """One scan: its cells are already distinct and each gets a hit or a miss, never both, so
        clamping after the single increment is exact."""
        cfg = self.config
        flat = self.log_odds.reshape(-1)
        flat[fc] = np.maximum(flat[fc] + np.float32(self._miss), np.float32(cfg.log_odds_min))
        flat[hc] = np.minimum(flat[hc] + np.float32(self._hit), np.float32(cfg.log_odds_max))
        observed = self.observed.reshape(-1)
        observed[fc] = True
        observed[hc] = True

    def _apply_merged(self, cells: np.ndarray, is_hit: np.ndarray, per_scan: np.ndarray, key: _BoxKey) -> None:
        """Several scans' distinct cells (``cells``, scan by scan, ``per_scan`` each) added at once:
        hit and miss counts per cell, clamped once, except where a bound may be reached in between
        (replayed scan by scan, :meth:`_replay`)."""
        cfg = self.config
        stamp = self._stamp
        # distinct cells of the whole batch, and each element's position among them
        idx = np.arange(cells.size, dtype=np.int32)
        keys = key(cells)
        stamp[keys] = idx
        first = stamp[keys] == idx
        unique = cells[first]
        stamp[keys[first]] = np.arange(unique.size, dtype=np.int32)
        cid = stamp[keys]
        n_hit = np.bincount(cid[is_hit], minlength=unique.size).astype(np.float64)
        n_free = np.bincount(cid[~is_hit], minlength=unique.size).astype(np.float64)
        flat = self.log_odds.reshape(-1)
        current = flat[unique].astype(np.float64)
        h, m = self._hit, self._miss
        up = current + n_hit * h
        down = current + n_free * m
        new = np.clip(up + n_free * m, cfg.log_odds_min, cfg.log_odds_max)
        replay = (n_hit > 0) & (n_free > 0) & ((up > cfg.log_odds_max) | (down < cfg.log_odds_min))
        if replay.any():
            new[replay] = self._replay(replay, current, cid, is_hit, per_scan)
        flat[unique] = new.astype(np.float32)
        self.observed.reshape(-1)[unique] = True

    def _replay(self, replay: np.ndarray, current: np.ndarray, cid: np.ndarray, is_hit: np.ndarray,
                per_scan: np.ndarray) -> np.ndarray:
        """Values of the distinct cells flagged ``replay`` after adding the batch scan by scan, clamped
        after each (``cid``: each element's distinct cell; ``current``: the values before the batch)."""
        cfg = self.config
        h, m = self._hit, self._miss
        slot = np.full(replay.size, -1, dtype=np.int64)
        slot[replay] = np.arange(int(replay.sum()))
        value = current[replay]
        el_slot = slot[cid]
        ends = np.cumsum(per_scan)
        for s in range(per_scan.size):
            sl = el_slot[ends[s] - per_scan[s]:ends[s]]
            hk = is_hit[ends[s] - per_scan[s]:ends[s]]
            keep = sl >= 0
            if not keep.any():
                continue
            np.add.at(value, sl[keep], np.where(hk[keep], h, m))  # distinct slots within a scan
            np.clip(value, cfg.log_odds_min, cfg.log_odds_max, out=value)
        return value

    def reset(self) -> None:
        """Forget every observation (keeps the extent)."""
        self.log_odds[:] = 0.0
        self.observed[:] = False
        self.scans_inserted = 0


def render_occupancy_grid(poses_world_sensor: np.ndarray, ranges: np.ndarray, angles: np.ndarray, *,
                          config: OccupancyGridConfig | None = None, range_min: float = 0.0,
                          range_max: float = float("inf"), progress: Progress | None = None) -> OccupancyGrid:
    """Build a fresh grid from scans and their (e.g. optimised) sensor poses.

    Re-rendering a map after pose-graph optimisation is this call with the new poses.
    Arguments as in :meth:`OccupancyGrid.insert_scans`.
    """
    grid = OccupancyGrid(config)
    grid.insert_scans(poses_world_sensor, ranges, angles, range_min=range_min, range_max=range_max,
                      progress=progress)
    return grid
