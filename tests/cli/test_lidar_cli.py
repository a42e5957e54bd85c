"""``posekit lidar-odometry``: the results folder on real scans and on a bag, and its clear errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from posekit.cli.main import main


@pytest.mark.slow
def test_lidar_odometry_cli_on_mulran_scans(tmp_path, shared_data):
    folder = shared_data("lidar3d/mulran_riverside02_keyframes")
    # a KITTI reference pairs row k with scan k of the input: 281 rows, scans 2..7 processed
    code = main(["-q", "lidar-odometry", str(folder), "--first", "2", "--limit", "6", "-o", str(tmp_path),
                 "--truth", str(folder / "optimized_poses.txt"), "--set", "map_voxel=0.5", "--no-plot"])
    assert code == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    shipped = np.loadtxt(folder / "optimized_poses.txt").reshape(-1, 3, 4)
    moved = float(np.linalg.norm(shipped[7, :, 3] - shipped[2, :, 3]))
    assert m["scans_processed"] == 6 and m["truth_poses_matched"] == 6
    assert m["ate_rmse_m"] < 0.02 * moved  # rows 2..7, not 0..5 (those are metres away)
    assert m["map_crispness_truth_poses_m"] > 0
    code = main(["-q", "lidar-odometry", str(folder), "--limit", "8", "-o", str(tmp_path), "--set", "map_voxel=0.5"])
    assert code == 0
    run = tmp_path / "lidar-odometry" / "latest"
    names = {p.name for p in run.iterdir()}
    assert {"trajectory.tum", "trajectory.kitti", "diagnostics.csv", "map.ply", "map.pcd", "height_map.yaml",
            "height_map.pgm", "height_map_confidence.pgm", "height_map.png", "trajectory.png", "report.md",
            "config.yml", "metrics.json", "status.json"} <= names
    m = json.loads((run / "metrics.json").read_text())
    assert m["scans"] == 8 and m["failures"] == 0 and m["status_counts"]["ok"] == 7
    assert 0.0 < m["map_crispness_m"] < 0.3 and m["cpu_per_scan_s"] > 0
    rows = list(csv.DictReader((run / "diagnostics.csv").open()))
    assert [r["status"] for r in rows[:2]] == ["first", "ok"]
    tum = np.loadtxt(run / "trajectory.tum")
    shipped = np.loadtxt(folder / "optimized_poses.txt").reshape(-1, 3, 4)
    # another system's estimate, not truth: agreement within 2 % of the ~30 m driven
    moved = np.linalg.norm(shipped[7, :, 3] - shipped[0, :, 3])
    assert np.linalg.norm(tum[7, 1:4] - (shipped[7, :, 3] - shipped[0, :, 3])) < 0.02 * moved
    assert json.loads((run / "status.json").read_text())["state"] == "complete"


def test_lidar_odometry_cli_bag_and_bad_inputs(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from posekit.io.rosbag import write_odometry
    from posekit.io.rosbag_pointcloud import write_point_cloud_bag
    from posekit.types.trajectory import Trajectory

    rng = np.random.default_rng(0)
    xy = rng.uniform(-15, 15, size=(8000, 2))
    walls = np.column_stack([rng.uniform(-15, 15, 3000), np.full(3000, 12.0), rng.uniform(0, 4, 3000)])
    world = np.concatenate([np.column_stack([xy, np.zeros(len(xy)) - 1.5]), walls,
                            walls[:, [1, 0, 2]], walls * [1, -1, 1]])
    scans = [world - [0.1 * k, 0, 0] for k in range(5)]
    scans[2] = np.full((30, 3), np.nan)  # a scan with nothing valid in it: skipped and counted
    bag = tmp_path / "drive.bag"
    write_point_cloud_bag(bag, [1.0 + 0.1 * k for k in range(5)], scans)
    assert main(["-q", "lidar-odometry", str(bag), "-o", str(tmp_path), "--no-plot", "--metric", "point_to_plane"]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["format"] == "rosbag" and m["topic"] == "/points" and m["skipped"] == 1
    assert m["nonfinite_points_dropped"] == 30 and m["failures"] == 0
    # a TUM reference sampled half a scan off the scans' times is interpolated at them
    ref_t = 0.95 + 0.1 * np.arange(7)
    tum = tmp_path / "ref.tum"
    tum.write_text("".join(f"{t:.6f} {t - 1.0:.6f} 0 0 0 0 0 1\n" for t in ref_t))
    assert main(["-q", "lidar-odometry", str(bag), "-o", str(tmp_path), "--no-plot", "--truth", str(tum)]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["truth_poses_matched"] == 5 and m["ate_rmse_m"] < 0.01
    odom = tmp_path / "odom.bag"
    write_odometry(Trajectory(np.array([1.0, 2.0]), np.stack([np.eye(4)] * 2)), odom)
    capsys.readouterr()
    assert main(["-q", "lidar-odometry", str(odom), "-o", str(tmp_path)]) == 1
    assert "no sensor_msgs/msg/PointCloud2 topic" in capsys.readouterr().err
    not_tum = tmp_path / "poses.txt"
    not_tum.write_text("1.0 0 0 0 0\n2.0 0 0 0 0\n")  # neither TUM nor KITTI's 12 columns
    capsys.readouterr()
    assert main(["-q", "lidar-odometry", str(bag), "-o", str(tmp_path), "--no-plot", "--truth", str(not_tum)]) == 1
    err = capsys.readouterr().err
    assert "poses.txt" in err and "r11" not in err  # the TUM reader's error, not KITTI's
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["-q", "lidar-odometry", str(empty), "-o", str(tmp_path)]) == 1
    assert main(["-q", "lidar-odometry", str(empty), "--from", "nonsense", "-o", str(tmp_path)]) in (1, 2)
