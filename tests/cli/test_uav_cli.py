"""``posekit simulate-uav``, ``posekit fly`` and ``posekit demo`` end to end, on short flights."""

from __future__ import annotations

import json
import shutil
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

from posekit.apps.fly import FlySummary, run_fly
from posekit.apps.uav_mission import FaultName, WorldName
from posekit.cli import cmd_demo
from posekit.cli.main import build_parser, main
from posekit.config import config_to_dict
from posekit.uav.pipeline import EstimatorConfig
from posekit.uav.pose_ekf import PoseEkfConfig

#: Seconds of the office mission flown by the fly and the demo tests (take-off and the first
#: stretch); every fault scenario starts later, so ``--fault`` here checks the plumbing only.
SHORT, DEMO = "12", "30"


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory) -> Path:
    """A short simulated office flight with a laser dropout, written by ``posekit simulate-uav``."""
    log = tmp_path_factory.mktemp("uav") / "short.uavlog"
    assert main(["simulate-uav", str(log), "--duration", SHORT, "--set", "seed=1", "-q"]) == 0
    return log


def _run_folder(output: Path, command: str) -> Path:
    folder = (output / command / "latest").resolve()
    assert (folder / "config.yml").is_file() and (folder / "metrics.json").is_file()
    assert json.loads((folder / "status.json").read_text())["state"] == "complete"
    return folder


def test_simulate_uav_writes_the_log(flight_log):
    meta = yaml.safe_load((flight_log / "meta.yaml").read_text())
    assert meta["world"] == "office" and meta["seed"] == 1 and meta["fault"] == "none"
    for name in ("imu.txt", "baro.txt", "laser_times.npy", "laser_ranges.npy", "groundtruth.tum"):
        assert (flight_log / name).is_file()


def test_fly_scores_the_log_and_skips_the_figures(flight_log, tmp_path, capsys):
    assert main(["fly", str(flight_log), "-o", str(tmp_path), "--no-plot", "--set", "ekf.engine=numpy"]) == 0
    assert "horizontal ATE" in capsys.readouterr().out
    folder = _run_folder(tmp_path, "fly")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["log"] == str(flight_log) and metrics["world"] == "office"
    assert metrics["errors"]["horizontal_ate_rmse"] < 0.02  # m; about 4 mm on this flight
    assert metrics["errors"]["altitude_rmse"] < 0.02
    assert metrics["errors"]["storeys_detected"] == metrics["errors"]["storeys_true"] == 1
    # config.yml holds the settings the run used: the defaults with the --set applied
    assert yaml.safe_load((folder / "config.yml").read_text()) == config_to_dict(EstimatorConfig(ekf=PoseEkfConfig(engine="numpy")))
    assert not list(folder.glob("*.png"))
    assert "Figures were skipped" in (folder / "report.md").read_text()
    assert (folder / "trajectory.tum").is_file() and (folder / "map_level0.pgm").is_file()
    assert "origin alignment in the plane" in (folder / "report.md").read_text()
    # groundtruth.tum is in the estimate's frame: an unaligned APE gives the report's errors
    assert main(["-q", "traj", str(folder / "trajectory.tum"), "--truth", str(folder / "groundtruth.tum"),
                 "-o", str(tmp_path), "--no-plot"]) == 0
    ape = json.loads((_run_folder(tmp_path, "traj") / "metrics.json").read_text())["estimates"]["trajectory"]
    e = metrics["errors"]
    assert ape["compared"] == len(np.loadtxt(folder / "trajectory.tum"))
    assert ape["rmse"] == pytest.approx(np.hypot(e["horizontal_ate_rmse"], e["altitude_rmse"]), rel=1e-6)


def test_fly_without_ground_truth(flight_log, tmp_path):
    log = tmp_path / "no_truth.uavlog"
    shutil.copytree(flight_log, log)
    (log / "groundtruth.tum").unlink()
    summary = run_fly(log=log, output=tmp_path / "runs", plot=False)
    assert isinstance(summary, FlySummary) and summary.errors is None and summary.scans > 100
    assert summary.results == _run_folder(tmp_path / "runs", "fly")
    assert "errors" not in json.loads((summary.results / "metrics.json").read_text())
    assert "No ground truth" in (summary.results / "report.md").read_text()


@pytest.mark.slow
def test_demo_short_mission_with_figures(tmp_path):
    saved = tmp_path / "demo.uavlog"
    argv = ["demo", "--duration", DEMO, "--fault", "imu_bias", "--write", str(saved),
            "--set", "ekf.accel_noise=0.2", "-o", str(tmp_path), "-q"]
    assert main(argv) == 0
    folder = _run_folder(tmp_path, "demo")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert (metrics["world"], metrics["seed"], metrics["faults"]) == ("office", 0, "imu_bias")
    assert metrics["errors"]["horizontal_ate_rmse"] < 0.02
    assert metrics["errors"]["yaw_max_deg"] < 1.0
    assert metrics["timings"]["simulation_s"] > 0
    assert yaml.safe_load((folder / "config.yml").read_text()) == config_to_dict(EstimatorConfig())
    pngs = {p.name for p in folder.glob("*.png")}
    assert {"trajectory_3d.png", "altitude_and_errors.png", "map_level0.png"} <= pngs
    assert all(f"![{name}]({name})" in (folder / "report.md").read_text() for name in pngs)
    assert (saved / "meta.yaml").is_file()


def test_mission_options_are_spelled_as_in_config_files(tmp_path):
    assert cmd_demo.WORLDS == typing.get_args(WorldName)
    assert cmd_demo.FAULTS == typing.get_args(FaultName)
    parser = build_parser()
    assert parser.parse_args(["demo", "--fault", "mirror-occluded"]).fault == "mirror_occluded"  # the old spelling
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["demo", "--fault", "smoke"])
    assert exc.value.code == 2
    # a bad setting is a posekit error (exit 1), and nothing is written
    assert main(["simulate-uav", str(tmp_path / "x.uavlog"), "--set", "fault=smoke", "-q"]) == 1
    assert not (tmp_path / "x.uavlog").exists()



def test_ctrl_c_in_fly_writes_the_scans_so_far(flight_log, tmp_path, monkeypatch):
    """The first Ctrl-C stops the estimator after the current scan: exit 130, the folder marked
    interrupted, trajectory and ground truth of the scans processed written and scored.  (The
    signal handling itself is util.interrupt's, tested with real signals on slam and odometry; here a
    stop request that fires after 150 scans stands in for it.)"""
    import contextlib

    import posekit.apps.fly as fly_app

    @contextlib.contextmanager
    def stop_after_150(message):
        calls = {"n": 0}

        def stop():
            calls["n"] += 1
            return calls["n"] >= 150

        yield stop

    monkeypatch.setattr(fly_app, "graceful_interrupt", stop_after_150)
    assert main(["-q", "fly", str(flight_log), "--no-plot", "-o", str(tmp_path)]) == 130
    run = (tmp_path / "fly" / "latest").resolve()
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "interrupted" and status["scans_processed"] == 150
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["interrupted"] is True
    rows = [line for line in (run / "trajectory.tum").read_text().splitlines() if line and not line.startswith("#")]
    truth = [line for line in (run / "groundtruth.tum").read_text().splitlines() if line and not line.startswith("#")]
    assert len(rows) == 150 == len(truth)
    assert metrics["errors"]["horizontal_ate_rmse"] < 0.05
