"""Vectorised assembly of the sparse Gauss-Newton system ``H dx = -g``.

Every edge contributes four ``d x d`` blocks (``ii, ij, ji, jj``) and every prior one block.
The sparsity pattern is fixed for a graph, so :class:`NormalEquations` computes once where each
block entry lands in the CSR ``data`` array; each iteration is then one ``np.bincount`` over
all entries (no per-edge Python loop, no COO -> CSR conversion).  Fixed nodes have no
variables.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from posekit.graph.linear import SPDSolver

__all__ = ["NormalEquations", "weighted_blocks"]


def weighted_blocks(res: np.ndarray, Ai: np.ndarray, Aj: np.ndarray, W: np.ndarray):
    """Per-edge blocks ``A^T W A`` and gradients ``A^T W e``.

    Returns ``blocks`` ``(M, 4, d, d)`` ordered ii, ij, ji, jj and ``grads`` ``(M, 2, d)``.
    """
    AiW = np.matmul(np.swapaxes(Ai, 1, 2), W)
    AjW = np.matmul(np.swapaxes(Aj, 1, 2), W)
    m, d = Ai.shape[0], Ai.shape[2]
    blocks = np.empty((m, 4, d, d))
    blocks[:, 0] = np.matmul(AiW, Ai)
    blocks[:, 1] = np.matmul(AiW, Aj)
    blocks[:, 2] = np.swapaxes(blocks[:, 1], 1, 2)
    blocks[:, 3] = np.matmul(AjW, Aj)
    grads = np.empty((m, 2, d))
    grads[:, 0] = np.einsum("mij,mj->mi", AiW, res)
    grads[:, 1] = np.einsum("mij,mj->mi", AjW, res)
    return blocks, grads


class NormalEquations:
    """Fixed sparsity pattern of the Hessian of a pose graph.

    The pattern is built on the node-block level (one ``d x d`` block per pair of connected
    free nodes, ~``d^2`` times fewer keys to sort than entry by entry); every block entry of
    every edge then has a precomputed position in the CSR ``data`` array.  Entries that touch
    a fixed node go to one spare slot past the end, so :meth:`assemble` is a single
    ``np.bincount`` with no masking.

    Parameters
    ----------
    num_nodes, d
        Node count and tangent dimension (3 or 6).
    edge_i, edge_j
        ``(M,)`` node indices of the edges.
    prior_nodes
        ``(K,)`` node indices with unary (prior) factors.
    fixed
        ``(N,)`` bool, nodes without variables.
    """

    def __init__(self, num_nodes: int, d: int, edge_i: np.ndarray, edge_j: np.ndarray,
                 prior_nodes: np.ndarray, fixed: np.ndarray) -> None:
        self.d = d
        self.num_nodes = num_nodes
        edge_i = np.asarray(edge_i, dtype=np.int64)
        edge_j = np.asarray(edge_j, dtype=np.int64)
        prior_nodes = np.asarray(prior_nodes, dtype=np.int64)
        free = ~np.asarray(fixed, bool)
        nv = int(free.sum())
        var = -np.ones(num_nodes, dtype=np.int64)
        var[free] = np.arange(nv)
        self.var = var
        self.free = free
        self.size = nv * d
        vi, vj, vp = var[edge_i], var[edge_j], var[prior_nodes]
        # block keys (row var, col var): 4 per edge (ii, ij, ji, jj), 1 per prior, 1 per diagonal
        brow = np.concatenate([np.stack([vi, vi, vj, vj], axis=1).reshape(-1), vp, np.arange(nv)])
        bcol = np.concatenate([np.stack([vi, vj, vi, vj], axis=1).reshape(-1), vp, np.arange(nv)])
        valid = (brow >= 0) & (bcol >= 0)
        keys = np.where(valid, brow * max(nv, 1) + bcol, -1)
        uniq, block_of = np.unique(keys, return_inverse=True)
        block_of = block_of.reshape(-1)
        has_dump = len(uniq) and uniq[0] < 0
        if has_dump:  # key -1: blocks touching a fixed node
            uniq = uniq[1:]
            block_of = block_of - 1
        urow = uniq // max(nv, 1)
        ucol = uniq % max(nv, 1)
        count = np.bincount(urow, minlength=nv)  # blocks per block row
        first = np.concatenate([[0], np.cumsum(count)])  # first block of each block row
        local = np.arange(len(uniq)) - first[urow]  # position of a block within its row
        self.nnz = len(uniq) * d * d
        r = np.arange(d)
        # CSR position of entry (p, q) of block b: base[b] + p * stride[b] + q
        base = first[urow] * d * d + local * d
        stride = count[urow] * d
        pos = (base[:, None, None] + r[:, None] * stride[:, None, None] + r[None, None, :])
        pos = np.concatenate([pos.reshape(-1, d * d), np.full((1, d * d), self.nnz)])  # last row: spare
        block_of = np.where(valid, block_of, len(uniq))
        m, k = len(edge_i), len(prior_nodes)
        self.edge_index = pos[block_of[:4 * m]].reshape(m, 4, d, d)
        self.prior_index = pos[block_of[4 * m:4 * m + k]].reshape(k, d, d)
        self.diag_index = np.ascontiguousarray(
            pos[block_of[4 * m + k:]].reshape(nv, d, d)[:, r, r].reshape(-1))
        # column indices and row pointers of the scalar CSR pattern
        cols = (ucol[:, None] * d + r).reshape(-1)  # (blocks, d) columns of each block
        rows_start = np.concatenate([[0], np.cumsum(np.repeat(count * d, d))])
        self.indptr = rows_start.astype(np.int32 if self.nnz < 2 ** 31 else np.int64)
        # within row (a, p) the entries are the d columns of each block of row a in order
        idx = np.empty(self.nnz, dtype=self.indptr.dtype)
        flat_pos = pos[:-1].reshape(-1)  # (blocks * d * d,) positions for (block, p, q)
        idx[flat_pos] = np.broadcast_to(cols.reshape(-1, 1, d), (len(uniq), d, d)).reshape(-1)
        self.indices = idx
        # gradient scatter (spare slot at self.size)
        gv = np.stack([vi, vj], axis=1)
        self.grad_index = np.where(gv[:, :, None] >= 0, gv[:, :, None] * d + r, self.size)
        self.gprior_index = np.where(vp[:, None] >= 0, vp[:, None] * d + r, self.size)

    def assemble(self, blocks: np.ndarray, grads: np.ndarray, prior_blocks: np.ndarray | None = None,
                 prior_grads: np.ndarray | None = None) -> tuple[csr_matrix, np.ndarray]:
        """Sum the blocks into ``H`` (CSR, full symmetric) and ``g``.

        ``blocks`` ``(M, 4, d, d)`` (ii, ij, ji, jj), ``grads`` ``(M, 2, d)``; prior blocks
        ``(K, d, d)`` and gradients ``(K, d)``.
        """
        return self.assemble_hessian(blocks, prior_blocks), self.assemble_gradient(grads, prior_grads)

    def assemble_hessian(self, blocks: np.ndarray, prior_blocks: np.ndarray | None = None) -> csr_matrix:
        """``H`` from the edge blocks ``(M, 4, d, d)`` and prior blocks ``(K, d, d)``."""
        if prior_blocks is not None and len(prior_blocks):
            index = np.concatenate([self.edge_index.reshape(-1), self.prior_index.reshape(-1)])
            vals = np.concatenate([blocks.reshape(-1), prior_blocks.reshape(-1)])
        else:
            index, vals = self.edge_index.reshape(-1), blocks.reshape(-1)
        return self.matrix(np.bincount(index, weights=vals, minlength=self.nnz + 1)[:self.nnz])

    def assemble_gradient(self, grads: np.ndarray, prior_grads: np.ndarray | None = None) -> np.ndarray:
        """``g`` from the edge gradients ``(M, 2, d)`` and prior gradients ``(K, d)``."""
        if prior_grads is not None and len(prior_grads):
            gindex = np.concatenate([self.grad_index.reshape(-1), self.gprior_index.reshape(-1)])
            gvals = np.concatenate([grads.reshape(-1), prior_grads.reshape(-1)])
        else:
            gindex, gvals = self.grad_index.reshape(-1), grads.reshape(-1)
        return np.bincount(gindex, weights=gvals, minlength=self.size + 1)[:self.size]

    def matrix(self, data: np.ndarray) -> csr_matrix:
        """``H`` from its ``data`` array (this pattern; shares ``indices``/``indptr``)."""
        H = csr_matrix((self.size, self.size))
        H.data, H.indices, H.indptr = data, self.indices, self.indptr
        H.has_sorted_indices = True
        H.has_canonical_format = True
        return H

    def diagonal(self, H: csr_matrix) -> np.ndarray:
        return H.data[self.diag_index]

    def add_to_diagonal(self, H: csr_matrix, values: np.ndarray | float) -> csr_matrix:
        """A copy of ``H`` with ``values`` added on the diagonal."""
        data = H.data.copy()
        data[self.diag_index] += values
        return self.matrix(data)

    def node_step(self, dx: np.ndarray) -> np.ndarray:
        """``(N, d)`` per-node step from the variable vector (zeros for fixed nodes)."""
        out = np.zeros((self.num_nodes, self.d))
        out[self.free] = dx.reshape(-1, self.d)
        return out


def solve_linear_least_squares(num_nodes: int, edge_i: np.ndarray, edge_j: np.ndarray, Ai: np.ndarray,
                               Aj: np.ndarray, b: np.ndarray, W: np.ndarray, fixed: np.ndarray,
                               x_fixed: np.ndarray, backend: str = "auto") -> np.ndarray:
    """Minimise ``sum_k r_k^T W_k r_k`` with ``r_k = A_i x_i + A_j x_j - b_k`` (linear, sparse).

    Parameters
    ----------
    Ai, Aj
        ``(M, r, d)`` coefficient blocks; ``b`` ``(M, r)``; ``W`` ``(M, r, r)``.
    fixed
        ``(N,)`` bool: nodes held at ``x_fixed`` (``(N, d)``, only fixed rows are read).

    Returns
    -------
    ndarray
        ``(N, d)`` solution (fixed rows equal ``x_fixed``).
    """
    d = Ai.shape[2]
    x0 = np.where(fixed[:, None], x_fixed, 0.0)
    res0 = np.einsum("mij,mj->mi", Ai, x0[edge_i]) + np.einsum("mij,mj->mi", Aj, x0[edge_j]) - b
    normal = NormalEquations(num_nodes, d, edge_i, edge_j, np.zeros(0, np.int64), fixed)
    blocks, grads = weighted_blocks(res0, Ai, Aj, W)
    H, g = normal.assemble(blocks, grads)
    dx = SPDSolver(backend).solve(H, -g)
    return x0 + normal.node_step(dx)
