"""The Gaussian pose prior of ``icp_3d(..., prior=)``: it holds the directions the pairs do not
constrain, leaves a well-constrained registration alone, and its normal terms are the gradient
of its cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posekit.config import load_config
from posekit.errors import ConfigError, DataError
from posekit.geometry.se3 import se3_exp, se3_log
from posekit.registration import IcpConfig, PosePrior, build_target, icp_3d
from posekit.registration.minimize import apply_increment

_CFG = {"metric": "point_to_plane", "minimizer": {"kernel": "none"}, "covariance": {"enabled": False},
        "convergence": {"max_iterations": 100}}


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _seen_from(T: np.ndarray, world: np.ndarray) -> np.ndarray:
    return (world - T[:3, 3]) @ T[:3, :3]


def _room(rng: np.random.Generator) -> np.ndarray:
    faces = []
    for axis, val in [(0, 0), (0, 6), (1, 0), (1, 4), (2, 0), (2, 3)]:
        p = rng.uniform([0, 0, 0], [6, 4, 3], (1500, 3))
        p[:, axis] = val
        faces.append(p)
    return np.vstack(faces)


def test_flat_plane_takes_the_unobservable_directions_from_the_prior(rng):
    """On a plane z = 0 the pairs fix only z, roll and pitch; x, y and yaw come from the prior."""
    plane = np.column_stack([rng.uniform(-10, 10, (4000, 2)), np.zeros(4000)])
    T_true = _pose([0.02, -0.01, 0.0], [0.0, 0.0, 1.5])
    source = _seen_from(T_true, plane)
    cfg = load_config(IcpConfig, _CFG)
    target = build_target(plane, dim=3, config=cfg)
    T_prior = _pose([0.0, 0.0, 0.05], [0.3, -0.2, 1.4])  # x, y, yaw set; z, roll, pitch wrong
    without = icp_3d(source, target, T_prior, cfg)
    assert not without and "degenerate" in without.reason  # yaw, x, y: singular normal equations
    prior = PosePrior.from_sigmas(T_prior, np.array([0.01, 0.01, 0, 0, 0, 0.001]), pair_sigma=0.01)
    res = icp_3d(source, target, T_prior, cfg, prior=prior)
    assert res, res.reason
    T = res.T_target_source
    # the plane's directions: z and the tilt of the sensor's up axis are the truth's
    assert abs(T[2, 3] - 1.5) < 1e-6
    assert np.allclose(T[2, :3], T_true[2, :3], atol=1e-6)
    # the free directions: the prior's, since the pairs add nothing there (to ~1 mm: the prior is in
    # its own frame, so the 0.1 m of z and 0.02 rad of tilt the pairs change tilt its x, y a little)
    assert np.allclose(T[:2, 3], [0.3, -0.2], atol=3e-3)
    assert not np.allclose(T[:2, 3], T_true[:2, 3], atol=0.1)
    yaw = math.atan2(T[1, 0] - T[0, 1], T[0, 0] + T[1, 1])
    assert abs(yaw - 0.05) < 2e-3


def test_well_constrained_registration_is_left_where_the_pairs_put_it(rng):
    room = _room(rng)
    T_true = _pose([0.02, -0.03, 0.1], [0.15, -0.1, 0.05])
    source = _seen_from(T_true, room)
    cfg = load_config(IcpConfig, _CFG)
    target = build_target(room, dim=3, config=cfg)
    plain = icp_3d(source, target, None, cfg)
    same = icp_3d(source, target, None, cfg, prior=None)
    assert plain and np.array_equal(plain.T_target_source, same.T_target_source)
    # a prior 5 cm / 0.6 deg off, as uncertain as a wheel odometry step (3 cm, 0.3 deg)
    T_off = T_true @ se3_exp(np.array([0.05, -0.03, 0.02, 0.0, 0.005, 0.01]))
    prior = PosePrior.from_sigmas(T_off, np.array([0.03] * 3 + [math.radians(0.3)] * 3), pair_sigma=0.01)
    res = icp_3d(source, target, T_off, cfg, prior=prior)
    assert res, res.reason
    err = se3_log(np.linalg.inv(T_true) @ res.T_target_source)
    assert np.linalg.norm(err[:3]) < 2e-3 and np.linalg.norm(err[3:]) < math.radians(0.02)
    assert np.linalg.norm(se3_log(np.linalg.inv(T_true) @ plain.T_target_source)) < 1e-6


def test_normal_terms_are_the_cost_gradient():
    T_prior = _pose([0.1, -0.2, 0.3], [1.0, 2.0, -0.5])
    T = T_prior @ se3_exp(np.array([1e-3, -2e-3, 5e-4, 1e-3, 0.0, -1e-3]))
    info = np.diag([4.0, 5.0, 6.0, 100.0, 200.0, 300.0])
    prior = PosePrior(T_target_source=T_prior, information=info)
    H, g, cost = prior.normal_terms(T)
    e = se3_log(np.linalg.inv(T_prior) @ T)
    assert cost == pytest.approx(float(e @ info @ e))
    h = 1e-7
    num = np.array([(prior.normal_terms(apply_increment(T, h * d))[2]
                     - prior.normal_terms(apply_increment(T, -h * d))[2]) / (2 * h) for d in np.eye(6)])
    assert np.allclose(num, 2 * g, rtol=1e-2, atol=1e-8)
    assert np.allclose(H, H.T) and np.all(np.linalg.eigvalsh(H) > 0)
    # at the prior itself the gradient vanishes
    assert np.allclose(prior.normal_terms(T_prior)[1], 0.0, atol=1e-12)


def test_bad_prior_is_refused(rng):
    with pytest.raises(DataError, match="information"):
        PosePrior(T_target_source=np.eye(4), information=-np.eye(6))
    with pytest.raises(DataError, match="sigmas"):
        PosePrior.from_sigmas(np.eye(4), np.array([-1.0] * 6), 0.01)
    pts = rng.normal(size=(200, 3))
    p2p = load_config(IcpConfig, {"metric": "point_to_point"})
    with pytest.raises(ConfigError, match="pose prior"):
        icp_3d(pts, pts, None, p2p, prior=PosePrior.from_sigmas(np.eye(4), np.ones(6), 0.01))
