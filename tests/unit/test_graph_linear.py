"""Sparse assembly of the normal equations and the SPD backends (pattern reuse, failures)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.graph.assembly import NormalEquations
from posekit.graph.linear import SPDSolver, available_backends


def _dense_reference(ne, n, d, ei, ej, blocks, grads, pn, pb, pg):
    var = ne.var
    D = np.zeros((ne.size, ne.size))
    G = np.zeros(ne.size)
    for k in range(len(ei)):
        for b, (a, c) in enumerate([(ei[k], ei[k]), (ei[k], ej[k]), (ej[k], ei[k]), (ej[k], ej[k])]):
            if var[a] >= 0 and var[c] >= 0:
                D[var[a] * d:var[a] * d + d, var[c] * d:var[c] * d + d] += blocks[k, b]
        for b, a in enumerate([ei[k], ej[k]]):
            if var[a] >= 0:
                G[var[a] * d:var[a] * d + d] += grads[k, b]
    for k, a in enumerate(pn):
        if var[a] < 0:
            continue
        D[var[a] * d:var[a] * d + d, var[a] * d:var[a] * d + d] += pb[k]
        G[var[a] * d:var[a] * d + d] += pg[k]
    return D, G


@pytest.mark.parametrize("d", [3, 6])
def test_block_pattern_assembly_matches_a_dense_sum(rng, d):
    n, m = 25, 70
    ei, ej = rng.integers(0, n, m), rng.integers(0, n, m)  # duplicates and self-edges included
    pn = np.array([3, 5, 5, 7])  # a repeated prior and a prior on a fixed node
    fixed = np.zeros(n, bool)
    fixed[[0, 7]] = True
    ne = NormalEquations(n, d, ei, ej, pn, fixed)
    blocks, grads = rng.normal(size=(m, 4, d, d)), rng.normal(size=(m, 2, d))
    pb, pg = rng.normal(size=(len(pn), d, d)), rng.normal(size=(len(pn), d))
    H, g = ne.assemble(blocks, grads, pb, pg)
    D, G = _dense_reference(ne, n, d, ei, ej, blocks, grads, pn, pb, pg)
    assert ne.size == (n - 2) * d
    np.testing.assert_array_equal(H.toarray(), D)  # same sums, same order: exact
    np.testing.assert_allclose(g, G, atol=1e-12)
    np.testing.assert_array_equal(ne.diagonal(H), np.diag(D))
    canonical = H.copy()
    canonical.sum_duplicates()
    canonical.sort_indices()
    np.testing.assert_array_equal(canonical.indices, H.indices)  # sorted rows, no duplicates
    np.testing.assert_array_equal(ne.add_to_diagonal(H, 2.5).toarray(), D + 2.5 * np.eye(ne.size))


def _spd_system(rng, d=6, n=40):
    ei = np.arange(n - 1)
    ej = ei + 1
    extra = rng.integers(0, n, size=(15, 2))
    ei, ej = np.concatenate([ei, extra[:, 0]]), np.concatenate([ej, extra[:, 1]])
    ne = NormalEquations(n, d, ei, ej, np.zeros(0, np.int64), np.eye(n, dtype=bool)[0])
    m = len(ei)
    A = rng.normal(size=(m, d, d))
    blocks = np.empty((m, 4, d, d))
    # each edge adds [A -A]^T [A -A] (PSD); the chain anchored at node 0 makes H SPD
    AtA = np.swapaxes(A, 1, 2) @ A
    blocks[:, 0], blocks[:, 1], blocks[:, 2], blocks[:, 3] = AtA, -AtA, -AtA, AtA
    return ne, blocks, rng.normal(size=(m, 2, d))


@pytest.mark.parametrize("backend", available_backends())
def test_backends_solve_and_reuse_the_symbolic_factorisation(rng, backend):
    ne, blocks, grads = _spd_system(rng)
    solver = SPDSolver(backend)
    for scale in (1.0, 3.0):  # second call: same pattern, new numbers
        H, g = ne.assemble(blocks * scale, grads)
        x = solver.solve(H, g)
        np.testing.assert_allclose(H @ x, g, atol=1e-8 * np.abs(g).max())
    assert solver._pattern is not None and solver._pattern[0] is ne.indptr


@pytest.mark.parametrize("backend", available_backends())
def test_backends_reject_an_indefinite_system(rng, backend):
    ne, blocks, grads = _spd_system(rng)
    H, g = ne.assemble(blocks, grads)
    solver = SPDSolver(backend)
    solver.solve(H, g)
    bad = ne.add_to_diagonal(H, -1e3 * np.abs(H.data).max())
    with pytest.raises(DataError, match="anchored|singular|indefinite|positive definite"):
        solver.solve(bad, g)
