"""Incremental pose-graph optimisation: add nodes and edges, re-optimise with a warm start.

:class:`IncrementalOptimizer` keeps the current estimate; a new node without a pose is placed by
composing the first edge that reaches it from an existing node, so each re-optimisation starts
next to the previous optimum and needs only a few iterations.  A robust kernel (e.g.
max-mixtures, as the rover design uses for its loop closures) can be applied to loop edges; in
incremental use each loop closure is judged against a graph that is already consistent, which
is how max-mixtures are meant to run.

:func:`replay_incremental` feeds a complete graph through the optimiser in batches of nodes
(online-SLAM order), e.g. to evaluate a robust back-end as it would run on the robot.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from posekit.errors import DataError
from posekit.graph.problem import GraphProblem
from posekit.graph.robust import RobustOptions, RobustResult, _finish, _kernel
from posekit.graph.solver import OptimizeResult, SolverOptions, optimize
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress, report

__all__ = ["IncrementalOptimizer", "replay_incremental"]


class IncrementalOptimizer:
    """Online pose graph.

    Parameters
    ----------
    dim
        2 or 3.
    options
        Solver settings of each re-optimisation (default: Gauss-Newton, at most 10 iterations).
    robust
        Optional robust settings; its kernel (not GNC) is applied to loop edges.
    """

    def __init__(self, dim: int, options: SolverOptions | None = None, robust: RobustOptions | None = None) -> None:
        if dim not in (2, 3):
            raise DataError(f"dimension must be 2 or 3, got {dim}")
        self.dim = dim
        self.options = options or SolverOptions(max_iterations=10)
        self.robust = robust
        if robust is not None and robust.method in ("gnc", "none"):
            self.kernel = None
        else:
            self.kernel = None if robust is None else _kernel(robust, 3 if dim == 2 else 6)
        self._ids: list[int] = []
        self._index: dict[int, int] = {}
        self._poses: list[np.ndarray] = []
        self._known: list[bool] = []
        self._edges: list[tuple[int, int]] = []
        self._meas: list[np.ndarray] = []
        self._info: list[np.ndarray] = []
        self._loop: list[bool] = []
        self.last_result: OptimizeResult | None = None

    @property
    def num_nodes(self) -> int:
        return len(self._ids)

    def add_node(self, node_id: int, pose: np.ndarray | None = None) -> None:
        """Add a node; ``pose`` ``T_world_node`` or None (placed from its first edge)."""
        if node_id in self._index:
            raise DataError(f"node {node_id} already exists")
        self._index[node_id] = len(self._ids)
        self._ids.append(int(node_id))
        self._poses.append(np.eye(self.dim + 1) if pose is None else np.asarray(pose, dtype=np.float64))
        self._known.append(pose is not None or not self._ids[:-1])

    def add_edge(self, from_id: int, to_id: int, measurement: np.ndarray, information: np.ndarray,
                 is_loop: bool | None = None) -> None:
        """Add the relative pose ``T_from_to`` with its information matrix."""
        for nid in (from_id, to_id):
            if nid not in self._index:
                raise DataError(f"edge {from_id} -> {to_id} refers to node {nid}, which was not added")
        i, j = self._index[from_id], self._index[to_id]
        meas = np.asarray(measurement, dtype=np.float64)
        if not self._known[j] and self._known[i]:
            self._poses[j] = self._poses[i] @ meas
            self._known[j] = True
        elif not self._known[i] and self._known[j]:
            self._poses[i] = self._poses[j] @ np.linalg.inv(meas)
            self._known[i] = True
        self._edges.append((i, j))
        self._meas.append(meas)
        self._info.append(np.asarray(information, dtype=np.float64))
        self._loop.append(abs(to_id - from_id) != 1 if is_loop is None else bool(is_loop))

    def graph(self) -> PoseGraph:
        """The current graph with the current estimate."""
        s = self.dim + 1
        t = 3 if self.dim == 2 else 6
        return PoseGraph(dim=self.dim, ids=np.array(self._ids, dtype=np.int64),
                         poses=np.array(self._poses).reshape(-1, s, s),
                         edges=np.array(self._edges, dtype=np.int64).reshape(-1, 2),
                         measurements=np.array(self._meas).reshape(-1, s, s),
                         information=np.array(self._info).reshape(-1, t, t),
                         is_loop=np.array(self._loop, dtype=bool))

    @property
    def num_edges(self) -> int:
        return len(self._edges)

    def optimize(self, *, unweighted: Sequence[int] = (), max_iterations: int | None = None) -> OptimizeResult:
        """Re-optimise from the current estimate (warm start).

        Parameters
        ----------
        unweighted
            Indices (in order of addition) of loop edges solved by plain least squares in this
            call only, without the robust kernel: a group of closures that were checked against
            each other pulls the graph into their basin, after which the kernel judges them.
        max_iterations
            Overrides the solver's iteration limit for this call.
        """
        graph = self.graph()
        mask = None
        if self.kernel is not None:
            mask = graph.is_loop.copy()
            idx = np.asarray(unweighted, dtype=np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= graph.num_edges):
                raise DataError(f"unweighted edge index out of range 0..{graph.num_edges - 1}: {idx.tolist()}")
            mask[idx] = False
        options = self.options if max_iterations is None else replace(self.options, max_iterations=max_iterations)
        result = optimize(graph, options, kernel=self.kernel, robust_mask=mask)
        self._poses = list(result.graph.poses)
        self.last_result = result
        return result


def replay_incremental(graph: PoseGraph, *, batch: int = 100, robust: RobustOptions | None = None,
                       options: SolverOptions | None = None, final_iterations: int = 20,
                       progress: Progress | None = None) -> RobustResult:
    """Run ``graph`` through an :class:`IncrementalOptimizer` in id order, ``batch`` nodes at a time.

    Edges are added as soon as both their nodes exist.  Returns the same verdicts as
    :func:`posekit.graph.robust.robust_optimize` (the kernel's weights of the loop closures).
    """
    t0 = time.perf_counter()
    opts = robust or RobustOptions(method="max_mixture")
    inc = IncrementalOptimizer(graph.dim, options or SolverOptions(max_iterations=5, rel_tol=1e-3), opts)
    order = np.argsort(graph.ids)
    rank = np.empty(graph.num_nodes, np.int64)
    rank[order] = np.arange(graph.num_nodes)
    edge_rank = rank[graph.edges].max(axis=1)
    edge_order = np.lexsort((graph.is_loop, edge_rank))  # odometry first within a node
    inner = 0
    e_ptr = 0
    for start in range(0, graph.num_nodes, batch):
        stop = min(start + batch, graph.num_nodes)
        for n in order[start:stop]:
            inc.add_node(int(graph.ids[n]), graph.poses[n] if start == 0 and n == order[0] else None)
        while e_ptr < len(edge_order) and edge_rank[edge_order[e_ptr]] < stop:
            k = edge_order[e_ptr]
            a, b = graph.edges[k]
            inc.add_edge(int(graph.ids[a]), int(graph.ids[b]), graph.measurements[k], graph.information[k],
                         bool(graph.is_loop[k]))
            e_ptr += 1
        inner += inc.optimize().iterations
        report(progress, stop, graph.num_nodes)
    # the incremental graph orders edges by arrival; map back to the input's edge order
    final_graph = inc.graph()
    inverse = np.empty(len(edge_order), np.int64)
    inverse[edge_order] = np.arange(len(edge_order))
    node_of_id = {int(v): k for k, v in enumerate(final_graph.ids)}
    perm = np.array([node_of_id[int(v)] for v in graph.ids])
    poses = final_graph.poses[perm]
    full = graph.with_poses(poses)
    problem = GraphProblem(full, se3_residual=opts.solver.se3_residual)
    kernel = inc.kernel
    result = optimize(full, replace(opts.solver, max_iterations=final_iterations), kernel=kernel,
                      robust_mask=full.is_loop if kernel is not None else None, problem=problem)
    inner += result.iterations
    s = problem.edge_chi2(problem.residuals(result.state))
    w = np.ones(full.num_edges)
    if kernel is not None:
        loops = full.is_loop
        raw = kernel.weight(s[loops])
        if opts.method == "max_mixture":
            w[loops] = (raw == 1.0).astype(float)
        elif hasattr(kernel, "switch"):
            w[loops] = kernel.switch(s[loops])
        elif hasattr(kernel, "scale"):
            w[loops] = kernel.scale(s[loops])
        else:
            w[loops] = raw
    return _finish(problem, result, w, opts, 0, inner, t0)
