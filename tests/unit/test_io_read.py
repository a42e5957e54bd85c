"""``posekit.io.read``: every format detected on a tiny hand-written or generated file, the object
its own reader returns, and round trips through the writers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posekit import io
from posekit.errors import FormatError
from posekit.geometry.se2 import se2_from_xytheta
from posekit.types.cloud import PointCloud, TriangleMesh
from posekit.types.laserlog import LaserLog, PoseRelations
from posekit.types.posegraph import PoseGraph
from posekit.types.trajectory import Trajectory

CARMEN = """\
# a hand-written CARMEN log: two FLASER scans of 3 beams, two ODOM lines
ODOM 0.0 0.0 0.0 0 0 0 100.00 host 100.00
FLASER 3 1.0 2.0 3.0 0.0 0.0 0.0 0.0 0.0 0.0 100.05 host 100.05
ODOM 0.5 0.0 0.1 0 0 0 100.10 host 100.10
FLASER 3 1.5 2.5 3.5 0.5 0.0 0.1 0.5 0.0 0.1 100.15 host 100.15
"""


def _trajectory(rng, n=20, dim=3) -> Trajectory:
    t = 1000.0 + np.arange(n) * 0.1
    if dim == 2:
        xy = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        return Trajectory.from_xytheta(t, np.c_[xy, rng.uniform(-3, 3, n)])
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return Trajectory.from_positions_quat_xyzw(t, rng.normal(size=(n, 3)), q)


def _graph2d(rng, n=6) -> PoseGraph:
    poses = se2_from_xytheta(np.c_[np.arange(n, dtype=float), rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)])
    edges = [(i, i + 1) for i in range(n - 1)] + [(0, n - 1)]
    meas = np.array([np.linalg.inv(poses[i]) @ poses[j] for i, j in edges])
    info = np.tile(np.diag([10.0, 10.0, 100.0]), (len(edges), 1, 1))
    return PoseGraph(dim=2, ids=np.arange(n), poses=poses, edges=np.array(edges), measurements=meas,
                     information=info, is_loop=np.array([False] * (n - 1) + [True]))


def test_carmen_log_reads_as_a_laser_log_and_round_trips(tmp_path):
    path = tmp_path / "tiny.clf"
    path.write_text(CARMEN, encoding="utf-8")
    log = io.read(path)
    assert isinstance(log, LaserLog) and len(log.scans) == 2
    np.testing.assert_allclose(log.scans[1].scan.ranges, [1.5, 2.5, 3.5])
    assert log.scans[1].ipc_ts == pytest.approx(100.15)
    odom = io.read(path, kind="trajectory")  # the kind asked for
    assert isinstance(odom, Trajectory) and len(odom) >= 2
    io.write_carmen(log, tmp_path / "again.log")  # .log: CARMEN told from DP-SLAM by its contents
    again = io.read(tmp_path / "again.log")
    assert isinstance(again, LaserLog)
    np.testing.assert_allclose([r.scan.ranges for r in again.scans], [r.scan.ranges for r in log.scans])


def test_dpslam_and_mines_logs(tmp_path):
    dp = tmp_path / "loop.log"
    dp.write_text("Odometry 0.0 0.0 0.0\nLaser 3 1.0 2.0 3.0\nOdometry 0.1 0.0 0.0\nLaser 3 1.1 2.1 3.1\n")
    log = io.read(dp)
    assert isinstance(log, LaserLog) and len(log.scans) == 2
    np.testing.assert_allclose(log.scans[1].scan.ranges, [1.1, 2.1, 3.1])
    line = " ".join(["1000", "0", "10", "20"] + ["0"] * 21 + ["1500"] * 682)  # 707 numbers, ranges in mm
    mines = tmp_path / "exp.dat"
    mines.write_text(line + "\n" + line.replace("1000 0 10 20", "2000 0 30 40", 1) + "\n")
    hokuyo = io.read(mines)
    assert isinstance(hokuyo, LaserLog) and len(hokuyo.scans) == 2
    assert np.nanmax(hokuyo.scans[0].scan.ranges) == pytest.approx(1.5)


@pytest.mark.parametrize("name, writer", [("est.tum", io.write_tum), ("est.txt", io.write_tum),
                                          ("est.kitti", io.write_kitti), ("poses.txt", io.write_kitti)])
def test_trajectories_round_trip(tmp_path, rng, name, writer):
    traj = _trajectory(rng)
    writer(traj, tmp_path / name)
    back = io.read(tmp_path / name)
    assert isinstance(back, Trajectory) and len(back) == len(traj)
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-6)


@pytest.mark.parametrize("name, writer", [("g.g2o", io.write_g2o), ("g_isam.txt", io.write_isam)])
def test_pose_graphs_round_trip(tmp_path, rng, name, writer):
    graph = _graph2d(rng)
    writer(graph, tmp_path / name)
    back = io.read(tmp_path / name)
    assert isinstance(back, PoseGraph) and back.num_nodes == graph.num_nodes
    np.testing.assert_array_equal(back.edges, graph.edges)
    np.testing.assert_allclose(back.measurements, graph.measurements, atol=1e-6)
    np.testing.assert_allclose(back.information, graph.information, rtol=1e-5)


def test_relations_round_trip(tmp_path):
    rel = PoseRelations(t1=np.array([1.0, 2.0]), t2=np.array([1.5, 3.0]),
                        translation=np.array([[0.1, 0.0, 0.0], [0.2, -0.1, 0.0]]),
                        rpy=np.array([[0.0, 0.0, 0.05], [0.0, 0.0, -0.1]]))
    io.write_relations(rel, tmp_path / "log.relations")
    back = io.read(tmp_path / "log.relations")
    assert isinstance(back, PoseRelations)
    np.testing.assert_allclose(back.translation, rel.translation)
    np.testing.assert_allclose(back.rpy, rel.rpy)


@pytest.mark.parametrize("name", ["c.pcd", "c.ply", "c.vtk"])
def test_clouds_round_trip(tmp_path, rng, name):
    cloud = PointCloud(xyz=rng.uniform(-2, 2, (50, 3)))
    {"c.pcd": io.write_pcd, "c.ply": io.write_ply, "c.vtk": io.write_vtk}[name](cloud, tmp_path / name)
    back = io.read(tmp_path / name)
    assert isinstance(back, PointCloud)
    np.testing.assert_allclose(back.xyz, cloud.xyz, atol=1e-6)


@pytest.mark.parametrize("name", ["m.ply", "m.vtk"])
def test_a_file_with_faces_reads_as_a_mesh(tmp_path, name):
    mesh = TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float),
                        np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]))
    (io.write_ply if name.endswith(".ply") else io.write_vtk)(mesh, tmp_path / name)
    back = io.read(tmp_path / name)
    assert isinstance(back, TriangleMesh)
    np.testing.assert_array_equal(np.asarray(back.faces), np.asarray(mesh.faces))
    assert isinstance(io.read(tmp_path / name, kind="pointcloud"), PointCloud)


def test_kitti_bin_and_a_folder_of_scans(tmp_path, rng):
    scans = tmp_path / "seq" / "velodyne"
    scans.mkdir(parents=True)
    records = [rng.normal(size=(30, 4)).astype("<f4") for _ in range(3)]
    for k, rec in enumerate(records):
        rec.tofile(scans / f"{k:06d}.bin")
    (scans / "times.txt").write_text("0.0\n0.1\n0.2\n")
    one = io.read(scans / "000001.bin")
    assert isinstance(one, PointCloud)
    np.testing.assert_allclose(one.xyz, records[1][:, :3], rtol=1e-6)
    folder = io.read(tmp_path / "seq")
    assert isinstance(folder, io.ScanFolder) and len(folder) == 3
    frame = folder.frame(2)
    assert frame.time == pytest.approx(0.2)
    np.testing.assert_allclose(frame.points, records[2][:, :3], rtol=1e-6)


def test_a_map_server_map(tmp_path):
    from posekit.mapping import OccupancyGrid, OccupancyGridConfig
    from posekit.mapping.map_io import read_map_server, write_map_server

    grid = OccupancyGrid(OccupancyGridConfig(resolution=0.1), bounds=(-1.0, -2.0, 2.0, 1.0))
    for _ in range(5):
        grid.insert_scan(np.array([-0.45, -1.45, 0.0]), np.array([2.0]), np.array([0.0]))
    write_map_server(grid, tmp_path / "map.yaml")
    found = io.read(tmp_path / "map.yaml")
    assert isinstance(found, io.MapServerFile)
    assert found.resolution == pytest.approx(0.1) and found.image_path.name == "map.pgm"
    ros = read_map_server(tmp_path / "map.yaml")
    assert found.image.shape == ros.data.shape and found.origin == pytest.approx(ros.origin)
    # the raw image and map_server's interpretation agree: occupied pixels are dark
    occupied = ros.data[::-1] == 100
    assert occupied.any() and (found.image[occupied] < 100).all()


def test_images_and_arrays(tmp_path, rng):
    import cv2

    image = rng.integers(0, 255, (8, 10, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "im.png"), image)  # BGR on disk
    back = io.read(tmp_path / "im.png")
    np.testing.assert_array_equal(back, image[..., ::-1])  # read_image_array: RGB
    np.save(tmp_path / "depth.npy", image[..., 0].astype(np.uint16))
    np.testing.assert_array_equal(io.read(tmp_path / "depth.npy"), image[..., 0])


def test_an_opencv_calibration_round_trips(tmp_path):
    from posekit.types.camera import CameraIntrinsics

    intr = CameraIntrinsics(fx=500.0, fy=510.0, cx=320.0, cy=240.0, width=640, height=480, k1=0.1, k2=-0.05)
    io.write_camera_calibration(tmp_path / "camera.yml", intr)
    back = io.read(tmp_path / "camera.yml")
    assert isinstance(back, io.CameraCalibration)
    got = back.intrinsics
    assert (got.fx, got.fy, got.cx, got.cy, got.k1, got.k2) == (500.0, 510.0, 320.0, 240.0, 0.1, -0.05)


def test_bop_annotations(tmp_path):
    gt = {"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10.0, 20.0, 500.0], "obj_id": 3}]}
    (tmp_path / "scene_gt.json").write_text(json.dumps(gt))
    back = io.read(tmp_path / "scene_gt.json")
    (pose,) = back[0]
    assert pose.obj_id == 3
    np.testing.assert_allclose(pose.T_camera_model[:3, 3], [0.010, 0.020, 0.500])  # mm in the file, m here


def test_ros_bags_read_as_laser_logs_or_odometry(tmp_path, rng):
    pytest.importorskip("rosbags", reason="ROS bags need the [ros] extra")
    log = io.read_carmen(_write(tmp_path / "tiny.clf", CARMEN))
    io.write_laserlog(log, tmp_path / "scans.bag")
    back = io.read(tmp_path / "scans.bag")
    assert isinstance(back, LaserLog) and len(back.scans) == 2
    np.testing.assert_allclose(back.scans[1].scan.ranges, [1.5, 2.5, 3.5], rtol=1e-6)
    odom = _trajectory(rng, dim=2)
    io.write_odometry(odom, tmp_path / "odom.bag")
    only_odometry = io.read(tmp_path / "odom.bag")  # no LaserScan topic: its odometry
    assert isinstance(only_odometry, Trajectory) and len(only_odometry) == len(odom)
    np.testing.assert_allclose(only_odometry.positions[:, :2], odom.positions, atol=1e-9)


def test_a_uav_log_folder(tmp_path):
    from posekit.apps.uav_mission import MissionSettings, simulate_mission  # tests may use any layer
    from posekit.types.uav_log import UavLog

    log, _ = simulate_mission(MissionSettings(duration=2.0))
    folder = io.write_uavlog(log, tmp_path / "short.uavlog")
    back = io.read(folder)
    assert isinstance(back, UavLog)
    np.testing.assert_array_equal(back.imu, log.imu)
    truth = io.read(folder, kind="trajectory")
    assert isinstance(truth, Trajectory) and len(truth) == len(log.ground_truth)


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_unknown_and_missing_files_name_the_file_and_the_formats(tmp_path):
    odd = _write(tmp_path / "notes.xyz", "hello\n")
    with pytest.raises(FormatError) as info:
        io.read(odd)
    message = str(info.value)
    assert str(odd) in message and "carmen" in message and "g2o" in message
    assert "scan_folder" in message or "scan-folder" in message
    with pytest.raises(FormatError, match="no such file"):
        io.read(tmp_path / "absent.g2o")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FormatError, match="folder"):
        io.read(empty)
    with pytest.raises(FormatError, match="unknown format"):
        io.read(odd, fmt="nonsense")


def test_fmt_skips_detection(tmp_path, rng):
    traj = _trajectory(rng)
    io.write_tum(traj, tmp_path / "poses.dat")  # a name no trajectory format claims
    back = io.read(tmp_path / "poses.dat", fmt="tum")
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-6)


def test_the_exports_exist():
    from posekit import graph

    for package in (io, graph):
        missing = [n for n in package.__all__ if not hasattr(package, n)]
        assert not missing, (package.__name__, missing)
    assert set(io.known_formats()) >= {"carmen", "tum", "g2o", "pcd", "ply", "rosbag", "uavlog"}


def test_real_files_of_each_kind(shared_data):
    """The shared recordings: a ROS 1 bag (LaserScan + Odometry), a MulRan folder of scans, a g2o
    graph, a PCL cloud, an OpenCV stereo-calibration XML that is an image list (a plain FileStorage)."""
    pytest.importorskip("rosbags", reason="ROS bags need the [ros] extra")
    bag = io.read(shared_data("laser/rosbag/mit-csail.bag"))
    assert isinstance(bag, LaserLog) and len(bag.scans) == 1988  # SOURCES.md: 1,988 scans
    scans = io.read(shared_data("lidar3d/mulran_riverside02_keyframes"))
    assert isinstance(scans, io.ScanFolder) and len(scans) == 281
    m3500 = io.read(shared_data("posegraph/manhattan_M3500/manhattanOlson3500_g2o.g2o"))
    assert isinstance(m3500, PoseGraph) and m3500.num_nodes == 3500
    milk = io.read(shared_data("clouds/pcl_test/milk.pcd"))
    assert isinstance(milk, PointCloud) and len(milk.xyz) == 13704
    storage = io.read(shared_data("images/opencv_chessboard_calib/stereo_calib.xml"))
    assert isinstance(storage, dict) and "imagelist" in storage
