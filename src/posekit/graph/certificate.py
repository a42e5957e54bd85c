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

:func:`certify` turns that into a proof at any point, stationary or not (weak Lagrangian
duality): with the translations made least-squares optimal for the rotations (then
``F(X) = tr(Λ)``), ``S + ε blkdiag(0, I) ⪰ 0`` makes ``Λ − εI`` dual feasible, so
``F* ≥ tr(Λ) − ε n d``.  Choosing ``ε = rel_gap · F / (n d)`` the test proves *F within
``rel_gap`` (default 1e-4) of the global optimum*.  Positive definiteness is decided by one
sparse Cholesky factorisation (CHOLMOD through CVXOPT when installed, else SciPy's SuperLU
``LDLᵀ`` without pivoting: every pivot positive) of that matrix without node 0's translation row
and column (the translations' common shift is an exact null vector of ``S``) -- no eigen-solver
tolerance in the verdict, and about the cost of one Gauss-Newton step.  Only near a critical
point can it succeed (``S Xᵀ = 0`` there, the ``d`` rows of ``X*`` and the shift spanning the
null space of a certified ``S``), so the command takes one (rarely ten) Gauss-Newton steps on
SE-Sync's problem first.  When the test fails, :func:`negative_curvature` finds the most
negative eigenpair of ``S`` (LOBPCG), the escape direction of :mod:`posekit.graph.staircase`.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, diags, identity
from scipy.sparse import triu as sparse_triu
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, MatrixRankWarning, eigsh, lobpcg, splu

from posekit.errors import DataError
from posekit.graph.linear import cholmod_provider
from posekit.graph.residuals_sesync import sesync_precisions
from posekit.graph.stiefel import blocks
from posekit.types.posegraph import PoseGraph

__all__ = ["Certificate", "certificate_matrix", "certify", "data_matrix", "dual_gap_test", "negative_curvature",
           "optimal_translations", "stacked_poses"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class Certificate:
    """Verdict of :func:`certify`.

    Attributes
    ----------
    certified
        ``S + ε blkdiag(0, I)`` is positive definite: SE-Sync's ``F`` at the poses is proven
        within ``rel_gap`` of the global optimum (see :func:`certify`).
    epsilon
        The margin ``ε`` of the test (``λ_min(S) > −ε`` on the rotations).
    lambda_min
        Estimate of the smallest eigenvalue of ``S`` (NaN when not asked for or not found).
    objective
        SE-Sync's ``F`` at the poses, their translations made least-squares optimal.
    stationarity
        ``‖S Xᵀ‖_F / max|diag M|``: residual of the first-order conditions (0 at an exact critical
        point; the proof does not depend on it).
    seconds
        Wall time.
    lower_bound
        A proven lower bound on SE-Sync's optimum ``F*`` when certified (``F* ≥ tr(Λ) − ε n d``,
        weak duality with the multipliers ``Λ − εI``), else NaN: ``objective − lower_bound``
        bounds the poses' suboptimality.
    """

    certified: bool
    epsilon: float
    lambda_min: float
    objective: float
    stationarity: float
    seconds: float
    lower_bound: float = float("nan")

    @property
    def relative_gap(self) -> float:
        """``(F − lower_bound) / F``: the proven relative suboptimality (NaN when not certified)."""
        return (self.objective - self.lower_bound) / max(abs(self.objective), 1e-300)

    def line(self) -> str:
        """``certified (λ_min = …)`` / ``not certified (…)`` for a terminal."""
        if self.certified:
            lam = "" if not np.isfinite(self.lambda_min) else f" = {self.lambda_min:.3g}"
            return (f"certified global optimum (F within {max(self.relative_gap, 0.0):.0e} of F*: "
                    f"λ_min(S){lam} > −{self.epsilon:.1g})")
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


def stacked_poses(graph: PoseGraph) -> np.ndarray:
    """``X = [t_1 … t_n | R_1 … R_n]`` (``d × n(d+1)``) of the graph's poses."""
    d = graph.dim
    t = graph.poses[:, :d, d].T  # (d, n)
    R = np.transpose(graph.poses[:, :d, :d], (1, 0, 2)).reshape(d, -1)  # [R_1 R_2 ...]
    return np.concatenate([t, R], axis=1)


def certificate_matrix(M: csr_matrix, Y: np.ndarray, n: int, d: int) -> csr_matrix:
    """``S = M − blkdiag(0, Λ)`` at a point ``Y`` (``(r, n(d+1))``, any rank ``r ≥ d``; see the
    module text): ``Λ_i = sym(Y_iᵀ (Y M)_i)``, ``d × d`` on every rotation block."""
    YM = np.asarray((M @ Y.T).T)  # (r, N)
    L = np.matmul(np.swapaxes(blocks(Y, n, d), 1, 2), blocks(YM, n, d))  # Y_i^T (Y M)_i
    lam_blocks = 0.5 * (L + np.swapaxes(L, 1, 2))
    base = n + d * np.arange(n)
    r = (base[:, None, None] + np.arange(d)[None, :, None]) * np.ones((1, 1, d), dtype=np.int64)
    c = (base[:, None, None] + np.arange(d)[None, None, :]) * np.ones((1, d, 1), dtype=np.int64)
    size = M.shape[0]
    Lam = coo_matrix((lam_blocks.ravel(), (r.ravel(), c.ravel())), shape=(size, size)).tocsr()
    return (M - Lam).tocsr()


def _factor_test(S: csr_matrix, eps: float):
    """(``S + εI`` positive definite, its ``LDLᵀ`` factor or None when exactly singular, the shifted
    matrix).  Every pivot is positive exactly when the matrix is positive definite."""
    size = S.shape[0]
    shifted = (S + eps * identity(size, format="csr")).tocsc()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", MatrixRankWarning)
            lu = splu(shifted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        pivots = lu.U.diagonal()
        return bool(np.all(np.isfinite(pivots)) and np.all(pivots > 0)), lu, shifted
    except (RuntimeError, MatrixRankWarning):  # exactly singular: not positive definite
        return False, None, shifted


def _is_positive_definite(A: csr_matrix) -> bool:
    """Whether the symmetric ``A`` is positive definite: CHOLMOD's Cholesky factorisation succeeds
    (through CVXOPT, when installed), else every pivot of SuperLU's ``LDLᵀ`` is positive."""
    A = A.tocsr()
    A.sort_indices()
    if cholmod_provider() == "cvxopt":
        from cvxopt import cholmod, matrix, spmatrix

        coo = sparse_triu(A, format="coo")  # CSR upper triangle = CSC lower triangle (symmetric A)
        L = spmatrix(matrix(coo.data), matrix(coo.col.astype(np.int64)), matrix(coo.row.astype(np.int64)), A.shape)
        try:
            F = cholmod.symbolic(L, uplo="L")
            cholmod.numeric(L, F)
        except ArithmeticError:
            return False
        return True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", MatrixRankWarning)
            lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except (RuntimeError, MatrixRankWarning):  # exactly singular
        return False
    pivots = lu.U.diagonal()
    return bool(np.all(np.isfinite(pivots)) and np.all(pivots > 0))


def _dual_test_matrix(S: csr_matrix, n: int, eps: float) -> csr_matrix:
    """``S + ε blkdiag(0, I)`` without node 0's translation row and column (``S``'s exact null
    vector, the translations' common shift, removed; ``S ⪰ 0`` on the rest is ``S ⪰ 0``)."""
    size = S.shape[0]
    shift = np.zeros(size)
    shift[n:] = eps
    A = (S + diags(shift, format="csr")).tocsr()
    return A[1:, 1:]


def dual_gap_test(S: csr_matrix, n: int, d: int, objective: float, scale: float,
                  rel_gap: float = 1e-4) -> tuple[bool, float]:
    """The dual test that "certified" means everywhere in posekit: ``(S + ε blkdiag(0, I)`` positive
    definite without node 0's translation, ``ε)``.

    With ``ε = rel_gap · |F| / (n d)`` (at least ``1e-14 · scale``) a positive definite matrix makes
    ``Λ − εI`` dual feasible, proving ``F`` within ``rel_gap`` of the optimum of SE-Sync's
    semidefinite relaxation (weak duality; see :func:`certify`).

    Parameters
    ----------
    S
        The certificate matrix (:func:`certificate_matrix`) at a point of any rank.
    n, d
        Nodes and dimension.
    objective
        ``F = tr(Y M Yᵀ)`` at that point (its translations least-squares optimal for the proof).
    scale
        ``max|diag M|`` (the floor of ``ε``).
    rel_gap
        The relative suboptimality proven.
    """
    eps = max(rel_gap * abs(objective) / max(n * d, 1), 1e-14 * scale)
    return _is_positive_definite(_dual_test_matrix(S, n, eps)), eps


def negative_curvature(S: csr_matrix, eps: float, precondition=None, k: int = 2) -> tuple[float, np.ndarray | None]:
    """The most negative eigenpair ``(λ, v)`` of ``S`` when ``λ < −ε``, else ``(nan, None)``.

    LOBPCG for the ``k`` smallest eigenvalues (preconditioned by ``precondition``, a function
    applying an approximate inverse of ``S``'s positive part to ``(N, k)`` arrays, e.g. a
    factor of ``M + δI``), falling back on Lanczos for the smallest algebraic eigenvalue.
    ``v`` (``(N,)``, unit norm) is a direction of negative curvature of SE-Sync's problem at the
    point ``S`` was built from -- the staircase's escape direction.  (Shift-invert around
    ``−ε`` is no good here: the null space of ``S`` and its small positive eigenvalues lie nearer.)
    """
    size = S.shape[0]
    if size < 3 * k + 2:
        return float("nan"), None
    rng = np.random.default_rng(0)
    vals, vecs = np.array([np.nan]), None
    try:
        op = None if precondition is None else LinearOperator((size, size), matvec=precondition, matmat=precondition,
                                                              dtype=np.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "not reaching the requested tolerance": checked below
            vals, vecs = lobpcg(S, rng.standard_normal((size, k)), M=op, largest=False, tol=1e-4, maxiter=100)
    except (np.linalg.LinAlgError, ValueError, RuntimeError) as exc:
        log.info("LOBPCG on the certificate failed: %s", exc)
    if vecs is None or not float(np.min(vals)) < -eps:
        try:
            vals, vecs = eigsh(S, k=1, which="SA", tol=1e-6, maxiter=min(20 * size, 2000))
        except (ArpackNoConvergence, RuntimeError, ValueError) as exc:
            log.info("no eigenpair of the certificate found: %s", exc)
            return float("nan"), None
    best = int(np.argmin(vals))
    v = vecs[:, best] / np.linalg.norm(vecs[:, best])
    lam = float(v @ (S @ v))  # the Rayleigh quotient: exact for the vector returned
    if not lam < -eps:
        return float("nan"), None
    return lam, v


def optimal_translations(M: csr_matrix, X: np.ndarray, n: int) -> np.ndarray:
    """``X`` with its translations replaced by the least-squares optimal ones for its rotations
    (``T M_tt = −R M_Rt``, node 0's translation kept: ``M_tt`` is the ``τ``-weighted graph
    Laplacian, singular along the common shift)."""
    Mtt = M[:n, :n].tocsc()
    rhs = -np.asarray(M[:n, n:] @ X[:, n:].T)  # (n, r)
    rhs = rhs[1:] - np.asarray(Mtt[1:, :1] @ X[:, :1].T)
    lu = splu(Mtt[1:, 1:].tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    out = X.copy()
    out[:, 1:n] = np.asarray(lu.solve(np.ascontiguousarray(rhs))).T
    return out


def certify(graph: PoseGraph, *, rel_gap: float = 1e-4, estimate: bool = True) -> Certificate:
    """Check whether ``graph.poses`` globally minimise SE-Sync's problem (see the module text).

    The translations are first made least-squares optimal for the rotations (so ``F = tr(Λ)``);
    then ``S + ε blkdiag(0, I)`` (node 0's translation removed) positive definite proves
    ``F* ≥ tr(Λ) − ε n d = F − rel_gap·|F|`` by weak duality, with ``ε = rel_gap·|F|/(n d)``
    (at least ``1e-14 · max|diag M|``): certified means *within ``rel_gap`` of the global
    optimum*, at any point, stationary or not (only near a critical point can it succeed).

    Parameters
    ----------
    graph
        The graph near a (local) minimiser of SE-Sync's objective, e.g. after
        :func:`posekit.graph.solver.optimize` with ``se3_residual="sesync"``.
    rel_gap
        The relative suboptimality that a certificate proves.
    estimate
        Also estimate ``λ_min(S)`` by Lanczos (reported only; the verdict never depends on it).
        When False, ``lambda_min`` is NaN.
    """
    t0 = time.perf_counter()
    d, n = graph.dim, graph.num_nodes
    M = data_matrix(graph)
    X = optimal_translations(M, stacked_poses(graph), n) if n > 1 else stacked_poses(graph)
    S = certificate_matrix(M, X, n, d)
    scale = float(np.abs(M.diagonal()).max()) if n else 1.0
    XM = np.asarray((M @ X.T).T)
    objective = float(np.sum(XM * X))
    trace_lambda = objective - float(np.sum(XM[:, :n] * X[:, :n]))  # tr(Λ): F less the translations' share (≈ 0)
    stationarity = float(np.linalg.norm(np.asarray(S @ X.T).ravel()) / max(scale, 1e-300))
    certified, eps = dual_gap_test(S, n, d, objective, scale, rel_gap)
    lower = trace_lambda - eps * n * d if certified else float("nan")
    lam_min = float("nan")
    if estimate and certified:
        _, lu, shifted = _factor_test(S, eps)
        lam_min = _nearest_eigenvalue(shifted, lu, eps) if lu is not None else lam_min
    elif estimate:
        lam_min, _ = negative_curvature(S, eps)
    return Certificate(certified=certified, epsilon=eps, lambda_min=lam_min, objective=objective,
                       stationarity=stationarity, seconds=time.perf_counter() - t0, lower_bound=lower)


def _nearest_eigenvalue(shifted, lu, eps: float) -> float:
    """The eigenvalue of ``S`` nearest ``−ε`` (shift-invert Lanczos on the factor), NaN if not found."""
    size = shifted.shape[0]
    try:
        op = LinearOperator((size, size), matvec=lu.solve, dtype=np.float64)
        vals = eigsh(shifted, k=1, sigma=0.0, which="LM", OPinv=op, tol=1e-8, return_eigenvectors=False,
                     maxiter=500)
        return float(np.min(vals) - eps)
    except (ArpackNoConvergence, RuntimeError, ValueError) as exc:  # the verdict does not depend on it
        log.info("smallest eigenvalue of the certificate not estimated: %s", exc)
        return float("nan")
