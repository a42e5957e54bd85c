"""Incremental scan-to-map SLAM on a multi-level map (one map level per storey).

Each storey has a point map made of keyframe scans (2.5D-projected, placed at their
estimated poses, voxel-downsampled) and a search structure over it (the Chetverikov boxing
grid by default, see :mod:`posekit.registration.search_boxing`).  Every scan is matched against
the map of its storey, which closes loops implicitly whenever the UAV comes back to a mapped
place; a scan becomes a keyframe after enough motion.  A new storey starts an empty level
anchored at the current pose (the floor transition reported by the altitude module).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_from_se2
from posekit.registration import IcpConfig, build_target, icp_2d
from posekit.registration.config import (
    ConvergenceConfig,
    CovarianceConfig,
    MinimizerConfig,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
)

__all__ = ["LevelMap", "MatchResult", "MultiLevelScanMap", "ScanMapConfig"]


def _default_icp() -> IcpConfig:
    return IcpConfig(
        preprocess=PreprocessConfig(voxel_size=0.08, target_voxel_size=0.05, min_points=30),
        search=SearchConfig(backend="boxing", max_distance=0.25),
        rejection=RejectionConfig(kind="none"),  # the 0.25 m search reach and the Cauchy kernel suffice
        convergence=ConvergenceConfig(max_iterations=20, translation_tol=1e-4, rotation_tol=1e-4, min_fitness=0.1),
        # a good prior (the EKF) allows a tight kernel: wrong pairs at the edge of the mapped area
        # then pull little; no degeneracy inflation (the Censi covariance itself is used)
        minimizer=MinimizerConfig(kernel="cauchy", kernel_scale=0.05),
        covariance=CovarianceConfig(sigma=0.02, noise_model="isotropic", degeneracy_ratio=0.0),
    )


@dataclass(frozen=True)
class ScanMapConfig:
    voxel: float = 0.05  # m, map resolution
    keyframe_distance: float = 0.25  # m
    keyframe_angle: float = np.radians(8.0)
    min_fitness: float = 0.3  # fraction of scan points matched (new areas are partly unmapped) ...
    min_inliers: int = 40  # ... or this many matched points
    search: str = "kdtree"
    icp: IcpConfig = field(default_factory=_default_icp)
    inlier_min_fitness: float = 0.1  # the least fitness with which min_inliers matched points still count
    level_tolerance: float = 0.5  # m: floor heights closer than this belong to the same map level
    min_keyframe_points: int = 10  # scans with fewer points do not become keyframes


@dataclass(kw_only=True)
class LevelMap:
    """The map of one storey."""

    index: int
    z_floor: float
    points: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 2)))
    keyframes: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=list)
    target: object | None = None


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
    """

    xytheta: NDArray[np.float64]
    covariance: NDArray[np.float64] | None
    accepted: bool
    fitness: float
    reason: str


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

    def match(self, points_level: NDArray[np.float64], guess_xytheta: NDArray[np.float64]) -> MatchResult:
        """Register a 2.5D scan (level frame) against the active map, starting at ``guess``."""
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
        return MatchResult(xytheta=xyt, covariance=res.covariance, accepted=ok, fitness=float(res.fitness),
                           reason=reason)

    def maybe_insert(self, points_level: NDArray[np.float64], xytheta: NDArray[np.float64], *,
                     force: bool = False) -> bool:
        """Add the scan as a keyframe when far enough from the last one (or ``force``)."""
        if self._last_key is not None and not force:
            d = np.hypot(*(xytheta[:2] - self._last_key[:2]))
            a = abs((xytheta[2] - self._last_key[2] + np.pi) % (2 * np.pi) - np.pi)
            if d < self.cfg.keyframe_distance and a < self.cfg.keyframe_angle:
                return False
        if len(points_level) < self.cfg.min_keyframe_points:
            return False
        level = self.active
        world = transform_points_2d(se2_from_xytheta(xytheta), points_level)
        level.keyframes.append((np.asarray(xytheta, dtype=np.float64).copy(), points_level.copy()))
        merged = np.vstack([level.points, world])
        keys = np.floor(merged / self.cfg.voxel).astype(np.int64)
        _, first = np.unique(keys, axis=0, return_index=True)
        level.points = merged[np.sort(first)]
        level.target = build_target(level.points, search=self.cfg.search, dim=2, config=self.cfg.icp)
        self._last_key = np.asarray(xytheta, dtype=np.float64).copy()
        return True
