"""Incremental scan-to-map SLAM on a multi-level map (one map level per storey).

Each storey has a point map made of keyframe scans (2.5D-projected, placed at their
estimated poses, one point per voxel) and a search structure over it (the Chetverikov boxing
grid by default, see :mod:`posekit.registration.search_boxing`).  Every scan is matched against
the map of its storey, which closes loops implicitly whenever the UAV comes back to a mapped
place; a scan becomes a keyframe after enough motion.  A new storey starts an empty level
anchored at the current pose (the floor transition reported by the altitude module).

A map point is the weighted mean of the keyframe returns nearest it (``ScanMapConfig.map_point
= "nearest_mean"``, the default since issue 24's fourth wave): a return within one voxel side of
a point joins the nearest point, any other return starts a point in a voxel that holds none; each
return is weighted by ``1/σ(r)²`` with the Hokuyo data-sheet range noise ``σ(r) = map_sigma0 +
map_sigma_per_m · r``, and a point stops moving after ``map_mean_max`` returns.  A wall first seen
from far is refined by the returns that follow.  ``"mean"`` averages the returns of fixed voxels
instead, which splits a wall lying on a voxel boundary into two lines, and ``"first"`` (the
default until then) keeps the first return of each voxel.  The scan match's target is the map's
points as they are, each pair weighed by the returns behind its point, ``N / (N + 3)``
(``icp.weighting.target_count_prior``, since issue 24's fifth wave): the newest edge of the map,
seen once and carrying the pose error of the keyframe that added it, pulls a match least.

Dynamic points (people walking through the scan, mixed pixels floating between surfaces) are
rejected against the free space of the level: every keyframe's beams are ray-cast into a coarse
log-odds occupancy grid of the level (:class:`~posekit.mapping.occupancy_grid.OccupancyGrid`);
a scan point (at the EKF's guess) whose cell and its eight neighbours are confidently free —
space that keyframe beams have passed through again and again — cannot be a wall and is left out
of the scan match and of the keyframe.  Map points whose cell later turns free (a person who
stood still when mapped, then left) are removed from the level map.  In a static world few
points are rejected: a wall point's cell is hit, not passed.

Every match also reports how well it fixes the position (issue 24): the eigenvalues of the
translation information of the ICP Hessian (yaw marginalised), their ratio and the weak axis
(:func:`translation_observability`); a corridor's match is flagged degenerate along its axis
(``ScanMapConfig.degeneracy_test``: by the ratio, or by counting the matched points whose map
normal faces the weak axis).  The EKF decides what to do with it
(``EstimatorConfig.degenerate_update``: by default it takes the match across the weak axis and
in yaw only).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_from_se2
from posekit.geometry.so2 import wrap_angle
from posekit.mapping.occupancy_grid import OccupancyGrid, OccupancyGridConfig
from posekit.registration import IcpConfig, Target, build_target, icp_2d
from posekit.registration.config import (
    ConvergenceConfig,
    CovarianceConfig,
    MinimizerConfig,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
    WeightingConfig,
)

__all__ = ["LevelMap", "MatchResult", "MultiLevelScanMap", "ScanMapConfig", "nearest_mean_merge",
           "translation_observability", "voxel_mean_merge", "voxel_union", "voxel_union_reference"]


def _voxel_keys(points: NDArray[np.float64], voxel: float) -> NDArray[np.int64]:
    """``(N,)`` one int64 per voxel of ``points`` ``(N, 2)`` (m): ``kx · 2³² + ky``."""
    k = np.floor(points / voxel).astype(np.int64)
    return (k[:, 0] << 32) + k[:, 1]


def voxel_union(old: NDArray[np.float64], new: NDArray[np.float64], voxel: float) -> NDArray[np.float64]:
    """``old`` ``(M, 2)`` (one point per voxel already) followed by the first point of ``new``
    ``(N, 2)`` in each voxel that ``old`` does not hold (m); the same array as
    :func:`voxel_union_reference` in O(N log N + M log M) on 1-D keys (a keyframe of a large map)."""
    if not len(new):
        return old.copy()
    return np.vstack([old, new[_fresh_voxels(old, new, voxel)]])


def _fresh_voxels(old: NDArray[np.float64], new: NDArray[np.float64], voxel: float) -> NDArray[np.int64]:
    """Rows of ``new`` ``(N, 2)``: the first point in each voxel that holds no point of ``old``
    ``(M, 2)`` (m), in their order in ``new``."""
    keys_new = _voxel_keys(new, voxel)
    _, first = np.unique(keys_new, return_index=True)
    first.sort()
    return first[~np.isin(keys_new[first], _voxel_keys(old, voxel))] if len(old) else first


def _return_sums(points: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, 4)`` the running-sum rows ``(w, w·x, w·y, 1)`` of the returns ``points`` ``(N, 2)``
    with ``weights`` ``(N,)``."""
    return np.column_stack([weights, weights * points[:, 0], weights * points[:, 1], np.ones(len(points))])


