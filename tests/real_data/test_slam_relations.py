"""SLAM scored on the field's ground truth: the Kümmerle et al. (2009) relations of the shared logs.

The whole intel log with the default settings is the regression for global consistency (issue
16): before the closure gate, its last three minutes were never pulled back onto the map (0.099 ±
0.339 m, 180 relations off by ~1.4 m).  The figures for every log are in ``bench/slam.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from posekit.apps.log_inputs import read_odometry_inputs
from posekit.apps.slam_scoring import is_relations_file
from posekit.slam import SlamConfig, run_slam
from posekit.slam.evaluate import score_kummerle


@pytest.mark.slow
def test_intel_whole_log_is_globally_consistent(shared_data):
    _, _, inputs = read_odometry_inputs(shared_data("laser/intel.clf.bz2"))
    result = run_slam(inputs, SlamConfig())
    k = score_kummerle(result, shared_data("laser/relations/intel.relations"))
    assert k["relations"] == 2984 and k["skipped"] == 0
    # measured 0.014 ± 0.016 m (local 0.013, revisit 0.017) on an AVX2 CPU, 0.013 ± 0.010 m on one
    # with AVX-512 (numpy's kernels round the last bit differently); published graph mapping
    # 0.031 ± 0.026.  Whether a closure waits for a second one depends on that last bit (two
    # confirmed closures with AVX2, none needed with AVX-512), so only the result is asserted.
    assert k["all"]["trans_mean_m"] < 0.025, k["line"]
    assert k["revisit"]["trans_mean_m"] < 0.03, k["line"]
    assert k["over_threshold"] == 0, k["worst"][:5]
    assert result.counts.closures_unconfirmed <= 4  # the gate dropped at most a few large closures


def test_fr079_trajectory_is_scored_in_the_robot_frame(shared_data):
    # the FR079 laser sits 4 cm behind the robot's centre: the relations describe the robot
    _, _, inputs = read_odometry_inputs(shared_data("laser/fr079.clf.bz2"), limit=700)
    np.testing.assert_allclose(inputs.laser_in_base_xytheta, [-0.04, 0.0, 0.0], atol=1e-9)
    result = run_slam(inputs, SlamConfig())
    base = result.trajectory("base")
    laser = result.trajectory("laser")
    np.testing.assert_allclose(base.positions[:, :2] - 0.04 * laser.poses[:, :2, 0], laser.positions[:, :2],
                               atol=1e-9)
    k = score_kummerle(result, shared_data("laser/relations/fr079.relations"))
    assert k["skipped"] > 0 and k["relations"] > 100  # only the relations inside the first 700 scans
    assert k["all"]["trans_mean_m"] < 0.04, k["line"]


def test_relations_files_are_told_from_corrected_logs():
    assert is_relations_file("a/intel.relations") and is_relations_file("x.RELATIONS.bz2")
    assert not is_relations_file("radish_corrected/intel-corrected.log.gz")


def _posekit(*args, cwd):
    return subprocess.run([sys.executable, "-m", "posekit", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600, check=False)


@pytest.mark.slow
def test_cli_slam_relations_writes_the_score_and_the_figure(shared_data, tmp_path):
    rel = shared_data("laser/relations/intel.relations")
    p = _posekit("slam", shared_data("laser/intel.clf.bz2"), "--limit", 1200, "--truth", rel, "-o", tmp_path,
                 cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    run = tmp_path / "slam" / "latest"
    m = json.loads((run / "metrics.json").read_text())
    k = m["kummerle"]
    assert k["frame"] == "base" and k["relations"] > 100 and k["skipped"] > 0
    assert k["local"]["count"] + (k["revisit"]["count"] if k["revisit"] else 0) == k["relations"]
    assert k["all"]["trans_mean_m"] < 0.05
    assert (run / "relations_worst.png").stat().st_size > 10_000
    assert "Kümmerle relations" in (run / "report.md").read_text()
    assert "Kümmerle relations (intel.relations)" in p.stdout


def test_cli_slam_bad_relations_file_names_the_line(shared_data, tmp_path):
    bad = tmp_path / "bad.relations"
    bad.write_text("976052905.167303 976052911.885496 -0.05 -0.12 0 0 0 -1.68\n1 2 3\n")
    p = _posekit("slam", shared_data("laser/intel.clf.bz2"), "--limit", 50, "--truth", bad, "-o", tmp_path,
                 cwd=tmp_path)
    assert p.returncode == 1
    assert "bad.relations:2: expected 8 numbers" in p.stderr
    assert "Traceback" not in p.stderr


def test_eval_slam_scores_logs_on_relations_files(shared_data, tmp_path):
    from posekit.cli.main import main

    log, rel = shared_data("laser/fr079.clf.bz2"), shared_data("laser/relations/fr079.relations")
    assert main(["-q", "eval-slam", str(log), "--truth", str(rel), "--limit", "300", "--workers", "1",
                 "-o", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "eval-slam/latest/summary.json").read_text())
    assert json.loads((tmp_path / "eval-slam/latest/metrics.json").read_text())["logs"] == 1
    assert (tmp_path / "eval-slam/latest/config.yml").exists()
    row = summary["logs"][0]
    assert row["reference"].endswith("fr079.relations") and row["relations"] > 30
    assert row["trans_mean"] < 0.04 and row["over_0_5_m"] == 0 and row["local_trans_mean"] is not None
    # the written trajectory is the robot's (base_link): 4 cm ahead of the FR079 laser
    from posekit.io.tum import read_tum

    traj = read_tum(tmp_path / "eval-slam/latest/fr079.clf.bz2.tum")
    assert len(traj) == 300
