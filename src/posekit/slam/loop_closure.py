"""Verify a loop-closure candidate: correlative search over a window, then ICP refinement.

1. the new node's scan (joined with a few previous keyframes, in its own frame) is matched
   against the candidate's submap (the scans of the keyframes around it, in the candidate's
   frame) by :func:`~posekit.slam.correlative.correlative_match` over a window centred on the
   current estimate -- the window comes from the graph's uncertainty, so a drifted estimate
   is no problem;
2. the best correlative pose is refined by point-to-line ICP against the submap points;
3. the closure is accepted only if the correlative score, its uniqueness (no pose 0.3-0.6 m away
   scores nearly as well: corridors), the ICP fitness, the agreement of ICP with the
   correlative pose and the observability of the ICP solution all pass.

Accepted closures still go through the robust back-end (max-mixtures), which can reject them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_inverse, xytheta_from_se2
from posekit.registration import build_target, icp_2d
from posekit.slam.config import CorrelativeConfig, LoopClosureConfig
from posekit.slam.correlative import correlative_match

__all__ = ["ClosureResult", "verify_closure"]


@dataclass(frozen=True, kw_only=True)
class ClosureResult:
    """Outcome of :func:`verify_closure`.

    Attributes
    ----------
    accepted
        Whether every test passed.
    reason
        Why it was rejected (empty when accepted).
    T_candidate_new
        ``(3, 3)`` relative pose of the new node in the candidate's frame (ICP refined when
        accepted).
    score, fitness, rmse
        Correlative score, ICP inlier fraction and RMSE (m); NaN when not reached.
    sigma_xy, sigma_theta
        Standard deviation of the ICP pose along its weakest translation axis (m, the square root
        of the largest eigenvalue of the translation block of the Censi covariance, inflated
        along unobservable directions) and in rotation (rad); NaN when not reached.
    seconds
        Wall time of the verification.
    """

    accepted: bool
    reason: str
    T_candidate_new: np.ndarray
    score: float = float("nan")
    fitness: float = float("nan")
    rmse: float = float("nan")
    seconds: float = 0.0
    sigma_xy: float = float("nan")
    sigma_theta: float = float("nan")


def verify_closure(points_new: np.ndarray, points_submap: np.ndarray, T_candidate_new_guess: np.ndarray, *,
                   window_xy: float, window_theta: float, loop: LoopClosureConfig,
                   correlative: CorrelativeConfig) -> ClosureResult:
    """Verify and refine one loop closure.

    Parameters
    ----------
    points_new
        ``(N, 2)`` points of the new node's scan(s) in the new node's laser frame (m).
    points_submap
        ``(M, 2)`` submap points in the candidate node's laser frame (m).
    T_candidate_new_guess
        ``(3, 3)`` current estimate of the new node in the candidate's frame.
    window_xy, window_theta
        Search window half-sizes (m, rad).
    loop
        Gates of the verification and the refinement's ICP (:attr:`LoopClosureConfig.icp`).
    correlative
        Settings of the correlative search.
    """
    t0 = time.perf_counter()

    def done(accepted: bool, reason: str, T: np.ndarray, **kw: float) -> ClosureResult:
        return ClosureResult(accepted=accepted, reason=reason, T_candidate_new=T, seconds=time.perf_counter() - t0,
                             **kw)

    try:
        match = correlative_match(points_new, points_submap, T_candidate_new_guess, window_xy=window_xy,
                                  window_theta=window_theta, min_score=loop.min_score, config=correlative,
                                  ambiguity_radius=loop.ambiguity_radius)
    except DataError as exc:
        return done(False, f"correlative: {exc}", T_candidate_new_guess)
    if not match:
        return done(False, f"correlative score below {loop.min_score}", T_candidate_new_guess)
    if match.ambiguity > loop.max_ambiguity:
        return done(False, f"ambiguous: a pose {loop.ambiguity_radius} m away scores {match.ambiguity:.2f} of the best",
                    match.T_submap_scan, score=match.score)
    try:
        target = build_target(points_submap, config=loop.icp)
        icp = icp_2d(points_new, target, match.T_submap_scan, loop.icp)
    except DataError as exc:
        return done(False, f"icp: {exc}", match.T_submap_scan, score=match.score)
    kw = {"score": match.score, "fitness": icp.fitness, "rmse": icp.rmse}
    if icp.covariance is not None:
        cov = np.asarray(icp.covariance, dtype=np.float64)
        kw["sigma_xy"] = float(np.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)))
        kw["sigma_theta"] = float(np.sqrt(max(cov[2, 2], 0.0)))
    if not icp:
        return done(False, f"icp: {icp.reason}", match.T_submap_scan, **kw)
    if icp.fitness < loop.min_icp_fitness:
        return done(False, f"icp fitness {icp.fitness:.2f} < {loop.min_icp_fitness}", icp.T_target_source, **kw)
    shift = xytheta_from_se2(se2_inverse(match.T_submap_scan) @ icp.T_target_source)
    if np.hypot(shift[0], shift[1]) > loop.max_icp_shift_xy or abs(shift[2]) > loop.max_icp_shift_theta:
        return done(False, "icp moved away from the correlative pose", icp.T_target_source, **kw)
    if loop.reject_degenerate and icp.degenerate:
        return done(False, "degenerate geometry (corridor)", icp.T_target_source, **kw)
    return done(True, "", icp.T_target_source, **kw)
