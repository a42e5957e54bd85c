"""The rover's simulated wheel/gyro odometry with slip, and the odometry prior of the 3D LiDAR odometry."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ConfigError, DataError
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.se3 import se3_exp, se3_inverse, se3_log
from posekit.odometry.lidar3d_prior import odometry_prior, prior_step
from posekit.sim.rover_lidar import RoverLidarConfig, rover_pose, rover_terrain
from posekit.sim.rover_odometry import RoverOdometryConfig, simulate_rover_odometry
from posekit.types.trajectory import Trajectory

_QUIET = RoverOdometryConfig(wheel_scale_bias=0.0, wheel_slip_noise=0.0, turn_slip=0.0, gyro_bias=0.0,
                             gyro_noise=0.0, tilt_noise=0.0)


@pytest.fixture(scope="module")
def truth():
    """20 s (40 m) of the simulated rover's true sensor poses at 100 Hz."""
    cfg = RoverLidarConfig()
    t = np.arange(2001) / 100.0
    return t, rover_pose(t, rover_terrain(cfg, 0), cfg), cfg


def test_noise_free_odometry_follows_the_truth(truth):
    t, T, cfg = truth
    odo = simulate_rover_odometry(t, T, cfg.sensor_height, _QUIET, np.random.default_rng(0))
    # exact distances, yaw rates and tilt; the one model error left is that the chassis is taken to
    # move along its forward axis (on side slopes it also moves sideways): 9 cm after 40 m
    err = np.linalg.norm(odo.T_odom_sensor[:, :3, 3] - T[:, :3, 3], axis=1)
    assert err[-1] < 0.004 * 40.0 and err[100] < 0.005
    np.testing.assert_allclose(odo.T_odom_sensor[:, :3, :3], T[:, :3, :3], atol=1e-6)
    assert odo.wheel_distance.sum() == pytest.approx(40.0, rel=0.02)  # 2 m/s for 20 s


def test_slip_and_gyro_bias_are_what_was_asked(truth):
    t, T, cfg = truth
    truth_dist = simulate_rover_odometry(t, T, cfg.sensor_height, _QUIET, np.random.default_rng(0)).wheel_distance
    slip = RoverOdometryConfig(wheel_scale_bias=0.03, wheel_slip_noise=0.0, turn_slip=0.0, gyro_bias=np.radians(0.5),
                               gyro_noise=0.0, tilt_noise=0.0)
    odo = simulate_rover_odometry(t, T, cfg.sensor_height, slip, np.random.default_rng(1))
    np.testing.assert_allclose(odo.wheel_distance, 1.03 * truth_dist, rtol=1e-12)  # wheels over-count 3 %
    _, _, yaw = euler_zyx_from_matrix(T[:, :3, :3])
    _, _, yaw_m = euler_zyx_from_matrix(odo.T_odom_sensor[:, :3, :3])
    err = np.unwrap(yaw_m - yaw)
    slope, offset = np.polyfit(t, err, 1)
    assert np.max(np.abs(err - (slope * t + offset))) < 1e-9  # a constant bias: heading error linear in time
    assert slope == pytest.approx(np.mean(odo.yaw_rate - np.diff(np.unwrap(yaw)) / np.diff(t)), rel=1e-9)
    noisy = simulate_rover_odometry(t, T, cfg.sensor_height, RoverOdometryConfig(), np.random.default_rng(2))
    end = np.linalg.norm(noisy.T_odom_sensor[-1, :3, 3] - T[-1, :3, 3])
    assert 0.2 < end < 4.0  # the default slip: dead reckoning metres off after 40 m, not cm, not tens of m
    with pytest.raises(ConfigError):
        RoverOdometryConfig(rate=0.0)


