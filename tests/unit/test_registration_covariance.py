"""Censi (2007) ICP covariance: Monte Carlo coverage and the corridor's unobservable direction.

The scans are ray-cast in a polygon world **[SIMULATED]**: real scans cannot be repeated with
independent noise, and the coverage check needs the true pose and the true noise σ.
"""

from __future__ import annotations

import math

import numpy as np

from posekit.config import load_config
from posekit.registration import IcpConfig, icp_2d
from posekit.registration.covariance import censi_covariance

CHI2_3_95 = 7.814727903251178  # 95 % quantile of chi-square with 3 dof (scipy.stats.chi2.ppf(0.95, 3))


def _raycast(segments, pose, rng, sigma, n_beams=360, max_range=30.0):
    x, y, th = pose
    ang = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    d = np.column_stack([np.cos(ang + th), np.sin(ang + th)])
    a, e = segments[:, 0], segments[:, 1] - segments[:, 0]
    ao = a[None] - np.array([x, y])
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[..., 0] * e[None, :, 1] - ao[..., 1] * e[None, :, 0]) / den
        s = (ao[..., 0] * d[:, None, 1] - ao[..., 1] * d[:, None, 0]) / den
    hit = (t > 0) & (s >= 0) & (s <= 1) & np.isfinite(t)
    r = np.where(hit, t, np.inf).min(axis=1)
    ok = np.isfinite(r) & (r < max_range)
    r = r[ok] + rng.normal(0.0, sigma, ok.sum())
    return np.column_stack([r * np.cos(ang[ok]), r * np.sin(ang[ok])])


def _se2(x, y, th):
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


ROOM = np.array([[[-4, -3], [5, -3]], [[5, -3], [5, 4]], [[5, 4], [-4, 4]], [[-4, 4], [-4, -3]]], float)
CORRIDOR = np.array([[[-60, -1], [60, -1]], [[-60, 1], [60, 1]]], float)


def test_monte_carlo_coverage_of_the_95_percent_ellipse(rng):
    sigma = 0.01
    cfg = load_config(IcpConfig, {"covariance": {"sigma": sigma}})
    true = (0.2, -0.1, 0.05)
    T_true = _se2(*true)
    inside, errors, predicted = [], [], []
    for _ in range(200):
        target = _raycast(ROOM, (0.0, 0.0, 0.0), rng, sigma)
        source = _raycast(ROOM, true, rng, sigma)
        res = icp_2d(source, target, None, cfg)
        assert res, res.reason
        E = res.T_target_source @ np.linalg.inv(T_true)  # left error, the covariance's frame
        delta = np.array([E[0, 2], E[1, 2], math.atan2(E[1, 0], E[0, 0])])
        inside.append(delta @ np.linalg.solve(res.covariance, delta) <= CHI2_3_95)
        errors.append(delta)
        predicted.append(np.sqrt(np.diag(res.covariance)))
    coverage = float(np.mean(inside))
    assert 0.90 <= coverage <= 0.98, coverage
    # predicted and empirical standard deviations agree within 25 % per axis
    ratio = np.std(errors, axis=0) / np.mean(predicted, axis=0)
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_corridor_shows_large_variance_along_its_axis(rng):
    sigma = 0.01
    cfg = load_config(IcpConfig, {"covariance": {"sigma": sigma}, "convergence": {"degeneracy_ratio": 0.02}})
    target = _raycast(CORRIDOR, (0.0, 0.0, 0.0), rng, sigma)
    source = _raycast(CORRIDOR, (0.3, 0.05, 0.02), rng, sigma)
    res = icp_2d(source, target, None, cfg)
    assert res and res.degenerate, res.reason
    C = res.covariance
    assert C[0, 0] > 1e4 * C[1, 1]  # along the corridor (x) vs across it (y)
    assert math.sqrt(C[0, 0]) > 0.5  # metres: the estimate carries no information along x
    E = res.T_target_source @ np.linalg.inv(_se2(0.3, 0.05, 0.02))
    assert abs(E[1, 2]) < 0.005 and abs(math.atan2(E[1, 0], E[0, 0])) < 0.003  # y, θ still right
    # without the degeneracy handling the raw Censi covariance still ranks x as the weak axis
    raw = load_config(IcpConfig, {"covariance": {"sigma": sigma, "degeneracy_ratio": 0.0},
                                  "convergence": {"degeneracy_ratio": 0.02}})
    res_raw = icp_2d(source, target, None, raw)
    assert res_raw.covariance[0, 0] > 10 * res_raw.covariance[1, 1]


def test_censi_formula_against_finite_differences(rng):
    """dx/dz = -H^-1 d2J/dzdx: perturb one range, re-solve the fixed-pair problem, compare."""
    k = 40
    p_src = rng.uniform(-5, 5, (k, 2))
    n = rng.normal(size=(k, 2))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = p_src + rng.normal(0, 0.01, (k, 2))
    R = np.eye(2)
    cov, H = censi_covariance("point_to_line", p_src, p_src, R, q, n, np.arange(k), None, sigma=1.0)

    def solve(ps):  # fixed-pair point-to-line least squares, linearised at identity (exact to 1st order)
        r = np.einsum("ij,ij->i", ps - q, n)
        J = np.column_stack([n, ps[:, 0] * n[:, 1] - ps[:, 1] * n[:, 0]])
        return -np.linalg.solve(J.T @ J, J.T @ r)

    base = solve(p_src)
    h = 1e-6
    cols = []
    for i in range(k):  # source ranges only (target terms are checked by symmetry of the formula)
        u = p_src[i] / np.linalg.norm(p_src[i])
        moved = p_src.copy()
        moved[i] += h * u
        cols.append((solve(moved) - base) / h)
    D = np.array(cols).T  # (3, k) sensitivity to the source ranges
    cols_t = []  # ... and to the target ranges
    for i in range(k):
        v = q[i] / np.linalg.norm(q[i])
        moved = q.copy()
        moved[i] += h * v
        r = np.einsum("ij,ij->i", p_src - moved, n)
        J = np.column_stack([n, p_src[:, 0] * n[:, 1] - p_src[:, 1] * n[:, 0]])
        cols_t.append((-np.linalg.solve(J.T @ J, J.T @ r) - base) / h)
    Dt = np.array(cols_t).T
    # equal up to the Gauss-Newton Hessian's neglected residual term (residuals ~1 cm here)
    np.testing.assert_allclose(cov, D @ D.T + Dt @ Dt.T, rtol=1e-2, atol=1e-5)
    np.testing.assert_allclose(np.diag(cov), np.diag(D @ D.T + Dt @ Dt.T), rtol=1e-3)
    assert H.shape == (3, 3)


def test_fast_path_equals_general_formula(rng):
    from posekit.registration import covariance as cv
    from posekit.registration.residuals import linearize

    for d, metric in ((2, "point_to_line"), (3, "point_to_plane")):
        k = 60
        ps = rng.normal(size=(k, d)) * 5
        q = ps + rng.normal(0, 0.01, (k, d))
        n = rng.normal(size=(k, d))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        j = rng.integers(0, 30, k)  # shared target points
        w = rng.uniform(0.5, 1.0, k)
        R = np.eye(d)
        fast, H1 = cv.censi_covariance(metric, ps, ps, R, q, n, j, w, 0.01, "range")
        r, J = linearize(metric, ps, q, n)
        slow, H2 = cv._censi_general(metric, ps, ps, R, q, n, j, w, 0.01, "range", r, J)
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose(H1, H2, rtol=1e-12)