def voxel_union_reference(old: NDArray[np.float64], new: NDArray[np.float64], voxel: float) -> NDArray[np.float64]:
    """The first point of ``old`` then ``new`` (both ``(·, 2)``, m) in every voxel, in their order
    (the 2-D ``np.unique`` over rows that :func:`voxel_union` replaces; kept for the tests)."""
    merged = np.vstack([old, new])
    _, first = np.unique(np.floor(merged / voxel).astype(np.int64), axis=0, return_index=True)
    return merged[np.sort(first)]


def voxel_mean_merge(points: NDArray[np.float64], sums: NDArray[np.float64], new: NDArray[np.float64],
                     weights: NDArray[np.float64], voxel: float,
                     max_count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Add the points ``new`` ``(N, 2)`` (m) with ``weights`` ``(N,)`` to a map of voxel means.

    ``points`` ``(M, 2)`` holds one point per voxel of side ``voxel`` (m), the weighted mean of
    the returns that fell in it; ``sums`` ``(M, 4)`` its running sums ``(Σw, Σw·x, Σw·y, n)``.  A
    voxel already holding ``max_count`` returns is left as it is.  Returns the new ``points`` and
    ``sums``: the old voxels in their order (moved to their new means), then the new voxels in
    the order of their first point in ``new``."""
    if sums.shape != (len(points), 4):
        raise DataError(f"voxel means: sums must be ({len(points)}, 4), got {sums.shape}")
    if not len(new):
        return points.copy(), sums.copy()
    keys = _voxel_keys(new, voxel)
    uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    acc = np.zeros((len(uniq), 4))
    np.add.at(acc, inverse, _return_sums(new, weights))
    out_points, out_sums = points.copy(), sums.copy()
    hit = np.zeros(len(uniq), dtype=bool)
    if len(points):
        old_keys = _voxel_keys(points, voxel)
        order = np.argsort(old_keys)
        at = np.minimum(np.searchsorted(old_keys[order], uniq), len(points) - 1)
        hit = old_keys[order][at] == uniq
        rows = order[at[hit]]
        live = sums[rows, 3] < max_count
        rows = rows[live]
        out_sums[rows] += acc[np.flatnonzero(hit)[live]]
        out_points[rows] = out_sums[rows, 1:3] / out_sums[rows, :1]
    fresh = np.flatnonzero(~hit)
    fresh = fresh[np.argsort(first[fresh], kind="stable")]
    return (np.vstack([out_points, acc[fresh, 1:3] / acc[fresh, :1]]), np.vstack([out_sums, acc[fresh]]))


def nearest_mean_merge(points: NDArray[np.float64], sums: NDArray[np.float64], new: NDArray[np.float64],
                       weights: NDArray[np.float64], voxel: float, max_count: int,
                       radius: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Add the returns ``new`` ``(N, 2)`` (m) with ``weights`` ``(N,)`` to a map of running means.

    A return within ``radius`` (m) of a map point joins the nearest one: ``points`` ``(M, 2)``
    are the weighted means of the returns that joined them, ``sums`` ``(M, 4)`` their running
    sums ``(Σw, Σw·x, Σw·y, n)``; a point already holding ``max_count`` returns stays where it is
    (the return is used up all the same).  Of the other returns, the first in each voxel of side
    ``voxel`` that holds no point starts a new point.  The window about each point follows the
    point, so a wall lying on a voxel boundary is not split into two biased halves, as fixed
    voxels split it (:func:`voxel_mean_merge`).  Returns the new ``points`` and ``sums``: the old
    points in their order, then the new ones in the order of their return in ``new``."""
    if sums.shape != (len(points), 4):
        raise DataError(f"nearest means: sums must be ({len(points)}, 4), got {sums.shape}")
    out_points, out_sums = points.copy(), sums.copy()
    if not len(new):
        return out_points, out_sums
    rest = np.arange(len(new))
    if len(points):
        dist, idx = cKDTree(points).query(new, distance_upper_bound=radius)
        near = np.isfinite(dist)
        rows = idx[near]
        live = sums[rows, 3] < max_count
        joined, rows = np.flatnonzero(near)[live], rows[live]
        acc = np.zeros((len(points), 4))
        np.add.at(acc, rows, _return_sums(new[joined], weights[joined]))
        touched = np.unique(rows)
        out_sums[touched] += acc[touched]
        out_points[touched] = out_sums[touched, 1:3] / out_sums[touched, :1]
        rest = np.flatnonzero(~near)
    if not len(rest):
        return out_points, out_sums
    fresh = rest[_fresh_voxels(out_points, new[rest], voxel)]
    return np.vstack([out_points, new[fresh]]), np.vstack([out_sums, _return_sums(new[fresh], weights[fresh])])


def _default_icp() -> IcpConfig:
    return IcpConfig(
        # the map's own points are the target (no second voxel grid over the means), each pair
        # weighed by the returns behind its point, N / (N + 3): a point of one return (a far wall
        # seen once, carrying the pose error of the keyframe that added it) counts 1/4, one of 8
        # returns 8/11.  With both (issue 24's fifth wave) the mean ATE of the 30 real-plan
        # flights is lower on every world, on the same flights (docs/uav_worlds.md)
        preprocess=PreprocessConfig(voxel_size=0.08, target_voxel_size=0.0, min_points=30),
        weighting=WeightingConfig(target_count_prior=3.0),
        search=SearchConfig(backend="boxing", max_distance=0.25),
        rejection=RejectionConfig(kind="none"),  # the 0.25 m search reach and the Cauchy kernel suffice
        convergence=ConvergenceConfig(max_iterations=20, translation_tol=1e-4, rotation_tol=1e-4, min_fitness=0.1),
        # a good prior (the EKF) allows a tight kernel: wrong pairs at the edge of the mapped area
        # then pull little; no degeneracy inflation (the Censi covariance itself is used).  0.03
        # (was 0.05) with nearest means: a more precise match on every real-plan world
        # (bench.uav_known_poses), more flights meeting every goal (docs/uav_worlds.md)
        minimizer=MinimizerConfig(kernel="cauchy", kernel_scale=0.03),
        covariance=CovarianceConfig(sigma=0.02, noise_model="isotropic", degeneracy_ratio=0.0),
    )


@dataclass(frozen=True)
class ScanMapConfig:
    """Settings of the multi-level scan-to-map matching: map, keyframes, dynamic points, degeneracy."""

    voxel: float = 0.05  # m, map resolution
    keyframe_distance: float = 0.25  # m
    keyframe_angle: float = np.radians(8.0)
    min_fitness: float = 0.3  # fraction of scan points matched (new areas are partly unmapped) ...
    min_inliers: int = 40  # ... or this many matched points
    search: str = "boxing"  # with the compiled engine boxing is the faster 2D search (same pairs as the k-d tree)
    icp: IcpConfig = field(default_factory=_default_icp)
    inlier_min_fitness: float = 0.1  # the least fitness with which min_inliers matched points still count
    level_tolerance: float = 0.5  # m: floor heights closer than this belong to the same map level
    min_keyframe_points: int = 10  # scans with fewer points do not become keyframes
    dynamic_rejection: bool = True  # leave out points in the level's confidently free space
    free_resolution: float = 0.1  # m, cell of the free-space grid
    free_log_odds: float = -1.5  # a cell with log-odds below this is confidently free
    free_grow_margin: float = 5.0  # m added on each side when the free-space grid grows (speed only)
    # m: keyframe beams clear free space up to this range only (farther returns mark nothing); far,
    # grazing beams along a corridor wall otherwise "clear" door niches and the wall line itself
    free_usable_range: float = 40.0
    # a match is degenerate (a corridor) when the smaller eigenvalue of its translation information
    # (the ICP Hessian, yaw marginalised) is below this fraction of the larger one (issue 24)
    degeneracy_ratio: float = 0.02
    # "ratio": degenerate below degeneracy_ratio; "normals": degenerate when fewer than
    # degeneracy_min_facing matched points have a map normal within 60° of the weak axis (an end
    # wall or a door frame pins the position along a corridor, whatever the eigenvalue ratio)
    degeneracy_test: Literal["ratio", "normals"] = "ratio"
    degeneracy_min_facing: int = 15
    degeneracy_facing_cos: float = 0.5  # a map normal within acos(this) (60°) of the weak axis faces it
    # "nearest_mean" with the 0.03 m kernel: 22 of 30 real-plan flights meet every goal, 15 with
    # "first" and the 0.05 m kernel; "mean" (fixed voxels): 20 (docs/uav_worlds.md)
    map_point: Literal["first", "mean", "nearest_mean"] = "nearest_mean"  # a map point: the first return in its voxel, the weighted mean of a voxel's returns, or of the returns nearest it
    map_mean_max: int = 8  # returns after which a mean map point stops moving
    map_sigma0: float = 0.01  # m: range noise σ(r) = map_sigma0 + map_sigma_per_m · r weights a return by 1/σ²
    map_sigma_per_m: float = 0.0012  # (the Hokuyo UTM-30LX data sheet: ±30 mm to 10 m, ±50 mm to 30 m)


@dataclass(kw_only=True)
class LevelMap:
    """The map of one storey."""

    index: int
    z_floor: float
    points: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 2)))
    keyframes: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=list)
    target: Target | None = None
    free: OccupancyGrid | None = None
    free_core: NDArray[np.bool_] | None = None  # free cells whose eight neighbours are free too
    # (M, 4) running sums (Σw, Σw·x, Σw·y, n) of the returns behind each map point (map_point "mean" or "nearest_mean")
    sums: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 4)))


