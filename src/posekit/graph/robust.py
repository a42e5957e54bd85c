"""Robust loop closures: M-estimators, max-mixtures, switchable constraints, DCS and GNC-TLS.

Every method acts on the loop-closure edges only (odometry is trusted) and works on the
squared whitened error ``s = e^T Omega e`` of an edge.  Kernels are solved by iteratively
reweighted least squares inside :func:`posekit.graph.solver.optimize`:

``huber`` (``delta``)
    ``rho = s`` for ``s <= delta^2``, else ``2 delta sqrt(s) - delta^2``.
``cauchy`` (``c``)
    ``rho = c^2 log(1 + s / c^2)``.
``dcs`` (``phi``; Agarwal et al., ICRA 2013)
    the edge information scaled by ``min(1, 2 phi / (phi + s))^2`` (g2o's ``RobustKernelDCS``).
``switchable`` (``xi``; Sünderhauf & Protzel, IROS 2012)
    a switch ``sigma in [0, 1]`` per loop closure scales its residual, with the switch prior
    ``xi (1 - sigma)^2``.  The switches are eliminated exactly: for fixed poses the optimal switch
    is ``sigma = xi / (xi + s)`` and the joint cost becomes ``xi s / (xi + s)``, so the
    solver minimises the same objective as a joint solve over poses and switches, and reports
    the switch values.
``max-mixture`` (Olson & Agarwal, RSS 2012)
    each loop closure is a mixture of the measured Gaussian (weight ``1 - w0``) and a broad
    null hypothesis with the information scaled by ``null_scale`` (weight ``w0``); at every
    linearisation the more likely component is used (the max, not the sum).
``gnc`` (graduated non-convexity with truncated least squares; Yang et al., RA-L 2020)
    a sequence of weighted least-squares problems with weights from the Black-Rangarajan dual
    of TLS at threshold ``c2``; the control parameter ``mu`` grows by ``mu_factor`` from a convex
    surrogate to TLS.  Each inner solve is warm-started from the previous one.

:func:`robust_optimize` returns the solution and which loop closures were accepted.  By default
it starts from :func:`consistent_seed`: from a plain odometry start every single-edge method
above can reject a whole group of correct closures that close one long loop (see
:mod:`posekit.graph.consistency`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Literal, TypeAlias

import numpy as np

from posekit.errors import ConfigError
from posekit.graph.consistency import pairwise_loop_support
from posekit.graph.init_chain import chain_initialize
from posekit.graph.problem import GraphProblem
from posekit.graph.solver import OptimizeResult, SolverOptions, optimize
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress

__all__ = [
    "DCS",
    "ROBUST_METHODS",
    "Cauchy",
    "Huber",
    "MaxMixture",
    "RobustMethod",
    "RobustOptions",
    "RobustResult",
    "Switchable",
    "robust_method",
    "robust_optimize",
]

log = logging.getLogger(__name__)

RobustMethod: TypeAlias = Literal["none", "huber", "cauchy", "dcs", "switchable", "max_mixture", "gnc"]
ROBUST_METHODS: tuple[RobustMethod, ...] = ("none", "huber", "cauchy", "dcs", "switchable", "max_mixture", "gnc")


def robust_method(name: str) -> RobustMethod:
    """``name`` as a :data:`RobustMethod` (one of :data:`ROBUST_METHODS`; the older spelling
    ``max-mixture`` of earlier config files is read as ``max_mixture``).

    Raises
    ------
    ConfigError
        ``name`` is not a robust method.
    """
    for method in ROBUST_METHODS:
        if method == name.replace("-", "_"):
            return method
    raise ConfigError(f"unknown robust method {name!r}; use one of {', '.join(ROBUST_METHODS)}")


@dataclass(frozen=True)
class Huber:
    delta: float = 1.345

    def rho(self, s):
        d2 = self.delta ** 2
        return np.where(s <= d2, s, 2.0 * self.delta * np.sqrt(s) - d2)

    def weight(self, s):
        return np.where(s <= self.delta ** 2, 1.0, self.delta / np.sqrt(np.maximum(s, 1e-300)))


@dataclass(frozen=True)
class Cauchy:
    c: float = 1.0

    def rho(self, s):
        return self.c ** 2 * np.log1p(s / self.c ** 2)

    def weight(self, s):
        return 1.0 / (1.0 + s / self.c ** 2)


@dataclass(frozen=True)
class DCS:
    phi: float = 1.0

    def rho(self, s):
        return np.where(s <= self.phi, s, self.phi * (3.0 * s - self.phi) / (s + self.phi))

    def weight(self, s):
        return self.scale(s) ** 2

    def scale(self, s):
        """The residual scale ``min(1, 2 phi / (phi + s))`` (reported as the edge's verdict)."""
        return np.minimum(1.0, 2.0 * self.phi / (self.phi + s))


@dataclass(frozen=True)
class Switchable:
    xi: float = 1.0

    def rho(self, s):
        return self.xi * s / (self.xi + s)

    def weight(self, s):
        return (self.xi / (self.xi + s)) ** 2

    def switch(self, s):
        return self.xi / (self.xi + s)


@dataclass(frozen=True)
class MaxMixture:
    """Two-component max-mixture; ``dof`` is the residual dimension (3 or 6)."""

    null_weight: float = 1e-3
    null_scale: float = 1e-9
    dof: int = 3

    @property
    def offset(self) -> float:
        # -2 log-likelihood difference of the null component at s = 0 (common terms dropped)
        return (-2.0 * np.log(self.null_weight) - self.dof * np.log(self.null_scale)
                + 2.0 * np.log(1.0 - self.null_weight))

    def rho(self, s):
        return np.minimum(s, self.null_scale * s + self.offset)

    def weight(self, s):
        return np.where(s <= self.null_scale * s + self.offset, 1.0, self.null_scale)

    def constant(self, s):
        """Pose-independent part of ``rho``: the offset where the null component is chosen."""
        return np.where(s <= self.null_scale * s + self.offset, 0.0, self.offset)


@dataclass(frozen=True)
class RobustOptions:
    """Settings of :func:`robust_optimize`.

    Attributes
    ----------
    method
        One of ``ROBUST_METHODS``.
    huber_delta, cauchy_c, dcs_phi, switch_prior
        Kernel parameters.  ``switch_prior`` is the switch prior information ``xi``; ``None``
        uses the edge dimension (3 in 2D, 6 in 3D), so that a closure whose chi2 equals its
        expected value keeps its switch at 0.5.
    mm_null_weight, mm_null_scale
        Max-mixture null component's weight ``w0`` and information scale ``lambda``.  A closure
        takes the null component when ``s > (-2 log w0 - dof log lambda) / (1 - lambda)``
        (76 in 2D, 138 in 3D with the defaults).  ``lambda = 1e-9``: a rejected closure must
        not pull; with ``1e-6`` the 1,050 rejected false closures of M3500 + 50 % (seed 1) still
        moved the solution by 9.4 m ATE (0.80 m with ``1e-9``).
    gnc_c2
        GNC-TLS threshold on ``s`` (``None``: the 99 % chi-square quantile of the edge dimension:
        11.34 in 2D, 16.81 in 3D).
    gnc_mu_init, gnc_mu_factor, gnc_max_outer, gnc_inner_iterations
        GNC schedule: ``mu`` starts at ``gnc_mu_init``, by default 0.1 from the consistent seed
        (already in the right basin; the textbook convex start would let the false closures
        drag it out again) and ``c2 / (2 s_max - c2)`` from a given start (``s_max`` the
        largest closure error, so every closure begins in the convex zone); it grows by
        ``gnc_mu_factor`` per outer step, with ``gnc_inner_iterations`` warm-started
        linearisations per step (one is enough: the weights move slowly).
    init
        ``"given"``: start from the graph's poses.  ``"consistent"`` (default): start from a
        seed that false closures cannot corrupt and that a long loop closed by many closures at
        once does not defeat (:func:`consistent_seed`: odometry chaining, then a few
        least-squares iterations and a loose DCS solve over the odometry and the loop closures
        with a pairwise-consistent partner, :mod:`posekit.graph.consistency`); the chosen method
        then judges *every* closure from there.  Falls back to ``"given"`` when
        the odometry alone does not connect the graph.
    consistency_window
        Node-rank window of the pairwise consistency test.
    accept_weight
        A loop closure counts as accepted when its final weight exceeds this: the switch value
        (switchable), the residual scale (DCS), ``rho'`` (Huber, Cauchy), the chosen component
        (max-mixture: 1 or 0) or the GNC weight.
    solver
        Inner :class:`~posekit.graph.solver.SolverOptions`.
    """

    method: RobustMethod = "gnc"
    huber_delta: float = 1.345
    cauchy_c: float = 1.0
    dcs_phi: float = 1.0
    switch_prior: float | None = None
    mm_null_weight: float = 1e-3
    mm_null_scale: float = 1e-9
    gnc_c2: float | None = None
    gnc_mu_init: float | None = None
    gnc_mu_factor: float = 2.0
    gnc_max_outer: int = 100
    gnc_inner_iterations: int = 1
    accept_weight: float = 0.5
    init: Literal["given", "consistent"] = "consistent"
    consistency_window: int = 5
    solver: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", robust_method(self.method))  # checked, one spelling
        _check_options(self)


#: ``field: (low, high, low allowed, high allowed)`` of every numeric setting of :class:`RobustOptions`
#: (``None``-able fields are checked when set): a zero GNC threshold divides by zero, a negative
#: switch prior rewards switching correct closures off, a null component as wide as the closure
#: rejects nothing.
_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "huber_delta": (0.0, math.inf, False, False), "cauchy_c": (0.0, math.inf, False, False),
    "dcs_phi": (0.0, math.inf, False, False), "switch_prior": (0.0, math.inf, False, False),
    "mm_null_weight": (0.0, 1.0, False, False), "mm_null_scale": (0.0, 1.0, False, False),
    "gnc_c2": (0.0, math.inf, False, False), "gnc_mu_init": (0.0, math.inf, False, False),
    "gnc_mu_factor": (1.0, math.inf, False, False), "gnc_max_outer": (1.0, math.inf, True, False),
    "gnc_inner_iterations": (1.0, math.inf, True, False), "accept_weight": (0.0, 1.0, True, True),
    "consistency_window": (1.0, math.inf, True, False),
}


