"""Coarse-to-fine point-to-point ICP of one pose hypothesis against a scene cluster.

Recognition refines many hypotheses per cluster (k views × roll peaks), each from a few
hundred view points against a cluster of a few hundred to a few thousand points, so the cost
is per-call overhead rather than arithmetic. This is a lean loop on the cluster's shared
k-d tree: per iteration one nearest-neighbour query, the pairs within the stage's reach, and
the closed-form (Kabsch/Umeyama, no scale) rigid step; the reach shrinks stage by stage
(e.g. 20 → 10 → 5 mm) so distant wrong pairs stop pulling once the pose is close.

Point-to-point rather than point-to-plane: from the 20–40° errors a coarse view match leaves,
a point-to-plane Gauss–Newton step overshoots (we measured jumps of 9 cm on a 13 cm object),
while the closed-form step only ever moves to the best rigid fit of the current pairs. The
winner of a cluster is then polished point-to-plane by :func:`posekit.registration.icp_3d`: the
full-resolution scene points around it registered to the fused model in the object frame,
whose target (k-d tree and normals) is built once per database — no per-cluster normal
estimation, the cost that dominated the polish when the scene was the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["StageResult", "refine_point_to_point"]


def _kabsch_rt(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``(3, 3)`` and translation ``(3,)`` minimising ``Σ |R a_i + t − b_i|²`` over
    ``(N, 3)`` pairs: :func:`posekit.registration.minimize.closed_form_step` without weights,
    centred copies or a 4 × 4 result (the ICP loop calls it thousands of times per scene)."""
    n = len(a)
    ca, cb = a.sum(axis=0) / n, b.sum(axis=0) / n
    H = a.T @ b - n * np.outer(ca, cb)
    U, _, Vt = np.linalg.svd(H)
    R = Vt.T @ U.T
    if np.linalg.det(R) < 0:  # a reflection: flip the axis of the smallest singular value
        Vt[2] = -Vt[2]
        R = Vt.T @ U.T
    return R, cb - R @ ca


@dataclass(frozen=True, kw_only=True)
class StageResult:
    """After the last stage run: ``T_target_source``, the pairs found in its reach, and the
    fraction of source points within ``check_distance`` of the target (``nan`` unless asked)."""

    T_target_source: np.ndarray
    n_pairs: int
    close_fraction: float
    ok: bool


def refine_point_to_point(source: np.ndarray, tree: cKDTree, T_init: np.ndarray,
                          stages: list[tuple[float, int]], *, tolerance: float = 1e-5, min_pairs: int = 6,
                          ) -> StageResult:
    """Register ``(N, 3)`` source points (object frame) to the points of ``tree`` (camera
    frame), starting at ``T_init`` (4, 4), through ``stages`` = ``[(reach_m, iterations)]``.

    A stage ends early when an update moves less than ``tolerance`` (m and rad). The result
    is not ``ok`` when fewer than ``min_pairs`` pairs lie within a stage's reach."""
    T = np.array(T_init, dtype=np.float64)
    R, t = T[:3, :3].copy(), T[:3, 3].copy()
    target = tree.data
    src = np.asarray(source, dtype=np.float64)
    cos_tol = np.cos(tolerance)
    n_pairs = 0
    for reach, iterations in stages:
        for _ in range(int(iterations)):
            p = src @ R.T + t
            d, j = tree.query(p, k=1, distance_upper_bound=reach)
            ok = d < reach
            n_pairs = int(np.count_nonzero(ok))
            if n_pairs < min_pairs:
                T[:3, :3], T[:3, 3] = R, t
                return StageResult(T_target_source=T, n_pairs=n_pairs, close_fraction=0.0, ok=False)
            dR, dt = _kabsch_rt(p[ok], target[j[ok]])
            R, t = dR @ R, dR @ t + dt
            # converged: the step moves less than ``tolerance`` (m) and turns less than it (rad)
            if dt @ dt < tolerance * tolerance and (np.trace(dR) - 1) / 2 > cos_tol:
                break
    T[:3, :3], T[:3, 3] = R, t
    return StageResult(T_target_source=T, n_pairs=n_pairs, close_fraction=float("nan"), ok=True)
