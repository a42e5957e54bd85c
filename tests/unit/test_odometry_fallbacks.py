"""The constant-velocity fallback of the laser odometry: remembered from matched scans only, and
compared with the odometry guess when the two disagree (FR079's wheels report forward motion for
scans 1404-1425 while the robot backs up)."""

from __future__ import annotations

import numpy as np

from posekit.geometry.se2 import se2_from_xytheta, xytheta_between, xytheta_compose
from posekit.odometry.config import OdometryConfig
from posekit.odometry.step import ConstantVelocity, match_with_fallbacks
from posekit.registration.result import IcpResult


def test_constant_velocity_extrapolates_from_the_last_matched_pose():
    cv = ConstantVelocity(max_gap=3)
    assert cv.increment(np.zeros(3)) is None  # nothing matched yet
    poses = [np.array([0.1 * k, 0.0, 0.02 * k]) for k in range(3)]
    cv.update(None, poses[0], True)
    cv.update(poses[0], poses[1], True)
    cv.update(poses[1], poses[2], True)
    # two scans rejected; their (odometry) poses went forward by 0.3 m instead of 0.1 m
    wrong1 = xytheta_compose(poses[2], [0.3, 0.0, 0.0])
    cv.update(poses[2], wrong1, False)
    wrong2 = xytheta_compose(wrong1, [0.3, 0.0, 0.0])
    cv.update(wrong1, wrong2, False)
    # the guess for the next scan is three matched steps after the last matched pose
    step = xytheta_between(poses[1], poses[2])
    expected = poses[2]
    for _ in range(3):
        expected = xytheta_compose(expected, step)
    np.testing.assert_allclose(xytheta_compose(wrong2, cv.increment(wrong2)), expected, atol=1e-12)
    for _ in range(2):
        cv.update(wrong2, wrong2, False)
    assert cv.increment(wrong2) is None  # more than max_gap scans since the last match
    # a match after the gap: the motion becomes the mean step since the last match
    later = np.array([0.8, 0.0, 0.0])
    cv.update(wrong2, later, True)
    np.testing.assert_allclose(cv.motion, xytheta_between(poses[2], later) / 5, atol=1e-12)


def _fake_attempts(fitness_of):
    """An ``attempt`` that 'registers' onto the guess itself with the fitness ``fitness_of(x)``."""
    calls = []

    def attempt(inc):
        calls.append(np.array(inc))
        T = se2_from_xytheta(inc)
        return IcpResult(T, True, "converged", fitness_of(inc[0]), 0.01, 100, 5), None, T

    return attempt, calls


def test_guesses_far_apart_are_both_registered_and_the_fitter_match_kept():
    cfg = OdometryConfig()
    odo, cv = np.array([0.1, 0.0, 0.0]), np.array([-0.1, 0.0, 0.0])
    attempt, calls = _fake_attempts(lambda x: 0.55 if x > 0 else 0.85)
    outcome, result = match_with_fallbacks(np.zeros(3), odo, cv, attempt, None, cfg)
    assert len(calls) == 2 and outcome.accepted and result.fitness == 0.85
    np.testing.assert_allclose(outcome.pose, cv)
    assert "constant-velocity guess" in outcome.reason
    # the odometry guess fits better: it is kept
    attempt, calls = _fake_attempts(lambda x: 0.85 if x > 0 else 0.55)
    outcome, _ = match_with_fallbacks(np.zeros(3), odo, cv, attempt, None, cfg)
    np.testing.assert_allclose(outcome.pose, odo)
    assert outcome.reason == ""


def test_guesses_that_agree_cost_one_registration():
    attempt, calls = _fake_attempts(lambda x: 0.8)
    outcome, _ = match_with_fallbacks(np.zeros(3), np.array([0.1, 0.0, 0.0]), np.array([0.12, 0.0, 0.01]),
                                      attempt, None, OdometryConfig())
    assert len(calls) == 1 and outcome.accepted


def test_a_large_correction_needs_a_good_fit():
    """A match far from its guess with few inliers is a false minimum (intel.bag, scan 11552: 0.48 m
    from the guess with 39 % inliers); the same correction with a good fit, or a small one, passes."""
    from posekit.odometry.step import decide

    cfg = OdometryConfig()

    def outcome(xytheta, fitness):
        T = se2_from_xytheta(xytheta)
        return decide(np.zeros(3), np.zeros(3), IcpResult(T, True, "converged", fitness, 0.01, 100, 5), None, T,
                      None, cfg)

    far = outcome([0.3, 0.0, 0.0], 0.4)
    assert not far.accepted and far.status == "failed" and "large correction with low fitness" in far.reason
    np.testing.assert_allclose(far.pose, np.zeros(3))  # the guess is kept
    turned = outcome([0.0, 0.0, np.radians(12.0)], 0.45)
    assert not turned.accepted and "low fitness" in turned.reason
    assert outcome([0.3, 0.0, 0.0], 0.6).accepted  # a good fit may correct that much
    near = outcome([0.15, 0.0, np.radians(5.0)], 0.4)
    assert near.accepted and near.reason == ""  # a small correction needs only min_fitness
    np.testing.assert_allclose(near.pose, [0.15, 0.0, np.radians(5.0)], atol=1e-12)
