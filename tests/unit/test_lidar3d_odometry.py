"""3D LiDAR local-map odometry: deskewing, cleaning, recovery of known motion, bad input, KITTI drift,
the simulated rover and its ray caster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.errors import ConfigError, DataError
from posekit.eval.kitti_drift import kitti_drift
from posekit.geometry.se3 import se3_exp, se3_inverse, se3_log, transform_points
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.odometry.lidar3d_local_map import Lidar3dOdometry, clean_scan, deskew_points
from posekit.odometry.lidar3d_map import VoxelMapBuilder, map_crispness


def _room(rng: np.random.Generator, n: int = 12000) -> np.ndarray:
    """Points on a 30 x 20 x 6 m room with two boxes and a pillar (world frame)."""
    faces = []
    k = n // 8
    u = rng.uniform(size=(k, 2))
    faces.append(np.column_stack([u[:, 0] * 30 - 15, u[:, 1] * 20 - 10, np.zeros(k)]))  # floor
    faces.append(np.column_stack([u[:, 0] * 30 - 15, np.full(k, 10.0), u[:, 1] * 6]))
    faces.append(np.column_stack([u[:, 0] * 30 - 15, np.full(k, -10.0), u[:, 1] * 6]))
    faces.append(np.column_stack([np.full(k, 15.0), u[:, 0] * 20 - 10, u[:, 1] * 6]))
    faces.append(np.column_stack([np.full(k, -15.0), u[:, 0] * 20 - 10, u[:, 1] * 6]))
    faces.append(np.column_stack([u[:, 0] * 2 + 3, np.full(k, 4.0), u[:, 1] * 1.5]))  # box faces
    faces.append(np.column_stack([np.full(k, -6.0), u[:, 0] * 3 - 5, u[:, 1] * 2.0]))
    a = u[:, 0] * 2 * np.pi
    faces.append(np.column_stack([-2 + 0.5 * np.cos(a), 6 + 0.5 * np.sin(a), u[:, 1] * 6]))  # pillar
    return np.concatenate(faces)


def _scans(rng, poses, noise=0.005):
    world = _room(rng)
    return [transform_points(se3_inverse(T), world + rng.normal(0, noise, world.shape)) for T in poses]


def test_deskew_known_answers():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(200, 3)) * 5
    t = rng.uniform(-0.05, 0.05, 200)
    v = np.array([2.0, -1.0, 0.5, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(deskew_points(p, t, v), p + t[:, None] * v[:3], atol=1e-12)
    w = np.array([0.0, 0.0, 0.0, 0.1, -0.2, 0.7])
    out = deskew_points(p, t, w)
    for i in (0, 57, 199):
        np.testing.assert_allclose(out[i], transform_points(se3_exp(t[i] * w), p[i:i + 1])[0], atol=1e-12)
    np.testing.assert_allclose(deskew_points(p, np.zeros(200), w), p, atol=1e-15)


def test_clean_scan_counts_nonfinite_and_gates_range():
    pts = np.array([[0.5, 0, 0], [5, 0, 0], [np.nan, 0, 0], [0, np.inf, 0], [200, 0, 0], [0, 3, 4]])
    times = np.array([0.0, 0.01, 0.02, 0.03, np.nan, 0.05])
    kept, kt, bad = clean_scan(pts, times, 1.0, 100.0)
    np.testing.assert_array_equal(kept, [[5, 0, 0], [0, 3, 4]])
    np.testing.assert_array_equal(kt, [0.01, 0.05])
    assert bad == 3  # the two non-finite points and the point with a NaN time
    with pytest.raises(DataError, match="3 point times for 6 points"):
        clean_scan(pts, times[:3], 1.0, 100.0)


@pytest.mark.parametrize("metric", ["gicp", "point_to_plane"])
def test_recovers_known_motion_in_a_room(metric):
    rng = np.random.default_rng(2)
    steps = 12
    # 0.25 m and 1.5 deg per scan with a little pitch: a curving, bumping drive
    inc = se3_exp(np.array([0.25, 0.02, 0.01, 0.002, -0.003, math.radians(1.5)]))
    poses = [np.eye(4)]
    for _ in range(steps - 1):
        poses.append(poses[-1] @ inc)
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(metric=metric, max_range=40.0, voxel_size=0.3))
    for k, scan in enumerate(_scans(rng, poses)):
        step = odo.step(k, 0.1 * k, scan)
        assert step.status in ("first", "ok", "retried"), step.reason
    err = se3_log(se3_inverse(poses[-1]) @ odo.poses[-1])
    assert np.linalg.norm(err[:3]) < 0.02  # 2 cm after 2.75 m
    assert np.degrees(np.linalg.norm(err[3:])) < 0.2
    assert odo.map.rebuilds <= steps  # the search structure is rebuilt only when the buffer changes


def test_standing_still_does_not_rebuild_the_map():
    rng = np.random.default_rng(3)
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(max_range=40.0, voxel_size=0.3))
    for k, scan in enumerate(_scans(rng, [np.eye(4)] * 6)):
        odo.step(k, 0.1 * k, scan)
    assert len(odo.map) == 1 and odo.map.rebuilds == 1
    assert np.linalg.norm(odo.poses[-1][:3, 3]) < 0.01


def test_bad_input_is_skipped_counted_or_refused():
    rng = np.random.default_rng(4)
    poses = [np.eye(4), se3_exp(np.array([0.2, 0, 0, 0, 0, 0])), se3_exp(np.array([0.4, 0, 0, 0, 0, 0]))]
    scans = _scans(rng, poses)
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(max_range=40.0, voxel_size=0.3))
    assert odo.step(0, 0.0, np.zeros((0, 3))).status == "skipped"  # empty scan: skipped, map untouched
    assert len(odo.map) == 0
    first = odo.step(1, 0.1, scans[0])
    assert first.status == "first"
    noisy = scans[1].copy()
    noisy[::10] = np.nan
    step = odo.step(2, 0.2, noisy)
    assert step.status == "ok" and step.n_nonfinite == len(noisy[::10])
    assert np.linalg.norm(step.T_world_sensor[:3, 3] - poses[1][:3, 3]) < 0.02
    with pytest.raises(DataError, match="not after the previous scan"):
        odo.step(3, 0.2, scans[2])
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        odo.step(3, 0.3, np.zeros((10, 2)))
    with pytest.raises(ConfigError):
        Lidar3dOdometryConfig(min_range=5.0, max_range=1.0)


def test_kitti_drift_known_answers():
    # a straight drive rolling about its own axis: every segment of L m of path has a chord of L m
    steps = [se3_exp(np.array([1.0, 0, 0, 0.01 * (k % 5), 0, 0])) for k in range(300)]
    ref = [np.eye(4)]
    for s in steps:
        ref.append(ref[-1] @ s)
    ref = np.stack(ref)
    assert kitti_drift(ref, ref, lengths=(50.0, 100.0)).translation_pct == pytest.approx(0.0, abs=1e-9)
    scaled = ref.copy()
    scaled[:, :3, 3] *= 1.02  # every segment 2 % too long
    d = kitti_drift(ref, scaled, lengths=(50.0, 100.0))
    assert d.translation_pct == pytest.approx(2.0, rel=1e-6)
    assert d.rotation_deg_per_m == pytest.approx(0.0, abs=1e-6)  # arccos near 1: ~1e-7 of rounding
    with pytest.raises(DataError, match="shorter than every segment"):
        kitti_drift(ref, ref, lengths=(1000.0,))


def test_map_crispness_is_the_plane_noise():
    rng = np.random.default_rng(5)
    xy = rng.uniform(-10, 10, size=(60000, 2))
    sigma = 0.02
    plane = np.column_stack([xy, rng.normal(0, sigma, len(xy))])
    c = map_crispness(plane, radius=0.5)
    assert c == pytest.approx(sigma, rel=0.15)
    builder = VoxelMapBuilder(0.2)
    builder.add(plane, np.eye(4))
    builder.add(plane + [0, 0, 0.3], np.eye(4))  # a second scan 30 cm off: a blurred map
    assert map_crispness(builder.cloud(), radius=0.5) > 3 * c
    # more neighbours per patch: the same plane noise, estimated from larger samples
    assert map_crispness(plane, radius=0.5, max_neighbors=64) == pytest.approx(sigma, rel=0.1)
    with pytest.raises(ConfigError, match="min_neighbors <= max_neighbors"):
        map_crispness(plane, max_neighbors=4)


@pytest.mark.slow
@pytest.mark.parametrize(("metric", "end_error"), [("point_to_plane", 0.02), ("gicp", 0.01)])
def test_simulated_rover_drift_and_skew(metric, end_error):
    from posekit.sim.rover_lidar import RoverLidarConfig, simulate_rover_run

    run = simulate_rover_run(RoverLidarConfig(scans=30), seed=3)
    assert all(np.ptp(t) == pytest.approx(0.1, abs=0.01) for t in run.point_times[:3])
    gt = np.einsum("ij,njk->nik", se3_inverse(run.T_world_sensor[0]), run.T_world_sensor)
    # this short 40 m-range run measures 1.5 % end error with point_to_plane (the default) and
    # 0.3 % with GICP; the 300-scan bench.lidar3d runs are what chose the default
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(max_range=40.0, metric=metric))
    for k in range(len(run.times)):
        assert odo.step(k, run.times[k], run.scans[k], run.point_times[k]).status in ("first", "ok", "retried")
    est = np.stack(odo.poses)
    travelled = float(np.sum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)))
    ground_xy = float(np.sum(np.linalg.norm(np.diff(gt[:, :2, 3], axis=0), axis=1)))
    assert ground_xy == pytest.approx(0.2 * 29, rel=0.05)  # 2 m/s along the path in the plane, 10 Hz
    assert np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]) / travelled < end_error


def test_raycast_kernel_matches_numpy_reference():
    pytest.importorskip("numba")
    from posekit.mapping.terrain_sim import SimulatedTerrain, TerrainConfig
    from posekit.sim.rover_lidar import SpinningLidarConfig, cast_rays

    terrain = SimulatedTerrain(TerrainConfig(size=20.0, raster=0.1, rocks=10), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    n = 2000
    az = rng.uniform(0, 2 * np.pi, n)
    el = rng.uniform(-0.6, 0.2, n)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    o = np.column_stack([rng.uniform(-3, 3, (n, 2)), np.full(n, 1.5)])
    lidar = SpinningLidarConfig(max_range=15.0)
    a = cast_rays(terrain, o, d, lidar, engine="numpy")
    b = cast_rays(terrain, o, d, lidar, engine="numba")
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
    np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=1e-9)
    hit = o[np.isfinite(a)] + a[np.isfinite(a), None] * d[np.isfinite(a)]
    np.testing.assert_allclose(hit[:, 2], terrain.height(hit[:, 0], hit[:, 1]), atol=1e-4)  # on the surface
    assert np.isfinite(a).mean() > 0.5


def test_adaptive_sigma_bounds():
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(initial_sigma=2.0, max_sigma=0.3))
    assert odo.sigma == 0.3  # capped from the start
    odo._dev_sq, odo._dev_n = 4.0, 1  # one 2 m deviation seen
    assert odo.sigma == 0.3
    free = Lidar3dOdometry(Lidar3dOdometryConfig(initial_sigma=2.0, min_sigma=0.05))
    assert free.sigma == 2.0
    free._dev_sq, free._dev_n = 1e-6, 4
    assert free.sigma == 0.05  # never below the noise floor
    with pytest.raises(ConfigError):
        Lidar3dOdometryConfig(max_sigma=-1.0)
