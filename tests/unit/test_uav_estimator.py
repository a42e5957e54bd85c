"""UAV estimator components on known inputs, and the pipeline on a short simulated flight."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.geometry.euler import euler_zyx_from_matrix, matrix_from_euler_zyx
from posekit.types.constants import GRAVITY
from posekit.types.laser_geometry import LaserGeometry
from posekit.uav.altitude import AltitudeConfig, AltitudeEstimator
from posekit.uav.pose_ekf import PoseEkf
from posekit.uav.projection import ProjectionConfig, project_25d, tilt_matrix


def _scan_for(geo: LaserGeometry, h_floor: float, h_ceiling: float, wall_x: float | None = None) -> np.ndarray:
    """Ranges of a level laser at body height h over a flat floor, ceiling h_ceiling above."""
    r = np.full(geo.n_beams, np.inf)
    for which, h in (("down", h_floor + geo.t_body_laser[2]), ("up", h_ceiling - geo.t_body_laser[2])):
        v = geo.virtual_laser(which)
        # the endpoint o + r d reaches |z| = h  ->  r = (h ± o_z) / |d_z|
        oz = v.origin[2]
        dz = v.directions[:, 2]
        r[v.indices] = (np.sign(dz) * h - oz) / dz
    if wall_x is not None:
        idx = geo.horizontal_indices()
        a = geo.angles[idx]
        front = np.cos(a) > 0.2
        r[idx[front]] = wall_x / np.cos(a[front])
    return r


def test_projection_removes_floor_hits_and_levels_points():
    geo = LaserGeometry()
    R = matrix_from_euler_zyx(0.0, np.radians(10.0), 0.0)  # pitched nose-down 10 deg
    ranges = np.full(geo.n_beams, np.nan)
    idx = geo.horizontal_indices()
    ranges[idx] = 2.0
    full = ProjectionConfig(beam_step=1)
    pts = project_25d(ranges, geo, tilt_matrix(R), z_body=1.0, floor_level=0.0, ceiling_level=2.5, config=full)
    # the forward beam at 2 m dips by 2 sin(10°) = 0.35 m: kept; the levelled distance is 2 cos(10°)
    forward = pts[np.argmin(np.abs(np.arctan2(pts[:, 1], pts[:, 0])))]
    assert forward[0] == pytest.approx(2.0 * np.cos(np.radians(10.0)) + 0.08 * np.sin(np.radians(10.0)), abs=1e-9)
    # a low-flying scan: forward beams hit the floor and are eliminated
    pts_low = project_25d(ranges * 3.0, geo, tilt_matrix(R), z_body=0.6, floor_level=0.0, ceiling_level=2.5)
    assert not np.any(np.abs(np.arctan2(pts_low[:, 1], pts_low[:, 0])) < 0.3)
    # mirror beams never appear
    assert len(pts) == len(idx)


def test_altitude_floor_step_and_variance_gate():
    geo = LaserGeometry()
    est = AltitudeEstimator(geo, AltitudeConfig())
    level = np.eye(3)
    t = 0.0
    # hover at 1.2 m, then fly over a 0.75 m table (floor step), then back
    for k in range(40):
        out = est.update(t, _scan_for(geo, 1.2, 1.6), level, 0.0, None)
        t += 0.025
    assert out.z == pytest.approx(1.2, abs=0.01) and out.source == "floor+ceiling"
    for k in range(40):
        out = est.update(t, _scan_for(geo, 0.45, 1.6), level, 0.0, None)
        t += 0.025
    assert out.floor_level == pytest.approx(0.75, abs=0.01)
    assert out.z == pytest.approx(1.2, abs=0.01)
    assert out.new_storey is None and est.storeys == [0.0]
    # a noisy downward group (occluded mirror) is disregarded; the ceiling keeps the altitude
    rng = np.random.default_rng(0)
    for k in range(20):
        r = _scan_for(geo, 1.2, 1.6)
        down = geo.virtual_laser("down").indices
        r[down] = rng.uniform(0.1, 1.5, size=len(down))
        out = est.update(t, r, level, 0.0, None)
        t += 0.025
    assert out.down_gated and out.source == "ceiling"
    assert out.z == pytest.approx(1.2, abs=0.01)


def test_altitude_falls_back_to_barometer_and_detects_a_new_storey():
    geo = LaserGeometry()
    est = AltitudeEstimator(geo)
    t = 0.0
    for k in range(40):
        est.update(t, _scan_for(geo, 1.2, 1.6), np.eye(3), 0.0, 101.2)  # barometer reads 100 m + 1.2
        t += 0.025
    assert est.baro_offset == pytest.approx(100.0, abs=0.01)
    blind = np.full(geo.n_beams, np.nan)
    out = est.update(t, blind, np.eye(3), 0.0, 101.5)
    # a short gap is bridged by the IMU prediction; the barometer takes over after baro_delay
    assert out.source == "predicted" and out.z == pytest.approx(1.2, abs=0.01)
    for k in range(25):
        t += 0.025
        out = est.update(t, blind, np.eye(3), 0.0, 101.5)
    assert out.source == "baro" and out.z == pytest.approx(1.5, abs=0.01)
    # the barometer never leaks into the laser filters: back in view, the floor is still at 0
    for k in range(10):
        t += 0.025
        out = est.update(t, _scan_for(geo, 1.2, 1.6), np.eye(3), 0.0, 101.5)
    assert out.source.startswith("floor") and out.z == pytest.approx(1.2, abs=0.01)
    assert out.floor_level == pytest.approx(0.0, abs=1e-9)
    # a floor 3 m higher below (upper storey reached): a new storey after storey_confirm_s
    found = []
    est2 = AltitudeEstimator(geo)
    t = 0.0
    for k in range(20):
        est2.update(t, _scan_for(geo, 4.2, 1.6), np.eye(3), 0.0, None)
        t += 0.025
    for k in range(40):
        out = est2.update(t, _scan_for(geo, 1.2, 1.6), np.eye(3), 0.0, None)
        found.append(out.new_storey)
        t += 0.025
    new = [f for f in found if f is not None]
    assert len(new) == 1 and new[0] == pytest.approx(3.0, abs=0.02)
    assert est2.storeys == [0.0, pytest.approx(3.0, abs=0.02)]


def test_altitude_needs_the_floor_at_start():
    geo = LaserGeometry()
    with pytest.raises(DataError, match="first scan"):
        AltitudeEstimator(geo).update(0.0, np.full(geo.n_beams, np.nan), np.eye(3), 0.0, None)


def test_ekf_static_and_constant_acceleration():
    ekf = PoseEkf(np.zeros(3), np.eye(3))
    t = np.arange(1, 201) / 200.0
    imu = np.column_stack([t, np.zeros((200, 3)), np.tile([0.0, 0.0, GRAVITY], (200, 1))])
    ekf.propagate(imu, 0.0)
    ekf.propagate_covariance()
    np.testing.assert_allclose(ekf.p, 0.0, atol=1e-9)
    # 1 m/s^2 forward, level attitude: after 1 s, x = 0.5 m, v = 1 m/s
    ekf = PoseEkf(np.zeros(3), np.eye(3))
    imu = np.column_stack([t, np.zeros((200, 3)), np.tile([1.0, 0.0, GRAVITY], (200, 1))])
    ekf.propagate(imu, 0.0)
    assert ekf.p[0] == pytest.approx(0.5, abs=1e-9) and ekf.v[0] == pytest.approx(1.0, abs=1e-12)
    # a yaw-rate of 0.1 rad/s for 1 s
    ekf = PoseEkf(np.zeros(3), np.eye(3))
    imu = np.column_stack([t, np.tile([0.0, 0.0, 0.1], (200, 1)), np.tile([0.0, 0.0, GRAVITY], (200, 1))])
    ekf.propagate(imu, 0.0)
    assert ekf.yaw == pytest.approx(0.1, abs=1e-12)
    # a laser update pulls the state and shrinks the covariance
    ekf.propagate_covariance()
    before = ekf.P[0, 0]
    assert ekf.update_pose_2d(0.01, 0.0, 0.1, np.diag([1e-4, 1e-4, 1e-5]))
    assert ekf.P[0, 0] < before and 0.0 < ekf.p[0] <= 0.01
    # an absurd update is gated
    assert not ekf.update_pose_2d(5.0, 5.0, 0.1, np.diag([1e-4, 1e-4, 1e-5]))


@pytest.mark.slow
def test_short_flight_end_to_end():
    from posekit.apps.uav_mission import MissionSettings, run_mission

    outcome = run_mission(MissionSettings(world="office", seed=0, duration=40.0))
    e = outcome.errors
    assert e.horizontal_ate_rmse < 0.03
    assert e.yaw_max_deg < 1.0
    assert e.altitude_rmse < 0.03
    assert e.storeys_detected == 1 and e.map_levels == 1
    d = outcome.result.diagnostics
    assert d["icp_ok"].mean() > 0.8
    # the match's own pose is recorded where it was accepted (NaN elsewhere), next to the filter's
    assert np.array_equal(np.isfinite(d["icp_yaw"]), d["icp_ok"]) and np.array_equal(np.isfinite(d["icp_x"]), d["icp_ok"])
    ok = d["icp_ok"]
    assert np.degrees(np.abs(np.angle(np.exp(1j * (d["icp_yaw"][ok] - d["yaw"][ok]))))).max() < 0.5
    assert np.hypot(d["icp_x"][ok] - d["x"][ok], d["icp_y"][ok] - d["y"][ok]).max() < 0.05
    assert np.isfinite(d["gyro_bias_z"]).all() and np.abs(d["gyro_bias_z"]).max() < 0.02  # rad/s
    _, pitch, _ = euler_zyx_from_matrix(outcome.log.ground_truth.rotations)
    assert np.degrees(np.abs(pitch)).max() > 3.0  # the flight really tilts: the projection matters


def test_uavlog_round_trip_and_bad_input(tmp_path):
    from posekit.apps.uav_mission import MissionSettings, simulate_mission
    from posekit.io.registry import detect
    from posekit.io.uavlog import read_uavlog, write_uavlog

    log, _ = simulate_mission(MissionSettings(duration=6.0))
    folder = write_uavlog(log, tmp_path / "f.uavlog")
    back = read_uavlog(folder)
    np.testing.assert_array_equal(back.imu, log.imu)
    np.testing.assert_allclose(back.ranges, log.ranges.astype(np.float32))
    assert back.laser == log.laser
    assert back.ground_truth.equals(log.ground_truth, atol=1e-9)
    assert detect(folder).name == "uavlog"
    # out-of-order IMU timestamps name the file and line
    lines = (folder / "imu.txt").read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    (folder / "imu.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=r"imu\.txt:1[12].*out of order"):
        read_uavlog(folder)
    # a missing stream
    write_uavlog(log, folder)
    (folder / "baro.txt").unlink()
    with pytest.raises(FormatError, match="baro.txt.*missing stream"):
        read_uavlog(folder)
    # a mirror configuration that does not fit the beam count
    write_uavlog(log, folder)
    meta = (folder / "meta.yaml").read_text().replace("last: 540", "last: 600")
    (folder / "meta.yaml").write_text(meta)
    with pytest.raises(FormatError, match="meta.yaml.*do not fit a laser of 541 beams"):
        read_uavlog(folder)


def test_mission_flight_is_the_path_the_simulated_log_flies():
    from posekit.apps.uav_mission import MissionSettings, mission_flight, simulate_mission
    from posekit.errors import ConfigError

    world, whole = mission_flight(MissionSettings())
    _, cut = mission_flight(MissionSettings(duration=6.0))
    assert len(world.levels) == 2 and whole.duration > 300.0  # the office's mission, two storeys
    # cut at the last knot at or before 6 s: the same knots as the whole mission up to there
    assert 0.0 < cut.duration <= 6.0
    np.testing.assert_array_equal(cut.knot_p, whole.knot_p[: len(cut.knot_t)])
    assert whole.knot_t[len(cut.knot_t)] > 6.0
    log, _ = simulate_mission(MissionSettings(duration=6.0))
    assert log.scan_times[-1] <= cut.duration + 1e-9 and log.scan_times[-1] > cut.duration - 0.05
    with pytest.raises(ConfigError, match="nowhere"):
        mission_flight(MissionSettings(world="nowhere"))  # type: ignore[arg-type]


def test_provisional_storey_gets_its_floor_from_the_transition():
    geo = LaserGeometry()
    est = AltitudeEstimator(geo)
    t = 0.0
    for k in range(20):
        est.update(t, _scan_for(geo, 4.2, 1.6), np.eye(3), 0.0, None)
        t += 0.025
    est.register_storey(2.8)  # risen through a shaft above a 2.8 m ceiling
    found = []
    for k in range(40):
        found.append(est.update(t, _scan_for(geo, 1.2, 1.6), np.eye(3), 0.0, None).new_storey)
        t += 0.025
    assert all(f is None for f in found)  # not a second new storey ...
    assert est.storeys == [0.0, pytest.approx(3.0, abs=0.02)]  # ... but the provisional one measured


def test_scan_map_match_with_too_few_points_is_a_rejection_not_a_crash():
    from posekit.uav.slam import MultiLevelScanMap

    rng = np.random.default_rng(0)
    wall = np.column_stack([np.linspace(-3, 3, 200), np.full(200, 2.0)])
    maps = MultiLevelScanMap()
    maps.level_for(0.0)
    assert maps.maybe_insert(wall, np.zeros(3), force=True)
    clump = rng.normal(0.0, 0.01, size=(60, 2)) + [0.0, 2.0]  # 60 points, one voxel after downsampling
    match = maps.match(clump, np.zeros(3))
    assert not match.accepted and "valid points" in match.reason


def test_flight_errors_aligned_ate_leaves_out_a_rigid_offset_only():
    from posekit.geometry.se3 import se3_from_rotation_translation
    from posekit.types.trajectory import Trajectory
    from posekit.uav.evaluate import evaluate_flight
    from posekit.uav.pipeline import EstimatorConfig, EstimatorResult
    from posekit.uav.slam import MultiLevelScanMap

    t = np.linspace(0.0, 40.0, 401)
    xy_true = np.column_stack([10.0 * np.sin(2 * np.pi * t / 40.0), 6.0 * (1.0 - np.cos(2 * np.pi * t / 40.0))])
    yaw_true = np.arctan2(np.gradient(xy_true[:, 1]), np.gradient(xy_true[:, 0]))
    z = np.full(len(t), 1.2)
    truth = Trajectory(t, se3_from_rotation_translation(matrix_from_euler_zyx(0.0, 0.0, yaw_true),
                                                        np.column_stack([xy_true, z])))

    def result_for(xy: np.ndarray, yaw: np.ndarray) -> EstimatorResult:
        # the estimate frame starts at the take-off pose: subtract it as the estimator would
        c, s = np.cos(yaw_true[0]), np.sin(yaw_true[0])
        local = (xy - xy_true[0]) @ np.array([[c, -s], [s, c]])
        T = se3_from_rotation_translation(matrix_from_euler_zyx(0.0, 0.0, yaw - yaw_true[0]),
                                          np.column_stack([local, z]))
        diag = {"roll": np.zeros(len(t)), "pitch": np.zeros(len(t)), "yaw": yaw - yaw_true[0]}
        return EstimatorResult(trajectory=Trajectory(t, T), diagnostics=diag, storeys=[0.0],
                               scan_map=MultiLevelScanMap(), timings={}, config=EstimatorConfig())

    exact = evaluate_flight(result_for(xy_true, yaw_true), truth)
    assert exact.horizontal_ate_rmse == pytest.approx(0.0, abs=1e-9)
    assert exact.horizontal_ate_aligned_rmse == pytest.approx(0.0, abs=1e-9)
    # the whole map turned by 1° about a point 3 m from take-off: drift to the unaligned ATE, nothing aligned
    a = np.radians(1.0)
    Rz = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pivot = np.array([3.0, 0.0])
    turned = evaluate_flight(result_for((xy_true - pivot) @ Rz.T + pivot, yaw_true + a), truth)
    expected = np.sqrt(np.mean(np.sum(((xy_true - pivot) @ Rz.T + pivot - xy_true) ** 2, axis=1)))
    assert turned.horizontal_ate_rmse == pytest.approx(expected, rel=1e-9)
    assert expected > 0.1  # m: 1° over a 20 m loop
    assert turned.horizontal_ate_aligned_rmse == pytest.approx(0.0, abs=1e-9)
    assert turned.yaw_max_deg == pytest.approx(1.0, abs=1e-6)


def test_veiling_mask_marks_mixed_pixels_and_grazing_returns_only():
    from posekit.uav.projection import veiling_mask

    angles = np.radians(np.arange(-30.0, 30.25, 0.25))
    # a wall across the beams 3 m ahead: every return meets it at < 30° incidence
    wall = 3.0 / np.cos(angles)
    assert not veiling_mask(wall, angles, np.radians(10.0)).any()
    # a box 2 m ahead covering beams 0°..10° in front of that wall, with a mixed pixel at its left
    # edge halfway between the two surfaces: it and its neighbours on both sides are marked; the
    # right edge (no mixed pixel) marks the last box return and the first wall return behind it
    r = wall.copy()
    box = (angles >= 0) & (angles <= np.radians(10.0))
    r[box] = 2.0 / np.cos(angles[box])
    edge = int(np.flatnonzero(box)[0]) - 1
    r[edge] = 0.5 * (r[edge - 1] + r[edge + 1])
    last = int(np.flatnonzero(box)[-1])
    marked = veiling_mask(r, angles, np.radians(10.0))
    assert set(np.flatnonzero(marked)) == {edge - 1, edge, edge + 1, last, last + 1}
    # a side wall 1 m to the left seen at incidence 90° - |angle to the wall|: beams that meet it
    # within 10° of grazing are marked, steeper ones are kept
    a_side = np.radians(np.arange(5.0, 60.0, 0.25))
    side = 1.0 / np.sin(a_side)  # wall y = 1, beam at angle a: incidence from the normal = 90° - a
    m = veiling_mask(side, a_side, np.radians(10.0))
    grazing = np.degrees(a_side) < 10.0 - 0.3  # the pair angle at a return is ≈ the grazing angle
    steep = np.degrees(a_side) > 10.0 + 0.3
    assert grazing.sum() > 10 and m[grazing].all()
    assert not m[steep].any()
    # NaN ranges (no return) mark nothing
    gap = wall.copy()
    gap[100:110] = np.nan
    assert not veiling_mask(gap, angles, np.radians(10.0)).any()
