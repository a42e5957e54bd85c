"""Sparse symmetric positive-definite solves for the normal equations.

The normal equations of a pose graph keep one sparsity pattern for the whole optimisation, so
:class:`SPDSolver` does the symbolic work (fill-reducing ordering, elimination tree, the map
from ``H``'s entries to the factor's input) once per pattern and afterwards only refreshes the
numbers.  ``H`` is passed as the full symmetric CSR matrix that
:class:`~posekit.graph.assembly.NormalEquations` builds; a symmetric CSR matrix *is* its own
CSC matrix, so no format conversion happens.

Backends
--------
``"cholmod"``
    CHOLMOD's supernodal Cholesky (BLAS-3 on the dense 3x3 / 6x6 node blocks), from
    scikit-sparse when installed, else from CVXOPT's bundled SuiteSparse (``pip install
    cvxopt``: binary wheels, nothing to compile).  AMD ordering and the symbolic factor are
    computed once.  4-5x faster than SuperLU on sphere2500.
``"qdldl"``
    The QDLDL ``L D L^T`` factorisation (optional pip package ``qdldl``) with an AMD ordering
    computed once; later factorisations only refresh the numbers.
``"superlu"`` (always available)
    SciPy's SuperLU with a symmetric fill-reducing ordering (minimum degree on ``A + A^T``),
    symmetric mode and no pivoting (``diag_pivot_thresh = 0``).  On an SPD matrix this is the
    Cholesky factorisation up to a diagonal scaling (``L D L^T``), at the same fill.

A non-positive pivot (singular or indefinite system, e.g. an unanchored component) raises
:class:`~posekit.errors.DataError`.
"""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
from scipy.sparse import csc_matrix, csr_matrix
from scipy.sparse.linalg import MatrixRankWarning, splu

from posekit.errors import DataError
from posekit.util.optional import require

__all__ = ["SPDSolver", "available_backends", "cholmod_provider"]

_ANCHOR = "is every component of the graph anchored by a fixed node or a prior?"


def cholmod_provider() -> str | None:
    """``"scikit-sparse"``, ``"cvxopt"`` or None: which installed package supplies CHOLMOD."""
    if importlib.util.find_spec("sksparse") is not None:
        return "scikit-sparse"
    if importlib.util.find_spec("cvxopt") is not None:
        return "cvxopt"
    return None


def available_backends() -> list[str]:
    """Installed backends, fastest first (``"superlu"`` is always there)."""
    found = []
    if cholmod_provider() is not None:
        found.append("cholmod")
    if importlib.util.find_spec("qdldl") is not None:
        found.append("qdldl")
    return found + ["superlu"]


