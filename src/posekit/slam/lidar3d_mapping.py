"""The 3D keyframe pose graph with max-mixture loop closures (the rover design's §4 in 3D).

:func:`map_keyframes` walks the keyframes (:mod:`posekit.slam.lidar3d_keyframes`) in order.  Each
new keyframe's pose is chained from the previous one's *optimised* pose with the odometry; its
loop candidates (:func:`posekit.slam.lidar3d_loops.loop_candidates`) are verified by registering
the submaps (:func:`~posekit.slam.lidar3d_loops.verify_loop`); after every new verified loop the
SE(3) graph (odometry edges with the per-metre model, loop edges with the fixed loop model) is
solved with :func:`posekit.graph.robust.robust_optimize` and ``MaxMixture`` (each loop a mixture of
its Gaussian and a null hypothesis; incremental, from a least-squares start over the pairwise-consistent
loops, :func:`solve_graph`), and the
optimised poses become the estimate the next gates use.  A final solve adds any loops a caller
injects (``extra_loops``: the false-loop test) and reports which loops the back-end accepted.

:func:`correct_trajectory` carries the keyframe corrections to every scan: the correction
``C = T_opt · T_odom⁻¹`` is interpolated on SE(3) between the two keyframes around a scan by
path length, and applied to the scan's odometry pose.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass

import numpy as np

from posekit.geometry.se3 import se3_interpolate, se3_inverse
from posekit.graph.consistency import pairwise_loop_support
from posekit.graph.init_chain import chain_initialize
from posekit.graph.robust import RobustOptions, robust_optimize
from posekit.graph.solver import SolverOptions, optimize
from posekit.slam.lidar3d_config import Lidar3dMappingConfig
from posekit.slam.lidar3d_keyframes import Keyframe, odometry_information, path_lengths
from posekit.slam.lidar3d_loops import (
    LoopCandidate,
    LoopVerification,
    loop_candidates,
    submap_target,
    verify_loop,
)
from posekit.types.posegraph import PoseGraph

__all__ = ["Lidar3dMapResult", "LoopEdge", "build_pose_graph", "correct_trajectory", "map_keyframes",
           "solve_graph"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LoopEdge:
    """A loop edge of the graph: keyframes ``i < j``, measured ``(4, 4)`` ``T_i_j``, and whether a
    caller injected it (not found by the candidate search)."""

    i: int
    j: int
    T_i_j: np.ndarray
    injected: bool = False


@dataclass(frozen=True, kw_only=True)
class Lidar3dMapResult:
    """What :func:`map_keyframes` produced.

    Attributes
    ----------
    keyframes
        The keyframes.
    T_world_keyframe
        ``(K, 4, 4)`` optimised keyframe poses (odometry frame; the first keyframe keeps its pose).
    graph
        The final pose graph (node ids = keyframe numbers) with the optimised poses.
    candidates, verifications
        Every proposed candidate, and the registration verdict on each.
    loops, loop_accepted
        The loop edges of the final graph and whether the back-end accepted each.
    solves, seconds
        Robust solves run, and the CPU time of the whole stage (s).
    """

    keyframes: list[Keyframe]
    T_world_keyframe: np.ndarray
    graph: PoseGraph
    candidates: list[LoopCandidate]
    verifications: list[LoopVerification]
    loops: list[LoopEdge]
    loop_accepted: np.ndarray
    solves: int
    seconds: float


def _loop_information(config: Lidar3dMappingConfig) -> np.ndarray:
    return np.diag([config.loop_sigma_translation ** -2] * 3 + [config.loop_sigma_rotation ** -2] * 3)


def build_pose_graph(keyframes: list[Keyframe], loops: list[LoopEdge], poses: np.ndarray,
                     config: Lidar3dMappingConfig) -> PoseGraph:
    """The SE(3) graph: one node per keyframe at ``poses`` ``(K, 4, 4)``, odometry edges between
    consecutive keyframes (per-metre model), one loop edge per ``loops`` entry (fixed model)."""
    n = len(keyframes)
    edges, meas, info = [], [], []
    for a, b in itertools.pairwise(keyframes):
        edges.append((a.number, b.number))
        meas.append(se3_inverse(a.T_odom_sensor) @ b.T_odom_sensor)
        info.append(odometry_information(b.distance - a.distance, config))
    loop_info = _loop_information(config)
    for loop in loops:
        edges.append((loop.i, loop.j))
        meas.append(loop.T_i_j)
        info.append(loop_info)
    is_loop = np.zeros(len(edges), dtype=bool)
    is_loop[n - 1:] = True
    return PoseGraph(dim=3, ids=np.arange(n), poses=poses, edges=np.asarray(edges, dtype=np.int64).reshape(-1, 2),
                     measurements=np.asarray(meas).reshape(-1, 4, 4), information=np.asarray(info).reshape(-1, 6, 6),
                     is_loop=is_loop)


def solve_graph(graph: PoseGraph, config: Lidar3dMappingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Optimise ``graph``; the ``(K, 4, 4)`` poses and the ``(L,)`` accepted flags of its loop edges.

    ``robust = max_mixture``: the start is a least-squares solve over the odometry and the loops
    that have a pairwise-consistent partner (:func:`posekit.graph.consistency.pairwise_loop_support`
    on the chained odometry, rank window ``loop_support_window``), which pulls in a lap closure that
    a kernel would reject from the odometry, and which an isolated false loop does not reach; then
    :func:`~posekit.graph.robust.robust_optimize` with ``MaxMixture`` (null weight
    ``mm_null_weight``) judges every loop from there.  ``none``: plain least squares.
    """
    if graph.num_edges == 0:
        return graph.poses.copy(), np.zeros(0, dtype=bool)
    start = graph.poses
    if config.robust == "max_mixture" and graph.is_loop.any():
        chained = chain_initialize(graph.subset_edges(~graph.is_loop), keep_roots=True)
        used = graph.is_loop & (pairwise_loop_support(graph, chained, window=config.loop_support_window) > 0)
        if used.any():
            start = optimize(graph.subset_edges(~graph.is_loop | used).with_poses(graph.poses), SolverOptions()).graph.poses
    options = RobustOptions(method="max_mixture" if config.robust == "max_mixture" else "none",
                            mm_null_weight=config.mm_null_weight, init="given")
    res = robust_optimize(graph.with_poses(start), options)
    poses = res.result.graph.poses
    poses = graph.poses[0] @ se3_inverse(poses[0]) @ poses  # the first keyframe stays where it was
    return poses, res.accepted[graph.is_loop].copy()


