"""A certificate of global optimality for pose-graph solutions (SE-Sync, Rosen et al. IJRR 2019;
Carlone et al. 2015 for 2D).

SE-Sync's isotropic problem ``F = Σ κ‖R_j − R_i R̃‖²_F + τ‖t_j − t_i − R_i t̃‖²`` (the weights of
:func:`posekit.graph.residuals_sesync.sesync_weights`) is a quadratic form of the poses stacked
as ``X = [t_1 … t_n | R_1 … R_n]`` (``d × n(d+1)``): ``F = tr(X M Xᵀ)`` with a sparse symmetric
data matrix ``M`` (:func:`data_matrix`).  At a critical point ``X*`` of ``F`` over ``SO(d)ⁿ``
the Lagrange multipliers of the constraints ``R_iᵀ R_i = I`` are
``Λ_i = sym(R_iᵀ (X* M)_i)`` (the rotation blocks; translations are unconstrained, their
multipliers are 0), and ``X*`` is a *global* minimiser -- of ``F`` and of its semidefinite
relaxation -- when the certificate matrix ``S = M − blkdiag(0, Λ)`` is positive semidefinite
(Rosen et al. 2019; keeping the translations in ``S`` instead of eliminating them is
equivalent, since ``M`` leaves the translations' common shift free).

:func:`certify` tests that by an ``LDLᵀ`` factorisation of ``S + εI`` (SciPy's SuperLU in
symmetric mode without pivoting, as :class:`~posekit.graph.linear.SPDSolver` uses it): every
pivot is positive exactly when ``λ_min(S) > −ε``, with
``ε = rel_tol · max |diag M|`` -- a test with no eigen-solver tolerance to tune, and about the cost
of one Gauss-Newton step.  The smallest eigenvalue itself is then estimated by shift-invert
Lanczos around ``−ε`` on the same factor (reported, not needed for the verdict).  ``S Xᵀ = 0`` always holds at a
critical point (the ``d`` rows of ``X*`` and the translations' shift span its null space), so a
certified ``S`` has ``λ_min ≈ 0``.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, identity
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, MatrixRankWarning, eigsh, splu

from posekit.errors import DataError
from posekit.graph.init_global import global_initialize
from posekit.graph.metrics import sesync_objective
from posekit.graph.residuals_sesync import sesync_precisions
from posekit.graph.solver import OptimizeResult, SolverOptions, optimize
from posekit.types.posegraph import PoseGraph

__all__ = ["Certificate", "certify", "certify_or_restart", "data_matrix"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Certificate:
    """Verdict of :func:`certify`.

    Attributes
    ----------
    certified
        ``S + εI`` is positive definite: the poses are a global minimiser of SE-Sync's problem.
    epsilon
        The margin ``ε`` of the test (``λ_min(S) > −ε``).
    lambda_min
        Estimate of the smallest eigenvalue of ``S`` (NaN when the eigen-solver did not converge).
    objective
        SE-Sync's ``F`` at the poses.
    stationarity
        ``‖X* S‖_F / ‖M‖``-like residual of the first-order conditions (0 at an exact critical point;
        a certificate is only meaningful when this is small).
    seconds
        Wall time.
    """

    certified: bool
    epsilon: float
    lambda_min: float
    objective: float
    stationarity: float
    seconds: float

    def line(self) -> str:
        """``certified (λ_min = …)`` / ``not certified (…)`` for a terminal."""
        if self.certified:
            lam = "" if not np.isfinite(self.lambda_min) else f" = {self.lambda_min:.3g}"
            return f"certified global optimum (λ_min(S){lam} > −{self.epsilon:.1g})"
        lam = f" = {self.lambda_min:.3g}" if np.isfinite(self.lambda_min) else ""
        return f"not certified (λ_min(S){lam} < −{self.epsilon:.1g})"


def _weights(graph: PoseGraph) -> tuple[np.ndarray, np.ndarray]:
    try:
        kappa, tau = sesync_precisions(graph)
    except np.linalg.LinAlgError as exc:
        raise DataError(f"an edge information matrix is singular: {exc}") from exc
    if not (np.all(np.isfinite(kappa)) and np.all(np.isfinite(tau)) and np.all(kappa > 0) and np.all(tau > 0)):
        raise DataError("SE-Sync's weights need positive, finite rotation and translation precisions on every edge")
    return kappa, tau


def data_matrix(graph: PoseGraph) -> csr_matrix:
    """SE-Sync's data matrix ``M`` (``n(d+1)`` square, sparse) with ``F(X) = tr(X M Xᵀ)``.

    Column order: the ``n`` translations (one column each, in node order), then the ``d``
    columns of every rotation (node ``i``'s at ``n + d i … n + d i + d − 1``).
    """
    d, n = graph.dim, graph.num_nodes
    kappa, tau = _weights(graph)
    i, j = graph.edges[:, 0].astype(np.int64), graph.edges[:, 1].astype(np.int64)
    Rz = graph.measurements[:, :d, :d]
    tz = graph.measurements[:, :d, d]
    rows, cols, vals = [], [], []

    def add(r, c, v):
        rows.append(np.ravel(r))
        cols.append(np.ravel(c))
        vals.append(np.ravel(v))

    ri = n + d * i[:, None] + np.arange(d)[None, :]  # (M, d) rotation columns of i
    rj = n + d * j[:, None] + np.arange(d)[None, :]
    eye = np.broadcast_to(np.eye(d), (len(i), d, d))
    # rotation term kappa ||R_j - R_i Rz||^2: [ii] += kappa I, [jj] += kappa I, [ij] -= kappa Rz, [ji] -= kappa Rz^T
    for a, b, block in ((ri, ri, eye), (rj, rj, eye), (ri, rj, -Rz), (rj, ri, -np.swapaxes(Rz, 1, 2))):
        add(np.broadcast_to(a[:, :, None], block.shape), np.broadcast_to(b[:, None, :], block.shape),
            kappa[:, None, None] * block)
    # translation term tau ||t_j - t_i - R_i tz||^2 = tau ||X v||^2, v = e_j - e_i - E_i tz
    v_idx = np.concatenate([j[:, None], i[:, None], ri], axis=1)  # (M, d + 2)
    v_val = np.concatenate([np.ones((len(i), 1)), -np.ones((len(i), 1)), -tz], axis=1)
    add(np.broadcast_to(v_idx[:, :, None], v_idx.shape + (d + 2,)), np.broadcast_to(v_idx[:, None, :], v_idx.shape + (d + 2,)),
        tau[:, None, None] * v_val[:, :, None] * v_val[:, None, :])
    size = n * (d + 1)
    M = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size)).tocsr()
    M.sum_duplicates()
    return M


def _stacked(graph: PoseGraph) -> np.ndarray:
    """``X = [t_1 … t_n | R_1 … R_n]`` (``d × n(d+1)``) of the graph's poses."""
    d = graph.dim
    t = graph.poses[:, :d, d].T  # (d, n)
    R = np.transpose(graph.poses[:, :d, :d], (1, 0, 2)).reshape(d, -1)  # [R_1 R_2 ...]
    return np.concatenate([t, R], axis=1)


def certify(graph: PoseGraph, *, rel_tol: float = 1e-7) -> Certificate:
    """Check whether ``graph.poses`` globally minimise SE-Sync's problem (see the module text).

    Parameters
    ----------
    graph
        The graph at a (local) minimiser of SE-Sync's objective, e.g. after
        :func:`posekit.graph.solver.optimize` with ``se3_residual="sesync"``.
    rel_tol
        ``ε = rel_tol · max |diag M|``.
    """
    t0 = time.perf_counter()
    d, n = graph.dim, graph.num_nodes
    M = data_matrix(graph)
    X = _stacked(graph)
    XM = np.asarray((M @ X.T).T)  # (d, N)
    R = graph.poses[:, :d, :d]
    G = XM[:, n:].reshape(d, n, d).transpose(1, 0, 2)  # (n, d, d): block i = (X M)_{:, rotation i}
    L = np.einsum("nki,nkj->nij", R, G)  # R_i^T (X M)_i
    lam_blocks = 0.5 * (L + np.swapaxes(L, 1, 2))
    base = n + d * np.arange(n)
    r = (base[:, None, None] + np.arange(d)[None, :, None]) * np.ones((1, 1, d), dtype=np.int64)
    c = (base[:, None, None] + np.arange(d)[None, None, :]) * np.ones((1, d, 1), dtype=np.int64)
    size = n * (d + 1)
    Lam = coo_matrix((lam_blocks.ravel(), (r.ravel(), c.ravel())), shape=(size, size)).tocsr()
    S = (M - Lam).tocsr()
    scale = float(np.abs(M.diagonal()).max()) if size else 1.0
    eps = rel_tol * scale
    stationarity = float(np.linalg.norm(np.asarray(S @ X.T).ravel()) / max(scale, 1e-300))
    shifted = (S + eps * identity(size, format="csr")).tocsc()
    # one LDL^T factorisation (symmetric ordering, no pivoting, Cholesky's fill) gives both the
    # verdict -- every pivot positive exactly when S + eps I is positive definite -- and the solves
    # of the shift-invert Lanczos estimate of lambda_min
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", MatrixRankWarning)
            lu = splu(shifted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        pivots = lu.U.diagonal()
        certified = bool(np.all(np.isfinite(pivots)) and np.all(pivots > 0))
    except (RuntimeError, MatrixRankWarning):  # exactly singular: not positive definite
        lu, certified = None, False
    lam_min = float("nan")
    if lu is not None:
        try:
            op = LinearOperator((size, size), matvec=lu.solve, dtype=np.float64)
            # the eigenvalue of S nearest -eps: that of S + eps I nearest 0
            vals = eigsh(shifted, k=1, sigma=0.0, which="LM", OPinv=op, tol=1e-8, return_eigenvectors=False,
                         maxiter=500)
            lam_min = float(np.min(vals) - eps)
        except (ArpackNoConvergence, RuntimeError, ValueError) as exc:  # the verdict does not depend on it
            log.info("smallest eigenvalue of the certificate not estimated: %s", exc)
    if not certified and not lam_min < -eps:  # the Lanczos estimate found a nearer eigenvalue: say only the bound
        lam_min = float("nan")
    return Certificate(certified, eps, lam_min, sesync_objective(graph), stationarity, time.perf_counter() - t0)


def certify_or_restart(graph: PoseGraph, result: OptimizeResult, solver: SolverOptions,
                       global_poses: np.ndarray | None = None) -> tuple[Certificate, OptimizeResult | None]:
    """Certify the solution ``result`` (an :class:`~posekit.graph.solver.OptimizeResult` of ``graph``
    under ``solver``) and, when that fails, solve again from the global initialisation and keep the
    lower cost.

    The certificate is that of SE-Sync's isotropic problem at a critical point next to the
    solution (≤ 10 Gauss-Newton steps on it: city10000 2, sphere2500 9), where it is meaningful.

    Returns
    -------
    certificate, restarted
        The certificate of the kept solution, and the new result when the restart was kept (else
        ``None``).
    """
    def check(res):
        polish = optimize(res.graph, replace(solver, se3_residual="sesync", method="gn", max_iterations=10,
                                             rel_tol=1e-6))
        return certify(polish.graph)

    cert = check(result)
    if cert.certified:
        return cert, None
    start = global_poses if global_poses is not None else global_initialize(graph)
    again = optimize(graph.with_poses(start), solver)
    if again.chi2_final < result.chi2_final * (1 - 1e-9):
        log.warning("the solution was not certified globally optimal; the solve from the global initialisation "
                    "reached a lower cost (%.6g < %.6g) and is kept", again.chi2_final, result.chi2_final)
        return check(again), again
    return cert, None
