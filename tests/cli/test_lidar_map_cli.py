"""``posekit lidar-map``: a tiny simulated lap that closes, the real MulRan scans (no revisit), bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.geometry.se3 import se3_inverse
from posekit.io.tum import read_tum, write_tum
from posekit.sim.rover_lidar import RoverLidarConfig, SpinningLidarConfig, simulate_rover_run
from posekit.types.trajectory import Trajectory


def _write_pcd(path, points: np.ndarray, times: np.ndarray) -> None:
    """Binary PCD with x y z and a per-point ``time`` field (s from the scan's stamp)."""
    data = np.column_stack([points, times]).astype(np.float32)
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z time\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
              f"WIDTH {len(data)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(data)}\nDATA binary\n")
    path.write_bytes(header.encode() + data.tobytes())


@pytest.fixture(scope="module")
def tiny_lap(tmp_path_factory):
    """[SIMULATED] 115 scans of a 41 m lap at 4 m/s with a 16 x 360 ray LiDAR: it passes the start again."""
    cfg = RoverLidarConfig(scans=115, path_radius=6.0, speed=4.0,
                           lidar=SpinningLidarConfig(channels=16, azimuth_steps=360))
    run = simulate_rover_run(cfg, seed=3)
    folder = tmp_path_factory.mktemp("lap")
    for k, (pts, rel) in enumerate(zip(run.scans, run.point_times)):
        _write_pcd(folder / f"{k:04d}.pcd", pts, rel)
    (folder / "times.txt").write_text("".join(f"{t:.6f}\n" for t in run.times))
    truth = folder.parent / "lap_truth.tum"
    write_tum(Trajectory(run.times, run.T_world_sensor), truth)
    return folder, truth


@pytest.mark.slow
def test_lidar_map_closes_the_simulated_lap(tiny_lap, tmp_path):
    folder, truth = tiny_lap
    code = main(["-q", "lidar-map", str(folder), "--truth", str(truth), "-o", str(tmp_path),
                 "--set", "odometry.max_range=40"])
    assert code == 0
    run = tmp_path / "lidar-map" / "latest"
    names = {p.name for p in run.iterdir()}
    assert {"trajectory.tum", "trajectory.kitti", "graph.g2o", "keyframes.tum", "trajectory_odometry.tum",
            "loops.csv", "map.ply", "map.pcd", "height_map.yaml", "height_map.pgm", "height_map_confidence.pgm",
            "height_map.png", "trajectory.png", "report.md", "config.yml", "metrics.json", "status.json"} <= names
    m = json.loads((run / "metrics.json").read_text())
    assert m["scans"] == 115 and m["failures"] == 0 and m["keyframes"] >= 15
    # the lap closes: loops found near the start, verified and accepted; none injected
    assert m["loops_proposed"] >= m["loops_verified"] >= m["loops_accepted"] >= 3
    assert m["loops_injected"] == 0
    rows = list(csv.DictReader((run / "loops.csv").open()))
    assert len(rows) == m["loops_proposed"] and all(float(r["separation_m"]) > 30.0 for r in rows)
    # the lap's end relative to the first keyframe (what a closure constrains), against the truth: on
    # this short lap the odometry alone is within a few cm, about a loop edge's own error (sparse
    # 16-beam submaps: 5-10 cm, 0.5-1 deg), so the closures must keep it there, not improve it
    kf0 = int(np.searchsorted(np.loadtxt(run / "trajectory.tum")[:, 0], np.loadtxt(run / "keyframes.tum")[0, 0]))
    ref = read_tum(truth).as_se3().poses
    for name in ("trajectory.tum", "trajectory_odometry.tum"):
        est = read_tum(run / name).as_se3().poses
        rel_est, rel_ref = se3_inverse(est[kf0]) @ est[-1], se3_inverse(ref[kf0]) @ ref[-1]
        assert np.linalg.norm(rel_est[:3, 3] - rel_ref[:3, 3]) < 0.15, name
    assert m["ate_rmse_m"] < 0.3 and m["truth_poses_matched"] >= 114  # the last mid-sweep time may pass the end
    assert len(np.loadtxt(run / "trajectory.tum")) == 115  # every scan, corrected
    g2o = (run / "graph.g2o").read_text().splitlines()
    assert sum(line.startswith("VERTEX_SE3:QUAT") for line in g2o) == m["keyframes"]
    # odometry edges and every verified loop (the back-end's verdict is in loops.csv)
    assert sum(line.startswith("EDGE_SE3:QUAT") for line in g2o) == m["keyframes"] - 1 + m["loops_verified"]
    assert json.loads((run / "status.json").read_text())["state"] == "complete"


@pytest.mark.slow
def test_lidar_map_on_mulran_scans_finds_no_false_loop(tmp_path, shared_data):
    folder = shared_data("lidar3d/mulran_riverside02_keyframes")
    # 12 real scans (about 90 m of road, no revisit): every one registered, no loop proposed or accepted
    code = main(["-q", "lidar-map", str(folder), "--limit", "12", "-o", str(tmp_path), "--no-plot",
                 "--set", "map_voxel=0.5"])
    assert code == 0
    run = tmp_path / "lidar-map" / "latest"
    m = json.loads((run / "metrics.json").read_text())
    assert m["scans"] == 12 and m["failures"] == 0 and m["loops_accepted"] == 0
    assert m["keyframes"] >= 5 and 0.0 < m["map_crispness_m"] < 0.3
    assert (run / "height_map.pgm").is_file() and (run / "map.pcd").is_file()


def test_lidar_map_bad_input_is_lidar_odometry_s(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["-q", "lidar-map", str(empty), "-o", str(tmp_path)]) == 1
    assert "empty" in capsys.readouterr().err
    folder = tmp_path / "scans"
    folder.mkdir()
    for k in range(3):
        _write_pcd(folder / f"{k}.pcd", np.full((50, 3), np.nan), np.zeros(50))
    (folder / "times.txt").write_text("0.0\n0.2\n0.1\n")  # not increasing: a format error naming the line
    assert main(["-q", "lidar-map", str(folder), "-o", str(tmp_path)]) == 1
    assert "times.txt" in capsys.readouterr().err
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")  # all points NaN: nothing to map
    assert main(["-q", "lidar-map", str(folder), "-o", str(tmp_path)]) == 1
    assert "no registered scan" in capsys.readouterr().err
