"""ICP steps 3, 4 and 6 on their own: weighting, rejection, robust kernels, minimisers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.registration.config import RejectionConfig, WeightingConfig
from posekit.registration.minimize import apply_increment, closed_form_step, gauss_newton_step, kernel_weights
from posekit.registration.rejection import AdaptiveThreshold, rejection_threshold
from posekit.registration.residuals import linearize
from posekit.registration.weighting import pair_weights


def test_rejection_thresholds():
    d = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 2.0])
    assert rejection_threshold(RejectionConfig(kind="none"), d, 1.0) == 1.0
    assert rejection_threshold(RejectionConfig(kind="fixed", max_distance=0.3), d, 1.0) == 0.3
    assert rejection_threshold(RejectionConfig(kind="trimmed", trim_fraction=0.9), d, 5.0) == 0.09
    # median 0.055 x 3 = 0.165, floored at min_distance
    assert rejection_threshold(RejectionConfig(kind="median", median_factor=3.0), d, 5.0) == pytest.approx(0.165)
    assert rejection_threshold(RejectionConfig(kind="median", min_distance=0.5), d, 5.0) == 0.5
    assert rejection_threshold(RejectionConfig(kind="adaptive", initial_sigma=0.1), d, 5.0) == pytest.approx(0.3)
    assert rejection_threshold(RejectionConfig(kind="adaptive"), d, 5.0, adaptive_sigma=0.02) == pytest.approx(0.06)


def test_adaptive_threshold_is_kiss_icp_sigma():
    th = AdaptiveThreshold(initial_sigma=2.0, min_motion=0.1, max_range=10.0)
    assert th.threshold == 6.0
    dev = np.eye(3)
    dev[:2, 2] = [0.03, 0.04]  # 0.05 m off, no rotation error
    still = np.eye(3)
    th.update(dev, still)  # no motion: ignored
    assert th.sigma == 2.0
    moving = np.eye(3)
    moving[0, 2] = 0.5
    th.update(dev, moving)
    assert th.sigma == pytest.approx(0.05)
    c, s = math.cos(0.01), math.sin(0.01)
    dev2 = np.array([[c, -s, 0.0], [s, c, 0.0], [0, 0, 1]])
    th.update(dev2, moving)  # delta = 2 * 10 * sin(0.005)
    assert th.sigma == pytest.approx(math.sqrt((0.05**2 + (20 * math.sin(0.005)) ** 2) / 2))


def test_weights_and_kernels():
    d = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(pair_weights(WeightingConfig(kind="distance"), d, 1.0), [1.0, 0.5, 0.0])
    assert pair_weights(WeightingConfig(), d, 1.0) is None
    ns = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    nt = np.array([[-1.0, 0.0], [1.0, 0.0], [math.cos(0.5), math.sin(0.5)]])
    w = pair_weights(WeightingConfig(kind="normal_compatibility", normal_max_angle=0.6), d, 1.0, ns, nt)
    np.testing.assert_allclose(w, [1.0, 0.0, math.cos(0.5)])
    r = np.array([0.0, 0.05, 0.2, -0.4])
    np.testing.assert_allclose(kernel_weights("huber", r, 0.1), [1, 1, 0.5, 0.25])
    np.testing.assert_allclose(kernel_weights("cauchy", r, 0.1), [1, 0.8, 0.2, 1 / 17])
    np.testing.assert_allclose(kernel_weights("tukey", r, 0.1), [1, 0.5625, 0, 0])
    assert kernel_weights("none", r, 0.1) is None


def test_closed_form_matches_known_transform(rng):
    for d in (2, 3):
        p = rng.normal(size=(30, d))
        T = np.eye(d + 1)
        if d == 2:
            T[:2, :2] = [[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]]
        else:
            from posekit.geometry.so3 import so3_exp
            T[:3, :3] = so3_exp(np.array([0.3, -0.5, 1.1]))
        T[:d, d] = rng.normal(size=d)
        q = p @ T[:d, :d].T + T[:d, d]
        np.testing.assert_allclose(closed_form_step(p, q, None), T, atol=1e-12)
        np.testing.assert_allclose(closed_form_step(p, q, rng.uniform(0.1, 1, 30)), T, atol=1e-12)


@pytest.mark.parametrize("metric,dim", [("point_to_point", 2), ("point_to_line", 2),
                                        ("point_to_point", 3), ("point_to_plane", 3)])
def test_jacobians_match_finite_differences(rng, metric, dim):
    p = rng.normal(size=(10, dim))
    q = p + rng.normal(scale=0.1, size=(10, dim))
    n = rng.normal(size=(10, dim))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T0 = np.eye(dim + 1)
    r0, J = linearize(metric, p, q, n)
    dof = J.shape[1]
    for k in range(dof):
        delta = np.zeros(dof)
        delta[k] = 1e-7
        T = apply_increment(T0, delta)
        r1, _ = linearize(metric, p @ T[:dim, :dim].T + T[:dim, dim], q, n)
        np.testing.assert_allclose((r1 - r0) / 1e-7, J[:, k], atol=1e-5)
    delta, H, g, cost = gauss_newton_step(r0, J, None)
    np.testing.assert_allclose(H @ delta, -g, atol=1e-10)
    assert cost == pytest.approx(float(r0 @ r0))
