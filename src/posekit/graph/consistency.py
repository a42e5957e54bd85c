"""Pairwise consistency of loop closures (in the spirit of PCM, Mangelson et al., ICRA 2018).

A single-edge robust kernel judges a loop closure by its error at the current estimate.  From
an odometry start that fails for a *group* of correct closures that all close one long loop
(M3500: ~110 closures between nodes 0-330 and 2600-2930, each with ``chi2 ~ 1e4`` after 2,300
odometry steps): every member looks like an outlier on its own, the kernels reject them all
and settle in a local minimum.  The members do agree *with each other*, which random false
closures almost never do.

Two closures ``a: p1 -> q1`` and ``b: p2 -> q2`` whose ends are close in time
(``|p1 - p2| <= window`` and ``|q1 - q2| <= window``) form a loop with two short odometry
pieces::

    T = Z_a  O(q1, q2)  Z_b^-1  O(p2, p1)   (identity when both closures are right)

with ``O(u, v) = X_u^-1 X_v`` from the odometry chain.  ``T``'s error is gated with a chi-square
test on the two closures' covariances plus the odometry steps' covariance (one mean step
covariance per step, inflated by the lever arm of the rotation error).  A closure with at least
``min_support`` consistent partners is *supported*.
"""

from __future__ import annotations

import numpy as np

from posekit.geometry.se2 import xytheta_from_se2
from posekit.geometry.se3 import se3_log
from posekit.types.posegraph import PoseGraph

__all__ = ["pairwise_loop_support"]


def _relative_logs(dim: int, T: np.ndarray) -> np.ndarray:
    if dim == 2:
        return xytheta_from_se2(T).reshape(-1, 3)
    return se3_log(T).reshape(-1, 6)


def pairwise_loop_support(graph: PoseGraph, odometry_poses: np.ndarray, *, window: int = 10,
                          quantile_chi2: float | None = None) -> np.ndarray:
    """Number of consistent partners of every edge (0 for odometry edges).

    Parameters
    ----------
    graph
        The pose graph; ``graph.is_loop`` marks the closures to test.
    odometry_poses
        ``(N, 3, 3)``/``(N, 4, 4)`` ``T_world_node`` from odometry alone (e.g.
        :func:`posekit.graph.init_chain.chain_initialize` of the odometry subgraph).
    window
        Largest difference of node rank (id order) between the ends of two partners.
    quantile_chi2
        Gate on the loop's squared Mahalanobis error (default: the 99.9 % chi-square quantile of
        the tangent dimension: 16.27 in 2D, 22.46 in 3D).

    Returns
    -------
    ndarray
        ``(M,)`` int64.
    """
    dim = graph.dim
    d = graph.tangent_dim
    gate = quantile_chi2 if quantile_chi2 is not None else (16.266 if dim == 2 else 22.458)
    support = np.zeros(graph.num_edges, np.int64)
    loops = np.flatnonzero(graph.is_loop)
    if len(loops) < 2:
        return support
    rank = np.empty(graph.num_nodes, np.int64)
    rank[np.argsort(graph.ids, kind="stable")] = np.arange(graph.num_nodes)
    i, j = graph.edges[loops, 0], graph.edges[loops, 1]
    flip = rank[i] > rank[j]
    p = np.where(flip, j, i)
    q = np.where(flip, i, j)
    Z = graph.measurements[loops].copy()
    if flip.any():
        Z[flip] = np.linalg.inv(Z[flip])
    cov = np.linalg.inv(graph.information[loops])  # closure covariance (frame of i; ~ same after flip)
    odo = ~graph.is_loop
    step_cov = np.linalg.inv(graph.information[odo]).mean(axis=0) if odo.any() else np.zeros((d, d))
    step_len = float(np.median(np.linalg.norm(graph.measurements[odo, :dim, dim], axis=1))) if odo.any() else 0.0
    # candidate pairs: both ends within `window` ranks.  Sort by the first end; each closure
    # pairs with the following ones whose first end is at most `window` later
    rp, rq = rank[p], rank[q]
    order = np.argsort(rp, kind="stable")
    sp = rp[order]
    hi = np.searchsorted(sp, sp + window, side="right")
    count = hi - np.arange(len(sp)) - 1
    a_pos = np.repeat(np.arange(len(sp)), count)
    b_pos = a_pos + 1 + (np.arange(len(a_pos)) - np.repeat(np.cumsum(count) - count, count))
    a, b = order[a_pos], order[b_pos]
    near = np.abs(rq[a] - rq[b]) <= window
    a, b = a[near], b[near]
    if len(a) == 0:
        return support
    X = odometry_poses
    inv = np.linalg.inv
    O_q = inv(X[q[a]]) @ X[q[b]]
    O_p = inv(X[p[b]]) @ X[p[a]]
    T = Z[a] @ O_q @ inv(Z[b]) @ O_p
    e = _relative_logs(dim, T)
    n_steps = (np.abs(rp[a] - rp[b]) + np.abs(rq[a] - rq[b])).astype(float)
    S = cov[a] + cov[b] + n_steps[:, None, None] * step_cov
    # lever arm: a rotation error of the odometry pieces moves the far end by ~ angle * length
    rot = slice(2, 3) if dim == 2 else slice(3, 6)
    rot_var = np.trace(step_cov[rot, rot]) / (1 if dim == 2 else 3)
    lever = n_steps * step_len
    S[:, np.arange(dim), np.arange(dim)] += (n_steps * rot_var * lever ** 2)[:, None] / 3.0
    s = np.einsum("mi,mi->m", e, np.linalg.solve(S, e[:, :, None])[:, :, 0])
    ok = s <= gate
    np.add.at(support, loops[a[ok]], 1)
    np.add.at(support, loops[b[ok]], 1)
    return support