def _check_options(opts: RobustOptions) -> None:
    """Every numeric setting finite and in its range, else a :class:`ConfigError` naming it."""
    for name, (low, high, low_ok, high_ok) in _RANGES.items():
        value = getattr(opts, name)
        if value is None:
            continue
        above = value >= low if low_ok else value > low
        below = value <= high if high_ok else value < high
        if not (math.isfinite(value) and above and below):
            bound = f"{'>=' if low_ok else '>'} {low:g}" + ("" if high == math.inf else
                                                           f" and {'<=' if high_ok else '<'} {high:g}")
            raise ConfigError(f"robust setting {name} must be a finite number {bound}, got {value!r}")


@dataclass
class RobustResult:
    """Robust solution and the verdict on each loop closure.

    Attributes
    ----------
    result
        The final :class:`~posekit.graph.solver.OptimizeResult` (its ``chi2_final`` counts every
        edge, rejected ones included).
    accepted
        ``(M,)`` bool: True for odometry and for accepted loop closures.
    loop_weights
        ``(M,)`` final weights (switch values for ``switchable``), 1 for odometry.
    outer_iterations, inner_iterations
        GNC outer steps and total linearisations.
    time_s
        Wall time (s).
    chi2_inliers
        chi2 over the accepted edges only.
    """

    result: OptimizeResult
    accepted: np.ndarray
    loop_weights: np.ndarray
    outer_iterations: int
    inner_iterations: int
    time_s: float
    chi2_inliers: float

    @property
    def rejected_loops(self) -> np.ndarray:
        """Indices of the rejected loop-closure edges."""
        return np.flatnonzero(~self.accepted)


