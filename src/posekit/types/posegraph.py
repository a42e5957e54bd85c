"""Pose graphs in SE(2) and SE(3): nodes (poses), relative-pose edges, priors.

A :class:`PoseGraph` holds everything as numpy arrays so the solver can work on all edges at
once.  Node poses are ``T_world_node`` matrices, ``(N, 3, 3)`` in 2D and ``(N, 4, 4)`` in 3D.
An edge ``k`` from node ``i`` to node ``j`` measures ``T_i_j = T_world_i^-1 T_world_j``, with an
information matrix over the tangent coordinates

* 2D: ``(x, y, theta)``,
* 3D: ``(x, y, z, rx, ry, rz)`` -- translation first, then a rotation vector.

Edges are indices into the node arrays (``edges[k] = (i, j)``); the original node ids of the
file are kept in ``ids``.  ``is_loop`` marks loop-closure edges (everything that does not link
consecutive ids ``j == i + 1`` unless the reader says otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from posekit.errors import DataError

__all__ = ["PoseGraph", "loop_mask_from_ids"]


def loop_mask_from_ids(ids: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Loop-closure mask by the usual convention: an edge between non-consecutive ids.

    Parameters
    ----------
    ids
        ``(N,)`` node ids.
    edges
        ``(M, 2)`` node indices (into ``ids``).
    """
    a = ids[edges[:, 0]]
    b = ids[edges[:, 1]]
    return np.abs(b - a) != 1


