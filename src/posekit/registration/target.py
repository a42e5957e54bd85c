"""The registration target: preprocessed points, their normals and a reusable search index.

Building the target (downsampling, normals, k-d tree or boxing grid) is usually the largest
fixed cost of a registration; :func:`build_target` does it once so that many sources can be
registered against the same target (scan-to-local-map odometry, multi-start registration).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ArgumentError, ConfigError, DataError
from posekit.registration.compiled import (
    mark_affected,
    mark_affected_rows,
    match_voxel_sorted,
    normals_2d_rows,
    use_compiled,
)
from posekit.registration.config import IcpConfig
from posekit.registration.preprocess import (
    as_points,
    estimate_normals,
    range_mask,
    valid_mask,
    voxel_downsample,
    voxel_sums,
)
from posekit.registration.residuals import plane_covariances
from posekit.registration.search_boxing import BoxingIndex
from posekit.registration.search_brute import BruteForceIndex
from posekit.registration.search_kdtree import KdTreeIndex

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_SEARCH", "DEFAULT_SEARCH_COMPILED", "MAX_BOXES_PER_POINT", "Target", "build_target",
           "match_exact_rows", "update_normals_2d"]

#: The default backend per dimension (numpy engine), chosen from ``bench/icp.py`` on real scans.
DEFAULT_SEARCH = {2: "kdtree", 3: "kdtree"}
#: The default with the compiled (numba) engine: its boxing query beats the k-d tree (intel
#: scans, build + 6 queries: 3-4x; 3D LiDAR pair at 0.1-0.25 m voxels: 1.6-1.9x per query,
#: ``bench/icp.py``); in 3D only while the grid stays small
#: (:data:`MAX_BOXES_PER_POINT` boxes per target point), the k-d tree otherwise.
DEFAULT_SEARCH_COMPILED = {2: "boxing", 3: "boxing"}
MAX_BOXES_PER_POINT = 16


@dataclass(kw_only=True)
class Target:
    """A preprocessed target cloud with its search index (build it with :func:`build_target`).

    Attributes
    ----------
    points : (M, d) ndarray
        Target points after preprocessing (target frame, m).
    dim : int
        2 or 3.
    backend : str
        ``boxing``, ``kdtree`` or ``brute``.
    compiled : bool
        Use the numba kernels where they apply (boxing build and query, PCA normals); see
        :mod:`posekit.registration.compiled`.
    max_distance : float
        Search reach (m).
    index
        The search structure (``query(points) -> (dist, index)``).
    point_counts : (M,) ndarray or None
        Returns behind each point (summed over a voxel when downsampled), for
        ``WeightingConfig.target_count_prior``; ``None``: not known.
    """

    points: np.ndarray
    dim: int
    backend: str
    max_distance: float
    index: Any
    normal_neighbors: int | None = None
    normal_radius: float | None = None
    workers: int = 1
    compiled: bool = False
    point_counts: np.ndarray | None = None
    _tree: cKDTree | None = field(default=None, repr=False)
    _normals_ext: np.ndarray | None = field(default=None, repr=False)
    _normal_ok_ext: np.ndarray | None = field(default=None, repr=False)
    _points_ext: np.ndarray | None = field(default=None, repr=False)
    _found_ext: np.ndarray | None = field(default=None, repr=False)
    _plane_cov_ext: np.ndarray | None = field(default=None, repr=False)
    _raw_normals_ext: np.ndarray | None = field(default=None, repr=False)
    # (M,) squared distance (m²) of each point's k-th PCA neighbour: which normals a change of
    # the cloud can alter (build_target(previous=...)); set by the compiled 2D boxing normals
    _kth_d2: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def tree(self) -> cKDTree:
        """A ``cKDTree`` on the points (built on first use, shared with the k-d tree backend)."""
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def _ensure_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Compute the padded normals and their flags on first use; return ``(normals_ext, ok_ext)``."""
        if self._normals_ext is None or self._normal_ok_ext is None:
            if self.compiled and self.dim == 2 and self.backend == "boxing" and self.normal_radius is None:
                normals, ok, self._kth_d2 = normals_2d_rows(self.points, self.index, self.normal_neighbors,
                                                            np.arange(len(self.points)))
            else:
                normals, ok = estimate_normals(self.points, self.normal_neighbors, self.normal_radius,
                                              tree=self.tree, workers=self.workers, compiled=self.compiled,
                                              keep_all=self.dim == 3)
                if self.dim == 3:  # the normals of non-planar points serve only GICP's covariances
                    self._raw_normals_ext = np.vstack([normals, np.zeros((1, 3))])
                    normals = np.where(ok[:, None], normals, 0.0)
            # One extra row so that index -1 ("no neighbour") reads a zero normal marked unusable.
            self._normals_ext = np.vstack([normals, np.zeros((1, self.dim))])
            self._normal_ok_ext = np.r_[ok, False]
        return self._normals_ext, self._normal_ok_ext

    @property
    def normals(self) -> np.ndarray:
        """``(M, d)`` unit normals (zeros where none could be estimated; computed on first use)."""
        return self._ensure_normals()[0][:-1]

    @property
    def normal_ok(self) -> np.ndarray:
        """``(M,)`` bool: the point has a usable normal."""
        return self._ensure_normals()[1][:-1]

    @property
    def normals_ext(self) -> np.ndarray:
        """``(M+1, d)`` normals with a zero padding row (index ``-1``/``M`` = "no neighbour")."""
        return self._ensure_normals()[0]

    @property
    def normal_ok_ext(self) -> np.ndarray:
        """``(M+1,)`` usable-normal flags with ``False`` in the padding row."""
        return self._ensure_normals()[1]

    def count_weights_ext(self, prior: float) -> np.ndarray | None:
        """``(M+1,)`` pair weights ``N / (N + prior)`` of the points (0 in the padding row), or
        ``None`` when the target has no counts or ``prior <= 0``
        (``WeightingConfig.target_count_prior``)."""
        if self.point_counts is None or not prior > 0:
            return None
        n = self.point_counts
        return np.r_[n / (n + prior), 0.0]

    @property
    def plane_covariances_ext(self) -> np.ndarray:
        """``(M+1, 3, 3)`` GICP covariances ``I - (1-ε) n nᵀ`` of every point with ``n`` its PCA
        normal, planar or not (Segal et al. 2009, as small_gicp); isotropic ``I`` in the padding
        row and where no normal exists (too few neighbours within ``normal_radius``)."""
        if self._plane_cov_ext is None:
            normals_ext = self._ensure_normals()[0]
            raw = self._raw_normals_ext if self._raw_normals_ext is not None else normals_ext
            self._plane_cov_ext = plane_covariances(raw)
        return self._plane_cov_ext

    @property
    def found_ext(self) -> np.ndarray:
        """``(M+1,)`` all ``True`` except the padding row."""
        if self._found_ext is None:
            self._found_ext = np.r_[np.ones(len(self.points), dtype=bool), False]
        return self._found_ext

    @property
    def points_ext(self) -> np.ndarray:
        """Points with one extra zero row (index ``-1`` reads it)."""
        if self._points_ext is None:
            self._points_ext = np.vstack([self.points, np.zeros((1, self.dim))])
        return self._points_ext


