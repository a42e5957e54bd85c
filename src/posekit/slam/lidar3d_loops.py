"""Loop-closure candidates between 3D keyframes and their verification by 3D registration.

**Candidates** (:func:`loop_candidates`): an accumulated-drift gate.  The relative position of two
keyframes ``i < j`` is uncertain by ``σ = loop_drift_rate × L`` per axis, ``L`` the path length
between them (the odometry's drift grows with distance travelled); ``j`` and ``i`` are a candidate
when the path between them is longer than ``loop_min_separation`` and their distance in the
current graph estimate is within ``loop_base_radius + loop_gate_sigmas × σ`` (a Mahalanobis gate on
that isotropic covariance), never beyond ``loop_max_radius`` (the submaps must overlap).  The
estimate is the graph optimised with every loop accepted so far, so after a first closure the
later keyframes' positions are already corrected and the gate (wider than needed then) stays
conservative: more candidates, each one checked.

**Verification** (:func:`verify_loop`): point-to-plane ICP (:func:`posekit.registration.icp_3d`)
of keyframe ``j``'s submap against keyframe ``i``'s from the graph's guess ``T_i_j``, coarse
(reach ``verify_max_distance``) then fine (pairs within ``3 × verify_inlier_distance``).  When that
fails, a coarse search over yaw offsets every ``verify_yaw_step`` around the guess keeps the
start with the most inliers, and the fine stage runs from there.  A loop is verified when the fine
registration converged, at least ``verify_min_fitness`` of the source points lie within
``verify_inlier_distance`` of the target's planes, and their RMS is at most ``verify_max_rmse``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_from_rotation_translation
from posekit.geometry.so3 import so3_exp
from posekit.registration import (
    ConvergenceConfig,
    CovarianceConfig,
    IcpConfig,
    IcpResult,
    MinimizerConfig,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
    Target,
    build_target,
    icp_3d,
)
from posekit.slam.lidar3d_config import Lidar3dMappingConfig

__all__ = ["LoopCandidate", "LoopVerification", "gate_radius", "loop_candidates", "submap_target", "verify_loop"]


@dataclass(frozen=True, kw_only=True)
class LoopCandidate:
    """Two keyframes that may see the same place.

    Attributes
    ----------
    i, j
        Keyframe numbers, ``i < j``.
    distance
        Their distance in the graph estimate when proposed (m).
    gate
        The gate radius it passed (m).
    separation
        Path length between them (m).
    """

    i: int
    j: int
    distance: float
    gate: float
    separation: float


@dataclass(frozen=True, kw_only=True)
class LoopVerification:
    """The registration verdict on one candidate.

    Attributes
    ----------
    candidate
        The :class:`LoopCandidate`.
    verified
        True when the registration passed every test (module notes).
    T_i_j
        ``(4, 4)`` registered relative pose (keyframe ``j`` in keyframe ``i``'s frame), or the
        guess when the registration did not converge.
    fitness, rmse
        Inlier share and inlier RMS (m) of the fine registration.
    yaw_searched
        Whether the coarse yaw search was needed.
    reason
        Why it was not verified (empty when verified).
    """

    candidate: LoopCandidate
    verified: bool
    T_i_j: np.ndarray
    fitness: float
    rmse: float
    yaw_searched: bool
    reason: str


def gate_radius(separation: float | np.ndarray, config: Lidar3dMappingConfig) -> np.ndarray:
    """Candidate gate radius (m) for keyframes ``separation`` m of path apart (module notes)."""
    sigma = config.loop_drift_rate * np.asarray(separation, dtype=np.float64)
    return np.minimum(config.loop_base_radius + config.loop_gate_sigmas * sigma, config.loop_max_radius)


def loop_candidates(positions: np.ndarray, distances: np.ndarray, j: int,
                    config: Lidar3dMappingConfig) -> list[LoopCandidate]:
    """Candidates of keyframe ``j`` among the keyframes before it, nearest first.

    Parameters
    ----------
    positions
        ``(K, 3)`` keyframe positions in the current graph estimate (m); only ``0..j`` are read.
    distances
        ``(K,)`` keyframe path lengths (m).
    j
        The new keyframe.
    config
        The gate's settings (module notes) and ``loop_max_candidates``.
    """
    sep = distances[j] - distances[:j]
    d = np.linalg.norm(positions[:j] - positions[j], axis=1)
    radius = gate_radius(sep, config)
    ok = np.flatnonzero((sep > config.loop_min_separation) & (d <= radius))
    ok = ok[np.argsort(d[ok], kind="stable")][:config.loop_max_candidates]
    return [LoopCandidate(i=int(i), j=int(j), distance=float(d[i]), gate=float(radius[i]), separation=float(sep[i]))
            for i in ok]


def _icp_config(config: Lidar3dMappingConfig, reach: float, max_iterations: int) -> IcpConfig:
    return IcpConfig(
        metric="point_to_plane", preprocess=PreprocessConfig(min_points=10),
        search=SearchConfig(backend="kdtree", max_distance=config.verify_max_distance),
        rejection=RejectionConfig(kind="fixed", max_distance=reach),
        minimizer=MinimizerConfig(method="gauss_newton", kernel="cauchy", kernel_scale=reach / 3.0),
        convergence=ConvergenceConfig(max_iterations=max_iterations, translation_tol=1e-4, rotation_tol=1e-4,
                                      inlier_distance=config.verify_inlier_distance, min_fitness=0.0),
        covariance=CovarianceConfig(enabled=False))


def submap_target(cloud: np.ndarray, config: Lidar3dMappingConfig) -> Target:
    """The search structure (k-d tree and normals) of a keyframe's submap, for :func:`verify_loop`."""
    cfg = _icp_config(config, config.verify_max_distance, 1)
    return build_target(cloud, "kdtree", dim=3, config=cfg, voxel_size=0.0, max_distance=config.verify_max_distance,
                        normals=True)


def _yaw_search(source: np.ndarray, target: Target, T_guess: np.ndarray, config: Lidar3dMappingConfig) -> IcpResult:
    """The coarse registration with the most inliers over yaw offsets of the guess."""
    coarse = _icp_config(config, config.verify_max_distance, 15)
    best: IcpResult | None = None
    steps = round(2 * np.pi / config.verify_yaw_step)
    for k in range(1, steps):
        yaw = se3_from_rotation_translation(so3_exp([0.0, 0.0, k * config.verify_yaw_step]), np.zeros(3))
        res = icp_3d(source, target, T_guess @ yaw, coarse)
        if best is None or res.fitness > best.fitness:
            best = res
    assert best is not None
    return best


def verify_loop(candidate: LoopCandidate, source_cloud: np.ndarray, target: Target | np.ndarray,
                T_guess_i_j: np.ndarray, config: Lidar3dMappingConfig) -> LoopVerification:
    """Register keyframe ``j``'s submap (``source_cloud``, its frame) to keyframe ``i``'s.

    Parameters
    ----------
    candidate
        The pair.
    source_cloud
        ``(N, 3)`` keyframe ``j``'s submap in its frame (m).
    target
        Keyframe ``i``'s submap: a :class:`~posekit.registration.Target` from
        :func:`submap_target`, or its ``(M, 3)`` points (m).
    T_guess_i_j
        ``(4, 4)`` the graph's estimate of ``j`` in ``i``'s frame.
    config
        Verification settings (module notes).
    """
    if not isinstance(target, Target):
        target = submap_target(np.asarray(target, dtype=np.float64), config)
    src = np.asarray(source_cloud, dtype=np.float64)
    if len(src) < 10:
        raise DataError(f"keyframe {candidate.j}: submap has {len(src)} points, too few to register")
    coarse = icp_3d(src, target, T_guess_i_j, _icp_config(config, config.verify_max_distance, 30))
    yaw_searched = False
    start = coarse
    if (not coarse or coarse.fitness < config.verify_min_fitness) and config.verify_yaw_step > 0:
        searched = _yaw_search(src, target, T_guess_i_j, config)
        yaw_searched = True
        if searched.fitness > coarse.fitness:
            start = searched
    fine = icp_3d(src, target, start.T_target_source,
                  _icp_config(config, 3.0 * config.verify_inlier_distance, 30))
    reason = ""
    if not fine:
        reason = f"registration failed: {fine.reason}"
    elif fine.fitness < config.verify_min_fitness:
        reason = f"fitness {fine.fitness:.2f} < {config.verify_min_fitness}"
    elif fine.rmse > config.verify_max_rmse:
        reason = f"rmse {fine.rmse:.3f} m > {config.verify_max_rmse} m"
    T = fine.T_target_source if fine else np.asarray(T_guess_i_j, dtype=np.float64)
    return LoopVerification(candidate=candidate, verified=not reason, T_i_j=T, fitness=float(fine.fitness),
                            rmse=float(fine.rmse), yaw_searched=yaw_searched, reason=reason)
