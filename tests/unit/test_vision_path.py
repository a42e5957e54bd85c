"""Ego-dynamic space, the waypoint MILP, Bézier paths and the path that clears the obstacle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posekit.errors import DataError
from posekit.vision.bezier import avoidance_control_points, bezier_curve, bezier_derivative
from posekit.vision.depth_map import clearance_radius, depth_image, waypoint_candidates
from posekit.vision.ego_dynamic import braking_distance, effective_distance, max_safe_speed
from posekit.vision.waypoint_milp import choose_waypoint, minimum_radius


def test_effective_distance_solves_equation_5_3():
    d_obs = np.array([0.1, 1.0, 2.5, 10.0])
    dt, a = 0.4, 3.0
    d_eff = effective_distance(d_obs, dt, a)
    # eq. 5.3 with Δt squared (the design prints Δt; 5.2 and 5.4 need Δt²):
    # d_eff² / (2 Δt² a_b) + d_eff − d_obs = 0
    np.testing.assert_allclose(d_eff**2 / (2 * dt**2 * a) + d_eff - d_obs, 0.0, atol=1e-12)
    # and v = d_eff / Δt flies d_eff then brakes within d_obs (eq. 5.1, 5.2)
    v = max_safe_speed(d_obs, dt, a)
    np.testing.assert_allclose(v * dt + braking_distance(v, a), d_obs, rtol=1e-12)
    assert effective_distance(-0.5, dt, a) == 0.0  # imminent collision
    with pytest.raises(DataError):
        effective_distance(1.0, 0.0, a)


def _brute_force(rho, r, eta, feasible):
    cost = np.where((r >= eta) & feasible, rho / r, np.inf)
    return int(np.argmin(cost)) if np.isfinite(cost).any() else -1


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2**31 - 1), st.floats(0.05, 0.8))
def test_milp_equals_brute_force(m, seed, eta):
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0, 400, m)
    r = rng.uniform(0.01, 1.0, m)
    feasible = rng.random(m) < 0.8
    expected = _brute_force(rho, r, eta, feasible)
    for form in ("bounds", "rows"):
        got = choose_waypoint(rho, r, eta, feasible=feasible, inequalities=form)
        if expected < 0:
            assert not got.valid and "no admissible waypoint" in got.reason
        else:
            assert got.valid and got.cost == pytest.approx(rho[expected] / r[expected])


def test_milp_bad_input_and_eta():
    assert minimum_radius(0.25, 0.04, 0.07) == pytest.approx(0.32)
    with pytest.raises(DataError, match="at least one candidate"):
        choose_waypoint(np.zeros(0), np.zeros(0), 0.3)
    with pytest.raises(DataError, match="positive"):
        choose_waypoint(np.ones(3), np.array([1.0, 0.0, 1.0]), 0.3)
    with pytest.raises(DataError, match="same length"):
        choose_waypoint(np.ones(3), np.ones(2), 0.3)


def test_bezier_endpoints_tangents_and_binomial_form():
    P = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 3.0], [4.0, 0.0]])
    q = bezier_curve(P, 11)
    np.testing.assert_allclose(q[0], P[0])
    np.testing.assert_allclose(q[-1], P[-1])
    t = 0.3  # explicit cubic Bernstein form
    expect = (1 - t) ** 3 * P[0] + 3 * t * (1 - t) ** 2 * P[1] + 3 * t**2 * (1 - t) * P[2] + t**3 * P[3]
    np.testing.assert_allclose(bezier_curve(P, np.array([t]))[0], expect)
    d = bezier_derivative(P, np.array([0.0, 1.0]))
    np.testing.assert_allclose(d, [3 * (P[1] - P[0]), 3 * (P[3] - P[2])])
    cp = avoidance_control_points(np.zeros(3), np.array([2.0, 0, 0]), np.array([4.0, 1.0, 0.5]))
    np.testing.assert_allclose(np.cross(cp[1] - cp[0], [1, 0, 0]), 0.0)  # leaves along the heading
    with pytest.raises(DataError):
        bezier_curve(P[:1])


def test_clearance_radius_and_depth_image():
    P = np.array([[0.0, 0.0, 4.0], [0.2, 0.0, 2.0], [1.5, 0.0, 5.0]])
    r = clearance_radius(P)
    assert r[0] == pytest.approx(0.2)  # point 1 sits 0.2 m beside the ray to point 0
    # segment to point 2 passes point 1 at its perpendicular distance
    u = P[2] / np.linalg.norm(P[2])
    assert r[2] == pytest.approx(np.linalg.norm(P[1] - (P[1] @ u) * u))
    img = depth_image(np.array([[10.0, 10.0], [100.0, 50.0]]), np.array([1.0, 3.0]), (160, 120), max_gap_px=20)
    assert img.shape == (120, 160) and img[10, 10] == 1.0 and img[50, 100] == 3.0 and np.isnan(img[110, 5])
    K = np.array([[500.0, 0, 80], [0, 500.0, 60], [0, 0, 1]])
    with pytest.raises(DataError, match="size_px"):
        waypoint_candidates(np.zeros((3, 2)), P, K, radius="keypoint")


def test_waypoint_in_simulated_scene_clears_the_box_by_eta():
    from posekit.vision.distance_experiment import default_camera
    from posekit.vision.path_selection import PathConfig, plan_path
    from posekit.vision.sim_camera import T_world_camera_from_position_yaw, design_experiment_scene
    from posekit.vision.two_view import two_view_obstacles

    cam = default_camera()
    scene = design_experiment_scene(np.random.default_rng(0))
    T1 = T_world_camera_from_position_yaw([2.5, 0, 0.5])
    T2 = T_world_camera_from_position_yaw([3.0, 0, 0.5])  # box front 2 m ahead
    res = two_view_obstacles(scene.render(cam, T1), scene.render(cam, T2), cam.K, cam.dist, T1, T2)
    v = res.valid
    cfg = PathConfig(delta=0.25, sigma_y=0.05, sigma_z=0.03, dt=0.5, a_brake=2.0, min_effective_distance=1.5)
    plan = plan_path(res.matches.pixels2[v], res.points_world[v], cam.K, T2, cfg)
    assert plan.choice.valid and plan.choice.eta == pytest.approx(0.3)
    assert plan.candidates.radius[plan.choice.index] >= 0.3
    # exact geometry of the box (front at x = 5, 0.5 x 0.6 x 0.6 m on the floor)
    lo, hi = np.array([5.0, -0.3, 0.0]), np.array([5.5, 0.3, 0.6])
    def gap(p):
        return np.linalg.norm(p - np.clip(p, lo, hi), axis=1)
    assert gap(plan.path_world).min() >= 0.3
    s = np.linspace(0, 1, 400)[:, None]
    approach = T2[:3, 3] + s * (plan.waypoint_world - T2[:3, 3]) * (1 - 0.3 / np.linalg.norm(plan.waypoint_world - T2[:3, 3]))
    assert gap(approach).min() >= 0.3 and approach[:, 2].min() >= 0.3  # above the floor too
    np.testing.assert_allclose(plan.path_world[0], T2[:3, 3])
    np.testing.assert_allclose(plan.path_world[-1], plan.goal_world)
    # impossible vehicle: nothing is wide enough
    wide = plan_path(res.matches.pixels2[v], res.points_world[v], cam.K, T2, PathConfig(delta=3.0))
    assert not wide.choice.valid and "no admissible waypoint" in wide.choice.reason
    assert wide.path_world.shape == (0, 3)