def build_target(
    points_target: Any,
    search: str | None = None,
    dim: int = 2,
    *,
    config: IcpConfig | None = None,
    max_distance: float | None = None,
    box_size: float | None = None,
    voxel_size: float | None = None,
    normals: bool | None = None,
    normal_neighbors: int | None = None,
    normal_radius: float | None = None,
    previous: Target | None = None,
    point_counts: np.ndarray | None = None,
) -> Target:
    """Preprocess a target cloud and build its search index once, for reuse across registrations.

    Parameters
    ----------
    points_target
        ``(M, dim)`` points in the target frame (m), or an object with ``points()`` (a
        ``LaserScan``). Non-finite points are dropped; the range gate of
        ``config.preprocess`` is applied about the frame origin.
    search
        ``"boxing"``, ``"kdtree"``, ``"brute"`` or ``"auto"``/``None`` (``config.search.backend``;
        ``auto`` picks :data:`DEFAULT_SEARCH`, or :data:`DEFAULT_SEARCH_COMPILED` when
        ``config.engine`` resolves to numba).
    dim
        2 or 3.
    config
        Settings for everything not given explicitly (default :class:`IcpConfig`).
    max_distance
        Search reach (m); default ``config.search.max_distance``.
    box_size
        Boxing box side (m); default ``config.search.box_size`` (``None``: the reach).
    voxel_size
        Voxel downsampling of the target (m); default ``config.preprocess.target_voxel_size``
        or ``voxel_size``. (Exact duplicate points need no removal: the search returns one of
        them and the PCA normals count them as neighbours.)
    normals
        Compute normals now (``None``: lazily, on first use by point-to-line/plane).
    normal_neighbors, normal_radius
        PCA neighbourhood for normals; defaults from ``config.preprocess``.
    previous
        The target this one replaces, built from the same cloud with points added and removed
        (a map after a keyframe). The normals of the points whose k nearest neighbours did not
        change are taken from it, the others recomputed: the same normals and flags as without
        it (:func:`update_normals_2d`), except where two neighbours tie exactly at the k-th
        distance (grid-aligned points; the tie is broken in another search order). Used by the
        compiled engine's 2D boxing targets with k-nearest normals once ``previous`` has its
        normals, with or without voxel downsampling (without it, a point that moved counts as
        removed and added: a map of running means); ignored otherwise.
    point_counts
        ``(M,)`` returns behind each point of ``points_target`` (a map of running means), kept
        with the points the preprocessing keeps and summed over each voxel; they weigh pairs
        when ``config.weighting.target_count_prior`` > 0.

    Returns
    -------
    Target

    Raises
    ------
    DataError
        Wrong shape or fewer than ``config.preprocess.min_points`` valid points.
    ConfigError
        Unknown search backend.
    """
    cfg = config or IcpConfig()
    if dim not in (2, 3):
        raise ConfigError(f"dim must be 2 or 3, got {dim}")
    vox = voxel_size
    if vox is None:
        vox = cfg.preprocess.target_voxel_size if cfg.preprocess.target_voxel_size is not None else cfg.preprocess.voxel_size
    compiled = use_compiled(cfg.engine)
    pts, counts = _preprocessed(as_points(points_target, dim, name="target points"), point_counts, cfg, vox,
                                compiled)
    reach = float(max_distance if max_distance is not None else cfg.search.max_distance)
    if not reach > 0:
        raise ConfigError(f"search max_distance must be positive, got {reach}")
    backend = search or cfg.search.backend
    if backend == "auto":
        backend = (DEFAULT_SEARCH_COMPILED if compiled else DEFAULT_SEARCH)[dim]
        if backend == "boxing" and dim == 3:
            side = max(reach, cfg.search.box_size or reach)
            cells = np.prod(np.floor((pts.max(axis=0) - pts.min(axis=0)) / side) + 5)
            if cells > MAX_BOXES_PER_POINT * max(len(pts), 4096):
                backend = "kdtree"
    index, tree = _search_index(pts, backend, reach, box_size, cfg, compiled)
    target = Target(points=pts, dim=dim, backend=backend, max_distance=reach, index=index,
                    normal_neighbors=(normal_neighbors if normal_neighbors is not None
                                      else cfg.preprocess.normal_neighbors),
                    normal_radius=normal_radius if normal_radius is not None else cfg.preprocess.normal_radius,
                    workers=cfg.search.workers, compiled=compiled, point_counts=counts, _tree=tree)
    if previous is not None:
        update_normals_2d(target, previous, vox)
    if normals:
        target._ensure_normals()
    return target


