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


@pytest.mark.slow
def test_lidar_odometry_reads_the_odometry_prior_beside_the_scans(tmp_path, capsys):
    from posekit.sim.rover_export import write_rover_scan_folder
    from posekit.sim.rover_lidar import RoverLidarConfig, simulate_rover_run

    cfg = RoverLidarConfig(scans=30)
    folder = write_rover_scan_folder(simulate_rover_run(cfg, seed=3), tmp_path / "rover", cfg)
    truth = folder / "truth.tum"
    args = ["-q", "lidar-odometry", str(folder), "-o", str(tmp_path), "--no-plot", "--truth", str(truth),
            "--set", "odometry.max_range=40"]
    assert main(args) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["prior"] == str(folder / "odometry.tum") and m["prior_scans"] == 29 and m["failures"] == 0
    assert m["truth_poses_matched"] == 30
    with_prior = m["ate_rmse_m"]
    assert main(args + ["--no-prior"]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["prior"] is None and m["prior_scans"] == 0
    # 6 m of the rover (seed 3 measures 3.4 cm with the prior, 4.3 cm without): the odometry prior
    # (initial guess and deskewing) helps from the first metres on
    assert with_prior < 0.05 and with_prior < 0.9 * m["ate_rmse_m"]
    bad = tmp_path / "bad_odometry.tum"
    bad.write_text("0.0 0 0 0 0 0 0 1\n")  # one pose: no increment
    capsys.readouterr()
    assert main(args + ["--odometry", str(bad)]) == 1
    assert "bad_odometry.tum" in capsys.readouterr().err
    assert main(args + ["--odometry", str(tmp_path / "missing.tum")]) == 1
    assert "missing.tum: no such odometry file" in capsys.readouterr().err


def test_lidar_odometry_counts_empty_scans_and_out_of_order_stamps(tmp_path):
    pytest.importorskip("rosbags")
    from posekit.io.rosbag_pointcloud import write_point_cloud_bag

    rng = np.random.default_rng(1)
    floor = np.column_stack([rng.uniform(-15, 15, (6000, 2)), np.full(6000, -1.5)])
    wall = np.column_stack([rng.uniform(-15, 15, 2000), np.full(2000, 9.0), rng.uniform(-1.5, 3, 2000)])
    world = np.concatenate([floor, wall, wall[:, [1, 0, 2]], wall * [1, -1, 1]])
    scans = [world - [0.1 * k, 0, 0] for k in range(6)]
    bag = tmp_path / "jumbled.bag"
    # the 4th message repeats the 3rd's stamp (a bag plays in time order): skipped, counted as out_of_order
    write_point_cloud_bag(bag, [1.0, 1.1, 1.2, 1.2, 1.3, 1.4], scans)
    assert main(["-q", "lidar-odometry", str(bag), "-o", str(tmp_path), "--no-plot"]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["status_counts"]["out_of_order"] == 1 and m["scans_processed"] == 5 and m["skipped"] == 1
    assert m["failure_reasons"] == {"time stamp not after the previous scan": 1}
    # wheel odometry from a bag's nav_msgs/Odometry topic as the prior (--odometry)
    from posekit.io.rosbag import write_odometry
    from posekit.types.trajectory import Trajectory

    t = np.linspace(0.9, 1.5, 13)
    moving = np.tile(np.eye(4), (len(t), 1, 1))
    moving[:, 0, 3] = t - 1.0  # 1 m/s along x: 0.1 m per scan, as the scans move
    write_odometry(Trajectory(t, moving), tmp_path / "wheels.bag")
    assert main(["-q", "lidar-odometry", str(bag), "-o", str(tmp_path), "--no-plot",
                 "--odometry", str(tmp_path / "wheels.bag")]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["prior"] == str(tmp_path / "wheels.bag") and m["prior_scans"] == 4 and m["failures"] == 0
    tum = np.loadtxt(tmp_path / "lidar-odometry" / "latest" / "trajectory.tum")
    # 0.523 m: the prior's term in the young map's registration ties each pose to the previous one
    # plus the increment, so this coarse scene's first registration error (3 cm at 1.5 m source
    # voxels, corrected later without the term: 0.499 m) carries over
    assert tum[-1, 1] == pytest.approx(0.5, abs=0.03)
    # a scan folder with an empty .bin (0 points) and an all-NaN one: both skipped and counted
    folder = tmp_path / "bins"
    folder.mkdir()
    for k, pts in enumerate(scans):
        if k == 2:
            pts = np.zeros((0, 3))
        elif k == 4:
            pts = np.full((50, 3), np.nan)
        np.column_stack([pts, np.ones(len(pts))]).astype("<f4").tofile(folder / f"{k:06d}.bin")
    assert main(["-q", "lidar-odometry", str(folder), "-o", str(tmp_path), "--no-plot"]) == 0
    m = json.loads((tmp_path / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert m["skipped"] == 2 and m["nonfinite_points_dropped"] == 50 and m["failures"] == 0
    rows = list(csv.DictReader((tmp_path / "lidar-odometry" / "latest" / "diagnostics.csv").open()))
    assert [r["status"] for r in rows] == ["first", "ok", "skipped", "ok", "skipped", "ok"]
    tum = np.loadtxt(tmp_path / "lidar-odometry" / "latest" / "trajectory.tum")
    assert tum[5, 1] == pytest.approx(0.5, abs=0.02)  # the walls and floor moved 0.1 m per scan


@pytest.mark.slow
def test_simulate_rover_writes_a_scan_folder_the_odometry_reads(tmp_path, capsys):
    from posekit.io.scan_folder import open_scan_folder
    from posekit.io.tum import read_tum

    out = tmp_path / "rover"
    assert main(["simulate-rover", str(out), "--seed", "2", "--scans", "3"]) == 0
    assert "3 scans (" in " ".join(capsys.readouterr().out.split())
    folder = open_scan_folder(out)
    frames = [folder.frame(k) for k in range(3)]
    # sweep starts in times.txt, the frame time moved to the middle of the sweep (0.05 s + 0.1 s k)
    np.testing.assert_allclose([f.time for f in frames], [0.05, 0.15, 0.25], atol=1e-3)
    assert all(f.point_times is not None and np.ptp(f.point_times) == pytest.approx(0.1, abs=0.01) for f in frames)
    truth, odometry = read_tum(out / "truth.tum"), read_tum(out / "odometry.tum")
    assert truth.timestamps[0] == 0.0 and truth.timestamps[-1] >= frames[-1].time
    assert len(odometry) == 31  # 100 Hz over the 0.3 s of sweeps
    # the odometry starts at the truth (but for its tilt error at 1 m above the chassis) and drifts by
    # slip (3 % bias + 5 % varying): cm after 0.6 m
    gap = np.linalg.norm(odometry.positions[-1] - truth.interpolate([odometry.timestamps[-1]]).positions[0])
    assert np.allclose(odometry.positions[0], truth.positions[0], atol=0.01) and 0.005 < gap < 0.15
    assert main(["simulate-rover", str(out), "--scans", "3"]) == 1  # will not overwrite scans
    assert "already holds .ply scans" in capsys.readouterr().err
