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
winner of a cluster is then polished by :func:`posekit.registration.icp_3d` (point-to-plane)
on the full-resolution scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["StageResult", "kabsch", "refine_point_to_point"]


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(4, 4)`` rigid transform minimising ``Σ |T a_i − b_i|²`` over ``(N, 3)`` pairs."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cb - R @ ca
    return T


@dataclass(frozen=True)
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
    target = tree.data
    src = np.asarray(source, dtype=np.float64)
    n_pairs = 0
    for reach, iterations in stages:
        for _ in range(int(iterations)):
            p = src @ T[:3, :3].T + T[:3, 3]
            d, j = tree.query(p, k=1, distance_upper_bound=reach)
            ok = np.isfinite(d)
            n_pairs = int(ok.sum())
            if n_pairs < min_pairs:
                return StageResult(T, n_pairs, 0.0, False)
            step = kabsch(p[ok], target[j[ok]])
            T = step @ T
            ang = np.arccos(np.clip((np.trace(step[:3, :3]) - 1) / 2, -1.0, 1.0))
            if np.linalg.norm(step[:3, 3]) < tolerance and ang < tolerance:
                break
    return StageResult(T, n_pairs, float("nan"), True)
