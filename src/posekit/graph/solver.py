"""Nonlinear least squares on pose graphs: Gauss-Newton, Levenberg-Marquardt, Powell's dog-leg.

The cost is g2o's ``chi2 = sum_k rho_k(e_k^T Omega_k e_k)`` (``rho`` the identity unless a robust
kernel applies to edge ``k``; robust kernels are handled by iteratively reweighted least squares
with the weights ``rho'(chi2_k)`` recomputed at every linearisation).  The gauge is fixed by the
graph's fixed nodes, else by its priors, else by node 0.

Stopping: relative cost decrease below ``rel_tol``, or the largest step component below
``step_tol``, or ``max_iterations``.  Every iteration is logged (``logging`` at INFO level) and
kept in :attr:`OptimizeResult.history`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from posekit.errors import DataError
from posekit.graph.linear import SPDSolver, available_backends
from posekit.graph.problem import GraphProblem
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress, report

__all__ = ["Kernel", "OptimizeResult", "SolverOptions", "evaluate_chi2", "optimize"]

log = logging.getLogger(__name__)


class Kernel(Protocol):
    """A robust kernel on the squared whitened error ``s = e^T Omega e``."""

    def rho(self, s: np.ndarray) -> np.ndarray: ...

    def weight(self, s: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SolverOptions:
    """Settings of :func:`optimize`.

    Attributes
    ----------
    method
        ``"gn"``, ``"lm"`` or ``"dogleg"``.
    max_iterations
        Linearisations at most.
    rel_tol
        Stop when an accepted step lowers the cost by less than ``rel_tol`` times the cost.
    step_tol
        Stop when the largest step component is below this (m / rad).
    lambda_init
        LM: initial damping ``lambda`` of ``(H + lambda I) dx = -g``; divided by 10 after an
        accepted step, multiplied by 10 after a rejected one (GTSAM's schedule).
    trust_radius
        Dog-leg: initial trust-region radius (norm of the step vector); ``None``: the norm of
        the first Gauss-Newton step.
    linear_solver
        ``"auto"``, ``"cholmod"``, ``"qdldl"`` or ``"superlu"`` (see :mod:`posekit.graph.linear`);
        ``"auto"`` takes CHOLMOD when installed (scikit-sparse, or CVXOPT's bundled copy: the
        ``fast`` extra), else QDLDL in 2D and SuperLU in 3D (the faster of the two on
        sphere2500 / city10000 here).
    se3_residual
        ``"geodesic"``, ``"g2o"`` or ``"boxminus"`` (see :mod:`posekit.graph.residuals_se3`).
    drop_weight
        Robust solves: loop closures whose weight is below this are left out of ``H`` (kept in
        the gradient), see :meth:`posekit.graph.problem.GraphProblem.linearize`; 0 keeps all.
    """

    method: Literal["gn", "lm", "dogleg"] = "gn"
    max_iterations: int = 100
    rel_tol: float = 1e-5
    step_tol: float = 1e-9
    lambda_init: float = 1e-5
    trust_radius: float | None = None
    linear_solver: str = "auto"
    se3_residual: str = "geodesic"
    drop_weight: float = 1e-6


@dataclass
class OptimizeResult:
    """Outcome of :func:`optimize`.

    Attributes
    ----------
    graph
        Copy of the input graph with the optimised poses.
    chi2_initial, chi2_final
        Plain (un-robustified) g2o chi2 before and after.
    cost_final
        The minimised (robust) cost.
    iterations
        Linearisations done.
    converged, reason
        Whether a stopping rule (not the iteration cap) ended the run, and which.
    history
        One dict per iteration: ``iteration, chi2, cost, step, lambda/radius, accepted, time_s``.
    weights
        ``(M,)`` final per-edge weights (1 without a robust kernel).
    time_s
        Wall time of the optimisation (s).
    """

    graph: PoseGraph
    chi2_initial: float
    chi2_final: float
    cost_final: float
    iterations: int
    converged: bool
    reason: str
    history: list[dict] = field(default_factory=list)
    weights: np.ndarray | None = None
    time_s: float = 0.0
    state: object = None


def evaluate_chi2(graph: PoseGraph, *, se3_residual: str = "geodesic") -> float:
    """g2o chi2 ``sum e^T Omega e`` (edges and priors) of ``graph`` at its current poses."""
    problem = GraphProblem(graph, se3_residual=se3_residual)
    state = problem.initial_state()
    return float(problem.edge_chi2(problem.residuals(state)).sum() + problem.prior_chi2(problem.prior_residuals(state)))


class _Objective:
    def __init__(self, problem: GraphProblem, kernel: Kernel | None, robust_mask: np.ndarray | None,
                 fixed_weights: np.ndarray | None) -> None:
        self.problem = problem
        self.kernel = kernel
        m = problem.graph.num_edges
        self.mask = np.ones(m, bool) if robust_mask is None else np.asarray(robust_mask, bool)
        self.fixed_weights = fixed_weights

    def evaluate(self, state):
        res = self.problem.residuals(state)
        s = self.problem.edge_chi2(res)
        prior = self.problem.prior_chi2(self.problem.prior_residuals(state))
        return self.cost(s, prior), s, prior

    def constant(self, s: np.ndarray) -> float:
        """The part of the cost that does not depend on the poses locally (max-mixture offsets).

        The relative-decrease test compares a decrease with the cost minus this part, else the
        null components' offsets (~55 per rejected closure) would stop the solver early.
        """
        if self.kernel is None or not hasattr(self.kernel, "constant"):
            return 0.0
        sk = s[self.mask] if self.fixed_weights is None else (s * self.fixed_weights)[self.mask]
        return float(self.kernel.constant(sk).sum())

    def cost(self, s: np.ndarray, prior: float) -> float:
        if self.fixed_weights is not None:
            s = s * self.fixed_weights
        if self.kernel is None:
            return float(s.sum() + prior)
        robust = self.kernel.rho(s[self.mask]).sum()
        return float(s[~self.mask].sum() + robust + prior)

    def weights(self, s: np.ndarray) -> np.ndarray | None:
        w = None if self.fixed_weights is None else self.fixed_weights.copy()
        if self.kernel is not None:
            w = np.ones_like(s) if w is None else w
            w[self.mask] *= self.kernel.weight(s[self.mask] * (1.0 if self.fixed_weights is None
                                                                else self.fixed_weights[self.mask]))
        return w


def optimize(graph: PoseGraph, options: SolverOptions | None = None, *, kernel: Kernel | None = None,
             robust_mask: np.ndarray | None = None, fixed_weights: np.ndarray | None = None,
             initial_state=None, problem: GraphProblem | None = None,
             progress: Progress | None = None) -> OptimizeResult:
    """Optimise the poses of ``graph``.

    Parameters
    ----------
    graph
        Pose graph; its poses are the initial guess (use :mod:`posekit.graph.init_lago` or
        :mod:`posekit.graph.init_chordal` for a global initialisation).
    options
        :class:`SolverOptions`.
    kernel
        Robust kernel (see :mod:`posekit.graph.robust`) applied to the edges in ``robust_mask``
        (default: all edges).
    fixed_weights
        ``(M,)`` constant weights on the information of each edge (GNC's inner solves).
    initial_state, problem
        Internal warm starts (incremental and GNC use them).

    Returns
    -------
    OptimizeResult
    """
    opts = options or SolverOptions()
    if opts.method not in ("gn", "lm", "dogleg"):
        raise DataError(f"unknown solver method {opts.method!r}; use gn, lm or dogleg")
    t0 = time.perf_counter()
    if problem is None:
        graph.check_connected()
        problem = GraphProblem(graph, se3_residual=opts.se3_residual)
    objective = _Objective(problem, kernel, robust_mask, fixed_weights)
    backend = opts.linear_solver
    if backend == "auto" and graph.dim == 3:
        backend = "cholmod" if "cholmod" in available_backends() else "superlu"  # measured faster on 6x6 blocks
    linear = problem.linear_solvers.setdefault(backend, SPDSolver(backend))  # symbolic work reused
    state = problem.initial_state() if initial_state is None else initial_state
    cost, s, prior = objective.evaluate(state)
    chi2_initial = float(s.sum() + prior)
    if not np.isfinite(cost):
        raise DataError("the initial cost is not finite (NaN or infinite poses?)")
    history: list[dict] = [{"iteration": 0, "chi2": chi2_initial, "cost": cost, "step": 0.0, "accepted": True,
                            "time_s": time.perf_counter() - t0}]
    log.info("iteration 0: chi2 %.6g cost %.6g", chi2_initial, cost)
    converged, reason = False, "maximum iterations reached"
    lam = None
    radius = opts.trust_radius
    iterations = 0
    if problem.normal.size == 0:
        converged, reason = True, "no free variables"
    while iterations < opts.max_iterations and not converged:
        iterations += 1
        weights = objective.weights(s)
        H, g, _ = problem.linearize(state, weights, opts.drop_weight)
        accepted = False
        info: dict = {}
        if opts.method == "gn":
            dx = linear.solve(H, -g)
            new_state = problem.retract(state, dx)
            new_cost, new_s, new_prior = objective.evaluate(new_state)
            accepted = True
        elif opts.method == "lm":
            if lam is None:
                lam = opts.lambda_init
            for _ in range(40):
                dx = linear.solve(problem.active_normal.add_to_diagonal(H, lam), -g)
                new_state = problem.retract(state, dx)
                new_cost, new_s, new_prior = objective.evaluate(new_state)
                if new_cost < cost and np.isfinite(new_cost):
                    lam = max(lam / 10.0, 1e-12)
                    accepted = True
                    break
                lam *= 10.0
                if np.max(np.abs(dx)) < opts.step_tol or lam > 1e12:
                    break
            info["lambda"] = lam
        else:  # dog-leg
            h_gn = linear.solve(H, -g)
            Hg = H @ g
            alpha = (g @ g) / max(g @ Hg, 1e-300)
            h_sd = -alpha * g
            if radius is None:
                radius = float(np.linalg.norm(h_gn))
            for _ in range(30):
                if np.linalg.norm(h_gn) <= radius:
                    dx = h_gn
                elif np.linalg.norm(h_sd) >= radius:
                    dx = -(radius / np.linalg.norm(g)) * g
                else:
                    diff = h_gn - h_sd
                    a, b, c = diff @ diff, 2 * h_sd @ diff, h_sd @ h_sd - radius ** 2
                    beta = (-b + np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)
                    dx = h_sd + beta * diff
                new_state = problem.retract(state, dx)
                new_cost, new_s, new_prior = objective.evaluate(new_state)
                predicted = -(2.0 * g @ dx + dx @ (H @ dx))
                gain = (cost - new_cost) / predicted if predicted > 0 else -1.0
                if gain > 0.75:
                    radius = max(radius, 3.0 * np.linalg.norm(dx))
                elif gain < 0.25:
                    radius = 0.5 * radius
                if gain > 0 and np.isfinite(new_cost):
                    accepted = True
                    break
                if radius < 1e-12:
                    break
            info["radius"] = radius
        step = float(np.max(np.abs(dx))) if dx.size else 0.0
        if accepted:
            decrease = cost - new_cost
            state, s, prior = new_state, new_s, new_prior
            previous, cost = cost, new_cost
        else:
            decrease, previous = 0.0, cost
        chi2 = float(s.sum() + prior)
        history.append({"iteration": iterations, "chi2": chi2, "cost": cost, "step": step, "accepted": accepted,
                        "time_s": time.perf_counter() - t0, **info})
        log.info("iteration %d: chi2 %.6g cost %.6g step %.3g%s", iterations, chi2, cost, step,
                 "" if accepted else " (rejected)")
        report(progress, iterations, opts.max_iterations)
        if not np.isfinite(cost):
            raise DataError(f"the cost became {cost} at iteration {iterations}")
        if accepted and abs(decrease) <= opts.rel_tol * max(previous - objective.constant(s), 1e-300):
            converged, reason = True, "relative cost decrease below rel_tol"
        elif step < opts.step_tol:
            converged, reason = True, "step below step_tol"
        elif cost < 1e-20:
            converged, reason = True, "zero cost"
        elif not accepted:
            converged, reason = True, "no step lowers the cost"
    poses = problem.poses_from_state(state)
    out = graph.with_poses(poses)
    final_weights = objective.weights(s)
    return OptimizeResult(graph=out, chi2_initial=chi2_initial, chi2_final=float(s.sum() + prior),
                          cost_final=cost, iterations=iterations, converged=converged, reason=reason,
                          history=history, weights=np.ones(graph.num_edges) if final_weights is None else final_weights,
                          time_s=time.perf_counter() - t0, state=state)
