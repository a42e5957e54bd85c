"""Results folders record their inputs resolved (issue 23 review): ``lidar-odometry``'s ``input``
typed relative to the working folder is stored absolute, so ``posekit view`` finds it from anywhere."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posekit.cli.main import main


def test_lidar_odometry_records_the_input_resolved(tmp_path, monkeypatch):
    pytest.importorskip("rosbags", reason="rosbags (the ros extra) is not installed")
    from posekit.io.rosbag_pointcloud import write_point_cloud_bag

    rng = np.random.default_rng(0)
    floor = np.column_stack([rng.uniform(-15, 15, (4000, 2)), np.full(4000, -1.5)])
    wall = np.column_stack([rng.uniform(-15, 15, 1500), np.full(1500, 12.0), rng.uniform(0, 4, 1500)])
    world = np.concatenate([floor, wall, wall[:, [1, 0, 2]], wall * [1, -1, 1]])
    (tmp_path / "data").mkdir()
    write_point_cloud_bag(tmp_path / "data" / "drive.bag", [1.0 + 0.1 * k for k in range(3)],
                          [world - [0.1 * k, 0, 0] for k in range(3)])
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "lidar-odometry", "data/drive.bag", "-o", "out", "--no-plot"]) == 0
    metrics = json.loads((tmp_path / "out" / "lidar-odometry" / "latest" / "metrics.json").read_text())
    assert metrics["input"] == str((tmp_path / "data" / "drive.bag").resolve())
