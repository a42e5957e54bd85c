"""The pose graph of each map level: keyframes, odometry edges, scan-matched loop closures.

Online, every scan is matched against its level's map, which already corrects drift whenever
the UAV returns to a mapped place.  The pose graph makes the loop closures explicit: each
keyframe is a node; consecutive keyframes are joined by their estimated relative pose; a
keyframe near an older, non-adjacent keyframe (``search_radius``, at least ``min_gap``
keyframes apart) is registered against it by point-to-line ICP, and a converged match with
high fitness whose correction is small becomes a loop-closure edge.  The graph is optimised
with max-mixture loop closures (a wrong closure is switched to its null hypothesis), and the
per-floor maps are re-rendered from the optimised keyframe poses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from posekit.geometry.se2 import se2_from_xytheta, xytheta_between, xytheta_from_se2
from posekit.graph.robust import RobustMethod, RobustOptions, robust_optimize
from posekit.registration import IcpConfig, Target, build_target, icp_2d
from posekit.registration.config import ConvergenceConfig, PreprocessConfig, SearchConfig
from posekit.types.posegraph import PoseGraph
from posekit.uav.slam import LevelMap, MultiLevelScanMap

__all__ = ["LevelGraphOutcome", "LoopClosureConfig", "RobustMethod", "level_pose_graph", "optimise_level_graphs",
           "register_keyframe"]

#: The ``method`` values :class:`posekit.graph.robust.RobustOptions` accepts.


def _icp_config() -> IcpConfig:
    """ICP of one keyframe against an older one (the default of :attr:`LoopClosureConfig.icp`)."""
    return IcpConfig(preprocess=PreprocessConfig(voxel_size=0.05, min_points=30),
                     search=SearchConfig(backend="kdtree", max_distance=0.4),
                     convergence=ConvergenceConfig(max_iterations=30, translation_tol=1e-5, rotation_tol=1e-5))


@dataclass(frozen=True)
class LoopClosureConfig:
    """Which keyframe pairs are tried as loop closures, which are kept, and the edge noise."""

    enabled: bool = True
    search_radius: float = 1.0  # m between keyframe positions
    min_gap: int = 40  # keyframes between the two ends of a loop
    every: int = 3  # try a closure from every k-th keyframe
    min_fitness: float = 0.7
    max_correction_xy: float = 0.3  # m: larger disagreements with the estimate are not trusted
    max_correction_yaw: float = np.radians(5.0)
    odom_sigma_xy: float = 0.01
    odom_sigma_yaw: float = np.radians(0.3)
    loop_sigma_xy: float = 0.02
    loop_sigma_yaw: float = np.radians(0.5)
    min_keyframes: int = 3  # levels with fewer keyframes get no pose graph
    robust_method: RobustMethod = "max_mixture"  # how wrong closures are rejected (see posekit.graph.robust)
    icp: IcpConfig = field(default_factory=_icp_config)  # keyframe-to-keyframe registration


@dataclass(frozen=True, kw_only=True)
class LevelGraphOutcome:
    """What the pose graph of one map level did (a row of ``metrics.json``'s ``pose_graphs``)."""

    level: int
    keyframes: int
    closures_found: int
    closures_accepted: int
    chi2_before: float
    chi2_after: float
    max_keyframe_shift: float  # m: how far the optimisation moved a keyframe
    time_s: float


def register_keyframe(scan: NDArray[np.float64], target: Target, guess: NDArray[np.float64],
                      cfg: LoopClosureConfig) -> NDArray[np.float64] | None:
    """The measured ``(x, y, ψ)`` of a keyframe's ``scan`` ``(M, 2)`` in ``target``'s frame, by ICP
    from ``guess``; ``None`` below ``cfg.min_fitness`` or farther from the guess than
    ``cfg.max_correction_xy`` / ``cfg.max_correction_yaw``."""
    res = icp_2d(scan, target, se2_from_xytheta(guess), cfg.icp)
    if not res or res.fitness < cfg.min_fitness:
        return None
    meas = xytheta_from_se2(res.T_target_source)
    corr = xytheta_between(guess, meas)
    if np.hypot(*corr[:2]) > cfg.max_correction_xy or abs(corr[2]) > cfg.max_correction_yaw:
        return None
    return meas


def _closures(level: LevelMap, cfg: LoopClosureConfig) -> list[tuple[int, int, NDArray[np.float64]]]:
    poses = np.array([p for p, _ in level.keyframes])
    found = []
    targets: dict[int, Target] = {}
    for j in range(cfg.min_gap, len(poses), cfg.every):
        older = poses[: j - cfg.min_gap + 1]
        d = np.hypot(*(older[:, :2] - poses[j, :2]).T)
        i = int(np.argmin(d))
        if d[i] > cfg.search_radius:
            continue
        if i not in targets:
            targets[i] = build_target(level.keyframes[i][1], dim=2, config=cfg.icp)
        meas = register_keyframe(level.keyframes[j][1], targets[i], xytheta_between(poses[i], poses[j]), cfg)
        if meas is not None:
            found.append((i, j, meas))
    return found


def level_pose_graph(level: LevelMap, closures: list[tuple[int, int, NDArray[np.float64]]],
                     cfg: LoopClosureConfig) -> PoseGraph:
    """The pose graph of ``level``'s keyframes: consecutive keyframes joined by their estimated
    relative pose (``cfg.odom_sigma_*``), and each ``(i, j, measured T_i_j as (x, y, ψ))`` of
    ``closures`` as a loop edge (``cfg.loop_sigma_*``); no node fixed (the solver holds the first)."""
    poses = np.array([p for p, _ in level.keyframes])
    n = len(poses)
    odo = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    rel = xytheta_between(poses[:-1], poses[1:])
    info_odo = np.diag([cfg.odom_sigma_xy**-2, cfg.odom_sigma_xy**-2, cfg.odom_sigma_yaw**-2])
    info_loop = np.diag([cfg.loop_sigma_xy**-2, cfg.loop_sigma_xy**-2, cfg.loop_sigma_yaw**-2])
    edges = np.vstack([odo] + ([np.array([(i, j) for i, j, _ in closures])] if closures else []))
    meas = np.concatenate([rel] + ([np.array([m for _, _, m in closures])] if closures else []))
    info = np.concatenate([np.repeat(info_odo[None], n - 1, axis=0), np.repeat(info_loop[None], len(closures), axis=0)])
    is_loop = np.r_[np.zeros(n - 1, dtype=bool), np.ones(len(closures), dtype=bool)]
    return PoseGraph(dim=2, ids=np.arange(n, dtype=np.int64), poses=se2_from_xytheta(poses),
                     edges=edges.astype(np.int64), measurements=se2_from_xytheta(meas), information=info,
                     is_loop=is_loop)


def _optimise_level(level: LevelMap, cfg: LoopClosureConfig) -> LevelGraphOutcome:
    """Close the loops of one level, optimise its graph and move its keyframes (in place)."""
    t0 = time.perf_counter()
    if not cfg.enabled or len(level.keyframes) < cfg.min_keyframes:
        return LevelGraphOutcome(level=level.index, keyframes=len(level.keyframes), closures_found=0,
                                 closures_accepted=0, chi2_before=0.0, chi2_after=0.0, max_keyframe_shift=0.0,
                                 time_s=0.0)
    closures = _closures(level, cfg)
    graph = level_pose_graph(level, closures, cfg)
    robust = robust_optimize(graph, RobustOptions(method=cfg.robust_method))
    new = xytheta_from_se2(robust.result.graph.poses)
    old = np.array([p for p, _ in level.keyframes])
    shift = float(np.hypot(*(new[:, :2] - old[:, :2]).T).max())
    level.keyframes = [(new[k], pts) for k, (_, pts) in enumerate(level.keyframes)]
    accepted = int(robust.accepted[graph.is_loop].sum())
    return LevelGraphOutcome(level=level.index, keyframes=len(old), closures_found=len(closures),
                             closures_accepted=accepted, chi2_before=float(robust.result.chi2_initial),
                             chi2_after=float(robust.result.chi2_final), max_keyframe_shift=shift,
                             time_s=time.perf_counter() - t0)


def optimise_level_graphs(scan_map: MultiLevelScanMap,
                          cfg: LoopClosureConfig | None = None) -> list[LevelGraphOutcome]:
    """Find loop closures, optimise each level's graph and move its keyframes (in place).

    Parameters
    ----------
    scan_map
        The estimator's per-storey maps; their keyframe poses are replaced by the optimised ones.
    cfg
        Loop-closure settings (defaults: :class:`LoopClosureConfig`).

    Returns
    -------
    list[LevelGraphOutcome]
        One outcome per map level, in level order.
    """
    cfg = cfg or LoopClosureConfig()
    return [_optimise_level(level, cfg) for level in scan_map.levels]