def test_prior_of_a_constant_twist():
    xi = np.array([2.0, 0.1, 0.05, 0.02, -0.03, 0.3])  # m/s, rad/s
    t = np.arange(0, 301) / 100.0
    traj = Trajectory(t, se3_exp(t[:, None] * xi[None, :]))
    scans = np.array([0.02, 0.55, 1.05, 2.999, 3.5])  # the last lies outside the odometry's span
    prior = odometry_prior(traj, scans, sweep=0.1)
    inc = prior.increments
    assert inc[0] is None and inc[4] is None and prior.covered == 3
    np.testing.assert_allclose(se3_log(inc[1]), 0.53 * xi, atol=2e-4)  # interpolation between 10 ms samples
    np.testing.assert_allclose(se3_log(inc[3]), (2.999 - 1.05) * xi, atol=2e-4)
    np.testing.assert_allclose(prior.twists[2], xi, atol=2e-3)
    np.testing.assert_allclose(prior.twists[0], xi, atol=2e-3)  # the sweep clipped to the span's start
    assert prior.twists[4] is None
    assert prior_step(traj, 1.0, 1.0, 0.1)[0] is None  # not after the previous scan: no increment
    with pytest.raises(DataError, match="at least 2 poses"):
        odometry_prior(Trajectory(t[:1], se3_exp(xi[None, :])), scans, 0.1)
    np.testing.assert_allclose(inc[2], se3_inverse(traj.interpolate([0.55]).poses[0])
                               @ traj.interpolate([1.05]).poses[0], atol=1e-12)


def test_step_deskews_with_the_given_twist_from_the_first_scan():
    from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
    from posekit.odometry.lidar3d_local_map import Lidar3dOdometry, deskew_points

    rng = np.random.default_rng(3)
    pts = rng.uniform(-20, 20, size=(500, 3))
    pts = pts[np.linalg.norm(pts, axis=1) > 2.0]
    times = rng.uniform(-0.05, 0.05, len(pts))
    xi = np.array([2.0, 0.0, 0.1, 0.0, 0.05, 0.4])
    plain = Lidar3dOdometry(Lidar3dOdometryConfig(max_range=40.0)).step(0, 0.0, pts, times)
    np.testing.assert_allclose(plain.points, pts)  # no motion known yet: the first scan stays as it is
    given = Lidar3dOdometry(Lidar3dOdometryConfig(max_range=40.0)).step(0, 0.0, pts, times, twist=xi)
    np.testing.assert_allclose(given.points, deskew_points(pts, times, xi), atol=1e-12)
    assert np.max(np.linalg.norm(given.points - pts, axis=1)) > 0.1  # 2 m/s and 0.4 rad/s over 50 ms
    with pytest.raises(DataError, match="6 finite numbers"):
        Lidar3dOdometry().step(0, 0.0, pts, times, twist=np.array([np.nan, 0, 0, 0, 0, 0]))


@pytest.mark.slow
def test_prior_term_holds_the_heading_while_the_map_is_young():
    """Seed 0's first 20 scans (the heading error the whole run keeps): the increment as the
    initial guess alone lets the young map's registration turn the heading 0.2-0.7° off (0.46° at
    scan 10); as a Gaussian term in the registration (the default ``prior_*`` settings) it stays
    within 0.061°."""
    from dataclasses import replace

    from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
    from posekit.odometry.lidar3d_local_map import Lidar3dOdometry
    from posekit.sim.rover_lidar import simulate_rover_run

    cfg = RoverLidarConfig(scans=20)
    run = simulate_rover_run(cfg, seed=0)
    assert run.odometry is not None
    prior = odometry_prior(Trajectory(run.odometry.times, run.odometry.T_odom_sensor), run.times, cfg.lidar.period)
    gt = np.einsum("ij,njk->nik", se3_inverse(run.T_world_sensor[0]), run.T_world_sensor)
    with_term = Lidar3dOdometryConfig(max_range=cfg.lidar.max_range)
    assert with_term.prior_yaw_sigma > 0 and with_term.prior_young_scans > 0
    yaw_errors = []
    for oc in (with_term, replace(with_term, prior_translation_sigma=0.0, prior_tilt_sigma=0.0, prior_yaw_sigma=0.0)):
        odo = Lidar3dOdometry(oc)
        for k, t in enumerate(run.times):
            odo.step(k, float(t), run.scans[k], run.point_times[k], increment=prior.increments[k],
                     twist=prior.twists[k])
        P = np.stack(odo.poses)
        yaw_errors.append(np.degrees(np.abs(np.unwrap(np.arctan2(P[:, 1, 0], P[:, 0, 0]))
                                            - np.unwrap(np.arctan2(gt[:, 1, 0], gt[:, 0, 0])))))
    assert yaw_errors[0].max() < 0.08, yaw_errors[0]
    assert yaw_errors[1][10] > 0.3, yaw_errors[1]
