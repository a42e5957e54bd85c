"""3D LiDAR odometry on real scans: the small_gicp pair (reference alignment) and MulRan keyframes."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.geometry.se3 import se3_inverse, se3_log
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.odometry.lidar3d_local_map import Lidar3dOdometry


@pytest.mark.parametrize(("metric", "t_tol", "r_tol_deg"), [("gicp", 0.06, 0.6), ("point_to_plane", 0.03, 0.3)])
def test_pair_small_gicp_alignment(shared_data, metric, t_tol, r_tol_deg):
    from posekit.io.ply import read_ply_cloud

    folder = shared_data("lidar3d/pair_small_gicp")
    source = read_ply_cloud(folder / "source.ply").xyz
    target = read_ply_cloud(folder / "target.ply").xyz
    T_ref = np.loadtxt(folder / "T_target_source.txt")
    odo = Lidar3dOdometry(Lidar3dOdometryConfig(metric=metric))
    odo.step(0, 0.0, target)
    step = odo.step(1, 0.1, source)  # no motion seen yet: from the identity, 0.5 m / 0.7 deg away
    assert step.status == "ok"
    err = se3_log(se3_inverse(T_ref) @ step.T_world_sensor)
    assert np.linalg.norm(err[:3]) < t_tol
    assert np.degrees(np.linalg.norm(err[3:])) < r_tol_deg


@pytest.mark.slow
def test_mulran_keyframes_first_scans(shared_data):
    from posekit.io.scan_folder import open_scan_folder

    folder = open_scan_folder(shared_data("lidar3d/mulran_riverside02_keyframes"))
    assert len(folder) == 281 and folder.times_path is not None
    shipped = np.loadtxt(folder.path / "optimized_poses.txt").reshape(-1, 3, 4)
    odo = Lidar3dOdometry()
    n = 21
    for k in range(n):
        frame = folder.frame(k)
        assert odo.step(k, frame.time, frame.points).status in ("first", "ok", "retried")
    moved = np.linalg.norm(shipped[n - 1, :, 3] - shipped[0, :, 3])  # ~65 m
    xy = odo.poses[-1][:2, 3]
    # the shipped poses are another system's estimate (no ground truth): agree within 3 % in the plane
    assert np.linalg.norm(xy - (shipped[n - 1, :2, 3] - shipped[0, :2, 3])) < 0.03 * moved
