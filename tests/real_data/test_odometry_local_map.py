"""Laser odometry on real scans: scan-to-local-map (Algorithm 1), scan-to-scan, CI fusion, bad input."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_between, xytheta_from_se2
from posekit.odometry import (
    LocalMapConfig,
    LocalMapOdometry,
    OdometryConfig,
    odometry_inputs,
    run_odometry,
)
from posekit.odometry.fused import fuse_increments, relative_covariance_from_icp
from posekit.types.scan import LaserScan

N_SCANS = 250  # Intel scans used here (whole-log runs are in bench/odometry.py)


@pytest.fixture(scope="module")
def intel_inputs():
    from conftest import intel_prefix_inputs

    return intel_prefix_inputs(N_SCANS)


@pytest.fixture(scope="module")
def corrected_intel():
    """Keyframes of the GMapping-corrected Intel log (corrected poses) with the raw scans."""
    from conftest import data_path

    from posekit.io.carmen import read_carmen

    laserlog = read_carmen(data_path("laser/radish_corrected/intel-corrected.log.gz"))
    return odometry_inputs(laserlog), np.stack([r.laser_pose_xytheta for r in laserlog.scans])


def test_intel_inputs_use_raw_odometry(intel_inputs):
    assert len(intel_inputs) == N_SCANS
    assert intel_inputs.odometry_source == "scan records"  # raw FLASER poses
    assert intel_inputs.scans[0].beam_count == 180


def test_corrected_log_odometry_is_chained_across_gmapping_resets(corrected_intel):
    """In the corrected logs the ODOM after each keyframe jumps to the corrected pose; the
    inputs must chain the raw increments instead (else odometry would equal the truth)."""
    inputs, truth = corrected_intel
    assert inputs.odometry_source == "ODOM"
    odo = inputs.odometry_xytheta
    drift = np.hypot(*(odo[:, :2] - truth[:, :2]).T)
    assert drift[-1] > 1.0  # raw odometry drifts over the whole run ...
    rel_err = np.hypot(*(xytheta_between(odo[:-1], odo[1:]) - xytheta_between(truth[:-1], truth[1:]))[:, :2].T)
    assert 0.01 < np.median(rel_err) < 0.1  # ... but is locally right to a few cm


def test_odom_records_in_file_order_with_a_reset():
    from posekit.odometry.pipeline import odometry_inputs
    from posekit.types.laserlog import LaserLog, OdometryRecord, ScanRecord

    scan = LaserScan(np.full(10, 2.0), -0.5, 0.1)
    recs = [OdometryRecord(np.array([0.0, 0.0, 0.0]), 1.0),
            OdometryRecord(np.array([1.0, 0.0, 0.0]), 2.0),
            ScanRecord(scan, np.array([5.0, 5.0, 1.0]), np.array([5.0, 5.0, 1.0]), 2.0),  # corrected pose
            OdometryRecord(np.array([5.0, 5.0, 1.0]), 0.0),  # GMapping reset (time stamp 0)
            OdometryRecord(np.array([5.0 + np.cos(1.0), 5.0 + np.sin(1.0), 1.0]), 3.0),
            ScanRecord(scan, np.array([9.0, 9.0, 0.0]), np.array([9.0, 9.0, 0.0]), 3.0)]
    inputs = odometry_inputs(LaserLog.from_records(recs))
    assert inputs.odometry_source == "ODOM"
    np.testing.assert_allclose(inputs.odometry_xytheta, [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], atol=1e-12)


def test_scan_to_map_follows_odometry_and_mostly_matches(intel_inputs):
    result = run_odometry(intel_inputs, OdometryConfig())
    counts = result.counts()
    assert counts["first"] == 1
    assert counts["matched"] >= 0.95 * (N_SCANS - 1)
    # failures are reported, with their reason
    for step in result.steps:
        if step.status in ("failed", "skipped"):
            assert step.reason
    # local map: bounded buffer, insertions only after enough motion
    cfg = OdometryConfig().local_map
    assert max(s.map_scans for s in result.steps) <= cfg.buffer_scans
    inserted = [k for k, s in enumerate(result.steps) if s.inserted]
    poses = result.poses_xytheta
    for a, b in itertools.pairwise(inserted):
        rel = xytheta_between(poses[a], poses[b])
        assert np.hypot(rel[0], rel[1]) > cfg.insert_translation or abs(rel[2]) > cfg.insert_rotation
    # stays near the (locally good) wheel odometry over 250 scans, but is not a copy of it
    diff = np.hypot(*(poses[:, :2] - intel_inputs.odometry_xytheta[:, :2]).T)
    assert diff.max() < 0.5
    assert diff.max() > 1e-3


def test_local_map_keyframe_motion_against_gmapping(corrected_intel):
    """Chained scan-to-map motion between corrected keyframes agrees with GMapping's poses
    better than the raw odometry does (first 40 keyframes of the corrected Intel log)."""
    inputs, truth = corrected_intel
    sub = inputs.subset(0, 41)
    result = run_odometry(sub, replace(OdometryConfig(), local_map=LocalMapConfig(insert_translation=0.0,
                                                                                   insert_rotation=0.0),
                                       icp=replace(OdometryConfig().icp, search=replace(
                                           OdometryConfig().icp.search, max_distance=1.0))))
    est = xytheta_between(result.poses_xytheta[:-1], result.poses_xytheta[1:])
    gt = xytheta_between(truth[:40], truth[1:41])
    odo = xytheta_between(sub.odometry_xytheta[:-1], sub.odometry_xytheta[1:])
    e_est = np.median(np.hypot(*(est - gt)[:, :2].T))
    e_odo = np.median(np.hypot(*(odo - gt)[:, :2].T))
    assert e_est < 0.04  # GMapping's own poses are only good to ~1-2 cm here
    assert e_est < e_odo


def test_scan_to_scan_mode_runs_and_agrees_with_map_mode(intel_inputs):
    sub = intel_inputs.subset(0, 120)
    s2s = run_odometry(sub, OdometryConfig(mode="scan_to_scan"))
    s2m = run_odometry(sub, OdometryConfig(mode="scan_to_map"))
    assert s2s.counts()["matched"] >= 110
    gap = np.hypot(*(s2s.poses_xytheta[:, :2] - s2m.poses_xytheta[:, :2]).T)
    assert gap.max() < 0.4  # scan-to-scan drifts faster (bench/eval_odometry.py measures by how much)


def test_ci_fusion_mode_reports_weights(intel_inputs):
    result = run_odometry(intel_inputs.subset(0, 80), OdometryConfig(fusion="ci"))
    fused = [s for s in result.steps if s.status == "fused"]
    assert len(fused) >= 70
    omegas = np.array([s.omega for s in fused])
    assert np.all((omegas >= 0) & (omegas <= 1))
    assert np.median(omegas) > 0.5  # ICP is far more certain than the wheels on Intel


def test_zero_motion_keeps_the_pose_and_the_map(intel_inputs):
    scan = intel_inputs.scans[10]
    exact = replace(OdometryConfig(), local_map=LocalMapConfig(voxel_size=0.0))
    for cfg, tol in ((exact, 1e-6), (OdometryConfig(), 1e-3)):  # the default map is voxel-filtered
        result = run_odometry([scan] * 30, cfg, odometry_xytheta=np.zeros((30, 3)))
        assert result.counts()["matched"] == 29
        np.testing.assert_allclose(result.poses_xytheta, 0.0, atol=tol)
        assert sum(s.inserted for s in result.steps) == 1
        assert result.steps[-1].map_scans == 1


def test_known_motion_is_recovered_from_a_real_scan(intel_inputs):
    """The same real scan seen from known poses: odometry off by 10 cm / 3°, ICP recovers it."""
    scan = intel_inputs.scans[5]
    pts = scan.points()
    true_poses = np.array([[0.0, 0.0, 0.0], [0.15, 0.02, 0.03], [0.3, 0.05, 0.06]])
    scans = []
    for p in true_poses:  # the points of the static world seen from pose p
        T = se2_from_xytheta(p)
        local = transform_points_2d(np.linalg.inv(T), pts)
        scans.append(local)
    odo = true_poses + np.array([[0, 0, 0], [0.1, -0.05, 0.05], [0.05, 0.08, -0.04]])
    est = LocalMapOdometry(replace(OdometryConfig(), local_map=LocalMapConfig(voxel_size=0.0)))
    out = []
    for k, s in enumerate(scans):
        inc = xytheta_between(odo[k - 1], odo[k]) if k else np.zeros(3)
        out.append(est.step(k, float(k), s, inc))
    np.testing.assert_allclose([[o.x, o.y, o.theta] for o in out], true_poses, atol=1e-4)


def test_bad_scans_are_flagged_and_odometry_used(intel_inputs):
    scans = list(intel_inputs.scans[:12])
    n = scans[0].beam_count
    dead = LaserScan(np.full(n, np.nan), scans[0].angle_min, scans[0].angle_increment, time=scans[4].time)
    few = LaserScan(np.where(np.arange(n) < 5, 2.0, np.inf), scans[0].angle_min, scans[0].angle_increment,
                    time=scans[6].time)
    half = LaserScan(scans[8].ranges[::2], scans[8].angle_min, 2 * scans[8].angle_increment, time=scans[8].time,
                     range_max=scans[8].range_max)
    scans[4], scans[6], scans[8] = dead, few, half
    odo = intel_inputs.odometry_xytheta[:12]
    result = run_odometry(scans, OdometryConfig(), odometry_xytheta=odo)
    assert result.steps[4].status == "skipped" and "too few valid points: 0" in result.steps[4].reason
    assert result.steps[6].status == "skipped" and "too few valid points: 5" in result.steps[6].reason
    # the skipped scans take the odometry motion
    np.testing.assert_allclose(xytheta_between(result.poses_xytheta[3], result.poses_xytheta[4]),
                               xytheta_between(odo[3], odo[4]), atol=1e-12)
    # a scan with a different beam count is still registered (points carry their own angles),
    # and flagged whatever the outcome
    assert result.steps[8].status in ("matched", "failed")
    assert "beam count 90 differs from the first scan's 180" in result.steps[8].reason


def test_all_invalid_log_and_wrong_shapes(intel_inputs):
    n = 180
    dead = [LaserScan(np.full(n, np.inf), -np.pi / 2, np.pi / 180, time=float(k)) for k in range(5)]
    result = run_odometry(dead, OdometryConfig())
    assert result.counts()["skipped"] == 4 and result.steps[0].reason.startswith("too few valid points")
    with pytest.raises(DataError, match="odometry of shape"):
        run_odometry(list(intel_inputs.scans[:5]), odometry_xytheta=np.zeros((4, 3)))
    with pytest.raises(DataError, match="NaN"):
        run_odometry(list(intel_inputs.scans[:2]), odometry_xytheta=np.array([[0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(DataError, match="at least one scan"):
        run_odometry([])


def test_false_minimum_is_rejected_by_the_gate(intel_inputs):
    """The scan seen from 1 m / 0.5 rad away while odometry says the robot stood still: no
    registration within the 0.5 m reach can explain it honestly; the pose must stay put."""
    pts = intel_inputs.scans[0].points()
    moved = transform_points_2d(np.linalg.inv(se2_from_xytheta([1.0, 0.8, 0.5])), pts)
    est = LocalMapOdometry(OdometryConfig())
    est.step(0, 0.0, pts, np.zeros(3))
    step = est.step(1, 1.0, moved, np.zeros(3))
    assert step.status == "failed"
    assert step.reason
    np.testing.assert_allclose([step.x, step.y, step.theta], 0.0, atol=1e-12)
    assert not step.inserted


def test_relative_covariance_and_fusion_prefer_the_certain_axis():
    # ICP certain across a corridor (y) and unsure along it (x); odometry moderate
    cov_left = np.diag([1.0, 1e-6, 1e-6])
    T = se2_from_xytheta([0.5, 0.0, 0.0])
    P = relative_covariance_from_icp(cov_left, T)
    np.testing.assert_allclose(P, [[1.0, 0, 0], [0, 1e-6 + 0.25e-6, 0.5e-6], [0, 0.5e-6, 1e-6]], atol=1e-12)
    z, _, omega = fuse_increments([0.8, 0.01, 0.0], P + 1e-12 * np.eye(3), [0.5, 0.0, 2 * np.pi - 0.001],
                                   np.diag([1e-3, 1e-3, 1e-3]))
    assert 0 < omega < 1
    assert abs(z[2]) < 0.01  # the odometry angle was unwrapped before fusing
    assert abs(z[0] - 0.5) < abs(z[0] - 0.8)  # along the corridor the odometry wins
    T_ref = se2_from_xytheta([1.0, 2.0, np.pi / 2])
    P2 = relative_covariance_from_icp(np.diag([1e-4, 4e-4, 1e-6]), T_ref @ se2_from_xytheta([0.1, 0, 0]), T_ref)
    assert P2.shape == (3, 3) and np.all(np.linalg.eigvalsh(P2) > 0)
    assert xytheta_from_se2(T_ref).shape == (3,)
