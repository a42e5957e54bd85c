"""LAGO-style global initialisation of 2D pose graphs (Carlone et al., ICRA 2013 / IJRR 2014).

1. **Orientations** by linear least squares on the angle differences, after making every edge's
   angle consistent with a spanning tree (the ``2 pi k`` regularisation of LAGO):
   ``min sum_k w_k (theta_j - theta_i - theta_z - 2 pi k_ij)^2`` with ``w_k = 1 / Sigma_theta``.
2. **Positions** by linear least squares with the orientations fixed:
   ``min sum_k || R_z^T R_i^T (t_j - t_i) - t_z ||^2_{Omega_tt}`` (linear in t).

The gauge is the optimiser's: the first fixed node, else the first prior node (at its prior
pose), else node 0 at its current pose.  The result avoids the local minima that long
odometry chains fall into and usually needs 1-3 Gauss-Newton iterations to the optimum.
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.geometry.so2 import wrap_angle
from posekit.graph.assembly import solve_linear_least_squares
from posekit.graph.init_chain import chain_initialize
from posekit.types.posegraph import PoseGraph

__all__ = ["gauge_node", "lago_initialize"]


def gauge_node(graph: PoseGraph) -> tuple[int, np.ndarray]:
    """The anchor node index and its pose (see module docstring)."""
    if len(graph.fixed_nodes):
        k = int(graph.fixed_nodes[0])
        return k, graph.poses[k]
    if len(graph.prior_nodes):
        return int(graph.prior_nodes[0]), graph.prior_poses[0]
    return 0, graph.poses[0]


def lago_initialize(graph: PoseGraph, *, backend: str = "auto") -> np.ndarray:
    """Initial ``(N, 3, 3)`` poses for a 2D graph (orientation then position linear solves)."""
    if graph.dim != 2:
        raise DataError("LAGO initialisation is for 2D graphs; use chordal_initialize in 3D")
    graph.check_connected()
    n = graph.num_nodes
    anchor, anchor_pose = gauge_node(graph)
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    z = xytheta_from_se2(graph.measurements).reshape(-1, 3)
    # spanning-tree orientations -> consistent 2*pi offsets per edge
    tree = xytheta_from_se2(chain_initialize(graph))[:, 2]
    raw = tree[j] - tree[i] - z[:, 2]
    k = np.round(raw / (2 * np.pi))
    cov = np.linalg.inv(graph.information)
    w = 1.0 / cov[:, 2, 2]
    fixed = np.zeros(n, bool)
    fixed[anchor] = True
    theta_fixed = np.zeros((n, 1))
    theta_fixed[anchor, 0] = tree[anchor]
    m = len(i)
    theta = solve_linear_least_squares(
        n, i, j, -np.ones((m, 1, 1)), np.ones((m, 1, 1)), (z[:, 2] + 2 * np.pi * k)[:, None],
        w[:, None, None], fixed, theta_fixed, backend)[:, 0]
    # positions: residual R_z^T R_i^T (t_j - t_i) - t_z with R_i from theta
    phi = theta[i] + z[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    B = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], axis=1)  # R(phi)^T
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    tz_local = np.column_stack([cz * z[:, 0] + sz * z[:, 1], -sz * z[:, 0] + cz * z[:, 1]])
    info_t = graph.information[:, :2, :2]
    t_fixed = np.zeros((n, 2))
    t = solve_linear_least_squares(n, i, j, -B, B, tz_local, info_t, fixed, t_fixed, backend)
    xyt = np.column_stack([t, theta])
    poses = se2_from_xytheta(xyt)
    # move the anchor onto its pose
    correction = anchor_pose @ np.linalg.inv(poses[anchor])
    poses = correction @ poses
    out = xytheta_from_se2(poses)
    out[:, 2] = wrap_angle(out[:, 2])
    return se2_from_xytheta(out)