def _kernel(opts: RobustOptions, dof: int):
    m = opts.method
    if m == "huber":
        return Huber(opts.huber_delta)
    if m == "cauchy":
        return Cauchy(opts.cauchy_c)
    if m == "dcs":
        return DCS(opts.dcs_phi)
    if m == "switchable":
        return Switchable(float(dof) if opts.switch_prior is None else opts.switch_prior)
    if m == "max_mixture":
        return MaxMixture(opts.mm_null_weight, opts.mm_null_scale, dof)
    raise ConfigError(f"unknown robust method {m!r}; use one of {', '.join(ROBUST_METHODS)}")


def robust_optimize(graph: PoseGraph, options: RobustOptions | None = None, *,
                    progress: Progress | None = None) -> RobustResult:
    """Optimise ``graph`` treating its loop closures (``graph.is_loop``) as possibly wrong.

    With ``options.init == "consistent"`` (default) the start is :func:`consistent_seed`
    (odometry chaining plus the pairwise-consistent closures); with ``"given"`` the graph's
    poses are the start: then use odometry chaining
    (:func:`posekit.graph.init_chain.chain_initialize`), which false closures cannot corrupt,
    rather than a global initialisation over all edges.
    """
    opts = options or RobustOptions()
    if opts.init not in ("given", "consistent"):
        raise ConfigError(f"unknown robust init {opts.init!r}; use given or consistent")
    t0 = time.perf_counter()
    graph.check_connected()
    loops = graph.is_loop
    seeded = None
    problem = GraphProblem(graph, se3_residual=opts.solver.se3_residual)
    if opts.init == "consistent" and opts.method != "none" and loops.any():
        given = problem.initial_state()
        chi2_given = float(problem.edge_chi2(problem.residuals(given)).sum()
                           + problem.prior_chi2(problem.prior_residuals(given)))
        poses, seeded = _seed(graph, opts)
        graph = graph.with_poses(poses)
        problem.graph = graph  # same edges: only the start changes
        result = _robust(graph, problem, opts, progress, t0, seeded)
        result.result.chi2_initial = chi2_given  # of the caller's poses, not of the seed
        return result
    return _robust(graph, problem, opts, progress, t0, seeded)


