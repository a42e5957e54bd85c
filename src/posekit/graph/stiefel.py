"""Products of Stiefel manifolds with free translations: the search space of SE-Sync's staircase.

A point is a dense matrix ``Y = [t_1 … t_n | Y_1 … Y_n]`` of shape ``(r, n(d+1))`` (the column
order of :func:`posekit.graph.certificate.data_matrix`): ``n`` translations in ``R^r`` and ``n``
blocks ``Y_i`` (``r × d``) with orthonormal columns, ``Y_iᵀ Y_i = I_d`` (the Stiefel manifold
``St(d, r)``).  At ``r = d`` the blocks are orthogonal matrices.  Tangent vectors are matrices of
the same shape; the metric is the Frobenius inner product of the embedding.
"""

from __future__ import annotations

import numpy as np

__all__ = ["blocks", "lift", "project_tangent", "retract", "round_to_rotations"]


def blocks(Y: np.ndarray, n: int, d: int) -> np.ndarray:
    """The ``(n, r, d)`` rotation blocks of ``Y`` (``(r, n(d+1))``), a copy."""
    r = Y.shape[0]
    return Y[:, n:].reshape(r, n, d).transpose(1, 0, 2).copy()


def _with_blocks(Y: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """``Y`` with its rotation blocks replaced by ``B`` (``(n, r, d)``)."""
    out = Y.copy()
    out[:, n:] = B.transpose(1, 0, 2).reshape(Y.shape[0], -1)
    return out


def _sym(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def project_tangent(Y: np.ndarray, V: np.ndarray, n: int, d: int) -> np.ndarray:
    """Orthogonal projection of ``V`` onto the tangent space at ``Y``: ``V_i − Y_i sym(Y_iᵀ V_i)`` on
    every block, translations unchanged."""
    r = Y.shape[0]
    Yr, Vr = Y[:, n:].reshape(r, n, d), V[:, n:].reshape(r, n, d)  # views: [k, i, a] = row k, block i, column a
    out = V.copy()
    Or = out[:, n:].reshape(r, n, d)
    # sym(Y_i^T V_i)[a, b] for every block, as d x d vectors of length n (d <= 3: a few vector operations)
    P = [[np.einsum("ki,ki->i", Yr[:, :, a], Vr[:, :, b]) for b in range(d)] for a in range(d)]
    for b in range(d):
        for a in range(d):
            Or[:, :, b] -= Yr[:, :, a] * (0.5 * (P[a][b] + P[b][a]))
    return out


def retract(Y: np.ndarray, V: np.ndarray, n: int, d: int) -> np.ndarray:
    """Polar retraction: every block of ``Y + V`` replaced by its nearest matrix with orthonormal
    columns (``U Wᵀ`` of its thin SVD ``U Σ Wᵀ``), translations ``t + v``."""
    Z = Y + V
    U, _, Wt = np.linalg.svd(blocks(Z, n, d), full_matrices=False)
    return _with_blocks(Z, np.matmul(U, Wt), n)


def lift(Y: np.ndarray, rank: int) -> np.ndarray:
    """``Y`` (``(r, N)``) embedded at rank ``rank ≥ r`` by appending zero rows."""
    return np.vstack([Y, np.zeros((rank - Y.shape[0], Y.shape[1]))])


def round_to_rotations(Y: np.ndarray, n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """SE-Sync's rounding of a rank-``r`` point to ``SO(d)ⁿ`` (Rosen et al. 2019, Algorithm 2).

    The rank-``d`` truncation of the stacked blocks (``Σ_d V_dᵀ`` of the SVD of
    ``[Y_1 … Y_n]``), reflected when fewer than half of its blocks have a positive determinant,
    each block then projected onto ``SO(d)``; the translations are expressed in the same ``d``
    directions (``U_dᵀ t``).

    Returns
    -------
    t, R
        ``(n, d)`` translations and ``(n, d, d)`` rotations ``R_world_node``.
    """
    rot = Y[:, n:]
    w, U = np.linalg.eigh(rot @ rot.T)  # left singular vectors of the stacked blocks, ascending
    Ud = U[:, np.argsort(w)[::-1][:d]]
    R_all = Ud.T @ rot  # (d, n d) = Σ_d V_dᵀ
    t_all = Ud.T @ Y[:, :n]
    Rb = R_all.reshape(d, n, d).transpose(1, 0, 2)
    if np.sum(np.linalg.det(Rb) > 0) < n / 2.0:  # reflect: most blocks must be rotations
        flip = np.ones(d)
        flip[-1] = -1.0
        Rb = flip[None, :, None] * Rb
        t_all = flip[:, None] * t_all
    U2, _, Wt2 = np.linalg.svd(Rb)
    det = np.linalg.det(np.matmul(U2, Wt2))
    U2[:, :, -1] *= np.where(det < 0, -1.0, 1.0)[:, None]
    return t_all.T.copy(), np.matmul(U2, Wt2)
