"""ROS 1 / ROS 2 bags: the tests write bags with rosbags' writers and read them back."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from posekit.errors import DataError, FormatError

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from posekit.io import rosbag
from posekit.io.registry import detect

RNG = np.random.default_rng(7)
N_SCANS, N_BEAMS = 4, 9
SCAN_RANGES = RNG.uniform(0.5, 10.0, size=(N_SCANS, N_BEAMS)).astype(np.float32)
SCAN_RANGES[0, 2] = np.inf  # REP-117 no return
SCAN_RANGES[1, 3] = np.nan  # REP-117 invalid
SCAN_RANGES[2, 4] = -np.inf  # REP-117 too close
IMU_W = RNG.normal(size=(5, 3))
IMU_A = RNG.normal(size=(5, 3)) + [0, 0, 9.81]
ODOM_XYZ = np.cumsum(RNG.normal(size=(6, 3)), axis=0)
ODOM_Q = RNG.normal(size=(6, 4))
ODOM_Q /= np.linalg.norm(ODOM_Q, axis=1, keepdims=True)
CLOUD_XYZ = RNG.normal(size=(2, 3, 3)).astype(np.float32)  # organized 3 x 2 (height 2, width 3)
CLOUD_I = RNG.uniform(0, 100, size=(2, 3)).astype(np.float32)
CLOUD_T = np.arange(6, dtype=np.uint32).reshape(2, 3) * 1000


def _header(ts, t: float, frame: str, ros1: bool):
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    sec = int(t)
    stamp = Time(sec=sec, nanosec=round((t - sec) * 1e9))
    return Header(seq=0, stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)


def _messages(ts, ros1: bool):
    """(topic, msgtype, time_ns, message) of every message the test bags hold."""
    t0 = 1700000000.25
    out = []
    LaserScan = ts.types["sensor_msgs/msg/LaserScan"]
    for k in range(N_SCANS):
        t = t0 + 0.1 * k
        intens = np.arange(N_BEAMS, dtype=np.float32) if k != 3 else np.zeros(0, dtype=np.float32)
        msg = LaserScan(header=_header(ts, t, "laser", ros1), angle_min=-1.0, angle_max=1.0,
                        angle_increment=0.25, time_increment=0.0, scan_time=0.1, range_min=0.1,
                        range_max=30.0, ranges=SCAN_RANGES[k], intensities=intens)
        out.append(("/scan", "sensor_msgs/msg/LaserScan", int(t * 1e9), msg))
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    for k in range(5):
        t = t0 + 0.01 * k + 0.005
        q_cov = np.array([-1.0] + [0.0] * 8) if k < 2 else np.diag([0.1, 0.2, 0.3]).ravel()
        msg = Imu(header=_header(ts, t, "imu", ros1),
                  orientation=Quaternion(x=0.0, y=0.0, z=np.sin(0.1 * k), w=np.cos(0.1 * k)),
                  orientation_covariance=q_cov,
                  angular_velocity=Vector3(x=IMU_W[k, 0], y=IMU_W[k, 1], z=IMU_W[k, 2]),
                  angular_velocity_covariance=np.zeros(9),
                  linear_acceleration=Vector3(x=IMU_A[k, 0], y=IMU_A[k, 1], z=IMU_A[k, 2]),
                  linear_acceleration_covariance=np.eye(3).ravel() * 0.01 if k < 4 else -np.ones(9))
        out.append(("/imu", "sensor_msgs/msg/Imu", int(t * 1e9), msg))
    Odometry = ts.types["nav_msgs/msg/Odometry"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    PoseWithCov = ts.types["geometry_msgs/msg/PoseWithCovariance"]
    Twist = ts.types["geometry_msgs/msg/Twist"]
    TwistWithCov = ts.types["geometry_msgs/msg/TwistWithCovariance"]
    zero = Vector3(x=0.0, y=0.0, z=0.0)
    for k in range(6):
        t = t0 + 0.2 * k + 0.001
        pose = Pose(position=Point(x=ODOM_XYZ[k, 0], y=ODOM_XYZ[k, 1], z=ODOM_XYZ[k, 2]),
                    orientation=Quaternion(x=ODOM_Q[k, 0], y=ODOM_Q[k, 1], z=ODOM_Q[k, 2], w=ODOM_Q[k, 3]))
        msg = Odometry(header=_header(ts, t, "odom", ros1), child_frame_id="base_link",
                       pose=PoseWithCov(pose=pose, covariance=np.zeros(36)),
                       twist=TwistWithCov(twist=Twist(linear=zero, angular=zero), covariance=np.zeros(36)))
        out.append(("/odom", "nav_msgs/msg/Odometry", int(t * 1e9), msg))
    PointCloud2 = ts.types["sensor_msgs/msg/PointCloud2"]
    PointField = ts.types["sensor_msgs/msg/PointField"]
    # x y z (f4), 4 padding bytes, intensity (f4), t (u4): point_step 24, rows padded by 8 bytes
    dtype = np.dtype({"names": ["x", "y", "z", "intensity", "t"], "formats": ["<f4"] * 4 + ["<u4"],
                      "offsets": [0, 4, 8, 16, 20], "itemsize": 24})
    pts = np.zeros((2, 3), dtype=dtype)
    for c, name in enumerate("xyz"):
        pts[name] = CLOUD_XYZ[..., c]
    pts["intensity"] = CLOUD_I
    pts["t"] = CLOUD_T
    rows = [np.concatenate([pts[r].view(np.uint8).ravel(), np.full(8, 0xAB, np.uint8)]) for r in range(2)]
    fields = [PointField(name="x", offset=0, datatype=7, count=1), PointField(name="y", offset=4, datatype=7, count=1),
              PointField(name="z", offset=8, datatype=7, count=1),
              PointField(name="intensity", offset=16, datatype=7, count=1),
              PointField(name="t", offset=20, datatype=6, count=1)]
    msg = PointCloud2(header=_header(ts, t0 + 0.5, "lidar", ros1), height=2, width=3, fields=fields,
                      is_bigendian=False, point_step=24, row_step=3 * 24 + 8, data=np.concatenate(rows),
                      is_dense=True)
    out.append(("/points", "sensor_msgs/msg/PointCloud2", int((t0 + 0.5) * 1e9), msg))
    return sorted(out, key=lambda m: m[2])


def _write_ros1(path: Path) -> Path:
    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(path) as writer:
        conns = {}
        for topic, msgtype, t_ns, msg in _messages(ts, ros1=True):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t_ns, ts.serialize_ros1(msg, msgtype))
    return path


def _write_ros2(path: Path, plugin) -> Path:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, t_ns, msg in _messages(ts, ros1=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t_ns, ts.serialize_cdr(msg, msgtype))
    return path


@pytest.fixture(params=["ros1", "ros2-sqlite3", "ros2-mcap"], scope="module")
def bag(request, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp(request.param)
    if request.param == "ros1":
        return _write_ros1(root / "test.bag")
    plugin = StoragePlugin.SQLITE3 if request.param == "ros2-sqlite3" else StoragePlugin.MCAP
    return _write_ros2(root / "bag2", plugin)


def test_topics_and_counts(bag):
    topics = rosbag.bag_topics(bag)
    assert topics == {"/scan": ("sensor_msgs/msg/LaserScan", 4), "/imu": ("sensor_msgs/msg/Imu", 5),
                      "/odom": ("nav_msgs/msg/Odometry", 6), "/points": ("sensor_msgs/msg/PointCloud2", 1)}


def test_laser_scans_read_back(bag):
    scans = rosbag.read_laser_scans(bag)
    assert len(scans) == N_SCANS
    for k, scan in enumerate(scans):
        np.testing.assert_array_equal(scan.ranges, SCAN_RANGES[k].astype(np.float64))
        assert scan.angle_min == -1.0 and scan.angle_increment == 0.25
        assert scan.range_min == pytest.approx(0.1, abs=1e-7) and scan.range_max == 30.0
        assert scan.time == pytest.approx(1700000000.25 + 0.1 * k, abs=1e-6)
    assert np.isposinf(scans[0].ranges[2]) and np.isnan(scans[1].ranges[3]) and np.isneginf(scans[2].ranges[4])
    np.testing.assert_array_equal(scans[0].intensities, np.arange(N_BEAMS))
    assert scans[3].intensities is None  # empty intensities array in the message


def test_imu_read_back_with_rep145_covariances(bag):
    imu = rosbag.read_imu(bag)
    assert len(imu) == 5
    np.testing.assert_allclose(imu.angular_velocity, IMU_W, rtol=0, atol=0)
    np.testing.assert_allclose(imu.linear_acceleration[:4], IMU_A[:4], rtol=0, atol=0)
    assert np.all(np.isnan(imu.linear_acceleration[4]))  # the last message: cov[0] = -1, not provided
    # the first two messages say "orientation not provided" (cov[0] = -1): NaN rows
    assert np.all(np.isnan(imu.orientation_quat_xyzw[:2]))
    np.testing.assert_allclose(imu.orientation_quat_xyzw[4], [0, 0, np.sin(0.4), np.cos(0.4)], atol=1e-15)
    np.testing.assert_allclose(imu.orientation_covariance[2], np.diag([0.1, 0.2, 0.3]))
    assert np.all(np.isnan(imu.angular_velocity_covariance))  # all zeros = unknown
    np.testing.assert_allclose(imu.linear_acceleration_covariance[0], 0.01 * np.eye(3))
    assert imu[0].orientation_quat_xyzw is None
    np.testing.assert_allclose(np.diff(imu.timestamps), 0.01, atol=1e-6)


def test_odometry_read_back_as_trajectory(bag):
    traj = rosbag.read_odometry(bag)
    assert len(traj) == 6
    np.testing.assert_allclose(traj.positions, ODOM_XYZ, rtol=0, atol=1e-15)
    q = traj.quat_xyzw()
    q_ref = ODOM_Q * np.sign(ODOM_Q[:, 3:4])  # canonical w >= 0
    np.testing.assert_allclose(q, q_ref, atol=1e-12)
    np.testing.assert_allclose(traj.timestamps - traj.timestamps[0], 0.2 * np.arange(6), atol=1e-6)


def test_point_cloud2_organized_with_padding(bag):
    clouds = list(rosbag.iter_point_clouds(bag))
    assert len(clouds) == 1
    t, cloud = clouds[0]
    assert t == pytest.approx(1700000000.75, abs=1e-6)
    assert (cloud.width, cloud.height) == (3, 2)
    np.testing.assert_array_equal(cloud.xyz, CLOUD_XYZ.reshape(-1, 3).astype(np.float64))
    np.testing.assert_array_equal(cloud.intensities, CLOUD_I.ravel().astype(np.float64))
    np.testing.assert_array_equal(cloud.fields["t"], CLOUD_T.ravel())


def test_registry_detects_bags_and_summarises(bag):
    # a ROS 1 bag file; a ROS 2 bag as its folder and as its metadata.yaml
    targets = [(bag, "rosbag")] if bag.suffix == ".bag" else [(bag, "rosbag2"), (bag / "metadata.yaml", "rosbag")]
    for target, name in targets:
        spec = detect(target)
        assert spec.name == name
        summary = spec.summarize(target, None)
        assert summary["messages"] == 16 and summary["topic /odom"] == "nav_msgs/msg/Odometry x 6"
    assert summary["version"] == ("ROS 1" if bag.suffix == ".bag" else "ROS 2")


def test_registry_summary_fields(bag):
    target = bag if bag.suffix == ".bag" else bag / "metadata.yaml"
    summary = detect(target).summarize(target, None)
    assert summary["time start"] == pytest.approx(1700000000.25, abs=1e-6)  # the first scan
    assert summary["duration s"] == pytest.approx(1.001, abs=1e-6)  # ... to the last odometry message
    assert summary["messages"] == 16
    assert summary["topic /odom"] == "nav_msgs/msg/Odometry x 6"
    assert summary["version"] == ("ROS 1" if bag.suffix == ".bag" else "ROS 2")


def test_topic_selection_errors(bag):
    with pytest.raises(DataError, match="no topic '/nope'"):
        rosbag.read_odometry(bag, topic="/nope")
    with pytest.raises(DataError, match="holds sensor_msgs/msg/Imu"):
        rosbag.read_odometry(bag, topic="/imu")


def test_big_endian_and_rgb_cloud_message():
    ts = get_typestore(Stores.ROS2_HUMBLE)
    PointField = ts.types["sensor_msgs/msg/PointField"]
    PointCloud2 = ts.types["sensor_msgs/msg/PointCloud2"]
    dtype = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": [">f8", ">f8", ">f8", ">u4"],
                      "offsets": [0, 8, 16, 24], "itemsize": 28})
    pts = np.zeros(2, dtype=dtype)
    pts["x"], pts["y"], pts["z"] = [1.5, -2.0], [0.25, 3.0], [7.0, np.nan]
    pts["rgb"] = [0x00FF8001, 0x00010203]
    fields = [PointField(name=n, offset=o, datatype=d, count=1)
              for n, o, d in (("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("rgb", 24, 6))]
    header = ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                             frame_id="")
    msg = PointCloud2(header=header, height=1, width=2, fields=fields, is_bigendian=True, point_step=28,
                      row_step=56, data=pts.view(np.uint8).ravel(), is_dense=False)
    cloud = rosbag.point_cloud_from_msg(msg)
    np.testing.assert_array_equal(cloud.xyz, [[1.5, 0.25, 7.0], [-2.0, 3.0, np.nan]])
    np.testing.assert_array_equal(cloud.colors, [[255, 128, 1], [1, 2, 3]])
    short = PointCloud2(header=header, height=1, width=3, fields=fields, is_bigendian=True, point_step=28,
                        row_step=84, data=pts.view(np.uint8).ravel(), is_dense=False)
    with pytest.raises(DataError, match="holds 56 bytes, expected 84"):
        rosbag.point_cloud_from_msg(short)


def test_not_a_bag(tmp_path):
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 20)
    with pytest.raises(FormatError, match="broken.bag"):
        rosbag.bag_topics(bad)
    with pytest.raises(FormatError, match="no metadata.yaml"):
        rosbag.bag_topics(tmp_path)


def test_missing_extra_is_named(monkeypatch, tmp_path):
    from posekit.errors import DependencyError

    bag = tmp_path / "x.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n")
    monkeypatch.setitem(sys.modules, "rosbags", None)  # import rosbags now fails as if not installed
    with pytest.raises(DependencyError, match=r"posekit\[ros\]"):
        rosbag.bag_topics(bag)


@pytest.mark.parametrize("name", ["odom.bag", "odom_ros2"])
def test_write_odometry_round_trip(tmp_path, name, shared_data):
    from posekit.io.registry import convert
    from posekit.io.tum import read_tum

    src = shared_data("images/slambook2_trajectories/groundtruth.txt")
    traj = read_tum(src)
    out = tmp_path / name
    rosbag.write_odometry(traj, out)
    back = rosbag.read_odometry(out)
    assert len(back) == 612
    # ns stamps; float64 seconds near 1.3e9 are spaced 2.4e-7 s apart, so equal to about one ulp
    np.testing.assert_allclose(back.timestamps, traj.timestamps, rtol=0, atol=3e-7)
    np.testing.assert_allclose(back.poses, traj.poses, rtol=0, atol=1e-15)
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary left behind
    with pytest.raises(FormatError, match="exists already"):
        rosbag.write_odometry(traj, out)
    if name.endswith(".bag"):
        _, spec, kind = convert(src, tmp_path / "via_convert.bag")
        assert (spec.name, kind) == ("rosbag", "trajectory")
        assert len(rosbag.read_odometry(tmp_path / "via_convert.bag")) == 612
