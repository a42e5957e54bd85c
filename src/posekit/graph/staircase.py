"""The Riemannian staircase (SE-Sync, Rosen et al. IJRR 2019, §5; Boumal 2015's saddle escape).

When the certificate of :mod:`posekit.graph.certificate` fails at a solution, SE-Sync's problem
``min tr(Y M Yᵀ)`` is lifted to rank ``r = d + 1`` (rotation blocks ``Y_i ∈ St(d, r)``,
translations in ``R^r``, see :mod:`posekit.graph.stiefel`), the point is moved along the
certificate matrix's eigenvector ``v`` of a negative eigenvalue (``[0; vᵀ]`` is a direction of
negative curvature at the lifted point), and a Riemannian trust-region method (truncated
conjugate gradients, preconditioned by ``(M + δI)⁻¹``) finds a critical point at that rank.  Its
certificate decides whether to climb another rank.  Every critical point is rounded to
``SO(d)ⁿ`` (:func:`~posekit.graph.stiefel.round_to_rotations`) and the rounding of lowest
SE-Sync cost is returned.

:func:`certify_or_restart` is what ``posekit optimize`` runs after its solve: certify, and when
that fails, restart from the global initialisation and climb the staircase, keeping the lowest
cost of the user's own problem.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import csr_matrix, identity
from scipy.sparse.linalg import splu

from posekit.graph.certificate import (
    Certificate,
    certificate_matrix,
    certify,
    data_matrix,
    dual_gap_test,
    negative_curvature,
    optimal_translations,
    stacked_poses,
)
from posekit.graph.init_global import global_initialize
from posekit.graph.metrics import sesync_objective
from posekit.graph.solver import OptimizeResult, SolverOptions, optimize
from posekit.graph.stiefel import blocks, lift, project_tangent, retract, round_to_rotations
from posekit.types.posegraph import PoseGraph

__all__ = ["CertificateOptions", "GlobalCheck", "StaircaseOptions", "StaircaseResult", "certify_or_restart",
           "riemannian_staircase"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class StaircaseOptions:
    """Tuning of :func:`riemannian_staircase`.

    Attributes
    ----------
    max_rank_steps
        Ranks climbed at most (``d + 1 … d + max_rank_steps``).
    grad_tol
        Stop the trust-region method when ``‖grad‖ ≤ grad_tol · max|diag M|``.
    max_iterations, max_inner
        Trust-region iterations per rank and conjugate-gradient steps per iteration.
    rel_gap
        A critical point is certified when the dual test proves its cost within ``rel_gap`` of the
        relaxation's optimum (:func:`~posekit.graph.certificate.dual_gap_test`, as
        :func:`~posekit.graph.certificate.certify`).
    rel_tol
        Escape only along an eigenvalue below ``−rel_tol · max|diag M|`` of the certificate matrix.
    precon_shift
        The preconditioner is ``(M + δI)⁻¹`` with ``δ = precon_shift · max|diag M|``.
    escape_halvings
        Backtracking halvings of the escape step before the escape gives up.
    tr_shrink_below, tr_expand_above, tr_accept_above
        Trust-region ratios (actual / predicted decrease): below the first the radius shrinks,
        above the second (at the boundary) it grows, above the third the step is taken.
    tr_shrink, tr_expand, tr_min_radius
        Radius factors on shrinking and growing; the radius at which the method stops.
    """

    max_rank_steps: int = 3
    grad_tol: float = 1e-9
    max_iterations: int = 200
    max_inner: int = 100
    rel_gap: float = 1e-4
    rel_tol: float = 1e-7
    precon_shift: float = 1e-6
    escape_halvings: int = 60
    tr_shrink_below: float = 0.25
    tr_expand_above: float = 0.75
    tr_accept_above: float = 0.05
    tr_shrink: float = 0.25
    tr_expand: float = 2.0
    tr_min_radius: float = 1e-14


@dataclass(frozen=True, kw_only=True)
class CertificateOptions:
    """Tuning of :func:`certify_or_restart` (``posekit optimize``'s ``certificate`` settings).

    Attributes
    ----------
    rel_gap
        The relative suboptimality a certificate proves (:func:`~posekit.graph.certificate.certify`).
    polish_steps, polish_more_steps
        Gauss-Newton steps on SE-Sync's problem before the certificate, and the further steps
        when that is not enough.
    staircase_polish_steps
        Gauss-Newton steps on SE-Sync's problem before the staircase climbs.
    polish_rel_tol
        Those polishing solves' ``rel_tol``.
    staircase
        The staircase's tuning (:class:`StaircaseOptions`).
    """

    rel_gap: float = 1e-4
    polish_steps: int = 1
    polish_more_steps: int = 9
    staircase_polish_steps: int = 10
    polish_rel_tol: float = 1e-6
    staircase: StaircaseOptions = field(default_factory=StaircaseOptions)


@dataclass(frozen=True, kw_only=True)
class StaircaseResult:
    """Outcome of :func:`riemannian_staircase`.

    Attributes
    ----------
    poses
        ``(n, d+1, d+1)`` ``T_world_node``: the rounding of lowest SE-Sync cost.
    objective
        SE-Sync's ``F`` at ``poses``.
    relaxation_objective
        ``F`` at the last critical point of the lifted problem (a lower bound on the optimum when
        ``relaxation_certified``).
    relaxation_certified
        The last critical point's certificate held: it minimises SE-Sync's semidefinite relaxation.
    rank, iterations, seconds
        The last rank reached, trust-region iterations over all ranks, wall time.
    """

    poses: np.ndarray
    objective: float
    relaxation_objective: float
    relaxation_certified: bool
    rank: int
    iterations: int
    seconds: float


class _Lifted:
    """Cost ``tr(Y M Yᵀ)``, its Riemannian gradient and Hessian on the product manifold."""

    def __init__(self, M: csr_matrix, n: int, d: int, scale: float, precon_shift: float) -> None:
        self.M, self.n, self.d = M, n, d
        delta = precon_shift * scale
        self._precon = splu((M + delta * identity(M.shape[0], format="csr")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                            diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def times_m(self, Y: np.ndarray) -> np.ndarray:
        return np.asarray((self.M @ Y.T).T)

    def cost(self, Y: np.ndarray) -> float:
        return float(np.sum(self.times_m(Y) * Y))

    def grad(self, Y: np.ndarray) -> np.ndarray:
        return project_tangent(Y, 2.0 * self.times_m(Y), self.n, self.d)

    def hess(self, Y: np.ndarray, S: csr_matrix, V: np.ndarray) -> np.ndarray:
        """``Hess f(Y)[V] = 2 Proj_Y(V S(Y))`` (``S`` the certificate matrix at ``Y``)."""
        return project_tangent(Y, 2.0 * np.asarray((S @ V.T).T), self.n, self.d)

    def precondition(self, Y: np.ndarray, V: np.ndarray) -> np.ndarray:
        return project_tangent(Y, self.precon_solve(V), self.n, self.d)

    def precon_solve(self, V: np.ndarray) -> np.ndarray:
        return self.precon_solve_columns(V.T).T

    def precon_solve_columns(self, B: np.ndarray) -> np.ndarray:
        """``(M + δI)⁻¹ B`` for ``B`` of shape ``(N,)`` or ``(N, k)``."""
        return np.asarray(self._precon.solve(np.ascontiguousarray(B, dtype=np.float64)))


def _to_boundary(eta: np.ndarray, delta: np.ndarray, radius: float) -> float:
    """``τ ≥ 0`` with ``‖eta + τ delta‖ = radius``."""
    a, b, c = np.vdot(delta, delta), 2.0 * np.vdot(eta, delta), np.vdot(eta, eta) - radius**2
    return float((-b + np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)) if a > 0 else 0.0


def _truncated_cg(f: _Lifted, Y: np.ndarray, S: csr_matrix, g: np.ndarray, radius: float,
                  max_inner: int) -> tuple[np.ndarray, np.ndarray]:
    """Steihaug-Toint truncated (preconditioned) CG on the trust-region model; (step, Hess·step)."""
    eta, Heta = np.zeros_like(g), np.zeros_like(g)
    r = g.copy()
    z = f.precondition(Y, r)
    p = -z
    rz = float(np.vdot(r, z))
    g_norm = float(np.linalg.norm(g))
    for _ in range(max_inner):
        Hp = f.hess(Y, S, p)
        pHp = float(np.vdot(p, Hp))
        alpha = rz / pHp if pHp > 0 else 0.0
        if pHp <= 0 or np.linalg.norm(eta + alpha * p) >= radius:
            tau = _to_boundary(eta, p, radius)
            return eta + tau * p, Heta + tau * Hp
        eta, Heta = eta + alpha * p, Heta + alpha * Hp
        r = r + alpha * Hp
        if np.linalg.norm(r) <= g_norm * min(g_norm**0.5, 0.1):
            break
        z = f.precondition(Y, r)
        rz_new = float(np.vdot(r, z))
        p = project_tangent(Y, -z + (rz_new / rz) * p, f.n, f.d)
        rz = rz_new
    return eta, Heta


def _trust_region(f: _Lifted, Y: np.ndarray, opts: StaircaseOptions, tol: float) -> tuple[np.ndarray, int]:
    """Riemannian trust-region descent from ``Y`` to a critical point (``‖grad‖ ≤ tol``)."""
    cost = f.cost(Y)
    radius = None
    for it in range(opts.max_iterations):
        g = f.grad(Y)
        g_norm = float(np.linalg.norm(g))
        if g_norm <= tol:
            return Y, it
        if radius is None:  # the first radius: a preconditioned gradient step's length
            radius = max(float(np.linalg.norm(f.precondition(Y, g))), 1e-8)
        S = certificate_matrix(f.M, Y, f.n, f.d)
        eta, Heta = _truncated_cg(f, Y, S, g, radius, opts.max_inner)
        candidate = retract(Y, eta, f.n, f.d)
        new_cost = f.cost(candidate)
        predicted = -(float(np.vdot(g, eta)) + 0.5 * float(np.vdot(eta, Heta)))
        rho = (cost - new_cost) / predicted if predicted > 0 else -1.0
        if rho < opts.tr_shrink_below:
            radius *= opts.tr_shrink
        elif rho > opts.tr_expand_above and np.linalg.norm(eta) >= 0.99 * radius:
            radius *= opts.tr_expand
        if rho > opts.tr_accept_above and new_cost < cost:
            Y, cost = candidate, new_cost
        elif radius < opts.tr_min_radius:
            return Y, it
    log.info("staircase: trust region stopped at its iteration limit (%d)", opts.max_iterations)
    return Y, opts.max_iterations


def _escape(f: _Lifted, Y: np.ndarray, v: np.ndarray, halvings: int) -> np.ndarray | None:
    """``[Y; 0]`` moved along ``[0; vᵀ]`` by backtracking until the cost decreases (None if never)."""
    Y_up = lift(Y, Y.shape[0] + 1)
    direction = np.zeros_like(Y_up)
    direction[-1] = v
    base = f.cost(Y_up)
    rot = v[f.n:].reshape(f.n, f.d)
    alpha = 1.0 / max(float(np.linalg.norm(rot, axis=1).max()), 1e-12)
    for _ in range(halvings):
        trial = retract(Y_up, alpha * direction, f.n, f.d)
        if f.cost(trial) < base - 1e-12 * abs(base):
            return trial
        alpha *= 0.5
    return None


def _anchored(poses: np.ndarray, T_world_0: np.ndarray) -> np.ndarray:
    """``poses`` moved rigidly so that node 0 is at ``T_world_0`` (the rounding leaves the
    global frame free; the user's solver keeps node 0 where it starts)."""
    return T_world_0 @ np.linalg.inv(poses[0]) @ poses


def _poses(t: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``(n, d+1, d+1)`` homogeneous poses from ``(n, d)`` translations and ``(n, d, d)`` rotations."""
    n, d = t.shape
    T = np.tile(np.eye(d + 1), (n, 1, 1))
    T[:, :d, :d], T[:, :d, d] = R, t
    return T


def riemannian_staircase(graph: PoseGraph, options: StaircaseOptions | None = None) -> StaircaseResult:
    """Climb SE-Sync's staircase from ``graph.poses`` (a critical point, or near one, of SE-Sync's problem).

    At rank ``d`` the trust-region method first refines the critical point; while its certificate
    fails (a negative eigenvalue of ``S``), the point is lifted one rank, moved along the
    eigenvector, and refined again -- at most ``max_rank_steps`` times.  Every critical point is
    rounded to ``SO(d)ⁿ``; the rounding of lowest SE-Sync cost is returned (its translations
    least-squares optimal for its rotations, node 0 moved back to its pose in ``graph``).

    Parameters
    ----------
    graph
        The pose graph; its poses are the start.
    options
        Tuning (:class:`StaircaseOptions`).
    """
    opts = options or StaircaseOptions()
    t0 = time.perf_counter()
    d, n = graph.dim, graph.num_nodes
    M = data_matrix(graph)
    scale = float(np.abs(M.diagonal()).max())
    eps, tol = opts.rel_tol * scale, opts.grad_tol * scale
    f = _Lifted(M, n, d, scale, opts.precon_shift)
    Y, iterations = _trust_region(f, stacked_poses(graph), opts, tol)
    best = graph.with_poses(_anchored(_poses(*round_to_rotations(Y, n, d)), graph.poses[0]))
    best_cost = sesync_objective(best)
    certified = False
    for step in range(opts.max_rank_steps + 1):
        S = certificate_matrix(M, Y, n, d)
        certified, _ = dual_gap_test(S, n, d, f.cost(Y), scale, opts.rel_gap)
        if certified:
            break
        lam, v = negative_curvature(S, eps, f.precon_solve_columns)
        if v is None or step == opts.max_rank_steps:
            break
        moved = _escape(f, Y, v, opts.escape_halvings)
        if moved is None:
            break
        Y, its = _trust_region(f, moved, opts, tol)
        iterations += its
        # the rounded rotations with their least-squares optimal translations, node 0 where it was
        rounded = graph.with_poses(_poses(*round_to_rotations(Y, n, d)))
        X = optimal_translations(M, stacked_poses(rounded), n)
        rounded = graph.with_poses(_anchored(_poses(X[:, :n].T, blocks(X, n, d)), graph.poses[0]))
        cost = sesync_objective(rounded)
        log.info("staircase rank %d: F %.8g (lambda %.3g), rounded %.8g", Y.shape[0], f.cost(Y), lam, cost)
        if cost < best_cost:
            best, best_cost = rounded, cost
    return StaircaseResult(poses=best.poses, objective=best_cost, relaxation_objective=f.cost(Y),
                           relaxation_certified=certified, rank=Y.shape[0], iterations=iterations,
                           seconds=time.perf_counter() - t0)


def _polished_certificate(res: OptimizeResult, solver: SolverOptions, opts: CertificateOptions) -> Certificate:
    """The certificate at a point of SE-Sync's problem next to ``res``: ``polish_steps`` (1)
    Gauss-Newton steps on it first (city10000, sphere2500 and every other shared graph but garage
    certify there), ``polish_more_steps`` (9) more when that is not enough.  The verdict is a proof
    at any point (see :func:`~posekit.graph.certificate.certify`); the steps only bring it near a
    critical point."""
    sesync = replace(solver, se3_residual="sesync", method="gn", max_iterations=opts.polish_steps,
                     rel_tol=opts.polish_rel_tol)
    polish = optimize(res.graph, sesync)
    cert = certify(polish.graph, rel_gap=opts.rel_gap, estimate=False)
    if cert.certified or polish.converged:  # converged: more steps would not move it
        return cert
    polish = optimize(polish.graph, replace(sesync, max_iterations=opts.polish_more_steps))
    return certify(polish.graph, rel_gap=opts.rel_gap, estimate=False)


@dataclass(frozen=True, kw_only=True)
class GlobalCheck:
    """What :func:`certify_or_restart` found.

    Attributes
    ----------
    certificate
        The certificate of the kept solution.
    result
        The kept solution when it came from another start, else None (the given one is kept).
    source
        Where the kept solution came from: ``"solve"``, ``"global initialisation"`` or
        ``"staircase (rank r)"``.
    staircase
        The staircase's outcome when it ran, else None.
    """

    certificate: Certificate
    result: OptimizeResult | None
    source: str
    staircase: StaircaseResult | None = None


def certify_or_restart(graph: PoseGraph, result: OptimizeResult, solver: SolverOptions,
                       global_poses: np.ndarray | None = None, *, staircase: bool = True,
                       options: CertificateOptions | None = None) -> GlobalCheck:
    """Certify the solution ``result`` (an :class:`~posekit.graph.solver.OptimizeResult` of ``graph``
    under ``solver``); when that fails, solve again from the global initialisation and, while
    still not certified, from the staircase's rounding (:func:`riemannian_staircase`, unless
    ``staircase`` is False), keeping the lowest cost of the user's problem.

    The certificate is that of SE-Sync's isotropic problem at a critical point next to the
    solution (≤ 10 Gauss-Newton steps on it: city10000 2, sphere2500 9), where it is meaningful.
    ``options`` (:class:`CertificateOptions`) tunes the gap, the polishing and the staircase.
    """
    opts = options or CertificateOptions()
    cert = _polished_certificate(result, solver, opts)
    if cert.certified:
        return GlobalCheck(certificate=cert, result=None, source="solve")
    best, check = result, GlobalCheck(certificate=cert, result=None, source="solve")
    start = global_poses if global_poses is not None else global_initialize(graph)
    again = optimize(graph.with_poses(start), solver)
    if again.chi2_final < best.chi2_final * (1 - 1e-9):
        log.warning("the solution was not certified globally optimal; the solve from the global initialisation "
                    "reached a lower cost (%.6g < %.6g) and is kept", again.chi2_final, best.chi2_final)
        best = again
        check = GlobalCheck(certificate=_polished_certificate(again, solver, opts), result=again,
                            source="global initialisation")
    if check.certificate.certified or not staircase:
        return check
    polish = optimize(best.graph, replace(solver, se3_residual="sesync", method="gn",
                                          max_iterations=opts.staircase_polish_steps, rel_tol=opts.polish_rel_tol))
    stair = riemannian_staircase(polish.graph, opts.staircase)
    climbed = optimize(graph.with_poses(stair.poses), solver)
    if climbed.chi2_final < best.chi2_final * (1 - 1e-9):
        log.warning("the solution was not certified globally optimal; the Riemannian staircase (rank %d) led to a "
                    "lower cost (%.6g < %.6g), which is kept", stair.rank, climbed.chi2_final, best.chi2_final)
        return GlobalCheck(certificate=_polished_certificate(climbed, solver, opts), result=climbed,
                           source=f"staircase (rank {stair.rank})", staircase=stair)
    return replace(check, staircase=stair)
