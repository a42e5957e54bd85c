"""Covariance Union: containment of every input, minimum volume, reference values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from posekit.errors import DataError
from posekit.fusion import covariance_union, cu_bound, loewner_max

# ../shared/reference/recognition.md §5 test vectors
MEANS = np.array([[0.0, 0.0], [2.0, 1.0]])
COVS = np.array([np.diag([4.0, 1.0]), [[2.0, 0.8], [0.8, 3.0]]])


def _spd(rng, n):
    X = rng.normal(size=(n, n))
    return X @ X.T + 0.1 * np.eye(n)


def _contains(u, U, means, covs, tol=1e-9):
    return all(np.linalg.eigvalsh(U - M).min() >= -tol * np.trace(U) for M in cu_bound(means, covs, u))


def test_cu_reference_values_free_mean():
    u, U = covariance_union(MEANS, COVS)
    np.testing.assert_allclose(u, [0.481813, 1.028075], atol=2e-5)
    np.testing.assert_allclose(U, [[4.304892, 0.757377], [0.757377, 3.000788]], atol=2e-5)
    assert np.linalg.det(U) == pytest.approx(12.344449, abs=1e-5)
    assert _contains(u, U, MEANS, COVS)


def test_cu_beats_the_midpoint_and_segment_constructions():
    _, U = covariance_union(MEANS, COVS)
    midpoint = MEANS.mean(axis=0)
    U_mid = loewner_max(*cu_bound(MEANS, COVS, midpoint))
    assert np.linalg.det(U_mid) == pytest.approx(15.600, abs=1e-3)  # reference table
    seg = min(np.linalg.det(loewner_max(*cu_bound(MEANS, COVS, MEANS[0] + t * (MEANS[1] - MEANS[0]))))
              for t in np.linspace(0, 1, 2001))
    assert seg == pytest.approx(15.444264, abs=1e-3)
    assert np.linalg.det(U) < 0.8 * seg
    # naive bound: the sum of all second moments about the mean of means
    naive = cu_bound(MEANS, COVS, midpoint).sum(axis=0)
    assert np.linalg.det(U) < np.linalg.det(naive)


def test_loewner_max_is_minimal_bound_for_two(rng):
    for _ in range(20):
        X, Y = rng.normal(size=(2, 2, 2))
        M1, M2 = X @ X.T + 0.1 * np.eye(2), Y @ Y.T + 0.1 * np.eye(2)
        U = loewner_max(M1, M2)
        assert np.linalg.eigvalsh(U - M1).min() >= -1e-10
        assert np.linalg.eigvalsh(U - M2).min() >= -1e-10
        # minimal: touches each bound along some direction (a zero eigenvalue of U − M_i)
        assert min(abs(np.linalg.eigvalsh(U - M1)).min(), abs(np.linalg.eigvalsh(U - M2)).min()) < 1e-9


def test_cu_two_inputs_matches_direct_search(rng):
    for _ in range(5):
        means = rng.normal(size=(2, 2)) * 2
        covs = np.array([_spd(rng, 2) for _ in range(2)])
        u, U = covariance_union(means, covs)

        def f(v, means=means, covs=covs):
            return np.log(np.linalg.det(loewner_max(*cu_bound(means, covs, np.asarray(v)))))

        best = minimize(f, means.mean(axis=0), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-13})
        assert np.log(np.linalg.det(U)) == pytest.approx(best.fun, abs=1e-6)
        assert _contains(u, U, means, covs)


def test_cu_many_inputs_contains_all_and_is_affine_equivariant(rng):
    K, n = 5, 3
    means = rng.normal(size=(K, n)) * 2
    covs = np.array([_spd(rng, n) for _ in range(K)])
    u, U = covariance_union(means, covs)
    assert _contains(u, U, means, covs)
    # active set: most inputs touch the bound (smallest eigenvalue of U − M_i near 0)
    slack = [np.linalg.eigvalsh(U - M).min() for M in cu_bound(means, covs, u)]
    assert sum(s < 1e-6 for s in slack) >= 2
    # smaller than the sequential Löwner bound at the mean of means
    M = cu_bound(means, covs, means.mean(axis=0))
    seq = M[0]
    for Mi in M[1:]:
        seq = loewner_max(seq, Mi)
    assert np.linalg.det(U) < np.linalg.det(seq)
    # affine equivariance: CU(A a + c, A P Aᵀ) = (A u + c, A U Aᵀ)
    A = rng.normal(size=(n, n)) + 2 * np.eye(n)
    c = rng.normal(size=n)
    u2, U2 = covariance_union(means @ A.T + c, np.einsum("ij,kjl,ml->kim", A, covs, A))
    np.testing.assert_allclose(u2, A @ u + c, atol=1e-5)
    np.testing.assert_allclose(U2, A @ U @ A.T, rtol=1e-5, atol=1e-5)


def test_cu_of_nested_estimates_is_the_larger_one():
    # b lies well inside a: (a, P_a) is consistent with b already, so it is the union
    means = np.array([[0.0, 0.0], [0.1, -0.1]])
    covs = np.array([np.diag([4.0, 4.0]), np.diag([0.5, 0.5])])
    u, U = covariance_union(means, covs)
    np.testing.assert_allclose(u, [0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(U, covs[0], atol=1e-4)


def test_cu_single_estimate_and_bad_input():
    u, U = covariance_union(MEANS[:1], COVS[:1])
    np.testing.assert_array_equal(u, MEANS[0])
    np.testing.assert_array_equal(U, COVS[0])
    with pytest.raises(DataError, match="positive definite"):
        covariance_union(MEANS, np.array([np.eye(2), np.zeros((2, 2))]))
    with pytest.raises(DataError, match=r"\(K, n\)"):
        covariance_union(MEANS, COVS[:1])
    with pytest.raises(DataError, match="NaN"):
        covariance_union(np.array([[0.0, np.inf], [1.0, 1.0]]), COVS)