def _chain(est: np.ndarray, keyframes: list[Keyframe], j: int) -> None:
    a, b = keyframes[j - 1].T_odom_sensor, keyframes[j].T_odom_sensor
    est[j] = est[j - 1] @ (se3_inverse(a) @ b)


def map_keyframes(keyframes: list[Keyframe], config: Lidar3dMappingConfig | None = None, *,
                  extra_loops: list[LoopEdge] | None = None, progress=None) -> Lidar3dMapResult:
    """Loop closures and the optimised keyframe graph (module notes).

    Parameters
    ----------
    keyframes
        From :func:`posekit.slam.lidar3d_keyframes.build_keyframes`, in order.
    config
        :class:`~posekit.slam.lidar3d_config.Lidar3dMappingConfig`.
    extra_loops
        Loop edges added before the final solve without verification (to test the back-end).
    progress
        Optional object with ``update(done, total)``.
    """
    config = config or Lidar3dMappingConfig()
    c0 = time.process_time()
    n = len(keyframes)
    est = np.stack([kf.T_odom_sensor for kf in keyframes])
    distances = np.array([kf.distance for kf in keyframes])
    targets: dict = {}
    candidates: list[LoopCandidate] = []
    verifications: list[LoopVerification] = []
    loops: list[LoopEdge] = []
    solves = 0
    for j in range(n):
        if j > 0:
            _chain(est, keyframes, j)
        found = False
        for cand in loop_candidates(est[:, :3, 3], distances, j, config):
            candidates.append(cand)
            if cand.i not in targets:
                targets[cand.i] = submap_target(keyframes[cand.i].cloud, config)
            v = verify_loop(cand, keyframes[j].cloud, targets[cand.i], se3_inverse(est[cand.i]) @ est[j], config)
            verifications.append(v)
            if v.verified:
                loops.append(LoopEdge(i=cand.i, j=j, T_i_j=v.T_i_j))
                found = True
        if found:
            graph = build_pose_graph(keyframes[:j + 1], loops, est[:j + 1], config)
            est[:j + 1], _ = solve_graph(graph, config)
            solves += 1
        if progress is not None:
            progress.update(j + 1, n)
    loops = loops + list(extra_loops or [])
    graph = build_pose_graph(keyframes, loops, est, config)
    accepted = np.zeros(0, dtype=bool)
    if loops:
        est, accepted = solve_graph(graph, config)
        solves += 1
        graph = graph.with_poses(est)
    log.info("lidar map: %d keyframes, %d candidates, %d verified, %d of %d loops accepted", n, len(candidates),
             sum(v.verified for v in verifications), int(accepted.sum()), len(loops))
    return Lidar3dMapResult(keyframes=keyframes, T_world_keyframe=est, graph=graph, candidates=candidates,
                            verifications=verifications, loops=loops, loop_accepted=accepted, solves=solves,
                            seconds=time.process_time() - c0)


def correct_trajectory(odom_poses: np.ndarray, keyframes: list[Keyframe], T_world_keyframe: np.ndarray) -> np.ndarray:
    """``(S, 4, 4)`` every scan's pose corrected by the optimised keyframes (module notes).

    Parameters
    ----------
    odom_poses
        ``(S, 4, 4)`` odometry poses of all scans (the keyframes' ``scan`` index into them).
    keyframes, T_world_keyframe
        The keyframes and their ``(K, 4, 4)`` optimised poses.
    """
    odom = np.asarray(odom_poses, dtype=np.float64)
    kf_scan = np.array([kf.scan for kf in keyframes])
    corr = np.asarray(T_world_keyframe) @ se3_inverse(odom[kf_scan])  # (K, 4, 4)
    s = path_lengths(odom)
    s_kf = s[kf_scan]
    out = np.empty_like(odom)
    for k in range(len(odom)):
        b = int(np.searchsorted(kf_scan, k, side="right"))
        if b == 0:
            C = corr[0]
        elif b == len(kf_scan) or kf_scan[b - 1] == k:
            C = corr[b - 1]
        else:
            a = b - 1
            span = s_kf[b] - s_kf[a]
            alpha = (s[k] - s_kf[a]) / span if span > 0 else (k - kf_scan[a]) / (kf_scan[b] - kf_scan[a])
            C = se3_interpolate(corr[a], corr[b], float(alpha))
        out[k] = C @ odom[k]
    return out
