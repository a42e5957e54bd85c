"""``posekit slam`` on a ROS 1 bag scores like the same log read from its CLF file.

The shared ``mit-csail.bag`` holds the CLF's scans (float32 ranges) and odometry (``/odom``, equal
to the CLF's scan odometry at every scan): the default run scores 0.0267 ± 0.0220 m on the Kümmerle
relations, the CLF 0.0264 ± 0.0219 m (README: 0.026).
"""

from __future__ import annotations

import json

import pytest

from posekit.cli.main import main

pytest.importorskip("rosbags", reason="rosbags (the ros extra) is not installed")


@pytest.mark.slow
def test_mit_csail_bag_scores_like_the_clf(tmp_path, shared_data):
    bag = shared_data("laser/rosbag/mit-csail.bag")
    rel = shared_data("laser/relations/mit-csail.relations")
    assert main(["-q", "slam", str(bag), "--truth", str(rel), "-o", str(tmp_path), "--no-plot"]) == 0
    metrics = json.loads(((tmp_path / "slam" / "latest").resolve() / "metrics.json").read_text())
    k = metrics["kummerle"]
    assert k["relations"] == 1172 and k["skipped"] == 0 and k["over_threshold"] == 0
    assert k["all"]["trans_mean_m"] == pytest.approx(0.0264, abs=0.001), k["line"]  # the CLF's score
    assert metrics["format"] == "rosbag" and metrics["scans"] == 1988


@pytest.mark.slow
def test_intel_bag_is_globally_consistent(tmp_path, shared_data):
    """``intel.bag`` holds the scans in stamp order with ``/odom`` at the CLF's ``ODOM`` stamps, both up to
    0.9 s out of order, and not the odometry the CLF logs with each scan: 308 scans get an odometry more
    than 5 cm from the CLF's.  Measured 0.017 ± 0.024 m on a CPU with AVX-512 and 0.018 ± 0.023 m with AVX2,
    none above 0.5 m (CLF 0.014 ± 0.016 m, the bound below is the CLF test's).  Before the odometry's
    large-correction gate (``FailureConfig.large_correction_*``) it was 0.019 ± 0.032 m with AVX2 and 0.37 m
    with AVX-512, where scan 11552 took a false minimum.  Interpolating the odometry at the scan stamps
    instead failed (5.8 m, 735 relations off)."""
    bag = shared_data("laser/rosbag/intel.bag")
    rel = shared_data("laser/relations/intel.relations")
    assert main(["-q", "slam", str(bag), "--truth", str(rel), "-o", str(tmp_path), "--no-plot"]) == 0
    k = json.loads(((tmp_path / "slam" / "latest").resolve() / "metrics.json").read_text())["kummerle"]
    assert k["relations"] == 2984 and k["skipped"] == 0
    assert k["all"]["trans_mean_m"] < 0.025, k["line"]
    assert k["over_threshold"] <= 0.002 * k["relations"], k["worst"][:5]
