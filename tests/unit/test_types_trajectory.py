"""Trajectory, IMU and camera types: construction, validation, interpolation, association."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from posekit.errors import DataError
from posekit.types.camera import CameraIntrinsics, StereoCalibration
from posekit.types.imu import ImuSample, ImuSeries, covariance_from_rep145
from posekit.types.trajectory import Trajectory, associate


def _random_se3(rng, n: int) -> Trajectory:
    quat_xyzw = Rotation.random(n, random_state=rng).as_quat()  # scipy is xyzw
    return Trajectory.from_positions_quat_xyzw(np.arange(n) * 0.1 + 5.0, rng.normal(size=(n, 3)), quat_xyzw)


# ------------------------------------------------------------------------- construction


def test_quaternion_orders_agree_and_match_scipy(rng):
    q_xyzw = Rotation.random(20, random_state=rng).as_quat()
    p = rng.normal(size=(20, 3))
    a = Trajectory.from_positions_quat_xyzw(np.arange(20.0), p, q_xyzw)
    b = Trajectory.from_positions_quat_wxyz(np.arange(20.0), p, q_xyzw[:, [3, 0, 1, 2]])
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-15)
    np.testing.assert_allclose(a.rotations, Rotation.from_quat(q_xyzw).as_matrix(), atol=1e-14)
    np.testing.assert_array_equal(a.positions, p)
    # accessors return canonical (w >= 0) quaternions in the named order
    q_canon = q_xyzw * np.sign(q_xyzw[:, 3:4])
    np.testing.assert_allclose(a.quat_xyzw(), q_canon, atol=1e-14)
    np.testing.assert_allclose(a.quat_wxyz(), q_canon[:, [3, 0, 1, 2]], atol=1e-14)


def test_se2_from_xytheta_and_lift():
    xyt = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi / 2], [1.0, 2.0, -3.0]])
    traj = Trajectory.from_xytheta([0.0, 1.0, 2.0], xyt)
    assert traj.is_se2 and traj.dim == 2 and len(traj) == 3
    np.testing.assert_allclose(traj.xytheta(), xyt, atol=1e-15)
    assert traj.path_length() == pytest.approx(3.0)
    lifted = traj.as_se3()
    assert lifted.poses.shape == (3, 4, 4)
    np.testing.assert_allclose(lifted.positions, np.column_stack([xyt[:, :2], np.zeros(3)]))
    np.testing.assert_allclose(Rotation.from_matrix(lifted.rotations).as_rotvec()[:, 2], xyt[:, 2], atol=1e-14)
    np.testing.assert_allclose(lifted.quat_wxyz()[1], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)
    with pytest.raises(DataError, match="SE\\(2\\)"):
        lifted.xytheta()


def test_arrays_are_copied_and_read_only(rng):
    poses = _random_se3(rng, 3).poses.copy()
    t = np.array([0.0, 1.0, 2.0])
    traj = Trajectory(t, poses)
    t[0] = 99.0
    poses[0, 0, 3] = 99.0
    assert traj.timestamps[0] == 0.0 and traj.poses[0, 0, 3] != 99.0
    with pytest.raises(ValueError):
        traj.poses[0, 0, 0] = 1.0


def test_validation_names_the_index(rng):
    good = _random_se3(rng, 5)
    poses = good.poses.copy()
    poses[3, 1, 3] = np.nan
    with pytest.raises(DataError, match="pose 3 .*NaN"):
        Trajectory(good.timestamps, poses)
    poses = good.poses.copy()
    poses[2, :3, :3] *= 1.01  # scaled rotation
    with pytest.raises(DataError, match="pose 2 .*not a rotation"):
        Trajectory(good.timestamps, poses)
    poses = good.poses.copy()
    poses[1, :3, 0] *= -1  # reflection: orthonormal but det = -1
    with pytest.raises(DataError, match="pose 1 .*det = -1"):
        Trajectory(good.timestamps, poses)
    t = good.timestamps.copy()
    t[4] = t[3]
    with pytest.raises(DataError, match="timestamp 4"):
        Trajectory(t, good.poses)
    with pytest.raises(DataError, match="shape"):
        Trajectory(good.timestamps[:4], good.poses)
    poses = good.poses.copy()
    poses[0, 3, 0] = 0.5
    with pytest.raises(DataError, match="pose 0 has bottom row"):
        Trajectory(good.timestamps, poses)
    with pytest.raises(DataError, match="zero quaternion"):
        Trajectory.from_positions_quat_xyzw([0.0], [[0, 0, 0]], [[0, 0, 0, 0]])


def test_slicing_transform_and_distances(rng):
    traj = _random_se3(rng, 10)
    sub = traj[2:5]
    assert len(sub) == 3 and sub.timestamps[0] == traj.timestamps[2]
    assert len(traj[-1]) == 1 and traj[-1].timestamps[0] == traj.timestamps[-1]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 0.7).as_matrix()
    T[:3, 3] = [1, 2, 3]
    moved = traj.transformed(T)
    np.testing.assert_allclose(moved.positions, traj.positions @ T[:3, :3].T + T[:3, 3], atol=1e-14)
    assert moved.path_length() == pytest.approx(traj.path_length(), rel=1e-13)
    assert traj.distances()[-1] == pytest.approx(traj.path_length())


# ------------------------------------------------------------------------ interpolation


def test_interpolation_matches_scipy_slerp(rng):
    traj = _random_se3(rng, 6)
    times = np.linspace(traj.timestamps[0], traj.timestamps[-1], 23)
    out = traj.interpolate(times)
    ref_rot = Slerp(traj.timestamps, Rotation.from_matrix(traj.rotations))(times).as_matrix()
    np.testing.assert_allclose(out.rotations, ref_rot, atol=1e-12)
    for c in range(3):
        np.testing.assert_allclose(out.positions[:, c], np.interp(times, traj.timestamps, traj.positions[:, c]),
                                   atol=1e-14)
    # sample times give the samples exactly
    np.testing.assert_array_equal(traj.interpolate(traj.timestamps).poses, traj.poses)
    with pytest.raises(DataError, match="outside the trajectory's span"):
        traj.interpolate([traj.timestamps[-1] + 0.01])


def test_se2_interpolation_takes_the_short_arc():
    traj = Trajectory.from_xytheta([0.0, 1.0], [[0, 0, 3.0], [2, 0, -3.0]])
    mid = traj.interpolate([0.5]).xytheta()[0]
    assert mid[0] == pytest.approx(1.0)
    assert abs(abs(mid[2]) - np.pi) < 1e-12  # half way between 3.0 and -3.0 across +-pi


# -------------------------------------------------------------------------- association


def test_associate_pairs_within_max_difference():
    a = [0.0, 1.0, 2.0, 3.0, 4.0]
    b = [0.004, 1.5, 2.009, 2.011, 3.02, 4.0]
    ia, ib = associate(a, b, max_difference=0.01)
    np.testing.assert_array_equal(ia, [0, 2, 4])
    np.testing.assert_array_equal(ib, [0, 2, 5])
    ia, ib = associate(a, b, max_difference=0.01, offset=-0.02)  # b becomes 2.011 -> 1.991, 3.02 -> 3.0
    np.testing.assert_array_equal(ia, [2, 3])
    np.testing.assert_array_equal(ib, [3, 4])
    with pytest.raises(DataError, match="found no matching timestamps"):
        associate(a, np.array(b) + 100.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 100), min_size=1, max_size=30, unique=True),
       st.lists(st.floats(0, 100), min_size=1, max_size=30, unique=True),
       st.floats(0.0, 2.0))
def test_associate_properties(a, b, max_diff):
    a, b = np.sort(a), np.sort(b)
    try:
        ia, ib = associate(a, b, max_difference=max_diff)
    except DataError:
        assert np.min(np.abs(a[:, None] - b[None, :])) > max_diff
        return
    assert len(ia) == len(ib) >= 1
    assert np.all(np.diff(ia) > 0) and np.all(np.diff(ib) > 0)  # each used once, time order
    assert np.all(np.abs(a[ia] - b[ib]) <= max_diff)


def test_trajectory_associate_returns_matched_trajectories(rng):
    traj = _random_se3(rng, 10)
    other = traj.with_timestamps(traj.timestamps + 0.003)[::2]
    m1, m2 = traj.associate(other, max_difference=0.005)
    assert len(m1) == len(m2) == 5
    np.testing.assert_array_equal(m1.poses, m2.poses)


# ----------------------------------------------------------------------------------- IMU


def test_imu_series_from_samples_and_rep145():
    cov, provided = covariance_from_rep145([-1, 0, 0, 0, 0, 0, 0, 0, 0])
    assert not provided and np.all(np.isnan(cov))
    cov, provided = covariance_from_rep145(np.zeros(9))
    assert provided and np.all(np.isnan(cov))
    cov, provided = covariance_from_rep145(np.arange(1, 10))
    assert provided and cov[1, 0] == 4.0  # row-major
    samples = [ImuSample(0.0, np.array([0.1, 0, 0]), np.array([0, 0, 9.81])),
               ImuSample(0.01, np.array([0.2, 0, 0]), np.array([0, 0, 9.80]),
                         orientation_quat_xyzw=np.array([0, 0, 0, 1.0]))]
    imu = ImuSeries.from_samples(samples)
    assert len(imu) == 2 and imu.rate_hz == pytest.approx(100.0)
    assert np.all(np.isnan(imu.orientation_quat_xyzw[0]))
    np.testing.assert_array_equal(imu.orientation_quat_wxyz()[1], [1, 0, 0, 0])
    assert imu[0].orientation_quat_xyzw is None and imu[1].angular_velocity[0] == 0.2
    with pytest.raises(DataError, match="sample 1"):
        ImuSeries([0.0, 0.0], np.zeros((2, 3)), np.zeros((2, 3)))
    # a row is finite or all NaN ("not provided"); partial NaN or Inf is rejected
    ImuSeries([0.0, 1.0], [[0, 0, 0], [np.nan] * 3], np.zeros((2, 3)))
    with pytest.raises(DataError, match="sample 1 .*non-finite angular_velocity"):
        ImuSeries([0.0, 1.0], [[0, 0, 0], [np.nan, 0, 0]], np.zeros((2, 3)))
    with pytest.raises(DataError, match="sample 0 .*non-finite linear_acceleration"):
        ImuSeries([0.0, 1.0], np.zeros((2, 3)), [[np.inf, 0, 0], [0, 0, 0]])
    with pytest.raises(DataError, match="unit quaternion"):
        ImuSeries([0.0], np.zeros((1, 3)), np.zeros((1, 3)), orientation_quat_xyzw=[[0, 0, 0, 2.0]])


# -------------------------------------------------------------------------------- camera


def _brown_conrady(xy: np.ndarray, k1, k2, p1, p2, k3) -> np.ndarray:
    """OpenCV's distortion model written out (independent of cv2) for the test."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([xd, yd])


