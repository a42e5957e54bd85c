"""The design's linear obstacle model and the simulated 5 m straight-path experiment."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from posekit.errors import DataError
from posekit.vision.distance_experiment import straight_path_experiment
from posekit.vision.obstacle_linear import design_system, solve_design_model
from posekit.vision.sim_camera import SimCamera, T_world_camera_from_position_yaw

K = np.array([[535.9, 0.0, 320.0], [0.0, 535.9, 240.0], [0.0, 0.0, 1.0]])
CAM = SimCamera(K)


def _views(rng, yaw, turn):
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    X = rng.uniform([3, -1, 0], [5, 1, 1.2], (40, 3)) @ R.T
    c1 = np.array([0.0, 0.0, 0.5])
    c2 = c1 + 0.5 * np.array([np.cos(yaw), np.sin(yaw), 0.0]) + [0.0, 0.0, 0.05]
    T1, T2 = T_world_camera_from_position_yaw(c1, yaw), T_world_camera_from_position_yaw(c2, yaw + turn)
    return X, c1, c2, CAM.project(X, T1)[0], CAM.project(X, T2)[0]


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_design_model_recovers_points_when_the_yaw_changes(rng, yaw):
    X, c1, c2, u1, u2 = _views(rng, yaw, 0.08)
    res = solve_design_model(u1, u2, K, c1, c2, yaw, yaw + 0.08)
    assert res.valid.all()
    np.testing.assert_allclose(res.points_world, X, atol=1e-8)
    np.testing.assert_allclose(res.distance, np.linalg.norm(X - c2, axis=1), atol=1e-8)
    # pixel size cancels (design: d = 1.4 um)
    res_m = solve_design_model(u1, u2, K, c1, c2, yaw, yaw + 0.08, pixel_size=1.4e-6)
    np.testing.assert_allclose(res_m.points_world, X, atol=1e-8)


def test_design_system_rows_are_equations_3_9_3_10_3_13(rng):
    X, c1, c2, u1, u2 = _views(rng, 0.3, 0.05)
    A, B = design_system(u1, u2, K, c1, c2, 0.3, 0.35)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", A, X), B, rtol=1e-9, atol=1e-6)
    assert np.all(A[:, 2, 2] == 0.0)  # c9 = 0


def test_straight_ahead_motion_makes_the_design_system_singular(rng):
    # Same yaw, motion along the optical axis: rows 3.9 and 3.10 are proportional.
    X = rng.uniform([3, -1, 0], [5, 1, 1.2], (20, 3))
    c1, c2 = np.array([0.0, 0, 0.5]), np.array([0.5, 0, 0.5])
    T1, T2 = T_world_camera_from_position_yaw(c1), T_world_camera_from_position_yaw(c2)
    u1, u2 = CAM.project(X, T1)[0], CAM.project(X, T2)[0]
    design = solve_design_model(u1, u2, K, c1, c2)
    assert not design.valid.any() and set(design.reason) == {"singular system"}
    full = solve_design_model(u1, u2, K, c1, c2, method="full")
    assert full.valid.all()
    np.testing.assert_allclose(full.points_world, X, atol=1e-8)
    # a keypoint at the camera's height has no vertical equation in either form
    level = solve_design_model(np.array([[400.0, 240.0]]), np.array([[410.0, 240.0]]), K, c1, c2, method="full")
    assert list(level.reason) == ["singular system"]


def test_design_model_bad_input(rng):
    _, c1, c2, u1, u2 = _views(rng, 0.0, 0.1)
    with pytest.raises(DataError, match="zero baseline"):
        solve_design_model(u1, u2, K, c1, c1)
    with pytest.raises(DataError, match="same shape"):
        solve_design_model(u1, u2[:-1], K, c1, c2)
    with pytest.raises(DataError, match="unknown method"):
        solve_design_model(u1, u2, K, c1, c2, method="gmres")


def test_simulated_experiment_error_under_3m_and_trends():
    # Design §4.4.1: images every 0.5 m towards a box 5 m ahead; mean error 1-12 % below 2.5 m.
    # Here (SIFT, optimal triangulation, 0.5 deg parallax gate): measured 0.4-2.4 % below 3 m.
    half = straight_path_experiment(0.5, min_obstacle_distance=0.4, max_obstacle_distance=3.1)
    by_d = {round(r.obstacle_distance, 2): r for r in half}
    assert set(by_d) == {0.5, 1.0, 1.5, 2.0, 2.5, 3.0}
    under3 = [r for r in half if r.obstacle_distance < 3.0]
    assert all(r.n_box >= 50 for r in under3)
    assert np.mean([r.mean_error for r in under3]) <= 0.03
    assert all(r.mean_error <= 0.03 for r in under3)
    # error grows with distance
    assert by_d[0.5].mean_error < by_d[1.5].mean_error < by_d[2.5].mean_error
    # the 0.25 m step is worse than 0.5 m at the same distances (design Fig. 4.13)
    quarter = straight_path_experiment(0.25, min_obstacle_distance=1.9, max_obstacle_distance=2.6)
    q = {round(r.obstacle_distance, 2): r for r in quarter}
    for d in (2.0, 2.5):
        assert q[d].mean_error > by_d[d].mean_error
    # the design's linear model (4-equation form) is less accurate than optimal triangulation
    assert np.mean([r.linear_mean_error for r in under3]) > np.mean([r.mean_error for r in under3])
    # error falls with the keypoints' pixel displacement (design: displacement near the image
    # centre is small and its error large)
    disp = np.concatenate([r.displacement_px for r in under3])
    err = np.concatenate([r.relative_error for r in under3])
    small, large = disp < np.percentile(disp, 25), disp > np.percentile(disp, 75)
    assert err[small].mean() > 2 * err[large].mean()