@dataclass(frozen=True, kw_only=True)
class MatchResult:
    """Outcome of matching one scan against the active level map.

    Attributes
    ----------
    xytheta
        ``(3,)`` matched pose ``(x, y, ψ)`` of the level frame in the map (the guess when not matched).
    covariance
        ``(3, 3)`` covariance of the match, or ``None`` when ICP gave none.
    accepted
        Whether the match is good enough to use.
    fitness
        Fraction of scan points matched.
    reason
        ``"ok"`` or why the match was rejected.
    dynamic_points
        Scan points left out as dynamic (in the level's free space).
    observability
        ``λ_min / λ_max`` of the match's translation information (the ICP Hessian with yaw
        marginalised; NaN without a Hessian): near 0 in a corridor.
    degenerate_axis
        ``(2,)`` unit vector (level frame) of the direction the scan does not constrain, when the
        match is degenerate by ``ScanMapConfig.degeneracy_test``; ``None`` otherwise.
    """

    xytheta: NDArray[np.float64]
    covariance: NDArray[np.float64] | None
    accepted: bool
    fitness: float
    reason: str
    dynamic_points: int = 0
    observability: float = float("nan")
    degenerate_axis: NDArray[np.float64] | None = None


def translation_observability(hessian: NDArray[np.float64],
                              pivot_xy: NDArray[np.float64] | None = None) -> tuple[float, NDArray[np.float64]]:
    """``λ_min / λ_max`` of the translation information of a 2D ICP Hessian ``(3, 3)`` of
    ``(x, y, θ)`` (the Schur complement that marginalises θ) and the unit eigenvector ``(2,)`` of
    ``λ_min``: the direction along which the scan slides (a corridor's axis).

    The ICP Hessian's θ turns about the target frame's origin; ``pivot_xy`` ``(2,)`` (m, target
    frame: the sensor's position) moves the pivot there first, so that the answer does not depend
    on how far the map's origin is (about a far origin a turn is nearly a translation, and
    marginalising it would take translation information away)."""
    H = np.asarray(hessian, dtype=np.float64)
    if pivot_xy is not None:
        # a turn δθ about p moves a point as the same turn about the origin plus δθ·(p_y, -p_x)
        A = np.eye(3)
        A[0, 2], A[1, 2] = pivot_xy[1], -pivot_xy[0]
        H = A.T @ H @ A
    info = H[:2, :2]
    if H[2, 2] > 0:
        info = info - np.outer(H[:2, 2], H[2, :2]) / H[2, 2]
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    if w[1] <= 0:
        return 0.0, v[:, 0]
    return float(max(w[0], 0.0) / w[1]), v[:, 0]


