"""Covariance Intersection: reference values, optimality, and consistency by Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.fusion import ci_weight, covariance_intersection

# Test vectors from ../shared/reference/recognition.md §5 (computed there with scipy):
# a = (0, 0), A = diag(4, 1); b = (2, 1), B = [[2, 0.8], [0.8, 3]].
A_MEAN = np.array([0.0, 0.0])
A_COV = np.diag([4.0, 1.0])
B_MEAN = np.array([2.0, 1.0])
B_COV = np.array([[2.0, 0.8], [0.8, 3.0]])


def test_ci_det_reference_values():
    x, P, omega = covariance_intersection(A_MEAN, A_COV, B_MEAN, B_COV, method="det")
    assert omega == pytest.approx(0.646552, abs=2e-6)
    np.testing.assert_allclose(x, [0.96852, 0.09952], atol=2e-5)
    np.testing.assert_allclose(P, [[2.809869, 0.190421], [0.190421, 1.297533]], atol=2e-6)
    assert np.linalg.det(P) == pytest.approx(3.609637, abs=2e-6)


def test_ci_trace_reference_values():
    x, P, omega = covariance_intersection(A_MEAN, A_COV, B_MEAN, B_COV, method="trace")
    assert omega == pytest.approx(0.463481, abs=2e-6)
    np.testing.assert_allclose(x, [1.292339, 0.216259], atol=2e-6)
    assert np.trace(P) == pytest.approx(4.002608, abs=2e-6)


def test_ci_fast_reference_values():
    # Fränken & Hüpper (2005) improved fast CI: closed form, no search
    _, P, omega = covariance_intersection(A_MEAN, A_COV, B_MEAN, B_COV, method="fast")
    assert omega == pytest.approx(0.529110, abs=2e-6)
    assert np.linalg.det(P) == pytest.approx(3.648953, abs=2e-6)


def test_ci_det_is_minimum_over_a_grid(rng):
    for _ in range(20):
        X, Y = rng.normal(size=(2, 3, 3))
        P_a = X @ X.T + 0.05 * np.eye(3)
        P_b = Y @ Y.T + 0.05 * np.eye(3)
        omega = ci_weight(P_a, P_b, "det")
        grid = np.linspace(0.0, 1.0, 2001)
        dets = [np.linalg.det(np.linalg.inv(w * np.linalg.inv(P_a) + (1 - w) * np.linalg.inv(P_b))) for w in grid]
        best = np.linalg.det(np.linalg.inv(omega * np.linalg.inv(P_a) + (1 - omega) * np.linalg.inv(P_b)))
        assert best <= min(dets) * (1 + 1e-9)


def test_ci_ignores_a_much_worse_estimate():
    P_a = np.diag([0.01, 0.01])
    P_b = np.diag([100.0, 100.0])
    x, P, omega = covariance_intersection([1.0, 2.0], P_a, [5.0, -3.0], P_b)
    assert omega == pytest.approx(1.0, abs=1e-6)  # boundary optimum: keep a alone
    np.testing.assert_allclose(x, [1.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(P, P_a, atol=1e-8)


def test_ci_identical_inputs_return_the_input():
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    x, Pf, _ = covariance_intersection([1.0, 1.0], P, [1.0, 1.0], P)
    np.testing.assert_allclose(Pf, P, atol=1e-12)
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9, 0.999])
def test_ci_is_consistent_under_unknown_correlation_monte_carlo(rng, rho):
    """The fused error's covariance stays below P_CI whatever the correlation of the inputs,
    while the independence-assuming (Kalman) fusion becomes overconfident when it is high."""
    P_a = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.003]])
    P_b = np.array([[0.10, -0.02, 0.001], [-0.02, 0.03, 0.0], [0.001, 0.0, 0.001]])
    La = np.linalg.cholesky(P_a)
    Lb = np.linalg.cholesky(P_b)
    n_runs = 20000
    # errors e_a = La z1, e_b = Lb (rho z1 + sqrt(1 - rho²) z2): cross-covariance rho La Lbᵀ
    z1 = rng.normal(size=(n_runs, 3))
    z2 = rng.normal(size=(n_runs, 3))
    e_a = z1 @ La.T
    e_b = (rho * z1 + np.sqrt(1 - rho**2) * z2) @ Lb.T
    truth = np.array([1.0, -2.0, 0.3])
    _, P_ci, omega = covariance_intersection(truth, P_a, truth, P_b)
    I_a, I_b = np.linalg.inv(P_a), np.linalg.inv(P_b)
    K_a = P_ci @ (omega * I_a)
    K_b = P_ci @ ((1 - omega) * I_b)
    err_ci = e_a @ K_a.T + e_b @ K_b.T  # the fusion is linear, so its error is this
    # same through the public function for a few runs (linearity check)
    for k in range(3):
        x, _, _ = covariance_intersection(truth + e_a[k], P_a, truth + e_b[k], P_b)
        np.testing.assert_allclose(x - truth, err_ci[k], atol=1e-12)
    emp = err_ci.T @ err_ci / n_runs
    # consistency: P_ci - emp is positive semidefinite (up to sampling noise, ~3 %)
    L = np.linalg.cholesky(P_ci)
    Li = np.linalg.inv(L)
    assert np.linalg.eigvalsh(Li @ emp @ Li.T).max() <= 1.03
    # the mean NEES is at most n
    nees = np.einsum("ki,ij,kj->k", err_ci, np.linalg.inv(P_ci), err_ci)
    assert nees.mean() <= 3.0 * 1.03
    # Kalman fusion assuming independence: overconfident for strong correlation
    P_kf = np.linalg.inv(I_a + I_b)
    err_kf = e_a @ (P_kf @ I_a).T + e_b @ (P_kf @ I_b).T
    nees_kf = np.einsum("ki,ij,kj->k", err_kf, np.linalg.inv(P_kf), err_kf).mean()
    if rho >= 0.9:
        assert nees_kf > 3.0 * 1.3


def test_ci_rejects_bad_input():
    with pytest.raises(DataError, match="positive definite"):
        covariance_intersection([0, 0], np.diag([1.0, 0.0]), [0, 0], np.eye(2))
    with pytest.raises(DataError, match="shape"):
        covariance_intersection([0, 0, 0], np.eye(2), [0, 0], np.eye(2))
    with pytest.raises(DataError, match="NaN"):
        covariance_intersection([np.nan, 0], np.eye(2), [0, 0], np.eye(2))
    with pytest.raises(DataError, match="symmetric"):
        covariance_intersection([0, 0], np.array([[1.0, 0.5], [0.0, 1.0]]), [0, 0], np.eye(2))
    with pytest.raises(DataError, match="unknown method"):
        covariance_intersection([0, 0], np.eye(2), [0, 0], np.eye(2), method="median")
