"""A folder of planar scans written from a real CARMEN log reads back as the log's scans and odometry,
and ``posekit odometry`` / ``posekit slam`` on it give the log's results (issue 23).

Each ``FLASER`` scan of ``mit-csail.clf.bz2`` becomes one ``.pcd`` of its returns (float64 x y 0 in the
laser frame); ``times.txt`` holds the scan times and ``odometry.tum`` the odometry laser pose at
each scan.  Read back, every return lies within 1e-12 m of the log's and the odometry within 1e-12.
The estimators are not bit-stable: moving every beam angle of the log itself by 2.2e-16 rad moves
the 300-scan odometry by up to 0.2 m; so the runs are compared on what they measure: the odometry's
path length, and the Kümmerle relation error of SLAM on the whole log (CLF 0.0264 m, the folder
0.0270 m measured).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from posekit.apps.log_inputs import read_odometry_inputs
from posekit.cli.main import main
from posekit.io.pcd_write import write_pcd
from posekit.io.tum import write_tum
from posekit.types.cloud import PointCloud
from posekit.types.scan import LaserScan
from posekit.types.trajectory import Trajectory


def _returns(scan: LaserScan) -> np.ndarray:
    angles = scan.angle_min + scan.angle_increment * np.arange(scan.beam_count)
    ok = np.isfinite(scan.ranges) & (scan.ranges >= scan.range_min) & (scan.ranges < scan.range_max)
    return np.column_stack([scan.ranges[ok] * np.cos(angles[ok]), scan.ranges[ok] * np.sin(angles[ok])])


def _write_folder(log: Path, out: Path, limit: int | None):
    _, _, inputs = read_odometry_inputs(log, limit=limit)
    (out / "scans").mkdir(parents=True)
    for k, scan in enumerate(inputs.scans):
        xy = _returns(scan)
        write_pcd(PointCloud(xyz=np.column_stack([xy, np.zeros(len(xy))])), out / "scans" / f"{k}.pcd",
                  precision="float64")
    (out / "times.txt").write_text("".join(f"{float(t)!r}\n" for t in inputs.times))
    write_tum(Trajectory.from_xytheta(inputs.times, inputs.odometry_xytheta), out / "odometry.tum")
    return inputs


def _metrics(root: Path, command: str) -> dict:
    return json.loads(((root / command / "latest").resolve() / "metrics.json").read_text())


@pytest.mark.slow
def test_folder_from_a_carmen_log_reads_back_and_odometry_matches(tmp_path, shared_data):
    log = shared_data("laser/mit-csail.clf.bz2")
    original = _write_folder(log, tmp_path / "folder", 300)
    spec, _, inputs = read_odometry_inputs(tmp_path / "folder")
    assert spec.name == "laser_scan_folder" and len(inputs) == 300
    np.testing.assert_array_equal(inputs.times, original.times)
    np.testing.assert_allclose(inputs.odometry_xytheta, original.odometry_xytheta, atol=1e-12)
    for a, b in zip(original.scans, inputs.scans, strict=True):
        np.testing.assert_allclose(_returns(b), _returns(a), atol=1e-12)
        assert b.angle_increment == pytest.approx(a.angle_increment, abs=1e-15)
    for name, source in (("log", log), ("folder", tmp_path / "folder")):
        limit = ["--limit", "300"] if name == "log" else []
        assert main(["-q", "odometry", str(source), *limit, "--no-plot", "-o", str(tmp_path / name)]) == 0
    on_log, on_folder = _metrics(tmp_path / "log", "odometry"), _metrics(tmp_path / "folder", "odometry")
    assert on_folder["format"] == "laser_scan_folder" and on_folder["scans"] == 300
    assert on_log["path_length_m"] == pytest.approx(33.17, abs=0.05)  # measured 33.170 (log), 33.156 (folder)
    assert on_folder["path_length_m"] == pytest.approx(on_log["path_length_m"], rel=0.005)


@pytest.mark.slow
def test_slam_on_the_folder_scores_like_the_clf(tmp_path, shared_data):
    log = shared_data("laser/mit-csail.clf.bz2")
    rel = shared_data("laser/relations/mit-csail.relations")
    _write_folder(log, tmp_path / "folder", None)
    assert main(["-q", "slam", str(tmp_path / "folder"), "--truth", str(rel), "--no-plot", "-o", str(tmp_path)]) == 0
    metrics = _metrics(tmp_path, "slam")
    k = metrics["kummerle"]
    assert metrics["format"] == "laser_scan_folder" and metrics["scans"] == 1988
    assert k["relations"] == 1172 and k["skipped"] == 0 and k["over_threshold"] == 0
    assert k["all"]["trans_mean_m"] == pytest.approx(0.0264, abs=0.001), k["line"]  # the CLF's score
