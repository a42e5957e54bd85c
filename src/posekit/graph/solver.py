"""Nonlinear least squares on pose graphs: Gauss-Newton, Levenberg-Marquardt, Powell's dog-leg.

The cost is g2o's ``chi2 = sum_k rho_k(e_k^T Omega_k e_k)`` (``rho`` the identity unless a robust
kernel applies to edge ``k``; robust kernels are handled by iteratively reweighted least squares
with the weights ``rho'(chi2_k)`` recomputed at every linearisation).  The gauge is fixed by the
graph's fixed nodes, else by its priors, else by node 0.

One loop (:func:`optimize`) drives a step policy chosen once from ``SolverOptions.method``:
:class:`GaussNewtonPolicy`, :class:`LevenbergMarquardtPolicy` or :class:`DogLegPolicy`, each an
object with GTSAM-style ``iterate()`` that returns the step it tried and whether it was taken.

Stopping: relative cost decrease below ``rel_tol``, or the largest step component below
``step_tol``, or ``max_iterations``.  Every iteration is logged (``logging`` at INFO level) and
kept in :attr:`OptimizeResult.history`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.graph.linear import SPDSolver, available_backends
from posekit.graph.problem import GraphProblem
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress, report

__all__ = [
    "DampingSchedule",
    "DogLegPolicy",
    "Evaluation",
    "GaussNewtonPolicy",
    "Kernel",
    "LevenbergMarquardtPolicy",
    "Linearisation",
    "OptimizeResult",
    "SolverOptions",
    "StepPolicy",
    "Trial",
    "TrustRegionSchedule",
    "evaluate_chi2",
    "optimize",
    "step_policy",
]

log = logging.getLogger(__name__)


class Kernel(Protocol):
    """A robust kernel on the squared whitened error ``s = e^T Omega e``."""

    def rho(self, s: np.ndarray) -> np.ndarray: ...

    def weight(self, s: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class DampingSchedule:
    """Levenberg-Marquardt's damping schedule (GTSAM's).

    Attributes
    ----------
    factor
        ``lambda`` is divided by this after an accepted step, multiplied after a rejected one.
    minimum, maximum
        Bounds of ``lambda``: it never drops below ``minimum``; above ``maximum`` the
        iteration gives up.
    max_tries
        Damped solves per iteration at most.
    """

    factor: float = 10.0
    minimum: float = 1e-12
    maximum: float = 1e12
    max_tries: int = 40

    def __post_init__(self) -> None:
        if self.max_tries < 1:
            raise ConfigError(f"damping.max_tries must be >= 1, got {self.max_tries}")


@dataclass(frozen=True)
class TrustRegionSchedule:
    """Dog-leg's trust-region schedule on the gain ratio (actual / predicted decrease).

    Attributes
    ----------
    good_gain, poor_gain
        Above ``good_gain`` the radius grows to at least ``grow`` times the step; below
        ``poor_gain`` it shrinks by ``shrink``.
    grow, shrink
        The factors.
    min_radius
        Below this radius the iteration gives up.
    max_tries
        Steps tried per iteration at most.
    """

    good_gain: float = 0.75
    poor_gain: float = 0.25
    grow: float = 3.0
    shrink: float = 0.5
    min_radius: float = 1e-12
    max_tries: int = 30

    def __post_init__(self) -> None:
        if self.max_tries < 1:
            raise ConfigError(f"trust_region.max_tries must be >= 1, got {self.max_tries}")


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
        accepted step, multiplied by 10 after a rejected one (GTSAM's schedule, ``damping``).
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
    damping
        LM's :class:`DampingSchedule`.
    trust_region
        Dog-leg's :class:`TrustRegionSchedule`.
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
    damping: DampingSchedule = field(default_factory=DampingSchedule)
    trust_region: TrustRegionSchedule = field(default_factory=TrustRegionSchedule)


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


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """A state with its cost: ``cost`` (robust), ``s`` (per-edge chi2) and ``prior`` (prior chi2)."""

    state: Any
    cost: float
    s: np.ndarray
    prior: float


@dataclass(frozen=True, kw_only=True)
class Linearisation:
    """The normal equations ``H dx = -g`` at ``state`` and the means to try a step from it.

    Attributes
    ----------
    H, g
        Gauss-Newton Hessian (sparse) and gradient at ``state``.
    state
        The linearisation point.
    problem
        The :class:`~posekit.graph.problem.GraphProblem` (retraction, damping pattern).
    linear
        The sparse SPD solver.
    objective
        Evaluates the (robust) cost of a state.
    """

    H: Any
    g: np.ndarray
    state: Any
    problem: GraphProblem
    linear: SPDSolver
    objective: _Objective

    def solve(self, A: Any) -> np.ndarray:
        """The step ``dx`` solving ``A dx = -g`` (``A`` is ``H`` or a damped ``H``)."""
        return self.linear.solve(A, -self.g)

    def try_step(self, dx: np.ndarray) -> Evaluation:
        """The state retracted by ``dx`` and its cost."""
        new_state = self.problem.retract(self.state, dx)
        cost, s, prior = self.objective.evaluate(new_state)
        return Evaluation(state=new_state, cost=cost, s=s, prior=prior)


@dataclass(frozen=True, kw_only=True)
class Trial:
    """What a step policy's iteration produced: the last step tried and whether it was taken.

    ``info`` holds the policy's state for the history (``lambda`` or ``radius``).
    """

    dx: np.ndarray
    candidate: Evaluation
    accepted: bool
    info: dict = field(default_factory=dict)


class StepPolicy(Protocol):
    """One iteration of a nonlinear least-squares method (GTSAM's ``iterate()``)."""

    def iterate(self, lin: Linearisation, current: Evaluation) -> Trial:
        """The step from ``current`` given the normal equations ``lin`` at its state."""
        ...


class GaussNewtonPolicy:
    """Gauss-Newton: the full step ``H dx = -g``, always taken."""

    def iterate(self, lin: Linearisation, current: Evaluation) -> Trial:
        """Solve the normal equations once."""
        dx = lin.solve(lin.H)
        return Trial(dx=dx, candidate=lin.try_step(dx), accepted=True)


class LevenbergMarquardtPolicy:
    """Levenberg-Marquardt: ``(H + lambda I) dx = -g``, ``lambda`` adapted per try (GTSAM's schedule).

    Parameters
    ----------
    lambda_init
        The first damping.
    step_tol
        A rejected step smaller than this ends the iteration's tries.
    schedule
        Factor, bounds and number of tries of the damping.
    """

    def __init__(self, lambda_init: float, step_tol: float, schedule: DampingSchedule) -> None:
        self.lam = lambda_init
        self.step_tol = step_tol
        self.schedule = schedule

    def iterate(self, lin: Linearisation, current: Evaluation) -> Trial:
        """Raise the damping until a step lowers the cost (then lower it), or give up."""
        sch = self.schedule
        for _ in range(sch.max_tries):
            dx = lin.solve(lin.problem.active_normal.add_to_diagonal(lin.H, self.lam))
            candidate = lin.try_step(dx)
            if candidate.cost < current.cost and np.isfinite(candidate.cost):
                self.lam = max(self.lam / sch.factor, sch.minimum)
                return Trial(dx=dx, candidate=candidate, accepted=True, info={"lambda": self.lam})
            self.lam *= sch.factor
            if np.max(np.abs(dx)) < self.step_tol or self.lam > sch.maximum:
                break
        return Trial(dx=dx, candidate=candidate, accepted=False, info={"lambda": self.lam})


class DogLegPolicy:
    """Powell's dog-leg: the Gauss-Newton / steepest-descent blend inside a trust region.

    Parameters
    ----------
    radius
        Initial trust-region radius; ``None``: the norm of the first Gauss-Newton step.
    schedule
        Gain thresholds, growth and shrink factors, smallest radius and tries.
    """

    def __init__(self, radius: float | None, schedule: TrustRegionSchedule) -> None:
        self.radius = radius
        self.schedule = schedule

    @staticmethod
    def _step(h_gn: np.ndarray, h_sd: np.ndarray, g: np.ndarray, radius: float) -> np.ndarray:
        """The dog-leg step of length at most ``radius``."""
        if np.linalg.norm(h_gn) <= radius:
            return h_gn
        if np.linalg.norm(h_sd) >= radius:
            return -(radius / np.linalg.norm(g)) * g
        diff = h_gn - h_sd
        a, b, c = diff @ diff, 2 * h_sd @ diff, h_sd @ h_sd - radius ** 2
        beta = (-b + np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)
        return h_sd + beta * diff

    def iterate(self, lin: Linearisation, current: Evaluation) -> Trial:
        """Shrink the trust region until the step's gain is positive, or give up."""
        sch = self.schedule
        H, g = lin.H, lin.g
        h_gn = lin.solve(H)
        Hg = H @ g
        alpha = (g @ g) / max(g @ Hg, 1e-300)
        h_sd = -alpha * g
        if self.radius is None:
            self.radius = float(np.linalg.norm(h_gn))
        accepted = False
        for _ in range(sch.max_tries):
            dx = self._step(h_gn, h_sd, g, self.radius)
            candidate = lin.try_step(dx)
            predicted = -(2.0 * g @ dx + dx @ (H @ dx))
            gain = (current.cost - candidate.cost) / predicted if predicted > 0 else -1.0
            if gain > sch.good_gain:
                self.radius = max(self.radius, sch.grow * np.linalg.norm(dx))
            elif gain < sch.poor_gain:
                self.radius = sch.shrink * self.radius
            if gain > 0 and np.isfinite(candidate.cost):
                accepted = True
                break
            if self.radius < sch.min_radius:
                break
        return Trial(dx=dx, candidate=candidate, accepted=accepted, info={"radius": self.radius})


def step_policy(opts: SolverOptions) -> StepPolicy:
    """The step policy of ``opts.method``.

    Raises
    ------
    DataError
        An unknown method.
    """
    if opts.method == "gn":
        return GaussNewtonPolicy()
    if opts.method == "lm":
        return LevenbergMarquardtPolicy(opts.lambda_init, opts.step_tol, opts.damping)
    if opts.method == "dogleg":
        return DogLegPolicy(opts.trust_radius, opts.trust_region)
    raise DataError(f"unknown solver method {opts.method!r}; use gn, lm or dogleg")


def _linear_solver(problem: GraphProblem, graph: PoseGraph, opts: SolverOptions) -> SPDSolver:
    backend = opts.linear_solver
    if backend == "auto" and graph.dim == 3:
        backend = "cholmod" if "cholmod" in available_backends() else "superlu"  # measured faster on 6x6 blocks
    return problem.linear_solvers.setdefault(backend, SPDSolver(backend))  # symbolic work reused


def _stop_reason(opts: SolverOptions, trial: Trial, decrease: float, previous: float, step: float,
                 current: Evaluation, objective: _Objective) -> str:
    """Why the solver stops after this iteration (``""``: it goes on)."""
    if trial.accepted and abs(decrease) <= opts.rel_tol * max(previous - objective.constant(current.s),
                                                                1e-300):
        return "relative cost decrease below rel_tol"
    if step < opts.step_tol:
        return "step below step_tol"
    if current.cost < 1e-20:
        return "zero cost"
    if not trial.accepted:
        return "no step lowers the cost"
    return ""


def _evaluate(objective: _Objective, state: Any) -> Evaluation:
    cost, s, prior = objective.evaluate(state)
    return Evaluation(state=state, cost=cost, s=s, prior=prior)


def optimize(graph: PoseGraph, options: SolverOptions | None = None, *, kernel: Kernel | None = None,
             robust_mask: np.ndarray | None = None, fixed_weights: np.ndarray | None = None,
             initial_state=None, problem: GraphProblem | None = None,
             progress: Progress | None = None) -> OptimizeResult:
    """Optimise the poses of ``graph``: one loop, the step chosen by ``options.method``'s policy.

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
    policy = step_policy(opts)
    t0 = time.perf_counter()
    if problem is None:
        graph.check_connected()
        problem = GraphProblem(graph, se3_residual=opts.se3_residual)
    objective = _Objective(problem, kernel, robust_mask, fixed_weights)
    linear = _linear_solver(problem, graph, opts)
    current = _evaluate(objective, problem.initial_state() if initial_state is None else initial_state)
    chi2_initial = float(current.s.sum() + current.prior)
    if not np.isfinite(current.cost):
        raise DataError("the initial cost is not finite (NaN or infinite poses?)")
    history: list[dict] = [{"iteration": 0, "chi2": chi2_initial, "cost": current.cost, "step": 0.0,
                            "accepted": True, "time_s": time.perf_counter() - t0}]
    log.info("iteration 0: chi2 %.6g cost %.6g", chi2_initial, current.cost)
    reason = "no free variables" if problem.normal.size == 0 else ""
    iterations = 0
    while iterations < opts.max_iterations and not reason:
        iterations += 1
        H, g, _ = problem.linearize(current.state, objective.weights(current.s), opts.drop_weight)
        lin = Linearisation(H=H, g=g, state=current.state, problem=problem, linear=linear,
                            objective=objective)
        trial = policy.iterate(lin, current)
        step = float(np.max(np.abs(trial.dx))) if trial.dx.size else 0.0
        previous = current.cost
        decrease = previous - trial.candidate.cost if trial.accepted else 0.0
        if trial.accepted:
            current = trial.candidate
        chi2 = float(current.s.sum() + current.prior)
        history.append({"iteration": iterations, "chi2": chi2, "cost": current.cost, "step": step,
                        "accepted": trial.accepted, "time_s": time.perf_counter() - t0, **trial.info})
        log.info("iteration %d: chi2 %.6g cost %.6g step %.3g%s", iterations, chi2, current.cost, step,
                 "" if trial.accepted else " (rejected)")
        report(progress, iterations, opts.max_iterations)
        if not np.isfinite(current.cost):
            raise DataError(f"the cost became {current.cost} at iteration {iterations}")
        reason = _stop_reason(opts, trial, decrease, previous, step, current, objective)
    converged = bool(reason)
    final_weights = objective.weights(current.s)
    return OptimizeResult(graph=graph.with_poses(problem.poses_from_state(current.state)),
                          chi2_initial=chi2_initial, chi2_final=float(current.s.sum() + current.prior),
                          cost_final=current.cost, iterations=iterations, converged=converged,
                          reason=reason if converged else "maximum iterations reached", history=history,
                          weights=np.ones(graph.num_edges) if final_weights is None else final_weights,
                          time_s=time.perf_counter() - t0, state=current.state)
