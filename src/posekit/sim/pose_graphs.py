"""Synthetic pose graphs with exact ground truth, made the way SE-Sync's benchmark generators make
them (Rosen et al. IJRR 2019, §7.1 "cube" experiments): a robot walks a ``side × side (× side)``
grid in a boustrophedon, odometry joins consecutive poses, and every pair of poses on neighbouring
grid points that are not consecutive is a loop closure with probability ``p_loop``; measurements
are the true relative poses perturbed by isotropic Gaussian translation noise ``sigma_t`` and
rotation noise ``exp(N(0, sigma_r² I))``, with the matching diagonal information.

Large ``sigma_r`` makes odometry chaining a poor start (its rotations drift far): the graphs where
a global initialisation and a certificate of optimality matter.
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, se2_inverse
from posekit.geometry.se3 import se3_inverse
from posekit.geometry.so3 import so3_exp
from posekit.types.posegraph import PoseGraph

__all__ = ["grid_graph"]


def _walk(side: int, dim: int) -> np.ndarray:
    """Grid points ``(side**dim, dim)`` in boustrophedon order (each step moves one cell)."""
    if dim == 2:
        pts = [(x if y % 2 == 0 else side - 1 - x, y) for y in range(side) for x in range(side)]
        return np.array(pts, dtype=np.float64)
    layer = _walk(side, 2)
    out = []
    for z in range(side):
        out.extend(np.c_[layer if z % 2 == 0 else layer[::-1], np.full(len(layer), z)])
    return np.array(out, dtype=np.float64)


def grid_graph(side: int = 10, dim: int = 3, *, p_loop: float = 0.1, sigma_t: float = 0.1, sigma_r: float = 0.05,
               seed: int = 0) -> tuple[PoseGraph, np.ndarray]:
    """A noisy ``dim``-D grid graph and its true poses.

    Parameters
    ----------
    side
        Grid points per axis (``side**dim`` poses, 1 m apart).
    dim
        2 (SE(2)) or 3 (SE(3), SE-Sync's "cube").
    p_loop
        Probability of a loop closure between non-consecutive poses on neighbouring grid points.
    sigma_t, sigma_r
        Translation (m) and rotation (rad) noise standard deviations.
    seed
        Random seed (the same seed gives the same graph).

    Returns
    -------
    graph, truth
        The graph (poses = odometry chaining of the noisy measurements, as a file would give
        them) and the ``(N, d+1, d+1)`` true poses.
    """
    if dim not in (2, 3) or side < 2 or not (0 <= p_loop <= 1) or sigma_t <= 0 or sigma_r <= 0:
        raise DataError(f"need dim 2 or 3, side >= 2, 0 <= p_loop <= 1 and positive noise; got {dim}, {side}, "
                        f"{p_loop}, {sigma_t}, {sigma_r}")
    rng = np.random.default_rng(seed)
    pts = _walk(side, dim)
    n = len(pts)
    if dim == 2:
        truth = se2_from_xytheta(np.c_[pts, rng.uniform(-np.pi, np.pi, n)])
    else:
        truth = np.tile(np.eye(4), (n, 1, 1))
        truth[:, :3, :3] = so3_exp(rng.normal(0.0, 1.0, (n, 3)) * np.pi / np.sqrt(3.0))
        truth[:, :3, 3] = pts
    pairs = [(k, k + 1) for k in range(n - 1)]
    index = {tuple(p.astype(int)): k for k, p in enumerate(pts)}
    for k, p in enumerate(pts):
        for axis in range(dim):
            q = p.copy()
            q[axis] += 1
            m = index.get(tuple(q.astype(int)))
            if m is not None and abs(m - k) > 1 and rng.random() < p_loop:
                pairs.append((min(k, m), max(k, m)))
    edges = np.array(pairs, dtype=np.int64)
    inv = se2_inverse if dim == 2 else se3_inverse
    meas = inv(truth[edges[:, 0]]) @ truth[edges[:, 1]]
    m = len(edges)
    if dim == 2:
        noise = se2_from_xytheta(np.c_[rng.normal(0, sigma_t, (m, 2)), rng.normal(0, sigma_r, m)])
        info = np.diag([1 / sigma_t**2, 1 / sigma_t**2, 1 / sigma_r**2])
    else:
        noise = np.tile(np.eye(4), (m, 1, 1))
        noise[:, :3, :3] = so3_exp(rng.normal(0, sigma_r, (m, 3)))
        noise[:, :3, 3] = rng.normal(0, sigma_t, (m, 3))
        info = np.diag([1 / sigma_t**2] * 3 + [1 / sigma_r**2] * 3)
    meas = meas @ noise
    chained = [truth[0]]
    for k in range(n - 1):
        chained.append(chained[-1] @ meas[k])
    graph = PoseGraph(dim=dim, ids=np.arange(n), poses=np.array(chained), edges=edges, measurements=meas,
                      information=np.tile(info, (m, 1, 1)), is_loop=np.abs(edges[:, 1] - edges[:, 0]) != 1)
    return graph, truth