def _robust(graph: PoseGraph, problem: GraphProblem, opts: RobustOptions, progress: Progress | None,
            t0: float, seeded: np.ndarray | None) -> RobustResult:
    loops = graph.is_loop
    if opts.method == "none":
        res = optimize(graph, opts.solver, problem=problem, progress=progress)
        return _finish(problem, res, np.ones(graph.num_edges), opts, 0, res.iterations, t0)
    if opts.method != "gnc":
        kernel = _kernel(opts, graph.tangent_dim)
        res = optimize(graph, opts.solver, kernel=kernel, robust_mask=loops, problem=problem, progress=progress)
        s = problem.edge_chi2(problem.residuals(res.state))
        w = np.ones(graph.num_edges)
        if isinstance(kernel, Switchable):
            w[loops] = kernel.switch(s[loops])
        elif isinstance(kernel, DCS):
            w[loops] = kernel.scale(s[loops])
        elif isinstance(kernel, MaxMixture):
            w[loops] = (kernel.weight(s[loops]) == 1.0).astype(float)
        else:
            w[loops] = kernel.weight(s[loops])
        return _finish(problem, res, w, opts, 0, res.iterations, t0)
    return _gnc(graph, problem, opts, progress, t0, seeded)


def consistent_seed(graph: PoseGraph, opts: RobustOptions | None = None) -> np.ndarray:
    """Start poses for robust optimisation that false loop closures cannot corrupt.

    Odometry chaining; then, over the odometry plus the loop closures that have a
    pairwise-consistent partner (:func:`~posekit.graph.consistency.pairwise_loop_support`, window
    ``opts.consistency_window``), a few least-squares iterations followed by a loose DCS solve
    (``opts.dcs_phi``).  Returns the graph's own poses when its odometry edges do not connect it.

    Returns
    -------
    ndarray
        ``(N, 3, 3)``/``(N, 4, 4)`` ``T_world_node``.
    """
    return _seed(graph, opts or RobustOptions())[0]


def _seed(graph: PoseGraph, opts: RobustOptions) -> tuple[np.ndarray, np.ndarray]:
    """:func:`consistent_seed` and the ``(M,)`` mask of the loop closures it trusts (supported
    and accepted by its DCS solve)."""
    used = np.zeros(graph.num_edges, bool)
    odometry = graph.subset_edges(~graph.is_loop)
    if len(odometry.components()) > 1:
        return graph.poses, used
    chained = chain_initialize(odometry, keep_roots=True)
    support = pairwise_loop_support(graph, chained, window=opts.consistency_window)
    used = graph.is_loop & (support > 0)
    sub = graph.subset_edges(~graph.is_loop | used).with_poses(chained)
    if not sub.is_loop.any():
        return chained, used
    # the supported closures are nearly all correct (M3500 + 50 %: 4 of 1,050 false ones pass):
    # least squares over them pulls in a long loop that a kernel would reject from odometry,
    # then DCS drops the few false ones that slipped through (both loose: the chosen method
    # polishes; no edge dropping: this subgraph has hardly any false closures to fill H)
    problem = GraphProblem(sub, se3_residual=opts.solver.se3_residual)  # shared: one pattern, one analysis
    quick = replace(opts.solver, max_iterations=min(opts.solver.max_iterations, 5), rel_tol=1e-2, drop_weight=0.0)
    l2 = optimize(sub, quick, problem=problem)
    kernel = DCS(opts.dcs_phi)
    res = optimize(sub, replace(quick, max_iterations=opts.solver.max_iterations), kernel=kernel,
                   robust_mask=sub.is_loop, initial_state=l2.state, problem=problem)
    log.info("consistent seed: %d of %d loop closures supported; L2 %d + DCS %d iterations",
             int(used.sum()), int(graph.is_loop.sum()), l2.iterations, res.iterations)
    s = problem.edge_chi2(problem.residuals(res.state))
    trusted = used.copy()
    trusted[used] = kernel.scale(s[sub.is_loop]) > opts.accept_weight
    return res.graph.poses, trusted


