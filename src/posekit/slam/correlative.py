"""Multi-resolution correlative scan matching by branch and bound (Olson 2009; Hess et al. 2016).

The submap is turned into a likelihood grid ``L`` (``exp(-d² / 2σ²)`` of the distance ``d`` to the
nearest submap point).  A pose ``(θ, dx, dy)`` of the scan is scored by the mean of ``L`` at the
scan's transformed points.  The search is exhaustive over a window -- it needs no good initial
guess -- but is pruned as in Cartographer's ``FastCorrelativeScanMatcher2D``:

* for every height ``h = 0..depth`` a *precomputation grid* ``L_h(c) = max L(c + [0, 2^h)²)``
  bounds the score of all ``2^h × 2^h`` translations of a block from above;
* candidates start at the coarsest height on a ``2^depth`` lattice for every discrete angle;
  a candidate is split into its four children only while its bound beats the best leaf found
  so far (depth first, best child first), so the result is the exact maximum of the score over
  the discretised window.

The angular step is ``acos(1 - r² / (2 d²))`` (``r`` the grid resolution, ``d`` the farthest
scan point): one step moves no point by more than a cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np
from scipy import ndimage

from posekit.errors import DataError
from posekit.registration.compiled import kernels
from posekit.slam.config import CorrelativeConfig, LoopClosureConfig

__all__ = ["CorrelativeMatch", "LikelihoodGrid", "correlative_match"]


#: Distance (in sigmas) beyond which the float32 likelihood ``exp(-d² / 2σ²)`` is exactly 0 (below the
#: smallest float32): a property of the arithmetic that keeps the cropped grids exact, not a setting.
_ZERO_BEYOND_SIGMAS = 15.0


def _distance_to_occupied(occupied: np.ndarray) -> np.ndarray:
    """Euclidean distance (cells) of every cell to the nearest occupied one (OpenCV's exact EDT)."""
    try:
        import cv2
    except ImportError:  # pragma: no cover - OpenCV is a core dependency; scipy gives the same values
        return ndimage.distance_transform_edt(~occupied)
    free = np.where(occupied, 0, 255).astype(np.uint8)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


class LikelihoodGrid:
    """Likelihood field of a point set, with the max-pooled grids of every branch-and-bound height.

    Parameters
    ----------
    points
        ``(M, 2)`` submap points in the submap frame (m).
    resolution, sigma
        Cell size and likelihood width (m).
    margin
        Border (m) added around the points' bounding box.
    depth
        Highest precomputation level.
    """

    def __init__(self, points: np.ndarray, *, resolution: float, sigma: float, margin: float, depth: int) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            raise DataError("correlative matching needs a submap with at least one point")
        self.resolution = float(resolution)
        # a zero border of ``pad`` cells: wide enough that every scan point kept by
        # :meth:`flat_cells` stays inside the array for every searched shift
        self.reach = int(np.ceil(margin / resolution)) + (1 << depth) + 1
        self.pad = 2 * self.reach
        self.origin = points.min(axis=0) - self.pad * resolution
        extent = points.max(axis=0) - points.min(axis=0)
        ny = int(np.ceil(extent[1] / resolution)) + 1 + 2 * self.pad
        nx = int(np.ceil(extent[0] / resolution)) + 1 + 2 * self.pad
        self.shape = (ny, nx)
        cells = np.floor((points - self.origin) / resolution).astype(np.int64)
        # The float32 likelihood is exactly 0 beyond 15 sigma of the points, and a max-pooled level
        # h is non-zero only up to 2^h - 1 cells below that band: every level is computed on the
        # crop holding those cells and embedded in zeros -- the same values as on the whole array.
        band = int(np.ceil(_ZERO_BEYOND_SIGMAS * sigma / resolution)) + 1
        lo = np.maximum(cells.min(axis=0) - band - (1 << depth), 0)
        hi = np.minimum(cells.max(axis=0) + band + 1, np.array([nx, ny]) - 1)
        crop = (slice(int(lo[1]), int(hi[1]) + 1), slice(int(lo[0]), int(hi[0]) + 1))
        occupied = np.zeros((crop[0].stop - crop[0].start, crop[1].stop - crop[1].start), dtype=bool)
        occupied[cells[:, 1] - lo[1], cells[:, 0] - lo[0]] = True
        distance = _distance_to_occupied(occupied) * resolution
        grid = np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
        # every level in one (depth + 1, ny * nx) array (the compiled search takes it whole)
        self.level_array = np.zeros((depth + 1, ny * nx), dtype=np.float32)
        self.levels = [self.level_array[h] for h in range(depth + 1)]
        self._embed(0, grid, crop)
        for h in range(1, depth + 1):
            step = 1 << (h - 1)
            pooled = grid.copy()
            np.maximum(grid[:, :-step], grid[:, step:], out=pooled[:, :-step])
            pooled2 = pooled.copy()
            np.maximum(pooled[:-step, :], pooled[step:, :], out=pooled2[:-step, :])
            grid = pooled2
            self._embed(h, grid, crop)

    def _embed(self, level: int, part: np.ndarray, crop: tuple[slice, slice]) -> None:
        self.level_array[level].reshape(self.shape)[crop] = part

    def cells(self, points: np.ndarray) -> np.ndarray:
        """``(N, 2)`` integer ``(ix, iy)`` cells of world points."""
        return np.floor((points - self.origin) / self.resolution).astype(np.int64)

    def flat_cells(self, points: np.ndarray) -> np.ndarray:
        """Flat indices of the points' cells, dropping points that no searched shift brings near the data.

        Kept points lie within ``reach`` cells of the data region, which is ``pad = 2 reach`` cells
        inside the array, so shifts up to ``reach`` cells never leave the array.
        """
        c = self.cells(points)
        lo, hi_x, hi_y = self.pad - self.reach, self.shape[1] - self.pad + self.reach, self.shape[0] - self.pad + self.reach
        keep = (c[:, 0] >= lo) & (c[:, 1] >= lo) & (c[:, 0] < hi_x) & (c[:, 1] < hi_y)
        c = c[keep]
        return c[:, 1] * self.shape[1] + c[:, 0]

    def offsets(self, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """Flat index offsets of cell shifts ``(dx, dy)``."""
        return np.asarray(dy, dtype=np.int64) * self.shape[1] + np.asarray(dx, dtype=np.int64)

    def score_flat(self, level: int, flat: np.ndarray, offsets: np.ndarray, n_points: int) -> np.ndarray:
        """Sum of level ``level`` over the cells ``flat`` shifted by each offset, divided by ``n_points``."""
        return self.levels[level][flat[None, :] + offsets[:, None]].sum(axis=1, dtype=np.float64) / n_points

    def score(self, level: int, cells: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """Mean of level ``level`` over ``(N, 2)`` ``cells`` shifted by each ``(dx[k], dy[k])``; 0 outside."""
        grid = self.levels[level].reshape(self.shape)
        ix = cells[None, :, 0] + np.asarray(dx)[:, None]
        iy = cells[None, :, 1] + np.asarray(dy)[:, None]
        inside = (ix >= 0) & (iy >= 0) & (ix < self.shape[1]) & (iy < self.shape[0])
        values = np.where(inside, grid[np.clip(iy, 0, self.shape[0] - 1), np.clip(ix, 0, self.shape[1] - 1)], 0.0)
        return values.mean(axis=1)


@dataclass(frozen=True, kw_only=True)
class CorrelativeMatch:
    """Result of :func:`correlative_match`.

    Attributes
    ----------
    T_submap_scan
        ``(3, 3)`` best pose of the scan in the submap frame.
    score
        Its score (mean likelihood, 0..1); ``found`` is False when nothing reached ``min_score``.
    found
        Whether a pose scored at least ``min_score``.
    angles_searched, nodes_expanded
        Discrete angles of the window and branch-and-bound nodes scored (work done).
    ambiguity
        Best score at the same angle among translations ``ambiguity_radius`` to
        ``2 * ambiguity_radius`` (m) away from the best one, divided by the best score: close to 1
        in a corridor, where the scan slides along the walls (NaN when not found).
    """

    T_submap_scan: np.ndarray
    score: float
    found: bool
    angles_searched: int
    nodes_expanded: int
    ambiguity: float = float("nan")

    def __bool__(self) -> bool:
        return self.found


def _pose(theta: float, x: float, y: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


#: A leaf of the search: ``(score, angle index, dx, dy)`` (cells); angle index -1 when none.
Leaf = tuple[float, int, int, int]


def correlative_match(points_scan: np.ndarray, points_submap: np.ndarray | LikelihoodGrid,
                      T_submap_scan_center: np.ndarray, *, window_xy: float, window_theta: float,
                      min_score: float, config: CorrelativeConfig | None = None,
                      ambiguity_radius: float = LoopClosureConfig.ambiguity_radius) -> CorrelativeMatch:
    """Best pose of a scan in a submap within a window, by branch and bound.

    Parameters
    ----------
    points_scan
        ``(N, 2)`` scan points in the scan (sensor) frame (m).
    points_submap
        ``(M, 2)`` submap points in the submap frame (m), or a prepared :class:`LikelihoodGrid`.
    T_submap_scan_center
        ``(3, 3)`` centre of the search window (the current guess, may be far off).
    window_xy, window_theta
        Half-sizes of the window (m, rad).
    min_score
        Poses scoring below this are never reported (also the initial pruning bound).
    ambiguity_radius
        Inner radius (m) of the ring searched for :attr:`CorrelativeMatch.ambiguity`.
    config
        Grid and search settings.

    Returns
    -------
    CorrelativeMatch
        Falsy when no pose in the window scored ``min_score``.
    """
    cfg = config or CorrelativeConfig()
    pts = _scan_points(points_scan, cfg)
    grid = _likelihood_grid(points_submap, T_submap_scan_center, window_xy, cfg)
    if grid is None:  # nothing of the submap is within reach of the window
        return CorrelativeMatch(T_submap_scan=np.array(T_submap_scan_center, dtype=np.float64), score=0.0,
                                found=False, angles_searched=0, nodes_expanded=0)
    res = grid.resolution
    depth = len(grid.levels) - 1
    angles = _angles(pts, res, window_theta, T_submap_scan_center, cfg)
    t0 = T_submap_scan_center[:2, 2]
    w = int(np.ceil(window_xy / res))
    if w + (1 << depth) + 1 > grid.reach:
        raise DataError(f"the likelihood grid was built for a window of at most "
                        f"{(grid.reach - (1 << depth) - 1) * res:.2f} m, not {window_xy} m")
    n_pts = len(pts)
    # every angle's rotated scan as flat cell indices (points that can never score are dropped)
    cells = []
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        cells.append(grid.flat_cells(pts @ np.array([[c, s], [-s, c]]) + t0))
    kern = _kernels(cfg.engine)
    if kern is not None:
        best, expanded = _search_compiled(kern, grid, cells, n_pts, w, depth, min_score)
    else:
        best, expanded = _search_numpy(grid, cells, n_pts, w, depth, min_score)
    return _finish(grid, cells, best, angles, t0, res, depth, ambiguity_radius, n_pts, T_submap_scan_center,
                   expanded)


def _scan_points(points_scan: np.ndarray, cfg: CorrelativeConfig) -> np.ndarray:
    """The finite scan points within ``max_range``, evenly subsampled to at most ``max_points``."""
    pts = np.asarray(points_scan, dtype=np.float64).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    dist = np.hypot(pts[:, 0], pts[:, 1])
    pts = pts[dist <= cfg.max_range]
    if len(pts) < cfg.min_points:
        raise DataError(f"correlative matching needs at least {cfg.min_points} scan points within "
                        f"{cfg.max_range} m, got {len(pts)}")
    if len(pts) > cfg.max_points:
        pts = pts[np.linspace(0, len(pts) - 1, cfg.max_points).round().astype(np.int64)]
    return pts


def _likelihood_grid(points_submap: np.ndarray | LikelihoodGrid, T_center: np.ndarray, window_xy: float,
                     cfg: CorrelativeConfig) -> LikelihoodGrid | None:
    """The grid to search (``points_submap`` itself when prepared); None when no submap point is in reach."""
    if isinstance(points_submap, LikelihoodGrid):
        return points_submap
    sub = np.asarray(points_submap, dtype=np.float64).reshape(-1, 2)
    reach = cfg.max_range + window_xy + cfg.submap_margin  # submap points farther from the window centre never score
    sub = sub[np.all(np.abs(sub - T_center[:2, 2]) <= reach, axis=1)]
    if len(sub) == 0:
        return None
    return LikelihoodGrid(sub, resolution=cfg.resolution, sigma=cfg.sigma, margin=window_xy, depth=cfg.depth)


def _angles(pts: np.ndarray, res: float, window_theta: float, T_center: np.ndarray,
            cfg: CorrelativeConfig) -> np.ndarray:
    """The discrete angles of the window: one step moves no point by more than a cell (``res``)."""
    d_max = float(np.hypot(pts[:, 0], pts[:, 1]).max())
    step = max(cfg.min_angular_step, float(np.arccos(max(-1.0, 1.0 - res * res / (2.0 * d_max * d_max)))))
    n_half = int(np.ceil(window_theta / step))
    theta0 = float(np.arctan2(T_center[1, 0], T_center[0, 0]))
    return theta0 + step * np.arange(-n_half, n_half + 1)


def _search_compiled(kern: ModuleType, grid: LikelihoodGrid, cells: list[np.ndarray], n_pts: int, w: int,
                     depth: int, min_score: float) -> tuple[Leaf, int]:
    """The best leaf and the nodes scored, by the compiled branch and bound."""
    counts = np.array([len(c) for c in cells], dtype=np.int64)
    packed = np.zeros((len(cells), max(1, int(counts.max(initial=0)))), dtype=np.int64)
    for k, c in enumerate(cells):
        packed[k, :len(c)] = c
    score, k, x, y, expanded = kern.branch_and_bound(grid.level_array, packed, counts, n_pts, w, depth,
                                                     grid.shape[1], float(min_score))
    return (score, int(k), int(x), int(y)), int(expanded)


def _search_numpy(grid: LikelihoodGrid, cells: list[np.ndarray], n_pts: int, w: int, depth: int,
                  min_score: float) -> tuple[Leaf, int]:
    """The best leaf and the nodes scored, by the numpy branch and bound (the same search)."""
    coarse = 1 << depth
    offsets = np.arange(-w, w + 1, coarse)
    gx, gy = np.meshgrid(offsets, offsets, indexing="xy")
    ox, oy = gx.ravel(), gy.ravel()
    coarse_off = grid.offsets(ox, oy)
    stack: list[tuple[float, int, int, int, int]] = []
    expanded = 0
    for k in range(len(cells)):
        sc = grid.score_flat(depth, cells[k], coarse_off, n_pts)
        expanded += len(sc)
        for idx in np.flatnonzero(sc >= min_score):
            stack.append((float(sc[idx]), k, int(ox[idx]), int(oy[idx]), depth))
    stack.sort(key=lambda c: c[0])
    best: Leaf = (min_score, -1, 0, 0)
    while stack:
        score, k, x, y, h = stack.pop()
        if score < best[0] or (best[1] >= 0 and score <= best[0]):
            continue
        if h == 0:
            best = (score, k, x, y)
            continue
        half = 1 << (h - 1)
        cx = np.array([x, x + half, x, x + half])
        cy = np.array([y, y, y + half, y + half])
        keep = (cx <= w) & (cy <= w)
        cx, cy = cx[keep], cy[keep]
        sc = grid.score_flat(h - 1, cells[k], grid.offsets(cx, cy), n_pts)
        expanded += len(sc)
        for idx in np.argsort(sc):
            if sc[idx] >= best[0]:
                stack.append((float(sc[idx]), k, int(cx[idx]), int(cy[idx]), h - 1))
    return best, expanded


def _kernels(engine: str) -> ModuleType | None:
    """The compiled search module for ``CorrelativeConfig.engine``, or None for the numpy loop."""
    if engine not in ("auto", "numba", "numpy"):
        raise DataError(f"correlative engine must be auto, numba or numpy, got {engine!r}")
    if engine == "numpy":
        return None
    if kernels(required=engine == "numba") is None:  # numba missing or broken: the numpy loop
        return None
    # imported here: the module compiles with numba, an optional dependency (extra ``fast``)
    from posekit.slam import correlative_kernels

    return correlative_kernels


def _finish(grid: LikelihoodGrid, cells: list, best: Leaf, angles: np.ndarray, t0: np.ndarray, res: float,
            depth: int, ambiguity_radius: float, n_pts: int, T_center: np.ndarray, expanded: int) -> CorrelativeMatch:
    """The match of the best leaf ``(score, angle index, dx, dy)`` and its ambiguity."""
    if best[1] < 0:
        return CorrelativeMatch(T_submap_scan=T_center.copy(), score=0.0, found=False, angles_searched=len(angles),
                                nodes_expanded=expanded)
    _, k, x, y = best
    T = _pose(float(angles[k]), t0[0] + x * res, t0[1] + y * res)
    r_in = max(1, round(ambiguity_radius / res))
    r_out = min(2 * r_in, (1 << depth))  # stays inside the grid's reach
    ring = np.arange(-r_out, r_out + 1)
    rx, ry = (a.ravel() for a in np.meshgrid(ring, ring))
    far = np.hypot(rx, ry) >= r_in
    rx, ry = rx[far] + x, ry[far] + y
    second = grid.score_flat(0, cells[k], grid.offsets(rx, ry), n_pts).max()
    return CorrelativeMatch(T_submap_scan=T, score=float(best[0]), found=True, angles_searched=len(angles),
                            nodes_expanded=expanded, ambiguity=float(second / best[0]))