class SPDSolver:
    """Factorise-and-solve object that keeps the symbolic analysis between calls.

    Parameters
    ----------
    backend
        ``"auto"`` (CHOLMOD, else QDLDL, else SuperLU), ``"cholmod"``, ``"qdldl"`` or ``"superlu"``.
    """

    def __init__(self, backend: str = "auto") -> None:
        if backend == "auto":
            backend = available_backends()[0]
        if backend not in ("cholmod", "qdldl", "superlu"):
            raise DataError(f"unknown linear solver backend {backend!r}; use auto, cholmod, qdldl or superlu")
        if backend != "superlu" and backend not in available_backends():
            module = "cvxopt" if backend == "cholmod" else "qdldl"
            require(module, extra="fast", purpose=f"the {backend} sparse factorisation backend")
        self.backend = backend
        self.provider = cholmod_provider() if backend == "cholmod" else backend
        self._pattern: tuple | None = None  # (indptr, indices) the cached symbolic work belongs to
        self._cache: dict = {}

    # ------------------------------------------------------------------ pattern cache
    def _same_pattern(self, H: csr_matrix) -> bool:
        if self._pattern is None:
            return False
        indptr, indices = self._pattern
        if indptr is H.indptr and indices is H.indices:
            return True
        return (indptr.shape == H.indptr.shape and indices.shape == H.indices.shape
                and np.array_equal(indptr, H.indptr) and np.array_equal(indices, H.indices))

    @staticmethod
    def _rows(H: csr_matrix) -> np.ndarray:
        """Row index of every stored entry of ``H``."""
        return np.repeat(np.arange(H.shape[0], dtype=np.int64), np.diff(H.indptr))

    def solve(self, H: csr_matrix, b: np.ndarray) -> np.ndarray:
        """Solve ``H x = b`` for SPD ``H`` (full symmetric CSR, canonical: sorted, no duplicates)."""
        if H.shape[0] == 0:
            return np.zeros(0)
        new = not self._same_pattern(H)
        if new:
            self._cache = {}
            self._pattern = (H.indptr, H.indices)
        if self.backend == "cholmod":
            x = self._solve_cholmod(H, b, new)
        elif self.backend == "qdldl":
            x = self._solve_qdldl(H, b, new)
        else:
            x = self._solve_superlu(H, b)
        if not np.all(np.isfinite(x)):
            raise DataError(f"normal equations are singular (non-finite solution); {_ANCHOR}")
        return x

    # ------------------------------------------------------------------ backends
    def _solve_cholmod(self, H: csr_matrix, b: np.ndarray, new: bool) -> np.ndarray:
        c = self._cache
        if self.provider == "scikit-sparse":
            from sksparse.cholmod import CholmodNotPositiveDefiniteError, analyze

            A = csc_matrix((H.data, H.indices, H.indptr), shape=H.shape)  # symmetric: CSR == CSC
            if new:
                c["symbolic"] = analyze(A, ordering_method="amd")
            try:
                factor = c["symbolic"].cholesky(A)
            except CholmodNotPositiveDefiniteError as exc:
                raise DataError(f"normal equations are not positive definite ({exc}); {_ANCHOR}") from exc
            return factor(b)
        from cvxopt import cholmod, matrix, spmatrix

        if new:
            rows = self._rows(H)
            mask = H.indices >= rows
            # the CSR upper triangle read as CSC is the lower triangle in column-major order
            # (row index = CSR column, column = CSR row), the order CHOLMOD stores
            S = spmatrix(matrix(H.data[mask]), matrix(H.indices[mask].astype(np.int64)), matrix(rows[mask]),
                         H.shape)
            if not (np.array_equal(np.asarray(S.I).ravel(), H.indices[mask])
                    and np.array_equal(np.asarray(S.J).ravel(), rows[mask])):  # pragma: no cover
                raise DataError("internal error: CHOLMOD pattern order differs from the CSR order")
            c["mask"], c["S"] = mask, S
            c["symbolic"] = cholmod.symbolic(S, uplo="L")
        else:
            c["S"].V = matrix(H.data[c["mask"]])
        try:
            cholmod.numeric(c["S"], c["symbolic"])
        except ArithmeticError as exc:
            raise DataError(f"normal equations are not positive definite (CHOLMOD); {_ANCHOR}") from exc
        x = matrix(np.array(b, dtype=np.float64))
        cholmod.solve(c["symbolic"], x)
        return np.asarray(x).ravel().copy()

    def _solve_superlu(self, H: csr_matrix, b: np.ndarray) -> np.ndarray:
        A = csc_matrix((H.data, H.indices, H.indptr), shape=H.shape)  # symmetric: CSR == CSC
        with warnings.catch_warnings():
            warnings.simplefilter("error", MatrixRankWarning)
            try:
                lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                          options={"SymmetricMode": True})
            except (RuntimeError, MatrixRankWarning) as exc:
                raise DataError(f"normal equations are singular ({exc}); {_ANCHOR}") from exc
        udiag = lu.U.diagonal()
        if np.any(udiag <= 0) or not np.all(np.isfinite(udiag)):
            raise DataError(f"normal equations are not positive definite (non-positive pivot); {_ANCHOR}")
        return lu.solve(b)

    def _solve_qdldl(self, H: csr_matrix, b: np.ndarray, new: bool) -> np.ndarray:
        import qdldl

        c = self._cache
        if new:
            rows = self._rows(H)
            # CSR lower triangle == upper triangle read as CSC
            lower = H.indices <= rows
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows[lower], minlength=H.shape[0]))])
            c["lower"], c["indptr"] = lower, indptr
        upper = csc_matrix((H.data[c["lower"]], H.indices[c["lower"]], c["indptr"]), shape=H.shape)
        try:
            if new:
                c["solver"] = qdldl.Solver(upper)
            else:
                c["solver"].update(upper)
        except ValueError as exc:
            raise DataError(f"normal equations are singular or indefinite ({exc}); {_ANCHOR}") from exc
        if not np.all(c["solver"].factors()[1] > 0):  # L D L^T of an SPD matrix has D > 0
            raise DataError(f"normal equations are not positive definite (non-positive pivot); {_ANCHOR}")
        return c["solver"].solve(b)
