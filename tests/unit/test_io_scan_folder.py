"""Scan folders (.pcd/.ply/KITTI .bin + times.txt), PointCloud2 bags, and height-map files."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.io.pcd_write import write_pcd
from posekit.io.ply_write import write_ply
from posekit.io.scan_folder import (
    MAX_SWEEP_OFFSET,
    open_scan_folder,
    point_times_from_fields,
    read_kitti_bin,
    sweep_times_from_fields,
)
from posekit.types.cloud import PointCloud


def _bin(path, pts):
    rec = np.column_stack([pts, np.ones(len(pts))]).astype("<f4")
    rec.tofile(path)


def test_kitti_bin_folder_in_natural_order_with_times(tmp_path):
    velo = tmp_path / "velodyne"
    velo.mkdir()
    rng = np.random.default_rng(0)
    scans = {k: rng.normal(size=(20 + k, 3)) for k in (0, 2, 10)}
    for k, pts in scans.items():
        _bin(velo / f"{k}.bin", pts)
    (tmp_path / "times.txt").write_text("0.0\n0.1\n0.25\n")
    folder = open_scan_folder(tmp_path)
    assert [p.name for p in folder.files] == ["0.bin", "2.bin", "10.bin"]  # 2 before 10
    frames = list(folder)
    assert [f.time for f in frames] == [0.0, 0.1, 0.25]
    np.testing.assert_allclose(frames[2].points, scans[10].astype(np.float32), atol=0)
    assert frames[1].point_times is None and frames[1].source == "2.bin"
    assert repr(folder) == f"ScanFolder({str(velo)!r}, 3 scans, times from times.txt)"


def test_pcd_and_ply_with_point_times_and_default_period(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    t_ns = np.linspace(0, 100_000_000, 50).astype(np.uint32)  # Ouster-style t (ns)
    write_pcd(PointCloud(xyz=pts, fields={"t": t_ns}), tmp_path / "000.pcd", encoding="binary")
    write_ply(PointCloud(xyz=pts, fields={"time": np.linspace(0.0, 0.1, 50).astype(np.float32)}),
              tmp_path / "001.ply")
    folder = open_scan_folder(tmp_path, period=0.05)
    f0, f1 = folder.frame(0), folder.frame(1)
    stamps = np.array([0.0, 0.05])  # no times.txt: k * period; the point times count from the stamp
    # the frame time moves to the middle of the sweep, where the point times are centred
    np.testing.assert_allclose([f0.time, f1.time], stamps + 0.05, atol=1e-8)
    np.testing.assert_allclose(f0.point_times, np.linspace(-0.05, 0.05, 50), atol=1e-8)  # ns -> s, centred
    np.testing.assert_allclose(f1.point_times, np.linspace(-0.05, 0.05, 50), atol=1e-7)
    # every point keeps its absolute instant: stamp + field = frame time + point time
    np.testing.assert_allclose(f0.time + f0.point_times, stamps[0] + t_ns * 1e-9, atol=1e-9)
    np.testing.assert_allclose(f1.time + f1.point_times, stamps[1] + np.linspace(0.0, 0.1, 50), atol=1e-7)
    np.testing.assert_allclose(f0.points, pts, atol=1e-6)
    assert [f.index for f in folder.frames_from(1)] == [1]  # --first: the skipped file is not read


def test_point_times_fields():
    assert point_times_from_fields({"intensity": np.zeros(3)}, 3) is None
    np.testing.assert_allclose(point_times_from_fields({"timestamp": np.array([10.0, 10.1, 10.2])}, 3),
                               [-0.1, 0.0, 0.1])
    assert point_times_from_fields({"time": np.zeros(4)}, 3) is None  # wrong length: not this cloud's
    rel, shift = sweep_times_from_fields({"time": np.array([0.0, 0.04, 0.1])}, 3)
    np.testing.assert_allclose(rel + shift, [0.0, 0.04, 0.1])  # relative to the stamp: shift = middle
    assert shift == pytest.approx(0.05)
    big = MAX_SWEEP_OFFSET + 1e6  # an absolute clock: the stamp is not moved
    rel, shift = sweep_times_from_fields({"timestamp": np.array([big, big + 0.1])}, 2)
    assert shift == 0.0
    np.testing.assert_allclose(rel, [-0.05, 0.05], atol=1e-6)
    assert sweep_times_from_fields({"intensity": np.zeros(3)}, 3) == (None, 0.0)


def test_scan_folder_errors(tmp_path):
    with pytest.raises(DataError, match="not a folder"):
        open_scan_folder(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DataError, match="no .pcd/.ply/.bin scan files"):
        open_scan_folder(tmp_path)
    for k in range(3):
        _bin(tmp_path / f"{k:06d}.bin", np.zeros((2, 3)))
    (tmp_path / "times.txt").write_text("0.0\n0.2\n0.1\n")
    with pytest.raises(FormatError, match="increase strictly") as exc:
        open_scan_folder(tmp_path)
    assert exc.value.line == 3
    (tmp_path / "times.txt").write_text("0.0\n0.2\n")
    with pytest.raises(FormatError, match="2 times for 3 scans"):
        open_scan_folder(tmp_path)
    (tmp_path / "bad.bin").write_bytes(b"\0" * 20)
    with pytest.raises(FormatError, match="multiple of 16"):
        read_kitti_bin(tmp_path / "bad.bin")


def test_frames_from_does_not_read_the_skipped_scans(tmp_path):
    (tmp_path / "0.bin").write_bytes(b"\0" * 20)  # malformed: reading it raises
    _bin(tmp_path / "1.bin", np.ones((5, 3)))
    folder = open_scan_folder(tmp_path)
    with pytest.raises(FormatError, match="multiple of 16"):
        folder.frame(0)
    frames = list(folder.frames_from(1))  # --first 1
    assert [f.index for f in frames] == [1] and frames[0].time == pytest.approx(0.1)


def test_scan_file_that_is_a_device_is_refused(tmp_path):
    link = tmp_path / "zero.bin"
    link.symlink_to("/dev/zero")  # np.fromfile would read forever
    with pytest.raises(FormatError, match="not a regular file"):
        read_kitti_bin(link)


@pytest.mark.parametrize("name", ["scans.bag", "scans_ros2"])
def test_point_cloud_bag_round_trip_and_topic_errors(tmp_path, name):
    pytest.importorskip("rosbags")
    from posekit.io.rosbag import write_odometry
    from posekit.io.rosbag_pointcloud import bag_point_cloud_topic, iter_bag_frames, write_point_cloud_bag
    from posekit.types.trajectory import Trajectory

    rng = np.random.default_rng(2)
    scans = [rng.normal(size=(40, 3)) * 5 for _ in range(3)]
    times = [rng.uniform(-0.05, 0.05, 40) for _ in range(3)]
    bag = tmp_path / name
    write_point_cloud_bag(bag, [10.0, 10.1, 10.2], scans, point_times=times, topic="/velodyne_points")
    assert bag_point_cloud_topic(bag) == ("/velodyne_points", 3)
    frames = list(iter_bag_frames(bag))
    stamps = np.array([10.0, 10.1, 10.2])
    mids = np.array([0.5 * (t.astype(np.float32).min() + t.astype(np.float32).max()) for t in times])
    # the frame time is the header stamp moved to the sweep's middle, where the point times are centred
    np.testing.assert_allclose([f.time for f in frames], stamps + mids, atol=1e-7)
    np.testing.assert_allclose(frames[2].points, scans[2], atol=1e-5)
    centred = times[2] - 0.5 * (times[2].min() + times[2].max())
    np.testing.assert_allclose(frames[2].point_times, centred, atol=1e-7)
    np.testing.assert_allclose(frames[2].time + frames[2].point_times, stamps[2] + times[2], atol=1e-6)
    with pytest.raises(DataError, match="'/other' is not a sensor_msgs/msg/PointCloud2 topic"):
        bag_point_cloud_topic(bag, "/other")
    odom = tmp_path / ("odom.bag" if name.endswith(".bag") else "odom_ros2")
    write_odometry(Trajectory(np.array([1.0, 2.0]), np.stack([np.eye(4)] * 2)), odom)
    with pytest.raises(DataError, match=r"no sensor_msgs/msg/PointCloud2 topic .*/odom \(nav_msgs/msg/Odometry\)"):
        bag_point_cloud_topic(odom)


def test_height_map_files_round_trip(tmp_path):
    from posekit.mapping.height_map import HeightMap, HeightMapConfig
    from posekit.mapping.height_map_io import read_height_map, write_height_map

    rng = np.random.default_rng(3)
    xy = rng.uniform(-5, 5, size=(40000, 2))
    z = 0.1 * xy[:, 0] + 0.3
    hm = HeightMap(HeightMapConfig(resolution=0.25))
    hm.add_points(np.column_stack([xy, z]), np.array([0.0, 0.0, 1.0]))
    est = hm.estimate()
    pgm = write_height_map(est, tmp_path / "hm.yaml", min_confidence=3.0)
    assert pgm.read_bytes()[:2] == b"P5" and (tmp_path / "hm_confidence.pgm").exists()
    back = read_height_map(tmp_path / "hm.yaml")
    known = np.isfinite(est.ground)
    np.testing.assert_array_equal(np.isfinite(back.ground), known)
    span = np.nanmax(est.ground) - np.nanmin(est.ground)
    assert np.max(np.abs(back.ground[known] - est.ground[known])) <= span / 65534 + 1e-12  # 16-bit levels
    np.testing.assert_allclose(back.confidence, est.confidence, atol=est.confidence.max() / 255)
    np.testing.assert_array_equal(back.classes, est.classes)
    np.testing.assert_allclose(back.origin_xy, est.origin_xy)


def test_info_formats_list_scan_folders_and_point_cloud_bags():
    from posekit.apps.info import formats

    specs = {s.name: s for s in formats()}
    for name in ("scan_folder", "rosbag", "rosbag2"):
        assert "lidar_scans" in specs[name].readers, name
    assert "odometry.tum" in specs["scan_folder"].description
    assert "PointCloud2" in specs["rosbag"].description