def _preprocessed(pts: np.ndarray, point_counts: np.ndarray | None, cfg: IcpConfig, vox: float,
                  compiled: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """The target points after the finite check, the range gate and the voxel grid ``vox``, and
    their counts (``None`` without ``point_counts``)."""
    counts = None
    if point_counts is not None:
        counts = np.asarray(point_counts, dtype=np.float64)
        if counts.shape != (len(pts),):
            raise ArgumentError(f"point_counts must be ({len(pts)},), one per target point, got {counts.shape}")
    keep = _kept_rows(pts, cfg)
    if keep is not None:
        pts = pts[keep]
        counts = None if counts is None else counts[keep]
    if counts is not None:
        counts = voxel_sums(pts, counts, vox)
    pts = voxel_downsample(pts, vox, compiled=compiled)
    if len(pts) < cfg.preprocess.min_points:
        raise DataError(
            f"target has {len(pts)} valid points after preprocessing, need at least {cfg.preprocess.min_points}"
        )
    return np.ascontiguousarray(pts), counts


def _kept_rows(points: np.ndarray, cfg: IcpConfig) -> np.ndarray | None:
    """``(N,)`` the rows that are finite and within the range gate of ``cfg.preprocess`` (the
    points' distance from the frame origin); ``None`` when every row is kept."""
    finite = valid_mask(points, name="target points")
    gate = range_mask(points if finite is None else np.where(finite[:, None], points, 0.0),
                      cfg.preprocess.min_range, cfg.preprocess.max_range)
    if gate is None:
        return finite
    return gate if finite is None else gate & finite


def _search_index(pts: np.ndarray, backend: str, reach: float, box_size: float | None, cfg: IcpConfig,
                  compiled: bool) -> tuple[Any, cKDTree | None]:
    """The search structure of ``backend`` on ``pts`` ``(M, d)`` and the k-d tree when one was built."""
    if backend == "boxing":
        return BoxingIndex(pts, reach, box_size if box_size is not None else cfg.search.box_size,
                           cfg.search.max_boxes, compiled=compiled), None
    if backend == "kdtree":
        tree = cKDTree(pts)
        return KdTreeIndex(pts, reach, workers=cfg.search.workers, tree=tree), tree
    if backend == "brute":
        return BruteForceIndex(pts, reach), None
    raise ConfigError(f"unknown search backend {backend!r}; expected boxing, kdtree, brute or auto")


def match_exact_rows(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``(len(new),)`` a row of ``old`` ``(M, d)`` holding exactly (bit for bit) the point
    ``new[j]`` (``(N, d)``), ``-1`` where none; any order (O((M + N) log M))."""
    row = np.dtype((np.void, old.dtype.itemsize * old.shape[1]))
    keys_old = np.ascontiguousarray(old).view(row).ravel()
    keys_new = np.ascontiguousarray(new, dtype=old.dtype).view(row).ravel()
    out = np.full(len(new), -1, dtype=np.int64)
    if not len(old):
        return out
    order = np.argsort(keys_old, kind="stable")
    at = np.minimum(np.searchsorted(keys_old[order], keys_new), len(old) - 1)
    hit = keys_old[order][at] == keys_new
    out[hit] = order[at[hit]]
    return out


def update_normals_2d(target: Target, previous: Target, voxel_size: float) -> bool:
    """Give ``target`` the normals of a fresh computation, reusing those of ``previous`` where the
    points' k nearest neighbours did not change.

    Both targets hold voxel-downsampled 2D clouds (voxel side ``voxel_size``, m; points sorted by
    voxel), or both are not downsampled (``voxel_size`` 0; points in any order, paired by their
    exact coordinates). A point of ``target`` keeps its normal from ``previous`` when ``previous`` holds
    exactly the same point and no added or removed point lies within its k-th-neighbour
    distance: its k nearest neighbours, and so its PCA normal, are then the same (ties at
    exactly the k-th distance aside). Every other point (new, or near a change) gets its
    neighbours from ``target``'s boxing grid, as a fresh computation would.

    Parameters
    ----------
    target
        The new target (compiled 2D boxing, normals not computed yet).
    previous
        The target it replaces, with its normals computed (by the compiled 2D boxing path).
    voxel_size
        The voxel side both were downsampled with (m), or 0.

    Returns
    -------
    bool
        Whether the normals were set (False: the targets do not qualify; ``target`` then
        computes its normals on first use as usual).
    """
    k = max(target.normal_neighbors if target.normal_neighbors is not None else 5, 2)
    if not (target.compiled and previous.compiled and target.dim == 2 == previous.dim
            and target.backend == "boxing" == previous.backend and target.normal_radius is None
            and previous.normal_radius is None and target.normal_neighbors == previous.normal_neighbors
            and previous._kth_d2 is not None and previous._normals_ext is not None
            and previous._normal_ok_ext is not None and min(len(target), len(previous)) >= k
            and target._normals_ext is None):
        return False
    n = len(target)
    old_of_new = (match_voxel_sorted(previous.points, target.points, voxel_size) if voxel_size > 0
                  else match_exact_rows(previous.points, target.points))
    kept = old_of_new >= 0
    src = old_of_new[kept]
    normals = np.zeros((n, 2))
    ok = np.zeros(n, dtype=bool)
    kth_d2 = np.full(n, np.inf)
    normals[kept] = previous._normals_ext[src]
    ok[kept] = previous._normal_ok_ext[src]
    kth_d2[kept] = previous._kth_d2[src]
    removed = np.ones(len(previous), dtype=bool)
    removed[src] = False
    changed = np.vstack([previous.points[removed], target.points[~kept]])
    affected = ~kept
    if len(changed):
        # a neighbourhood wider than (almost) one box side reaches beyond the 3x3 boxes around
        # a change: those few points are tested against every change
        side = target.index.box_size * (1.0 - 1e-9)
        wide = kept & (kth_d2 >= side * side)
        mark_affected_rows(target.points, np.flatnonzero(wide), changed, kth_d2, affected)
        affected |= wide & ~np.isfinite(kth_d2)
        mark_affected(target.index, changed, np.where(wide, -1.0, kth_d2), affected)
    rows = np.flatnonzero(affected)
    normals[rows], ok[rows], kth_d2[rows] = normals_2d_rows(target.points, target.index, target.normal_neighbors,
                                                            rows)
    target._normals_ext = np.vstack([normals, np.zeros((1, 2))])
    target._normal_ok_ext = np.r_[ok, False]
    target._kth_d2 = kth_d2
    log.debug("target normals: %d of %d recomputed (%d points changed)", len(rows), n, len(changed))
    return True
