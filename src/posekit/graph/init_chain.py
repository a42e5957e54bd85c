"""Odometry chaining: initial poses by composing edges along a spanning tree.

Odometry edges are preferred over loop closures (a minimum spanning tree with loop closures
weighted higher), so on a sequential graph this is plain dead reckoning.

Readers return what a file holds; a graph whose file had no poses (``graph.poses_missing``: a
g2o file without ``VERTEX`` lines, iSAM text) gets them from :func:`fill_missing_poses`, as
GTSAM's ``readG2o`` does.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

from posekit.geometry.so3 import project_to_so3
from posekit.types.posegraph import PoseGraph

__all__ = ["chain_initialize", "fill_missing_poses", "spanning_tree"]


def spanning_tree(graph: PoseGraph) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Breadth-first spanning forest preferring odometry edges.

    Returns
    -------
    orders
        One array per component: node indices in BFS order (root first).
    parents
        Parent node index of every node in ``orders`` (``-9999`` for the root).
    tree_edge
        ``(N,)`` signed edge reference of each node's tree edge: ``k + 1`` when edge ``k`` goes
        parent -> node, ``-(k + 1)`` when it goes node -> parent, 0 for roots.
    """
    n = graph.num_nodes
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    weight = np.where(graph.is_loop, 2.0, 1.0)
    # keep the lowest-weight edge of each node pair: the MST is taken on a symmetric graph
    mst = minimum_spanning_tree(coo_matrix((weight, (np.minimum(i, j), np.maximum(i, j))), shape=(n, n)).tocsr())
    tree = (mst + mst.T).tocsr()
    order_edges = np.argsort(weight, kind="stable")[::-1]  # low-weight edges written last win
    key = i.astype(np.int64) * n + j
    key_rev = j.astype(np.int64) * n + i
    keys = np.concatenate([key[order_edges], key_rev[order_edges]])
    vals = np.concatenate([order_edges + 1, -(order_edges + 1)])
    ref = dict(zip(keys.tolist(), vals.tolist()))
    visited = np.zeros(n, bool)
    orders, parents = [], []
    tree_edge = np.zeros(n, np.int64)
    roots = list(graph.fixed_nodes) + list(graph.prior_nodes) + list(range(n))
    for root in roots:
        if visited[root]:
            continue
        order, pred = breadth_first_order(tree, int(root), directed=False, return_predecessors=True)
        visited[order] = True
        par = pred[order]
        orders.append(order)
        parents.append(par)
        child = order[1:]
        tree_edge[child] = [ref[int(p) * n + int(c)] for p, c in zip(par[1:], child)]
    return orders, parents, tree_edge


def chain_initialize(graph: PoseGraph, *, keep_roots: bool = False) -> np.ndarray:
    """Initial poses by composing measurements along the spanning forest.

    Parameters
    ----------
    keep_roots
        Keep each component root's current pose (else identity, or the prior's pose for a
        prior node).

    Returns
    -------
    ndarray
        ``(N, 3, 3)`` or ``(N, 4, 4)`` ``T_world_node``.
    """
    s = graph.dim + 1
    poses = np.tile(np.eye(s), (graph.num_nodes, 1, 1))
    meas = graph.measurements
    inv = np.linalg.inv(meas)
    priors = graph.prior_poses
    prior_pose = {int(k): priors[a] for a, k in enumerate(graph.prior_nodes)}
    orders, parents, tree_edge = spanning_tree(graph)
    for order, par in zip(orders, parents):
        root = int(order[0])
        if keep_roots:
            poses[root] = graph.poses[root]
        elif root in prior_pose:
            poses[root] = prior_pose[root]
        for node, p in zip(order[1:].tolist(), par[1:].tolist()):
            k = tree_edge[node]
            poses[node] = poses[p] @ (meas[k - 1] if k > 0 else inv[-k - 1])
    if graph.dim == 3:
        poses[:, :3, :3] = project_to_so3(poses[:, :3, :3])
    return poses


def fill_missing_poses(graph: PoseGraph) -> PoseGraph:
    """The graph with poses chained from its edges when its source held none.

    Parameters
    ----------
    graph
        A graph as a reader returns it.

    Returns
    -------
    PoseGraph
        ``graph`` itself when ``graph.poses_missing`` is False; else a copy whose poses are
        :func:`chain_initialize` (component roots at identity or their prior's pose).
    """
    if not graph.poses_missing:
        return graph
    return graph.with_poses(chain_initialize(graph))