def test_camera_projection_with_and_without_distortion(rng):
    # the left camera of ../shared/data/images/opencv_stereo/left_intrinsics.yml
    cam = CameraIntrinsics(fx=535.9157, fy=535.9157, cx=342.2832, cy=235.5708, width=640, height=480,
                           k1=-0.26637, k2=-0.038589, p1=0.0017832, p2=-0.00028122, k3=0.23839)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.4, 0.4, 50), rng.uniform(1, 3, 50)])
    xy = pts[:, :2] / pts[:, 2:]
    ideal = cam.project(pts, distort=False)
    np.testing.assert_allclose(ideal, xy * [cam.fx, cam.fy] + [cam.cx, cam.cy], atol=1e-12)
    distorted = cam.project(pts)
    np.testing.assert_allclose(distorted, _brown_conrady(xy, cam.k1, cam.k2, cam.p1, cam.p2, cam.k3)
                               * [cam.fx, cam.fy] + [cam.cx, cam.cy], atol=1e-9)
    assert np.max(np.abs(distorted - ideal)) > 5.0  # the distortion matters here
    back = cam.unproject(distorted, depth=pts[:, 2])
    np.testing.assert_allclose(back, pts, atol=1e-8)
    np.testing.assert_allclose(cam.unproject(ideal, undistort=False), np.column_stack([xy, np.ones(50)]),
                               atol=1e-14)
    assert np.all(np.isnan(cam.project([[0.0, 0.0, -1.0]])))
    np.testing.assert_array_equal(cam.K, [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    half = cam.scaled(0.5)
    np.testing.assert_allclose(half.project(pts, distort=False), (ideal + 0.5) * 0.5 - 0.5, atol=1e-12)


def test_camera_validation_and_stereo():
    with pytest.raises(DataError, match="focal"):
        CameraIntrinsics(fx=-1, fy=1, cx=0, cy=0)
    with pytest.raises(DataError, match="higher-order"):
        CameraIntrinsics.from_matrix(np.eye(3), distortion=[0, 0, 0, 0, 0, 0.1, 0, 0])
    cam = CameraIntrinsics.from_matrix([[500, 0, 320], [0, 501, 240], [0, 0, 1]], distortion=[0.1, 0.01, 0, 0])
    assert (cam.fx, cam.fy, cam.k1, cam.k3) == (500.0, 501.0, 0.1, 0.0)
    T = np.eye(4)
    T[0, 3] = -0.12
    stereo = StereoCalibration(cam, cam, T)
    assert stereo.baseline == pytest.approx(0.12)
    with pytest.raises(DataError, match="unknown"):
        _ = StereoCalibration(cam, cam).baseline
