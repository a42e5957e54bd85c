"""``posekit slam``: results folder on every laser format, a truncated log, Ctrl-C."""

from __future__ import annotations

import bz2
import json

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.io.tum import read_tum
from posekit.mapping.map_io import read_map_server


def _run(args, tmp_path) -> tuple[int, object]:
    rc = main(["slam", *map(str, args), "-o", str(tmp_path)])
    return rc, tmp_path / "slam" / "latest"


@pytest.mark.parametrize("name, limit", [("laser/loop5.log", 150), ("laser/mines_hokuyo/exp1.dat", 120)])
def test_results_folder_on_other_formats(shared_data, tmp_path, name, limit):
    rc, out = _run([shared_data(name), "--limit", limit], tmp_path)
    assert rc == 0
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
    traj = read_tum(out / "trajectory.tum")
    assert len(traj) == limit
    m = json.loads((out / "metrics.json").read_text())
    assert m["scans"] == limit and m["keyframes"] >= 2
    grid = read_map_server(out / "map.yaml")
    assert grid.resolution == pytest.approx(0.05) and (grid.data == 100).sum() > 100
    assert (out / "map.png").stat().st_size > 100
    assert (out / "graph.g2o").read_text().count("VERTEX_SE2") == m["keyframes"]
    for f in ("trajectory.kitti", "odometry.tum", "report.md", "trajectory.png", "closures.csv", "config.yml"):
        assert (out / f).exists(), f
    kf = np.loadtxt(out / "keyframes.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(kf) == m["keyframes"]
    # a keyframe's pose in keyframes.csv is the laser trajectory's pose at that scan
    laser = read_tum(out / "trajectory_laser.tum")
    np.testing.assert_allclose(kf[:, 3:5], laser.positions[kf[:, 1].astype(int), :2], atol=1e-5)
    # trajectory.tum is the robot's base frame: the Mines laser sits 0.145 m ahead of the axle
    mount = 0.145 if "mines" in name else 0.0
    heading = laser.poses[:, :2, 0]  # laser x axis in the world (the mount has no yaw)
    np.testing.assert_allclose(traj.positions[:, :2], laser.positions[:, :2] - mount * heading, atol=1e-5)


def test_truncated_log_is_reported(shared_data, tmp_path):
    with bz2.open(shared_data("laser/intel.clf.bz2"), "rt") as fh:
        lines = [next(fh) for _ in range(900)]
    cut = tmp_path / "cut.clf"
    last = next(i for i in range(len(lines) - 1, 0, -1) if lines[i].startswith("FLASER"))
    cut.write_text("".join(lines[:last]) + lines[last][: len(lines[last]) // 2])
    rc, out = _run([cut], tmp_path / "runs")
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["reader_skipped"].get("truncated last line") == 1
    assert any("ends inside its last line" in msg for msg in m["messages"])


def test_ctrl_c_leaves_a_consistent_folder(shared_data, tmp_path, monkeypatch):
    from posekit.slam.pipeline import SlamPipeline

    real = SlamPipeline.process

    def process(self, index, *args, **kwargs):
        if index == 90:
            raise KeyboardInterrupt
        return real(self, index, *args, **kwargs)

    monkeypatch.setattr(SlamPipeline, "process", process)
    rc, out = _run([shared_data("laser/loop5.log")], tmp_path)
    assert rc == 130
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and status["scans_processed"] == 90
    assert len(read_tum(out / "trajectory.tum")) == 90
    assert json.loads((out / "metrics.json").read_text())["interrupted"] is True
    assert "interrupted" in (out / "report.md").read_text()
    assert not list(out.glob("*.tmp*"))  # atomic writes leave no partial files


@pytest.mark.slow
def test_real_sigint_stops_at_a_scan_boundary(shared_data, tmp_path):
    """A real Ctrl-C (SIGINT) in the middle of the run: exit 130, every file of the folder written
    for the scans processed so far (the first Ctrl-C is honoured between two scans)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "posekit", "-q", "slam", str(shared_data("laser/intel.clf.bz2")),
                             "--limit", "5000", "-o", str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("slam/*/config.yml")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # inside the SLAM loop (5,000 scans take ~10 s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    out = tmp_path / "slam" / "latest"
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and 0 < status["scans_processed"] < 5000
    assert len(read_tum(out / "trajectory.tum")) == status["scans_processed"]
    assert (out / "map.png").exists() and (out / "report.md").exists()


def test_truth_corrected_log_and_no_plot(shared_data, tmp_path, capsys):
    """--truth with a GMapping-corrected log gives the diagnostic (what --reference gave); --no-plot
    leaves the figures out but still writes the map (map.pgm + map.yaml are data)."""
    ref = shared_data("laser/radish_corrected/intel-corrected.log.gz")
    rc, out = _run([shared_data("laser/intel.clf.bz2"), "--limit", 300, "--truth", ref, "--no-plot"], tmp_path)
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["evaluation"]["reference"] == str(ref) and 0 < m["evaluation"]["trans_mean"] < 0.2
    assert "kummerle" not in m
    assert "Kümmerle relation error" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert {"map.pgm", "map.yaml", "config.yml", "metrics.json", "report.md"} <= names
    assert not {n for n in names if n.endswith(".png")}, names
    assert "![map]" not in (out / "report.md").read_text()


def test_missing_truth_fails_before_the_run(shared_data, tmp_path):
    rc, _ = _run([shared_data("laser/loop5.log"), "--truth", tmp_path / "nope.relations"], tmp_path)
    assert rc == 1
    assert not (tmp_path / "slam").exists()


def test_slam_records_the_log_path_resolved(shared_data, tmp_path, monkeypatch):
    (tmp_path / "loop5.log").write_bytes(shared_data("laser/loop5.log").read_bytes())
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "slam", "loop5.log", "--limit", "20", "-o", "out", "--no-plot"]) == 0
    metrics = json.loads((tmp_path / "out" / "slam" / "latest" / "metrics.json").read_text())
    assert metrics["log"] == str((tmp_path / "loop5.log").resolve())