@dataclass
class PoseGraph:
    """A pose graph with poses, relative-pose edges and optional priors.

    Attributes
    ----------
    dim
        2 (SE(2)) or 3 (SE(3)).
    ids
        ``(N,)`` int64 node ids (unique).
    poses
        ``(N, 3, 3)`` or ``(N, 4, 4)`` float64, ``T_world_node``.
    edges
        ``(M, 2)`` int64 node *indices* ``(i, j)``.
    measurements
        ``(M, 3, 3)``/``(M, 4, 4)``, measured ``T_i_j``.
    information
        ``(M, 3, 3)``/``(M, 6, 6)`` symmetric positive-definite information matrices in the
        tangent order given in the module docstring.
    is_loop
        ``(M,)`` bool, True for loop-closure edges.
    prior_nodes
        ``(K,)`` node indices that carry an absolute prior.
    prior_poses
        ``(K, 3, 3)``/``(K, 4, 4)`` prior ``T_world_node``.
    prior_information
        ``(K, 3, 3)``/``(K, 6, 6)``.
    fixed_nodes
        Node indices held constant by the solver (g2o ``FIX``).  When there is neither a
        prior nor a fixed node, the solver fixes the first node (the gauge).
    poses_missing
        True when the source held no node poses (a g2o file without ``VERTEX`` lines, iSAM
        text): ``poses`` are identity placeholders until
        :func:`posekit.graph.init_chain.fill_missing_poses` chains the edges.  Graphs made
        by :meth:`with_poses` have poses (False).
    """

    dim: int
    ids: np.ndarray
    poses: np.ndarray
    edges: np.ndarray
    measurements: np.ndarray
    information: np.ndarray
    is_loop: np.ndarray
    prior_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    prior_poses: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (P, d+1, d+1) once built
    prior_information: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (P, t, t) once built
    fixed_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    poses_missing: bool = False

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise DataError(f"pose graph dimension must be 2 or 3, got {self.dim}")
        s = self.dim + 1
        t = 3 if self.dim == 2 else 6
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, s, s)
        self.edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        self.measurements = np.asarray(self.measurements, dtype=np.float64).reshape(-1, s, s)
        self.information = np.asarray(self.information, dtype=np.float64).reshape(-1, t, t)
        self.is_loop = np.asarray(self.is_loop, dtype=bool).reshape(-1)
        self.prior_nodes = np.asarray(self.prior_nodes, dtype=np.int64).reshape(-1)
        self.fixed_nodes = np.asarray(self.fixed_nodes, dtype=np.int64).reshape(-1)
        self.prior_poses = np.asarray(self.prior_poses, dtype=np.float64).reshape(-1, s, s)
        self.prior_information = np.asarray(self.prior_information, dtype=np.float64).reshape(-1, t, t)
        n, m = len(self.ids), len(self.edges)
        if len(self.poses) != n:
            raise DataError(f"{len(self.poses)} poses for {n} node ids")
        if len(self.measurements) != m or len(self.information) != m or len(self.is_loop) != m:
            raise DataError(f"edge arrays disagree: {m} edges, {len(self.measurements)} measurements, "
                            f"{len(self.information)} information matrices, {len(self.is_loop)} loop flags")
        if m and (self.edges.min() < 0 or self.edges.max() >= n):
            raise DataError(f"edge node index outside 0..{n - 1}")
        if len(np.unique(self.ids)) != n:
            raise DataError("node ids are not unique")

    # ------------------------------------------------------------------ basic views
    def __repr__(self) -> str:  # one line, not the matrices
        missing = ", poses missing" if self.poses_missing else ""
        return (f"PoseGraph(SE({self.dim}), {len(self.ids)} nodes, {len(self.edges)} edges of which "
                f"{int(np.count_nonzero(self.is_loop))} loops, {len(self.prior_nodes)} priors{missing})")

    @property
    def num_nodes(self) -> int:
        return len(self.ids)

    @property
    def num_edges(self) -> int:
        return len(self.edges)

    @property
    def tangent_dim(self) -> int:
        """3 in 2D, 6 in 3D."""
        return 3 if self.dim == 2 else 6

    @property
    def num_loops(self) -> int:
        return int(self.is_loop.sum())

    def index_of(self, node_ids: np.ndarray | list[int]) -> np.ndarray:
        """Node indices of the given ids (raises DataError naming a missing id)."""
        node_ids = np.asarray(node_ids, dtype=np.int64)
        order = np.argsort(self.ids)
        pos = np.searchsorted(self.ids[order], node_ids)
        pos = np.clip(pos, 0, len(order) - 1)
        found = self.ids[order][pos] == node_ids
        if not np.all(found):
            raise DataError(f"node id {int(node_ids[~found][0])} is not in the graph")
        return order[pos]

    def with_poses(self, poses: np.ndarray) -> PoseGraph:
        """A copy with other node poses (edges shared, not copied); its poses are not missing."""
        return replace(self, poses=np.array(poses, dtype=np.float64, copy=True), poses_missing=False)

    def subset_edges(self, keep: np.ndarray) -> PoseGraph:
        """A graph with only the edges where ``keep`` is True."""
        keep = np.asarray(keep, dtype=bool)
        return replace(self, edges=self.edges[keep], measurements=self.measurements[keep],
                       information=self.information[keep], is_loop=self.is_loop[keep])

    def components(self) -> list[np.ndarray]:
        """Connected components as arrays of node indices, largest first."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.num_nodes
        adj = coo_matrix((np.ones(self.num_edges), (self.edges[:, 0], self.edges[:, 1])), shape=(n, n))
        count, labels = connected_components(adj, directed=False)
        comps = [np.flatnonzero(labels == c) for c in range(count)]
        comps.sort(key=lambda c: (-len(c), int(c[0])))
        return comps

    def check_connected(self, source: str | None = None) -> None:
        """Raise DataError naming the components when the graph is not connected.

        A disconnected graph has no unique solution unless every component is anchored by a
        fixed node or a prior (node 0 anchors its component when there are neither).
        """
        comps = self.components()
        if len(comps) <= 1:
            return
        anchored = set(self.prior_nodes.tolist()) | set(self.fixed_nodes.tolist())
        if not anchored:
            anchored = {0}  # the solver's default gauge
        loose = [c for c in comps if not anchored.intersection(c.tolist())]
        if not loose:
            return
        where = f"{source}: " if source else ""
        desc = "; ".join(_describe_component(self.ids[c]) for c in comps[:6])
        more = f" (and {len(comps) - 6} more)" if len(comps) > 6 else ""
        raise DataError(f"{where}pose graph is not connected: {len(comps)} components: {desc}{more}. "
                        "Add an edge between them or a prior on a node of each component.")

    def copy(self) -> PoseGraph:
        return replace(self, poses=self.poses.copy(), edges=self.edges.copy(),
                       measurements=self.measurements.copy(), information=self.information.copy(),
                       is_loop=self.is_loop.copy())


def _describe_component(ids: np.ndarray) -> str:
    ids = np.sort(ids)
    if len(ids) == 1:
        return f"node {ids[0]}"
    contiguous = ids[-1] - ids[0] + 1 == len(ids)
    if contiguous:
        return f"nodes {ids[0]}..{ids[-1]} ({len(ids)})"
    head = ", ".join(str(v) for v in ids[:4])
    return f"{len(ids)} nodes ({head}, ...)"
