"""The least-squares problem of a pose graph: state, residuals, Jacobians, retraction.

:class:`GraphProblem` hides the 2D/3D difference from the solvers: a state is ``(N, 3)``
``(x, y, theta)`` in 2D and ``(t (N, 3), R (N, 3, 3))`` in 3D.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.graph.assembly import NormalEquations, weighted_blocks
from posekit.graph.residuals_se2 import EdgesSE2, edge_residuals_se2, prior_residuals_se2, retract_se2
from posekit.graph.residuals_se3 import (
    RESIDUAL_MODES,
    EdgesSE3,
    edge_residuals_se3,
    prior_residuals_se3,
    retract_se3,
)
from posekit.graph.residuals_sesync import sesync_residuals_se2, sesync_residuals_se3, sesync_weights
from posekit.types.posegraph import PoseGraph

__all__ = ["GraphProblem"]


class GraphProblem:
    """Residuals and normal equations of ``graph`` (gauge: fixed nodes, else priors, else node 0).

    Parameters
    ----------
    graph
        The pose graph (its poses are the initial state).
    se3_residual
        ``"geodesic"``, ``"g2o"`` or ``"boxminus"`` (see :mod:`posekit.graph.residuals_se3`), or
        ``"sesync"``: minimise SE-Sync's chordal objective instead (2D and 3D, see
        :mod:`posekit.graph.residuals_sesync`); the reported chi2 is then SE-Sync's ``F``.
    """

    def __init__(self, graph: PoseGraph, *, se3_residual: str = "geodesic") -> None:
        if se3_residual not in RESIDUAL_MODES + ("sesync",):
            raise DataError(f"se3_residual must be one of {RESIDUAL_MODES + ('sesync',)}, got {se3_residual!r}")
        self.graph = graph
        self.dim = graph.dim
        self.d = graph.tangent_dim
        self.mode = se3_residual
        n = graph.num_nodes
        fixed = np.zeros(n, bool)
        fixed[graph.fixed_nodes] = True
        if not fixed.any() and len(graph.prior_nodes) == 0 and n:
            fixed[0] = True
        self.fixed = fixed
        self.information = graph.information
        if se3_residual == "sesync":  # SE-Sync's chordal cost (2D and 3D), see residuals_sesync
            self.information = sesync_weights(graph)
            self._z2 = xytheta_from_se2(graph.measurements).reshape(-1, 3) if self.dim == 2 else None
        self.edges: EdgesSE2 | EdgesSE3
        if self.dim == 2:
            self.edges = EdgesSE2.from_graph(graph.edges, graph.measurements)
            self.prior_xyt = xytheta_from_se2(graph.prior_poses).reshape(-1, 3)
        else:
            self.edges = EdgesSE3.from_graph(graph.edges, graph.measurements)
        self.normal = NormalEquations(n, self.d, graph.edges[:, 0], graph.edges[:, 1], graph.prior_nodes, fixed)
        self.active_normal = self.normal
        self._odometry_connected: bool | None = None
        self._subset_cache: dict[bytes, NormalEquations] = {}
        self.linear_solvers: dict = {}  # backend -> SPDSolver, shared by the solves of this problem

    # ---------------------------------------------------------------- state handling
    def initial_state(self):
        return self.state_from_poses(self.graph.poses)

    def state_from_poses(self, poses: np.ndarray):
        if self.dim == 2:
            return xytheta_from_se2(poses).reshape(-1, 3)
        return poses[:, :3, 3].copy(), poses[:, :3, :3].copy()

    def poses_from_state(self, state) -> np.ndarray:
        if self.dim == 2:
            return se2_from_xytheta(state).reshape(-1, 3, 3)
        t, R = state
        out = np.tile(np.eye(4), (len(t), 1, 1))
        out[:, :3, :3] = R
        out[:, :3, 3] = t
        return out

    def retract(self, state, dx: np.ndarray):
        step = self.normal.node_step(dx)
        if self.dim == 2:
            return retract_se2(state, step)
        return retract_se3(state, step)

    # ---------------------------------------------------------------- residuals
    def residuals(self, state, jacobians: bool = False):
        if self.mode == "sesync":
            g = self.graph
            if self._z2 is not None:  # 2D (set with the mode in __init__)
                return sesync_residuals_se2(state, g.edges[:, 0], g.edges[:, 1], self._z2, jacobians)
            return sesync_residuals_se3(state, g.edges[:, 0], g.edges[:, 1], g.measurements[:, :3, :3],
                                        g.measurements[:, :3, 3], jacobians)
        if isinstance(self.edges, EdgesSE2):  # 2D
            return edge_residuals_se2(state, self.edges, jacobians)
        return edge_residuals_se3(state, self.edges, self.mode, jacobians)

    def prior_residuals(self, state, jacobians: bool = False):
        g = self.graph
        if len(g.prior_nodes) == 0:
            return (np.zeros((0, self.d)), np.zeros((0, self.d, self.d))) if jacobians else np.zeros((0, self.d))
        if self.dim == 2:
            return prior_residuals_se2(state, g.prior_nodes, self.prior_xyt, jacobians)
        return prior_residuals_se3(state, g.prior_nodes, g.prior_poses, jacobians)

    def edge_chi2(self, res: np.ndarray) -> np.ndarray:
        """Per-edge ``e^T Omega e`` ``(M,)``."""
        return np.einsum("mi,mij,mj->m", res, self.information, res)

    def prior_chi2(self, pres: np.ndarray) -> float:
        if len(pres) == 0:
            return 0.0
        return float(np.einsum("mi,mij,mj->", pres, self.graph.prior_information, pres))

    def linearize(self, state, weights: np.ndarray | None = None, drop_below: float = 0.0):
        """Normal equations at ``state`` with per-edge weights on the information.

        Edges whose weight is below ``drop_below`` (rejected loop closures: GNC's zero weights,
        the max-mixture null component, DCS / switchable weights ~1e-9) are left out of ``H``
        (not of ``g``, so the fixed point is unchanged): random false closures are what fills
        the Cholesky factor, and without them each factorisation costs what the clean graph's
        does.  The pattern of each such edge subset is cached.  Edges are only dropped while the
        remaining ones still connect the graph (checked once: the odometry must connect it).

        Returns ``H`` (CSR), ``g`` and the per-edge residuals ``(M, d)``; :attr:`active_normal`
        is the :class:`~posekit.graph.assembly.NormalEquations` of ``H``.
        """
        res, Ai, Aj = self.residuals(state, jacobians=True)
        W = self.information if weights is None else self.information * weights[:, None, None]
        blocks, grads = weighted_blocks(res, Ai, Aj, W)
        pres, pA = self.prior_residuals(state, jacobians=True)
        pblocks = pgrads = None
        if len(pres):
            PW = np.matmul(np.swapaxes(pA, 1, 2), self.graph.prior_information)
            pblocks = np.matmul(PW, pA)
            pgrads = np.einsum("mij,mj->mi", PW, pres)
        normal = self.normal
        if weights is not None and drop_below > 0.0:
            keep = weights >= drop_below
            if not keep.all() and self._may_drop(keep):
                normal = self._subset_normal(keep)
                blocks = blocks[keep]
        H = normal.assemble_hessian(blocks, pblocks)
        g = self.normal.assemble_gradient(grads, pgrads)  # the gradient always has every edge
        self.active_normal = normal
        return H, g, res

    def _may_drop(self, keep: np.ndarray) -> bool:
        if self._odometry_connected is None:
            g = self.graph
            e = g.edges[~g.is_loop]
            n = g.num_nodes
            adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
            self._odometry_connected = connected_components(adj, directed=False)[0] == 1
        return bool(self._odometry_connected) and bool(keep[~self.graph.is_loop].all())

    def _subset_normal(self, keep: np.ndarray) -> NormalEquations:
        key = np.packbits(keep).tobytes()
        cached = self._subset_cache.get(key)
        if cached is None:
            g = self.graph
            cached = NormalEquations(g.num_nodes, self.d, g.edges[keep, 0], g.edges[keep, 1], g.prior_nodes,
                                     self.fixed)
            if len(self._subset_cache) >= 4:
                self._subset_cache.pop(next(iter(self._subset_cache)))
            self._subset_cache[key] = cached
        return cached
