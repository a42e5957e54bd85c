"""Odometry motion model: Jacobians, covariance vs Monte Carlo, composition."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ConfigError, DataError
from posekit.geometry.se2 import xytheta_compose
from posekit.odometry.motion_model import (
    MotionNoise,
    compose_jacobians,
    compose_with_covariance,
    decompose_increment,
    increments_from_poses,
    integrate_increments,
    odometry_increment_covariance,
    sample_odometry_increment,
)


def test_compose_jacobians_match_finite_differences(rng):
    for _ in range(20):
        a = rng.normal(size=3) * [2, 2, 3]
        b = rng.normal(size=3) * [1, 1, 3]
        J_a, J_b = compose_jacobians(a, b)
        h = 1e-7
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            num_a = (xytheta_compose(a + e, b) - xytheta_compose(a - e, b)) / (2 * h)
            num_b = (xytheta_compose(a, b + e) - xytheta_compose(a, b - e)) / (2 * h)
            np.testing.assert_allclose(J_a[:, j], num_a, atol=1e-6)
            np.testing.assert_allclose(J_b[:, j], num_b, atol=1e-6)


def test_decompose_forward_backward_and_pure_rotation():
    np.testing.assert_allclose(decompose_increment([1.0, 0.0, 0.5]), [0.0, 1.0, 0.5])
    np.testing.assert_allclose(decompose_increment([-1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(decompose_increment([0.0, 0.0, 0.3]), [0.0, 0.0, 0.3])
    rot1, trans, rot2 = decompose_increment([1.0, 1.0, 0.0])
    assert rot1 == pytest.approx(np.pi / 4) and trans == pytest.approx(np.sqrt(2)) and rot2 == pytest.approx(-np.pi / 4)


@pytest.mark.parametrize("increment", [[0.3, 0.02, 0.1], [0.5, -0.1, -0.4], [-0.2, 0.01, 0.05], [0.0, 0.0, 0.3]])
def test_increment_covariance_matches_monte_carlo(rng, increment):
    noise = MotionNoise(alpha1=0.01, alpha2=0.002, alpha3=0.005, alpha4=0.001)
    samples = sample_odometry_increment(increment, 40000, noise, rng)
    emp = np.cov(samples.T)
    P = odometry_increment_covariance(increment, noise)
    # first order is accurate for small noise: within 10 % on the diagonal
    np.testing.assert_allclose(np.diag(emp), np.diag(P), rtol=0.1)
    np.testing.assert_allclose(samples.mean(axis=0), increment, atol=3 * np.sqrt(np.diag(P).max() / 40000) + 2e-4)


def test_zero_motion_has_the_floor_covariance():
    noise = MotionNoise(min_sigma_xy=0.01, min_sigma_theta=0.002)
    P = odometry_increment_covariance([0.0, 0.0, 0.0], noise)
    np.testing.assert_allclose(P, np.diag([1e-4, 1e-4, 4e-6]), atol=1e-15)
    assert np.linalg.eigvalsh(P).min() > 0


def test_chained_covariance_matches_monte_carlo(rng):
    """Propagate 20 noisy steps of a curved path; compare the end-pose covariance with sampling."""
    noise = MotionNoise(alpha1=0.005, alpha2=0.001, alpha3=0.002, alpha4=0.0005, min_sigma_xy=0.0, min_sigma_theta=0.0)
    step = np.array([0.2, 0.0, 0.05])
    steps = np.tile(step, (20, 1))
    cov = odometry_increment_covariance(steps, noise)
    poses, P = integrate_increments(steps, covariances=cov)
    runs = 4000
    end = np.zeros((runs, 3))
    for _ in range(20):
        draws = sample_odometry_increment(step, runs, noise, rng)
        end = xytheta_compose(end, draws)
    emp = np.cov(end.T)
    np.testing.assert_allclose(np.diag(emp), np.diag(P[-1]), rtol=0.15)
    np.testing.assert_allclose(end.mean(axis=0), poses[-1], atol=0.02)


def test_compose_with_covariance_and_increments_round_trip(rng):
    poses = np.cumsum(rng.normal(size=(30, 3)) * [0.2, 0.2, 0.1], axis=0)
    inc = increments_from_poses(poses)
    back, _ = integrate_increments(inc, poses[0])
    np.testing.assert_allclose(back[:, :2], poses[:, :2], atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[:, 2] - poses[:, 2]))), 0, atol=1e-12)
    c, P = compose_with_covariance([1, 0, np.pi / 2], np.diag([0, 0, 0.01]), [1, 0, 0], np.zeros((3, 3)))
    np.testing.assert_allclose(c, [1, 1, np.pi / 2], atol=1e-12)
    # heading uncertainty moves the end point sideways (here along -x)
    np.testing.assert_allclose(P, [[0.01, 0, -0.01], [0, 0, 0], [-0.01, 0, 0.01]], atol=1e-12)


def test_bad_inputs():
    with pytest.raises(ConfigError, match="alpha1"):
        MotionNoise(alpha1=-1.0)
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        increments_from_poses(np.zeros((4, 2)))
    with pytest.raises(DataError, match="covariances"):
        integrate_increments(np.zeros((3, 3)), covariances=np.zeros((2, 3, 3)))
