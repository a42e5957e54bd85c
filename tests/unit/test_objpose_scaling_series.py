"""Scaling Series: the annealed particle filter recovers 6-D poses from partial views."""

import numpy as np
import pytest

from posekit.objpose.likelihood import inlier_fractions, log_likelihood
from posekit.objpose.metrics import pose_errors
from posekit.objpose.models import BoxModel, CylinderModel
from posekit.objpose.scaling_series import ScalingSeriesConfig, scaling_series


def _view(model, R, t, rng, noise=0.001):
    """The camera-facing half of a densely sampled model at pose (R, t), with range noise."""
    p, n = model.sample_surface(4000, rng)
    pc, nc = p @ R.T + t, n @ R.T
    vis = (nc * pc).sum(1) < 0
    return pc[vis] + rng.normal(0, noise, (vis.sum(), 3))


def _random_rotation(rng):
    from posekit.geometry.so3 import so3_exp

    return so3_exp(rng.normal(size=3) / np.sqrt(3) * rng.uniform(0, np.pi))


@pytest.mark.parametrize("model", [BoxModel((0.19, 0.26, 0.075)), CylinderModel(0.04, 0.1)])
def test_recovers_pose_from_any_orientation(model, rng):
    for _ in range(3):
        R, t = _random_rotation(rng), np.array([0.05, -0.03, 0.8])
        z = _view(model, R, t, rng)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        res = scaling_series(model, z, z.mean(0), rng=rng)
        e = pose_errors(model, res.T_camera_model, T)
        # before ICP: within a few mm and a few degrees of the truth (symmetries allowed)
        assert e["position_m"] < 0.012, e
        assert e["rotation_deg"] < 6.0, e
        assert res.inlier_fraction > 0.85
    assert res.rounds == int(np.ceil(6 * np.log2(1 / ScalingSeriesConfig().delta_final)))


def test_reproducible_with_seed():
    model = BoxModel((0.1, 0.2, 0.05))
    z = _view(model, np.eye(3), np.array([0, 0, 0.7]), np.random.default_rng(3))
    a = scaling_series(model, z, z.mean(0), rng=np.random.default_rng(7))
    b = scaling_series(model, z, z.mean(0), rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.T_camera_model, b.T_camera_model)


def test_visibility_rejects_box_behind_its_face(rng):
    # points on the +z face of a box seen from the camera at the origin looking along +z would
    # be the -z (camera-facing) face; with the box body in front of them they lie on its far face
    box = BoxModel((0.2, 0.2, 0.1))
    face = np.c_[rng.uniform(-0.1, 0.1, (300, 2)), np.zeros(300)] + [0, 0, 1.0]
    R = np.eye(3)[None].repeat(2, 0)
    t = np.array([[0, 0, 1.05], [0, 0, 0.95]])      # behind the points (correct), in front (wrong)
    r = inlier_fractions(box, face, R, t, 0.005)
    np.testing.assert_allclose(r, [1.0, 0.0])
    np.testing.assert_allclose(inlier_fractions(box, face, R, t, 0.005, visibility=False), [1.0, 1.0])


def test_log_likelihood_peaks_at_mu():
    r = np.array([0.5, 0.9, 1.0])
    ll = log_likelihood(r, 1.0, 0.1)
    assert np.all(np.diff(ll) > 0) and ll[-1] == 0.0
    assert ll[0] == pytest.approx(-0.25 / 0.02)
