"""SLAM pipeline on the first scans of the Intel log, bad input, results folder and Ctrl-C.

Reference: the GMapping-corrected Radish poses of the same run (``intel-corrected.log.gz``),
relations drawn as in :mod:`posekit.slam.evaluate`.  The whole-log numbers are in
``bench/slam.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import relation_error
from posekit.odometry.pipeline import OdometryInputs
from posekit.slam import SlamConfig, SlamPipeline, run_slam
from posekit.types.scan import LaserScan

N_SCANS = 500


@pytest.fixture(scope="module")
def intel():
    from conftest import intel_prefix

    return intel_prefix(N_SCANS)


@pytest.fixture(scope="module")
def intel_result(intel):
    inputs, _ = intel
    return run_slam(inputs, SlamConfig())


def test_intel_prefix_matches_the_corrected_poses(intel, intel_result):
    inputs, ref = intel
    res = intel_result
    assert len(res.times) == N_SCANS and np.all(np.isfinite(res.poses_xytheta))
    assert 30 <= len(res.keyframes) <= 120  # 0.5 m / 0.4 rad keyframes
    r = relation_error(res.trajectory(), ref.relations, max_difference=1e-6, missing="skip")
    assert len(r.used) > 100
    # no loop is closed in the first 500 scans: this is the local-map front end through the graph
    # (0.070 m measured; raw wheel odometry 0.154 m on the same relations; whole log: bench/slam.py)
    assert r.translation.mean < 0.085, r.translation.mean
    from posekit.types.trajectory import Trajectory

    order = np.argsort(inputs.times, kind="stable")
    t = inputs.times[order]
    keep = np.concatenate(([True], np.diff(t) > 0))
    wheel = relation_error(Trajectory.from_xytheta(t[keep], inputs.odometry_xytheta[order][keep]), ref.relations,
                           max_difference=1e-6, missing="skip")
    assert r.translation.mean < 0.6 * wheel.translation.mean
    assert res.graph is not None and res.graph.num_nodes == len(res.keyframes)
    assert not res.interrupted


def test_no_odometry_runs_on_scan_matching_only(intel):
    inputs, ref = intel
    n = 300
    bare = OdometryInputs(inputs.times[:n], inputs.scans[:n], None, "none")
    res = run_slam(bare, SlamConfig())
    assert any("no odometry" in m for m in res.messages)
    r = relation_error(res.trajectory(), ref.relations, max_difference=1e-6, missing="skip")
    assert r.translation.mean < 0.15, r.translation.mean  # constant-velocity prediction is enough indoors


def _edited(inputs: OdometryInputs, n: int, empty_at: int | None = None, gap_at: int | None = None) -> OdometryInputs:
    scans = list(inputs.scans[:n])
    times = inputs.times[:n].copy()
    if empty_at is not None:
        s = scans[empty_at]
        scans[empty_at] = LaserScan(np.full(s.beam_count, np.inf), s.angle_min, s.angle_increment, s.time,
                                    s.range_min, s.range_max)
    if gap_at is not None:
        times[gap_at:] += 120.0
    return OdometryInputs(times, tuple(scans), inputs.odometry_xytheta[:n], inputs.odometry_source)


def test_all_max_range_scan_and_time_gap_are_reported(intel):
    inputs, _ = intel
    base = run_slam(_edited(inputs, 200), SlamConfig())
    res = run_slam(_edited(inputs, 200, empty_at=100, gap_at=150), SlamConfig())
    assert res.counts.no_returns == 1 and res.counts.time_gaps == 1
    assert any("scan 100" in m and "no valid return" in m for m in res.messages)
    import re

    assert any(re.search(r"time gap of 120\.\d s before scan 150 .*odometry bridges it", m) for m in res.messages)
    # the odometry bridges the empty scan: the path is the same within a few cm
    d = np.hypot(*(res.poses_xytheta[:, :2] - base.poses_xytheta[:, :2]).T)
    assert d.max() < 0.05


def test_result_midway_is_consistent(intel):
    inputs, _ = intel
    slam = SlamPipeline(SlamConfig())
    slam.total_scans = 200
    for k in range(120):
        inc = np.zeros(3) if k == 0 else None
        if k:
            from posekit.geometry.se2 import xytheta_between

            inc = xytheta_between(inputs.odometry_xytheta[k - 1], inputs.odometry_xytheta[k])
        slam.process(k, float(inputs.times[k]), inputs.scans[k], inc)
    res = slam.result()
    assert res.interrupted and len(res.times) == 120 and res.poses_xytheta.shape == (120, 3)


def test_empty_input_is_a_clear_error():
    with pytest.raises(DataError, match="at least one scan"):
        run_slam(OdometryInputs(np.zeros(0), (), None, "none"), SlamConfig())


def test_scans_whose_time_jumps_back_are_skipped_and_jitter_is_kept():
    scans = tuple(LaserScan(np.full(10, 2.0), -0.5, 0.1) for _ in range(6))
    times = np.array([10.0, 10.2, 10.1, 3.0, 10.4, 10.6])  # 10.1: jitter; 3.0: a clock jump
    odo = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)]
    inputs = OdometryInputs(times, scans, odo, "test").without_backward_times()
    np.testing.assert_array_equal(inputs.times, [10.0, 10.2, 10.1, 10.4, 10.6])
    np.testing.assert_array_equal(inputs.odometry_xytheta[:, 0], [0, 1, 2, 4, 5])
    assert len(inputs.notes) == 2
    assert "1 scan(s) are stamped up to 0.100 s before" in inputs.notes[0]
    assert "scan 3 (t=3.000 s, 7.200 s before scan 2's)" in inputs.notes[1]
    tidy = OdometryInputs(np.arange(3.0), scans[:3], None, "none")
    assert tidy.without_backward_times() is tidy
    res = run_slam(inputs, SlamConfig())
    assert any("goes backwards" in m for m in res.messages) and len(res.times) == 5


def test_interrupt_inside_a_keyframe_leaves_out_the_half_recorded_scan(intel, monkeypatch):
    """Ctrl-C lands wherever it lands: here inside the loop search of keyframe 12, after the node
    and its edge were added but before the scan's keyframe index was recorded."""
    inputs, _ = intel
    slam = SlamPipeline(SlamConfig())
    real = SlamPipeline._search_loops

    def search(self, new):
        if new == 12:
            raise KeyboardInterrupt
        return real(self, new)

    monkeypatch.setattr(SlamPipeline, "_search_loops", search)
    with pytest.raises(KeyboardInterrupt):
        run_slam(inputs, SlamConfig(), pipeline=slam)
    assert len(slam.odo_poses) == len(slam.scan_keyframe) + 1  # the half-recorded scan
    res = slam.result()
    assert res.interrupted and len(res.times) == len(slam.scan_keyframe)
    assert res.poses_xytheta.shape == (len(res.times), 3) and np.all(np.isfinite(res.poses_xytheta))
    assert len(res.keyframes) == 12 and res.graph.num_nodes == 12
    assert res.scan_keyframe.max() == 11


def test_stop_request_ends_the_run_between_scans(intel):
    inputs, _ = intel
    asked = []

    def stop():
        asked.append(1)
        return len(asked) >= 150

    res = run_slam(inputs, SlamConfig(), stop=stop)
    assert res.interrupted and len(res.times) == 150
    assert any("stopped on request after 150" in m for m in res.messages)
