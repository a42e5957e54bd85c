"""``posekit odometry``: the results folder on a real log (first scans only)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from posekit.cli.main import main


@pytest.mark.parametrize(("log_name", "source", "extra"), [
    ("laser/intel.clf.bz2", "scan records", []),
    ("laser/loop5.log", "scan records", ["--mode", "scan_to_scan", "--matcher", "point_to_point", "--search", "kdtree"]),
    ("laser/loop5.log", "scan records", ["--fusion", "ci", "--search", "boxing", "--set", "local_map.buffer_scans=5"]),
])
def test_odometry_cli_writes_results_folder(tmp_path, shared_data, log_name, source, extra):
    log = shared_data(log_name)
    code = main(["-q", "odometry", str(log), "--limit", "60", "-o", str(tmp_path), "--plot-scans", "20", *extra])
    assert code == 0
    run = tmp_path / "odometry" / "latest"
    names = {p.name for p in run.iterdir()}
    assert {"trajectory.tum", "trajectory.kitti", "diagnostics.csv", "trajectory.png", "config.yml",
            "metrics.json", "status.json"} <= names
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["scans"] == 60 and metrics["odometry_source"] == source
    assert sum(metrics["status_counts"].values()) == 60
    rows = list(csv.DictReader((run / "diagnostics.csv").open()))
    assert len(rows) == 60 and rows[0]["status"] == "first"
    tum = np.loadtxt(run / "trajectory.tum")
    assert tum.shape[1] == 8 and len(tum) >= 59  # repeated scan time stamps are dropped
    # TUM pose = diagnostics pose (same run, same numbers)
    by_time = {float(r["time"]): (float(r["x"]), float(r["y"])) for r in rows}
    for t, x, y in tum[:10, :3]:
        assert by_time[t] == pytest.approx((x, y), abs=1e-9)
    assert (run / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((run / "status.json").read_text())["state"] == "complete"
    cfg_text = (run / "config.yml").read_text()
    if "--fusion" in extra:
        assert "fusion: ci" in cfg_text and "buffer_scans: 5" in cfg_text


def test_odometry_cli_config_round_trip_and_bad_setting(tmp_path, shared_data):
    log = shared_data("laser/loop5.log")
    assert main(["-q", "odometry", str(log), "--limit", "30", "-o", str(tmp_path)]) == 0
    cfg = tmp_path / "odometry" / "latest" / "config.yml"
    assert main(["-q", "odometry", str(log), "--limit", "30", "-o", str(tmp_path / "b"), "--config", str(cfg)]) == 0
    assert main(["-q", "odometry", str(log), "-o", str(tmp_path), "--set", "local_map.nonsense=1"]) == 1


def test_odometry_cli_no_plot_skips_the_figure(tmp_path, shared_data):
    log = shared_data("laser/loop5.log")
    assert main(["-q", "odometry", str(log), "--limit", "30", "-o", str(tmp_path), "--no-plot"]) == 0
    run = tmp_path / "odometry" / "latest"
    names = {p.name for p in run.iterdir()}
    assert "trajectory.png" not in names
    assert {"trajectory.tum", "diagnostics.csv", "config.yml", "metrics.json", "status.json"} <= names


def test_odometry_cli_records_the_log_path_resolved(tmp_path, shared_data, monkeypatch):
    (tmp_path / "loop5.log").write_bytes(shared_data("laser/loop5.log").read_bytes())
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "odometry", "loop5.log", "--limit", "10", "-o", "out", "--no-plot"]) == 0
    metrics = json.loads((tmp_path / "out" / "odometry" / "latest" / "metrics.json").read_text())
    assert metrics["log"] == str((tmp_path / "loop5.log").resolve())
