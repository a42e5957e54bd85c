"""2D graph SLAM: local-map odometry -> keyframes -> online pose graph -> loop closures -> robust back-end.

Per scan (in log order):

1. the scan is registered against the local map (:class:`~posekit.odometry.local_map.LocalMapOdometry`,
   the rover's Algorithm 1) starting from the wheel-odometry increment, or from a
   constant-velocity guess when the log has no odometry (scan matching only);
2. when the matched pose moved far enough since the last keyframe the scan becomes a node,
   joined to the previous node by the odometry edge (:mod:`posekit.slam.keyframes`);
3. candidates among older nodes are drawn from the graph's relative uncertainty, which grows
   with the loop, and the estimated distance (:mod:`posekit.slam.loop_candidates`), verified by
   branch-and-bound correlative matching against a submap over a window of that uncertainty and
   refined by ICP (:mod:`posekit.slam.loop_closure`), then re-fitted against the candidate's own
   neighbourhood only (the *local check*: a closure fitted to a bent submap moves and is rejected);
4. a verified closure with a small correction enters the graph at once; one with a large
   correction (the end of a long loop) waits for an independent second closure that agrees with
   it (:mod:`posekit.slam.closure_gate`), and the pair is solved once without the kernel; the
   graph is re-optimised incrementally (warm start, max-mixture kernel on loop edges by default,
   :class:`~posekit.graph.incremental.IncrementalOptimizer`);
5. at the end (or when stopped) a final robust optimisation from the online estimate gives the
   keyframe poses and the verdict on each closure; every scan's pose is its keyframe's pose composed with the odometry
   motion since that keyframe and a share of the correction of the edge to the next keyframe
   (:func:`~posekit.slam.keyframes.scan_poses`).

:class:`SlamPipeline` is streaming: :meth:`SlamPipeline.process` takes one scan at a time and
:meth:`SlamPipeline.result` may be called at any moment (e.g. after Ctrl-C) for what was done.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import (
    se2_from_xytheta,
    se2_inverse,
    transform_points_2d,
    xytheta_between,
    xytheta_compose,
    xytheta_from_se2,
    xytheta_inverse,
)
from posekit.graph.incremental import IncrementalOptimizer
from posekit.graph.robust import RobustOptions, RobustResult, robust_method, robust_optimize
from posekit.graph.solver import SolverOptions, optimize
from posekit.odometry.local_map import LocalMapOdometry
from posekit.odometry.pipeline import OdometryInputs
from posekit.registration import build_target, icp_2d
from posekit.slam.closure_gate import PendingClosure, closure_disagreement, innovation_chi2, predicted_pose
from posekit.slam.config import SlamConfig
from posekit.slam.counters import SlamCounts
from posekit.slam.keyframes import Keyframe, KeyframeSelector, odometry_edge_information, scan_poses
from posekit.slam.loop_candidates import edge_variances, find_candidates, path_uncertainty
from posekit.slam.loop_closure import ClosureResult, verify_closure
from posekit.types.posegraph import PoseGraph
from posekit.types.scan import LaserScan
from posekit.types.trajectory import Trajectory
from posekit.util.progress import Progress, report

__all__ = ["ClosureAttempt", "SlamPipeline", "SlamResult", "run_slam"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ClosureAttempt:
    """One verified candidate: nodes ``(candidate, new)``, verdicts, scores and the measured pose."""

    candidate: int
    new: int
    verified: bool
    reason: str
    score: float
    fitness: float
    T_candidate_new: np.ndarray
    seconds: float
    in_graph: bool = False  # finally accepted by the robust back-end (set by result())
    sigma_xy: float = float("nan")  # ICP std along the weakest translation axis (m)
    sigma_theta: float = float("nan")  # ICP rotation std (rad)


@dataclass(kw_only=True)
class SlamResult:
    """What a SLAM run produced.

    Attributes
    ----------
    times
        ``(N,)`` times of the processed scans (s).
    poses_xytheta
        ``(N, 3)`` optimised laser poses of every processed scan (world = first keyframe's
        odometry frame).
    odometry_xytheta
        ``(N, 3)`` local-map odometry poses (before loop closure).
    keyframes
        The graph's nodes.
    graph
        The final pose graph (optimised poses); loop edges are the verified closures.
    accepted
        ``(M,)`` bool per graph edge: odometry, or a loop closure kept by the robust back-end.
    attempts
        Every verified candidate with its outcome.
    counts
        Every counter of the run (:class:`~posekit.slam.counters.SlamCounts`: scans, keyframes,
        candidates, closures, odometry status ...); ``counts.to_dict()`` is what ``metrics.json``
        holds.
    messages
        Warnings about the input (time gaps, empty scans...).
    timings
        Seconds per stage.
    interrupted
        True when :meth:`SlamPipeline.result` was called before the last scan.
    scan_keyframe
        ``(N,)`` index of the last keyframe at or before each scan.
    laser_in_base_xytheta
        ``(3,)`` ``T_base_laser`` of the log (see :attr:`trajectory`'s ``frame="base"``).
    """

    times: np.ndarray
    poses_xytheta: np.ndarray
    odometry_xytheta: np.ndarray
    keyframes: list[Keyframe]
    graph: PoseGraph | None
    accepted: np.ndarray
    attempts: list[ClosureAttempt]
    counts: SlamCounts
    messages: list[str]
    timings: dict
    interrupted: bool = False
    scan_keyframe: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    laser_in_base_xytheta: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def trajectory(self, frame: str = "laser") -> Trajectory:
        """The poses as an SE(2) :class:`~posekit.types.trajectory.Trajectory` (sorted by time).

        ``frame="laser"``: ``T_world_laser`` as estimated; ``"base"``: the robot's ``T_world_base``
        (REP-105 ``base_link``), the laser poses composed with the inverse of
        :attr:`laser_in_base_xytheta` -- what robot ground truth (Kümmerle relations) describes.
        """
        if frame not in ("laser", "base"):
            raise DataError(f"trajectory frame must be 'laser' or 'base', got {frame!r}")
        order = np.argsort(self.times, kind="stable")
        times = self.times[order]
        keep = np.concatenate(([True], np.diff(times) > 0))
        poses = self.poses_xytheta[order][keep]
        if frame == "base":
            poses = xytheta_compose(poses, xytheta_inverse(self.laser_in_base_xytheta))
        return Trajectory.from_xytheta(times[keep], poses)

    @property
    def loop_closures(self) -> list[ClosureAttempt]:
        """Closures in the final graph (kept by the robust back-end)."""
        return [a for a in self.attempts if a.in_graph]


class SlamPipeline:
    """Streaming 2D graph SLAM; call :meth:`process` per scan, then :meth:`result`."""

    def __init__(self, config: SlamConfig | None = None, *, has_odometry: bool = True) -> None:
        self.config = config or SlamConfig()
        cfg = self.config
        self.has_odometry = has_odometry
        self.odometry = LocalMapOdometry(cfg.odometry)
        self.selector = KeyframeSelector(cfg.keyframes)
        robust = RobustOptions(method=robust_method(cfg.backend.robust))
        solver = SolverOptions(max_iterations=cfg.backend.iterations, rel_tol=cfg.backend.rel_tol)
        self.backend = IncrementalOptimizer(2, solver, robust if cfg.backend.robust != "none" else None)
        self.keyframes: list[Keyframe] = []
        self.estimates: list[np.ndarray] = []  # (3,) current estimate per node
        self.edges: list[tuple[int, int]] = []
        self.edge_var: list[tuple[float, float, float]] = []  # per edge: (var_xy m², var_theta rad², length m)
        self.attempts: list[ClosureAttempt] = []
        self.times: list[float] = []
        self.odo_poses: list[np.ndarray] = []
        self.scan_keyframe: list[int] = []
        self.messages: list[str] = []
        self.counts = SlamCounts()
        self.timings = {"odometry": 0.0, "loop_closure": 0.0, "optimization": 0.0}
        self._last_motion = np.zeros(3)
        self._last_time: float | None = None
        self._path = 0.0
        self._pending = 0
        self._skip = 0
        self._waiting: list[PendingClosure] = []
        self.laser_in_base_xytheta = np.zeros(3)  # T_base_laser, set by run_slam from the inputs
        self.total_scans: int | None = None

    # ------------------------------------------------------------------ per scan
    def process(self, index: int, time_s: float, scan: LaserScan, increment: np.ndarray | None) -> None:
        """Process one scan.

        Parameters
        ----------
        index
            Scan index (for messages).
        time_s
            Scan time (s).
        scan
            The scan.
        increment
            ``(3,)`` odometry motion since the previous scan (previous laser frame), or ``None``
            for scan matching only (constant-velocity prediction).
        """
        cfg = self.config
        points = scan.points()
        if len(points) == 0:
            self.counts.no_returns += 1
            if self.counts.no_returns <= 3:
                self.messages.append(f"scan {index} (t={time_s:.3f} s) has no valid return "
                                     f"(all {scan.beam_count} readings at max range or invalid): odometry used")
        last_time = self._last_time
        gap = (last_time is not None and np.isfinite(time_s)
               and abs(time_s - last_time) > cfg.keyframes.max_time_gap)
        if gap and last_time is not None:
            self.counts.time_gaps += 1
            self.messages.append(f"time gap of {time_s - last_time:.1f} s before scan {index} "
                                 f"(t={time_s:.3f} s): " + ("odometry bridges it" if increment is not None
                                                              else "no odometry: assuming no motion"))
        if increment is None:
            increment = np.zeros(3) if gap else self._last_motion
        self._last_time = time_s if np.isfinite(time_s) else self._last_time
        t0 = time.perf_counter()
        prev = self.odometry.pose
        step = self.odometry.step(index, time_s, points, np.asarray(increment, dtype=np.float64))
        self.timings["odometry"] += time.perf_counter() - t0
        status = self.counts.odometry_status
        status[step.status] = status.get(step.status, 0) + 1
        pose = self._odometry_pose()
        if prev is not None:
            self._last_motion = xytheta_between(prev, pose)
            self._path += float(np.hypot(*self._last_motion[:2]))
        self.times.append(float(time_s))
        self.odo_poses.append(pose)
        self.counts.scans += 1
        if self.selector.is_keyframe(pose, len(points)):
            self._add_keyframe(len(self.odo_poses) - 1, float(time_s), pose, points)
        self.scan_keyframe.append(len(self.keyframes) - 1)

    def _odometry_pose(self) -> np.ndarray:
        """A copy of the odometry's current ``(3,)`` pose (every odometry step sets one).

        Raises
        ------
        DataError
            The odometry has processed no scan yet.
        """
        pose = self.odometry.pose
        if pose is None:
            raise DataError("the SLAM odometry has no pose yet: process a scan first")
        return pose.copy()

    def _add_keyframe(self, scan_index: int, time_s: float, pose: np.ndarray, points: np.ndarray) -> None:
        cfg = self.config
        node = len(self.keyframes)
        kf = Keyframe(node=node, scan_index=scan_index, time=time_s, odometry_pose=pose, points=points,
                      path_length=self._path)
        self.keyframes.append(kf)
        self.counts.keyframes += 1
        if node == 0:
            self.backend.add_node(0, se2_from_xytheta(pose))
            self.estimates.append(pose.copy())
            return
        prev = self.keyframes[node - 1]
        delta = xytheta_between(prev.odometry_pose, pose)
        info = odometry_edge_information(delta, cfg.keyframes)
        if cfg.keyframes.refine_edges:
            t0 = time.perf_counter()
            delta = self._refine_edge(node, delta)
            self.timings["edge_refinement"] = self.timings.get("edge_refinement", 0.0) + time.perf_counter() - t0
        self.backend.add_node(node)
        self.backend.add_edge(node - 1, node, se2_from_xytheta(delta), info, is_loop=False)
        self.estimates.append(xytheta_compose(self.estimates[-1], delta))
        self.edges.append((node - 1, node))
        self.edge_var.append((*edge_variances(info), float(np.hypot(delta[0], delta[1]))))
        if cfg.loop.enabled:
            t0 = time.perf_counter()
            self._search_loops(node)
            self.timings["loop_closure"] += time.perf_counter() - t0
        if self._pending >= cfg.backend.optimize_every:
            self._optimize()

    def _refine_edge(self, node: int, delta: np.ndarray) -> np.ndarray:
        """The odometry edge ``(3,)`` into ``node``, re-measured against the previous keyframes' scans."""
        cfg = self.config.keyframes
        prev = node - 1
        target_pts = self._points_in(prev, range(max(0, prev - cfg.refine_nodes + 1), prev + 1))
        try:
            icp = icp_2d(self.keyframes[node].points, build_target(target_pts, config=cfg.refine_icp),
                         se2_from_xytheta(delta), cfg.refine_icp)
        except DataError:
            self.counts.edges_kept += 1
            return delta
        refined = xytheta_from_se2(icp.T_target_source)
        shift = xytheta_between(delta, refined)
        if (not icp or icp.degenerate or icp.fitness < cfg.refine_min_fitness
                or np.hypot(shift[0], shift[1]) > cfg.refine_max_shift_xy or abs(shift[2]) > cfg.refine_max_shift_theta):
            self.counts.edges_kept += 1
            return delta
        self.counts.edges_refined += 1
        return refined

    # ------------------------------------------------------------------ loop closure
    def _points_in(self, frame: int, nodes: range) -> np.ndarray:
        """Scan points of ``nodes`` in the laser frame of node ``frame`` (current estimates)."""
        T_frame_world = se2_inverse(se2_from_xytheta(self.estimates[frame]))
        parts = [transform_points_2d(T_frame_world @ se2_from_xytheta(self.estimates[n]), self.keyframes[n].points)
                 for n in nodes]
        return np.concatenate(parts)

    def _search_loops(self, new: int) -> None:
        cfg = self.config.loop
        self._expire_pending(new)
        if self._skip > 0:
            self._skip -= 1
            return
        if new % max(cfg.every_n_nodes, 1):
            return
        est = np.array(self.estimates)
        if self._waiting and self._search_predicted(new, est):
            return
        ev = np.array(self.edge_var, dtype=np.float64).reshape(-1, 3)
        unc = path_uncertainty(len(est), np.array(self.edges, dtype=np.int64).reshape(-1, 2), ev[:, 0], ev[:, 1],
                               ev[:, 2], new, lever_arm=cfg.lever_arm)
        path = np.array([k.path_length for k in self.keyframes])
        cands = find_candidates(new, est, path, unc.sigma_xy**2, cfg)
        self.counts.candidates += len(cands)
        if not cands:
            return
        src = self._points_in(new, range(max(0, new - cfg.source_nodes), new + 1))
        for cand in cands:
            j = cand.node
            T_guess = se2_inverse(se2_from_xytheta(est[j])) @ se2_from_xytheta(est[new])
            win = float(np.clip(cfg.sigma_gate * cand.sigma, cfg.min_window_xy, cfg.max_window_xy))
            win_th = float(np.clip(cfg.sigma_gate * unc.sigma_theta[j], cfg.min_window_theta, cfg.max_window_theta))
            res, k = self._verify(j, new, src, T_guess, win, win_th)
            if res.accepted and self._admit(j, new, res.T_candidate_new, k, est):
                return

    def _verify(self, j: int, new: int, src: np.ndarray, T_guess: np.ndarray, win: float,
                win_th: float) -> tuple[ClosureResult, int]:
        """Correlative match + ICP of ``src`` against node ``j``'s submap, then the optional checks;
        records the attempt and returns ``(result, attempt index)``."""
        cfg = self.config.loop
        n = len(self.keyframes)
        sub = self._points_in(j, range(max(0, j - cfg.submap_nodes), min(n - 1 - cfg.min_node_gap // 2, j + cfg.submap_nodes) + 1))
        res = verify_closure(src, sub, T_guess, window_xy=win, window_theta=win_th, loop=cfg,
                             correlative=self.config.correlative)
        if res.accepted and cfg.reverse_check:
            res = self._reverse_check(j, new, res)
        if res.accepted and cfg.local_check:
            res = self._local_check(j, new, src, res)
        self.attempts.append(ClosureAttempt(candidate=j, new=new, verified=res.accepted, reason=res.reason,
                                            score=res.score, fitness=res.fitness,
                                            T_candidate_new=res.T_candidate_new, seconds=res.seconds,
                                            sigma_xy=res.sigma_xy, sigma_theta=res.sigma_theta))
        return res, len(self.attempts) - 1

    def _closure_information(self) -> np.ndarray:
        cfg = self.config.loop
        return np.diag([1 / cfg.sigma_xy**2, 1 / cfg.sigma_xy**2, 1 / cfg.sigma_theta**2])

    def _admit(self, j: int, new: int, T: np.ndarray, attempt: int, est: np.ndarray) -> bool:
        """A verified closure: into the back-end when its correction is small, else held until a
        second closure agrees (:mod:`posekit.slam.closure_gate`).  True when an edge was added."""
        cfg = self.config.loop
        info = self._closure_information()
        chi2 = innovation_chi2(est[j], est[new], T, info)
        if chi2 <= cfg.direct_chi2:
            self._add_closure(j, new, T, info)
            return True
        candidate = PendingClosure(candidate=j, new=new, T_candidate_new=T, information=info, attempt=attempt,
                                   chi2=chi2)
        for other in self._waiting:
            if new - other.new > cfg.source_nodes and self._agrees(other, j, new, T, est)[0]:
                self._confirm(other, candidate)
                return True
        self.counts.closures_waiting += 1
        self.attempts[attempt] = replace(self.attempts[attempt], reason=f"large correction (chi2 {chi2:.0f}): "
                                         "waiting for a second closure")
        self._waiting.append(candidate)
        return False

    def _agrees(self, pending: PendingClosure, j: int, new: int, T: np.ndarray,
                est: np.ndarray) -> tuple[bool, float, float]:
        """``(agrees, dxy, dtheta)``: the cycle of ``pending`` and the closure ``j -> new`` (``T``)."""
        cfg = self.config.loop
        dxy, dth = closure_disagreement(pending, j, new, T, est)
        return dxy <= cfg.confirm_max_xy and dth <= cfg.confirm_max_theta, dxy, dth

    def _search_predicted(self, new: int, est: np.ndarray) -> bool:
        """Verify ``new`` against the older nodes where a waiting closure says it now is; True when
        a closure was confirmed."""
        cfg = self.config.loop
        src = self._points_in(new, range(max(0, new - cfg.source_nodes), new + 1))
        path = np.array([k.path_length for k in self.keyframes])
        for pending in list(self._waiting):
            if new - pending.new <= cfg.source_nodes:  # would share source scans with it
                continue
            P = predicted_pose(pending, est, new)
            # the usual candidate rules around the predicted pose, within search_radius of it
            moved = est.copy()
            moved[new] = P
            cands = find_candidates(new, moved, path, np.zeros(len(est)), cfg)
            self.counts.candidates += len(cands)
            for cand in cands:
                j = cand.node
                T_guess = se2_inverse(se2_from_xytheta(est[j])) @ se2_from_xytheta(P)
                res, a = self._verify(j, new, src, T_guess, cfg.confirm_window_xy, cfg.confirm_window_theta)
                if not res.accepted:
                    continue
                agrees, dxy, dth = self._agrees(pending, j, new, res.T_candidate_new, est)
                if agrees:
                    info = self._closure_information()
                    chi2 = innovation_chi2(est[j], est[new], res.T_candidate_new, info)
                    self._confirm(pending, PendingClosure(candidate=j, new=new, T_candidate_new=res.T_candidate_new,
                                                          information=info, attempt=a, chi2=chi2))
                    return True
                self.attempts[a] = replace(self.attempts[a], verified=False,
                                           reason=f"disagrees with the waiting closure {pending.candidate}->"
                                                  f"{pending.new} by {dxy:.3f} m, {dth:.3f} rad")
        return False

    def _confirm(self, a: PendingClosure, b: PendingClosure) -> None:
        """Two closures that agree: both into the graph, solved once without the kernel."""
        self._waiting = [p for p in self._waiting if p is not a and p is not b]
        first = self.backend.num_edges
        for p in (a, b):
            self.attempts[p.attempt] = replace(self.attempts[p.attempt], verified=True, reason="")
            self._add_closure(p.candidate, p.new, p.T_candidate_new, p.information)
        self.counts.closures_confirmed += 2
        t0 = time.perf_counter()
        res = self.backend.optimize(unweighted=[first, first + 1], max_iterations=self.config.backend.final_iterations)
        self.estimates = list(xytheta_from_se2(res.graph.poses))
        self.counts.optimizations += 1
        self.timings["optimization"] += time.perf_counter() - t0

    def _add_closure(self, j: int, new: int, T: np.ndarray, info: np.ndarray) -> None:
        self.counts.verified += 1
        self.backend.add_edge(j, new, T, info, is_loop=True)
        self.edges.append((j, new))
        self.edge_var.append((*edge_variances(info), float(np.hypot(T[0, 2], T[1, 2]))))
        self._pending += 1
        self._skip = self.config.loop.skip_after_accept

    def _expire_pending(self, new: int) -> None:
        keep = []
        for p in self._waiting:
            if new - p.new > self.config.loop.confirm_nodes:
                self.counts.closures_unconfirmed += 1
                self.attempts[p.attempt] = replace(self.attempts[p.attempt], verified=False,
                                                   reason=f"large correction (chi2 {p.chi2:.0f}) that no later "
                                                          "closure confirmed")
            else:
                keep.append(p)
        self._waiting = keep

    def _local_check(self, j: int, new: int, src: np.ndarray, res: ClosureResult) -> ClosureResult:
        """Re-fit the closure against the candidate's own neighbourhood; reject it when that disagrees."""
        cfg = self.config.loop
        k = cfg.local_check_nodes
        t0 = time.perf_counter()
        target = self._points_in(j, range(max(0, j - k), min(new - 1, j + k) + 1))
        try:
            icp = icp_2d(src, build_target(target, config=cfg.local_check_icp), res.T_candidate_new,
                         cfg.local_check_icp)
        except DataError:
            icp = None
        seconds = res.seconds + time.perf_counter() - t0
        if icp is None or not icp or icp.fitness < cfg.local_min_fitness:  # too little overlap to tell
            self.counts.local_check_uninformative += 1
            return replace(res, seconds=seconds)
        d = xytheta_from_se2(se2_inverse(res.T_candidate_new) @ icp.T_target_source)
        if np.hypot(d[0], d[1]) > cfg.local_max_xy or abs(d[2]) > cfg.local_max_theta:
            return replace(res, accepted=False, seconds=seconds,
                           reason=f"local check moved {np.hypot(d[0], d[1]):.3f} m, {abs(d[2]):.3f} rad")
        return replace(res, seconds=seconds)

    def _reverse_check(self, j: int, new: int, res: ClosureResult) -> ClosureResult:
        """Match the candidate's scans into the new node's recent submap; both directions must agree."""
        cfg = self.config.loop
        src = self._points_in(j, range(max(0, j - cfg.source_nodes), j + 1))
        sub = self._points_in(new, range(max(0, new - 2 * cfg.submap_nodes), new + 1))
        guess = se2_inverse(res.T_candidate_new)
        back = verify_closure(src, sub, guess, window_xy=cfg.reverse_window_xy, window_theta=cfg.reverse_window_theta,
                              loop=cfg, correlative=self.config.correlative)
        seconds = res.seconds + back.seconds
        if not back.accepted:
            return replace(res, accepted=False, reason=f"reverse check: {back.reason}", seconds=seconds)
        d = xytheta_from_se2(res.T_candidate_new @ back.T_candidate_new)
        if np.hypot(d[0], d[1]) > cfg.reverse_max_xy or abs(d[2]) > cfg.reverse_max_theta:
            return replace(res, accepted=False, seconds=seconds,
                           reason=f"reverse check disagrees by {np.hypot(d[0], d[1]):.3f} m, {abs(d[2]):.3f} rad")
        return replace(res, seconds=seconds)

    def _optimize(self) -> None:
        t0 = time.perf_counter()
        res = self.backend.optimize()
        self.estimates = list(xytheta_from_se2(res.graph.poses))
        self.counts.optimizations += 1
        self._pending = 0
        self.timings["optimization"] += time.perf_counter() - t0

    # ------------------------------------------------------------------ result
    def _consistent_prefix(self) -> tuple[int, int]:
        """``(scans, keyframes)`` whose state is complete: a ``KeyboardInterrupt`` that lands inside
        :meth:`process` (between two appends, or between a keyframe's node and its edge) leaves the
        last scan or keyframe half recorded; the result leaves it out."""
        n = min(len(self.times), len(self.odo_poses), len(self.scan_keyframe))
        k = min(len(self.estimates), self.backend.num_nodes,
                sum(1 for kf in self.keyframes if kf.scan_index < n))
        have = {(a, b) for a, b in self.edges if b == a + 1}
        joined = 1 if k else 0
        while joined < k and (joined - 1, joined) in have:
            joined += 1
        return n, joined

    def result(self) -> SlamResult:
        """Final robust optimisation and every scan's pose (may be called at any time, also after a
        ``KeyboardInterrupt`` inside :meth:`process`: a half-recorded last scan is left out)."""
        cfg = self.config
        n, n_kf = self._consistent_prefix()
        interrupted = self.total_scans is not None and n < self.total_scans
        if n == 0:
            raise DataError("SLAM processed no scan")
        keyframes = list(self.keyframes[:n_kf])
        graph = None
        accepted = np.zeros(0, dtype=bool)
        attempts = [a for a in self.attempts if a.new < n_kf]
        t0 = time.perf_counter()
        if n_kf >= 2:
            graph = self.backend.graph()
            if graph.num_nodes > n_kf or len(self.estimates) > n_kf:
                keep = np.all(graph.edges < n_kf, axis=1)
                graph = PoseGraph(dim=2, ids=graph.ids[:n_kf], poses=graph.poses[:n_kf], edges=graph.edges[keep],
                                  measurements=graph.measurements[keep], information=graph.information[keep],
                                  is_loop=graph.is_loop[keep])
            graph = graph.with_poses(np.array([se2_from_xytheta(p) for p in self.estimates[:n_kf]]))
            if graph.num_loops and cfg.backend.robust != "none":
                # from the online estimate: the closures confirmed online are already in their basin
                rr: RobustResult = robust_optimize(graph, RobustOptions(
                    method=robust_method(cfg.backend.robust), init="given",
                    solver=SolverOptions(max_iterations=cfg.backend.final_iterations)))
                graph, accepted = rr.result.graph, rr.accepted
            else:
                res = optimize(graph, SolverOptions(max_iterations=cfg.backend.final_iterations))
                graph, accepted = res.graph, np.ones(graph.num_edges, dtype=bool)
            kept = {(int(i), int(j)) for (i, j), a, loop in zip(graph.edges, accepted, graph.is_loop) if a and loop}
            attempts = [replace(a, in_graph=(a.candidate, a.new) in kept) if a.verified else a for a in attempts]
            key_poses = xytheta_from_se2(graph.poses)
        else:
            key_poses = np.array(self.estimates[:n_kf]).reshape(-1, 3)
        self.timings["final_optimization"] = time.perf_counter() - t0
        odo = np.array(self.odo_poses[:n])
        kf_of = np.minimum(np.array(self.scan_keyframe[:n], dtype=np.int64), n_kf - 1)
        poses = odo.copy()
        if n_kf:
            poses = scan_poses(odo, kf_of, keyframes, key_poses, interpolate=cfg.keyframes.interpolate_scans,
                               rotation_weight=cfg.keyframes.interpolation_rotation_weight)
        counts = replace(self.counts.copy(), closures_in_graph=int(sum(a.in_graph for a in attempts)))
        return SlamResult(times=np.array(self.times[:n]), poses_xytheta=poses, odometry_xytheta=odo,
                          keyframes=keyframes, graph=graph, accepted=accepted, attempts=attempts, counts=counts,
                          messages=list(self.messages), timings=dict(self.timings), interrupted=interrupted,
                          scan_keyframe=kf_of, laser_in_base_xytheta=np.array(self.laser_in_base_xytheta,
                                                                              dtype=np.float64))


def run_slam(inputs: OdometryInputs, config: SlamConfig | None = None, *, progress: Progress | None = None,
             pipeline: SlamPipeline | None = None, stop: Callable[[], bool] | None = None) -> SlamResult:
    """SLAM over a whole log.

    Parameters
    ----------
    inputs
        Per-scan times, scans and odometry laser poses (:func:`posekit.odometry.odometry_inputs`);
        ``odometry_xytheta=None`` runs on scan matching alone.
    config
        Settings (default :class:`~posekit.slam.config.SlamConfig`).
    progress
        Receives (scans done, total).
    pipeline
        A pipeline to fill (so that the caller can take :meth:`SlamPipeline.result` of a run
        stopped by ``KeyboardInterrupt``).
    stop
        Asked before every scan; when it returns True the run ends there and the result of the
        scans so far comes back (``interrupted=True``), e.g. the flag of
        :func:`posekit.util.interrupt.graceful_interrupt` for Ctrl-C at a safe point.
    """
    odo = inputs.odometry_xytheta
    n = len(inputs)
    if n == 0:
        raise DataError("SLAM needs at least one scan, got none")
    if odo is not None and (odo.shape != (n, 3) or not np.all(np.isfinite(odo))):
        raise DataError(f"odometry must be ({n}, 3) and finite, got shape {odo.shape}")
    slam = pipeline or SlamPipeline(config, has_odometry=odo is not None)
    slam.total_scans = n
    slam.laser_in_base_xytheta = np.asarray(inputs.laser_in_base_xytheta, dtype=np.float64)
    slam.messages.extend(inputs.notes)
    if odo is None:
        slam.messages.append("the log has no odometry: scan matching only (constant-velocity prediction)")
    for k, scan in enumerate(inputs.scans):
        if stop is not None and k and stop():
            slam.messages.append(f"stopped on request after {k} of {n} scans")
            break
        inc = None if odo is None else (xytheta_between(odo[k - 1], odo[k]) if k else np.zeros(3))
        slam.process(k, float(inputs.times[k]), scan, inc)
        report(progress, k + 1, n)
    return slam.result()