class MultiLevelScanMap:
    """Maps per storey; :meth:`match` a scan, :meth:`maybe_insert` keyframes."""

    def __init__(self, config: ScanMapConfig | None = None):
        self.cfg = config or ScanMapConfig()
        self.levels: list[LevelMap] = []
        self.current: int = -1
        self._last_key: NDArray[np.float64] | None = None

    def level_for(self, z_floor: float) -> LevelMap:
        """Switch to the level whose floor is ``z_floor`` (creating it when new)."""
        for level in self.levels:
            if abs(level.z_floor - z_floor) < self.cfg.level_tolerance:
                if self.current != level.index:
                    self._last_key = None
                self.current = level.index
                return level
        level = LevelMap(index=len(self.levels), z_floor=z_floor)
        self.levels.append(level)
        self.current = level.index
        self._last_key = None
        return level

    @property
    def active(self) -> LevelMap:
        return self.levels[self.current]

    def dynamic_mask(self, points_level: NDArray[np.float64], xytheta: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``(M,)`` which points of a scan at pose ``xytheta`` lie in the active level's free space."""
        level = self.active
        if not self.cfg.dynamic_rejection or level.free is None or level.free_core is None or not len(points_level):
            return np.zeros(len(points_level), dtype=bool)
        cells = level.free.cell_of(transform_points_2d(se2_from_xytheta(xytheta), points_level))
        ny, nx = level.free_core.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        out = np.zeros(len(points_level), dtype=bool)
        out[inside] = level.free_core[cells[inside, 1], cells[inside, 0]]
        return out

    def match(self, points_level: NDArray[np.float64], guess_xytheta: NDArray[np.float64]) -> MatchResult:
        """Register a 2.5D scan (level frame) against the active map, starting at ``guess``.

        Points in the level's free space (:meth:`dynamic_mask`) are left out first.
        """
        dynamic = self.dynamic_mask(points_level, guess_xytheta)
        n_dynamic = int(dynamic.sum())
        if n_dynamic:
            points_level = points_level[~dynamic]
        result = self._match(points_level, guess_xytheta)
        return replace(result, dynamic_points=n_dynamic) if n_dynamic else result

    def _match(self, points_level: NDArray[np.float64], guess_xytheta: NDArray[np.float64]) -> MatchResult:
        level = self.active
        if level.target is None or len(points_level) < self.cfg.icp.preprocess.min_points:
            return MatchResult(xytheta=guess_xytheta, covariance=None, accepted=False, fitness=0.0,
                               reason="no map yet" if level.target is None else "too few scan points")
        try:
            res = icp_2d(points_level, level.target, se2_from_xytheta(guess_xytheta), self.cfg.icp)
        except DataError as exc:  # e.g. too few points left after voxel downsampling
            return MatchResult(xytheta=guess_xytheta, covariance=None, accepted=False, fitness=0.0, reason=str(exc))
        xyt = xytheta_from_se2(res.T_target_source)
        # entering unmapped space the inlier *fraction* drops while the mapped part still pins the
        # pose: enough inlier pairs in absolute numbers also make a usable match
        inliers = res.fitness * len(points_level) / max(self.cfg.icp.preprocess.angular_step, 1)
        ok = bool(res) and (res.fitness >= self.cfg.min_fitness or
                            (res.fitness >= self.cfg.inlier_min_fitness
                             and min(inliers, res.n_pairs) >= self.cfg.min_inliers))
        reason = res.reason if not ok and not bool(res) else ("low fitness" if not ok else "ok")
        ratio, axis = ((float("nan"), None) if res.hessian is None
                       else translation_observability(res.hessian, xyt[:2]))
        degenerate = ratio < self.cfg.degeneracy_ratio
        if axis is not None and self.cfg.degeneracy_test == "normals":
            degenerate = self.facing_points(points_level, xyt, axis) < self.cfg.degeneracy_min_facing
        return MatchResult(xytheta=xyt, covariance=res.covariance, accepted=ok, fitness=float(res.fitness),
                           reason=reason, observability=ratio, degenerate_axis=axis if degenerate else None)

    def facing_points(self, points_level: NDArray[np.float64], xytheta: NDArray[np.float64],
                      axis: NDArray[np.float64]) -> int:
        """Scan points ``(M, 2)`` at pose ``xytheta`` with a map neighbour within the ICP reach whose
        normal is within ``acos(degeneracy_facing_cos)`` (60°) of ``axis`` ``(2,)`` (level frame): the points that constrain the pose
        along ``axis``."""
        target = self.active.target
        if target is None or not len(points_level):
            return 0
        _, idx = target.index.query(transform_points_2d(se2_from_xytheta(xytheta), points_level))
        idx = idx[idx >= 0]
        normals, usable = target.normals[idx], target.normal_ok[idx]
        return int((usable & (np.abs(normals @ np.asarray(axis)) >= self.cfg.degeneracy_facing_cos)).sum())

    def is_keyframe_pose(self, xytheta: NDArray[np.float64], last: NDArray[np.float64] | None = None) -> bool:
        """Whether pose ``xytheta`` is far enough from ``last`` (default: the last keyframe of the
        level; none yet: yes) to make a keyframe."""
        last = self._last_key if last is None else last
        if last is None:
            return True
        d = np.hypot(*(xytheta[:2] - last[:2]))
        a = abs(float(wrap_angle(xytheta[2] - last[2])))
        return not (d < self.cfg.keyframe_distance and a < self.cfg.keyframe_angle)

    def maybe_insert(self, points_level: NDArray[np.float64], xytheta: NDArray[np.float64], *,
                     force: bool = False) -> bool:
        """Add the scan as a keyframe when far enough from the last one (or ``force``)."""
        if not force and not self.is_keyframe_pose(xytheta):
            return False
        points_level = points_level[~self.dynamic_mask(points_level, xytheta)]
        if len(points_level) < self.cfg.min_keyframe_points:
            return False
        level = self.active
        world = transform_points_2d(se2_from_xytheta(xytheta), points_level)
        level.keyframes.append((np.asarray(xytheta, dtype=np.float64).copy(), points_level.copy()))
        old, sums, kept = level.points, level.sums, points_level
        if self.cfg.dynamic_rejection:
            stale = self._update_free_space(level, points_level, xytheta, np.vstack([old, world]))
            keep_old, keep_new = ~stale[:len(old)], ~stale[len(old):]
            old, world, kept = old[keep_old], world[keep_new], kept[keep_new]
            if self.cfg.map_point != "first":
                sums = sums[keep_old]
        if self.cfg.map_point != "first":
            ranges = np.hypot(kept[:, 0], kept[:, 1])
            weights = 1.0 / (self.cfg.map_sigma0 + self.cfg.map_sigma_per_m * ranges) ** 2
            if self.cfg.map_point == "mean":
                level.points, level.sums = voxel_mean_merge(old, sums, world, weights, self.cfg.voxel,
                                                            self.cfg.map_mean_max)
            else:
                level.points, level.sums = nearest_mean_merge(old, sums, world, weights, self.cfg.voxel,
                                                              self.cfg.map_mean_max, self.cfg.voxel)
        else:
            level.points = voxel_union(old, world, self.cfg.voxel)
        # only the normals near the points added or removed are computed again (the same normals
        # but for exact ties at the k-th neighbour distance, which real coordinates do not make)
        # a mean map point's returns weigh its pairs (WeightingConfig.target_count_prior)
        counts = (level.sums[:, 3] if self.cfg.map_point != "first" and self.cfg.icp.weighting.target_count_prior > 0
                  else None)
        level.target = build_target(level.points, search=self.cfg.search, dim=2, config=self.cfg.icp,
                                    previous=level.target, point_counts=counts)
        self._last_key = np.asarray(xytheta, dtype=np.float64).copy()
        return True

    def _update_free_space(self, level: LevelMap, points_level: NDArray[np.float64], xytheta: NDArray[np.float64],
                           merged: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Ray-cast the keyframe into the level's free-space grid; ``(M,)`` which of the map points
        ``merged`` ``(M, 2)`` now lie in free space (stale)."""
        if level.free is None:
            level.free = OccupancyGrid(OccupancyGridConfig(resolution=self.cfg.free_resolution,
                                                             grow_margin=self.cfg.free_grow_margin,
                                                             usable_range=self.cfg.free_usable_range))
        ranges = np.hypot(points_level[:, 0], points_level[:, 1])
        angles = np.arctan2(points_level[:, 1], points_level[:, 0])
        level.free.insert_scan(np.asarray(xytheta, dtype=np.float64), ranges, angles)
        free = level.free.log_odds < self.cfg.free_log_odds
        level.free_core = ndimage.binary_erosion(free, structure=np.ones((3, 3), dtype=bool), border_value=0)
        cells = level.free.cell_of(merged)
        ny, nx = free.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        stale = np.zeros(len(merged), dtype=bool)
        # the non-eroded grid on purpose: testing map points against free_core (as scan rejection does)
        # keeps more grazing wall points but scored worse on csail (horizontal ATE 4.24 -> 7.07 cm)
        stale[inside] = free[cells[inside, 1], cells[inside, 0]]
        return stale
