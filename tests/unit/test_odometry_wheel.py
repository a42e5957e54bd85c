"""Wheel odometry (differential drive ticks, CARMEN poses) and gyro correction."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ConfigError, DataError
from posekit.odometry.gyro import gyro_corrected_increments, integrate_yaw_rate
from posekit.odometry.motion_model import increments_from_poses, integrate_increments
from posekit.odometry.wheel import (
    MINES_ROBOT,
    DifferentialDrive,
    integrate_wheel_ticks,
    laser_poses_from_robot,
    odometry_at_times,
    wheel_increments,
)

TICKS_PER_METRE = 2000 / (2 * np.pi * 0.077)  # Mines robot (SOURCES.md)


def test_straight_line_one_wheel_turn():
    poses = integrate_wheel_ticks([0, 1000, 2000], [0, 1000, 2000])
    np.testing.assert_allclose(poses[-1], [2 * np.pi * 0.077, 0, 0], atol=1e-12)


def test_turn_in_place_full_circle():
    # a full robot turn in place: each wheel travels 2π · 0.165 m (the half-axle circle)
    n = 2 * np.pi * 0.165 * TICKS_PER_METRE
    poses = integrate_wheel_ticks(np.linspace(0, -n, 50), np.linspace(0, n, 50))
    np.testing.assert_allclose(poses[:, :2], 0, atol=1e-12)
    assert np.unwrap(poses[:, 2])[-1] == pytest.approx(2 * np.pi, abs=1e-9)


def test_circle_is_exact_whatever_the_step():
    """Constant curvature: a quarter circle of radius 1 m ends at (1, 1, π/2) for 2 or 200 steps."""
    R, b = 1.0, 0.165
    left_len, right_len = (R - b) * np.pi / 2, (R + b) * np.pi / 2
    for steps in (2, 200):
        left = np.linspace(0, left_len * TICKS_PER_METRE, steps + 1)
        right = np.linspace(0, right_len * TICKS_PER_METRE, steps + 1)
        np.testing.assert_allclose(integrate_wheel_ticks(left, right)[-1], [1.0, 1.0, np.pi / 2], atol=1e-9)


def test_counter_wrap_and_laser_offset():
    robot = DifferentialDrive(counter_modulus=65536)
    left = np.array([65000, 65500, 464]) % 65536  # wraps between the 2nd and 3rd reading
    inc = wheel_increments(left, left, robot)
    np.testing.assert_allclose(inc[:, 0], np.array([500.0, 500.0]) * robot.metres_per_tick, atol=1e-12)
    laser = laser_poses_from_robot(np.array([[1.0, 2.0, np.pi / 2]]), MINES_ROBOT)
    np.testing.assert_allclose(laser, [[1.0, 2.145, np.pi / 2]], atol=1e-12)


def test_mines_log_ticks_real_data(shared_data):
    """exp1.dat: integrate the real encoder counts; the path is smooth and plausibly sized."""
    path = shared_data("laser/mines_hokuyo/exp1.dat")
    data = np.loadtxt(path, usecols=(0, 2, 3), max_rows=400)
    poses = integrate_wheel_ticks(data[:, 1], data[:, 2])
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    dt = np.diff(data[:, 0]) * 1e-6
    assert np.all(steps / dt < 2.0)  # under 2 m/s between scans
    assert 1.0 < steps.sum() < 200.0


def test_odometry_at_times_interpolates_heading_across_pi():
    times = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [1.0, 2.0, -np.pi + 0.1]])
    mid = odometry_at_times([0.5, -1.0, 2.0], times, poses)
    np.testing.assert_allclose(mid[0, :2], [0.5, 1.0])
    assert abs(abs(mid[0, 2]) - np.pi) < 1e-12
    np.testing.assert_allclose(mid[1], poses[0])
    np.testing.assert_allclose(mid[2], poses[1])


def test_gyro_integration_exact_for_linear_rate():
    gt = np.linspace(0, 10, 101)
    rate = 0.1 + 0.02 * gt  # ∫ = 0.1 t + 0.01 t²
    steps = np.array([0.05, 2.33, 7.9])
    rot = integrate_yaw_rate(steps, gt, rate)
    f = lambda t: 0.1 * t + 0.01 * t**2
    np.testing.assert_allclose(rot, np.diff(f(steps)), atol=1e-12)
    with pytest.raises(DataError, match="span"):
        integrate_yaw_rate([0.0, 11.0], gt, rate)


def test_gyro_correction_removes_rotational_slip(rng):
    """Simulated skid-steer drive: wheels get the distance right but over-rotate by 15 %;
    replacing the rotation by gyro rates recovers the path."""
    n = 400
    t = np.linspace(0, 40, n + 1)
    true_inc = np.column_stack([np.full(n, 0.05), np.zeros(n), 0.03 * np.sin(t[:-1] / 3)])
    truth, _ = integrate_increments(true_inc)
    odo_inc = true_inc.copy()
    odo_inc[:, 2] *= 1.15
    odo, _ = integrate_increments(odo_inc)
    gyro_t = np.linspace(0, 40, 4001)
    yaw_rate = np.interp(gyro_t, t[:-1] + np.diff(t) / 2, true_inc[:, 2] / np.diff(t)) + rng.normal(0, 1e-4, 4001)
    corrected, _ = integrate_increments(gyro_corrected_increments(odo_inc, integrate_yaw_rate(t, gyro_t, yaw_rate)))
    err_odo = np.hypot(*(odo[-1, :2] - truth[-1, :2]))
    err_gyro = np.hypot(*(corrected[-1, :2] - truth[-1, :2]))
    assert err_odo > 1.0
    assert err_gyro < 0.1 * err_odo
    # translation lengths are the odometry's
    np.testing.assert_allclose(np.hypot(*np.diff(corrected[:, :2], axis=0).T), 0.05, atol=1e-12)


def test_carmen_poses_round_trip_through_increments(rng):
    poses = np.cumsum(rng.normal(size=(50, 3)) * [0.1, 0.1, 0.05], axis=0)
    rebuilt, _ = integrate_increments(increments_from_poses(poses), poses[0])
    np.testing.assert_allclose(rebuilt[:, :2], poses[:, :2], atol=1e-12)


def test_bad_wheel_input():
    with pytest.raises(DataError, match="differ in length"):
        wheel_increments([0, 1, 2], [0, 1])
    with pytest.raises(DataError, match="at least 2"):
        wheel_increments([0], [0])
    with pytest.raises(DataError, match="NaN"):
        wheel_increments([0, np.nan], [0, 1])
    with pytest.raises(ConfigError, match="half_axle"):
        DifferentialDrive(half_axle=0.0)
    with pytest.raises(DataError, match="gyro rotations"):
        gyro_corrected_increments(np.zeros((3, 3)), np.zeros(2))


@pytest.mark.parametrize("name", ["exp1", "test_lab"])  # the two Mines layouts
def test_mines_wheel_model_agrees_with_laser_odometry(shared_data, name):
    """The robot model of SOURCES.md (r = 77 mm, b = 165 mm, 2000 ticks) gives the same driven
    distance and turned angle as scan matching over 120 real scans (a wrong wheel radius or
    axle would show here as a scale error)."""
    import logging

    from posekit.io.mines import read_mines
    from posekit.odometry import OdometryConfig, odometry_inputs, run_odometry

    logging.getLogger("posekit.io.mines").setLevel(logging.ERROR)  # test_lab ends in a cut line
    inputs = odometry_inputs(read_mines(shared_data(f"laser/mines_hokuyo/{name}.dat"))).subset(0, 120)
    assert inputs.odometry_source == "wheel ticks"
    result = run_odometry(inputs, OdometryConfig())
    assert result.counts()["matched"] >= 115

    def length(p):
        return np.hypot(*np.diff(p[:, :2], axis=0).T).sum()

    def turned(p):
        return np.abs(np.diff(np.unwrap(p[:, 2]))).sum()

    assert length(inputs.odometry_xytheta) > 3.0
    assert length(result.poses_xytheta) / length(inputs.odometry_xytheta) == pytest.approx(1.0, abs=0.06)
    assert turned(result.poses_xytheta) / turned(inputs.odometry_xytheta) == pytest.approx(1.0, abs=0.15)