def _gnc(graph: PoseGraph, problem: GraphProblem, opts: RobustOptions, progress, t0: float,
         seeded: np.ndarray | None = None) -> RobustResult:
    loops = graph.is_loop
    c2 = opts.gnc_c2 if opts.gnc_c2 is not None else (11.345 if graph.dim == 2 else 16.812)
    weights = np.ones(graph.num_edges)
    state = problem.initial_state()
    inner = 0
    s = problem.edge_chi2(problem.residuals(state))
    smax = float(s[loops].max()) if loops.any() else 0.0
    if smax <= c2:  # every closure already an inlier: the plain solve, then check again
        res = optimize(graph, opts.solver, initial_state=state, problem=problem)
        state, inner = res.state, res.iterations
        s = problem.edge_chi2(problem.residuals(state))
        smax = float(s[loops].max()) if loops.any() else 0.0
        if smax <= c2:
            return _finish(problem, res, weights, opts, 0, inner, t0)
    # textbook start: mu such that the closure with error s_ref is at the edge of the convex zone;
    # s_ref = the largest error overall, or, from the consistent seed, the largest error among
    # the closures the seed trusted (at most mu = 0.1: the seed is in the right basin, and a
    # convex start would let the false closures drag it out again)
    trusted = loops if seeded is None or not seeded.any() else seeded
    s_ref = float(s[trusted].max()) if trusted.any() else smax
    if opts.gnc_mu_init is not None:
        mu = opts.gnc_mu_init
    elif seeded is not None and seeded.any():
        mu = min(0.1, c2 / max(2.0 * s_ref - c2, 1e-12))
    else:
        mu = c2 / max(2.0 * smax - c2, 1e-12)
    inner_opts = replace(opts.solver, max_iterations=opts.gnc_inner_iterations, rel_tol=1e-3)
    outer = 0
    for outer in range(1, opts.gnc_max_outer + 1):
        sl = s[loops]
        lo = mu / (mu + 1.0) * c2
        hi = (mu + 1.0) / mu * c2
        w = np.sqrt(c2 * mu * (mu + 1.0) / np.maximum(sl, 1e-300)) - mu
        w = np.where(sl <= lo, 1.0, np.where(sl >= hi, 0.0, np.clip(w, 0.0, 1.0)))
        previous = weights[loops].copy()
        weights[loops] = w
        res = optimize(graph, inner_opts, fixed_weights=weights, initial_state=state, problem=problem)
        state = res.state
        inner += res.iterations
        s = problem.edge_chi2(problem.residuals(state))
        binary = np.all((w < 1e-6) | (w > 1 - 1e-6))
        if binary and np.array_equal(previous > 0.5, w > 0.5) and outer > 1:
            break
        mu *= opts.gnc_mu_factor
    # final polish with the binary inlier set
    final_w = np.where(weights > opts.accept_weight, 1.0, 0.0)
    final_w[~loops] = 1.0
    res = optimize(graph, opts.solver, fixed_weights=final_w, initial_state=state, problem=problem)
    inner += res.iterations
    return _finish(problem, res, weights, opts, outer, inner, t0)


def _finish(problem: GraphProblem, res: OptimizeResult, weights: np.ndarray, opts: RobustOptions,
            outer: int, inner: int, t0: float) -> RobustResult:
    loops = problem.graph.is_loop
    accepted = ~loops | (weights > opts.accept_weight)
    s = problem.edge_chi2(problem.residuals(res.state))
    return RobustResult(result=res, accepted=accepted, loop_weights=weights, outer_iterations=outer,
                        inner_iterations=inner, time_s=time.perf_counter() - t0,
                        chi2_inliers=float(s[accepted].sum()))
