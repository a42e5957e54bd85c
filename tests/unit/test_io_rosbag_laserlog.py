"""Laser logs in ROS bags: the shared bag reads as its CLF twin, LaserScan + Odometry + TF round trips."""

from __future__ import annotations

import bz2

import numpy as np
import pytest

from posekit.errors import DataError, FormatError

pytest.importorskip("rosbags", reason="rosbags (the ros extra) is not installed")

from posekit.apps.convert import convert_file
from posekit.apps.log_inputs import read_odometry_inputs
from posekit.io import rosbag
from posekit.io.carmen import read_carmen
from posekit.io.rosbag_laserlog import read_laserlog, write_laserlog
from posekit.odometry.pipeline import odometry_inputs
from posekit.types.laserlog import LaserLog, OdometryRecord, ScanRecord
from posekit.types.scan import LaserScan

CSAIL_BAG = "laser/rosbag/mit-csail.bag"


@pytest.fixture(scope="module")
def csail():
    from conftest import data_path

    return read_laserlog(data_path(CSAIL_BAG)), read_carmen(data_path("laser/mit-csail.clf.bz2"))


def test_shared_bag_reads_as_its_clf(csail):
    bag, clf = csail
    assert len(bag.scans) == len(clf.scans) == 1988 and len(bag.odometry) == 1988
    np.testing.assert_array_equal(bag.scan_times(), np.sort(clf.scan_times()))
    order = np.argsort(clf.scan_times(), kind="stable")
    a, b = odometry_inputs(bag), odometry_inputs(clf)
    assert a.odometry_source == b.odometry_source == "scan records"
    np.testing.assert_allclose(a.odometry_xytheta, b.odometry_xytheta[order], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.laser_in_base_xytheta, np.zeros(3))
    np.testing.assert_allclose(bag.scans[5].scan.ranges, clf.scans[order[5]].scan.ranges, rtol=1e-6)


def test_odometry_from_tf_equals_odometry_topic(shared_data, csail):
    bag, _ = csail
    tf = read_laserlog(shared_data(CSAIL_BAG), odom_topic="/tf")
    np.testing.assert_allclose(np.stack([r.odom_pose_xytheta for r in tf.scans]),
                               np.stack([r.odom_pose_xytheta for r in bag.scans]), rtol=0, atol=1e-9)
    none = read_laserlog(shared_data(CSAIL_BAG), odom_topic="none")
    assert not none.odometry and none.scans[0].odom_pose_xytheta is None


def test_topic_errors(shared_data):
    with pytest.raises(FormatError, match="no topic '/laser'"):
        read_laserlog(shared_data(CSAIL_BAG), scan_topic="/laser")
    with pytest.raises(FormatError, match="holds sensor_msgs/msg/LaserScan, expected nav_msgs/msg/Odometry"):
        read_laserlog(shared_data(CSAIL_BAG), odom_topic="/scan")
    with pytest.raises(DataError, match="applies to ROS bags"):
        read_odometry_inputs(shared_data("laser/loop5.log"), scan_topic="/scan")


def _synthetic_log() -> LaserLog:
    """20 scans with intensities, ODOM between them, a laser 0.2 m ahead of the base turned by 0.1 rad."""
    mount = np.array([0.2, 0.0, 0.1])
    records = []
    for k in range(20):
        t = 100.0 + 0.1 * k
        odom = np.array([0.05 * k, 0.01 * k, 0.02 * k])
        records.append(OdometryRecord(pose_xytheta=odom, ipc_ts=t - 0.01))
        c, s = np.cos(odom[2]), np.sin(odom[2])
        laser = odom + np.array([c * mount[0] - s * mount[1], s * mount[0] + c * mount[1], mount[2]])
        ranges = np.linspace(1.0, 3.0, 91) + 0.01 * k
        ranges[3] = np.inf
        ranges[4] = np.nan
        scan = LaserScan(ranges=ranges, angle_min=-np.pi / 2, angle_increment=np.pi / 90, time=t, range_max=30.0,
                         intensities=np.arange(91.0))
        records.append(ScanRecord(scan=scan, laser_pose_xytheta=laser, odom_pose_xytheta=odom, ipc_ts=t))
    return LaserLog.from_records(records, source="synthetic")


@pytest.mark.parametrize("name", ["out.bag", "out_ros2"])
def test_laserlog_round_trip(tmp_path, name):
    log = _synthetic_log()
    write_laserlog(log, tmp_path / name)
    topics = rosbag.bag_topics(tmp_path / name)
    assert topics["/scan"] == ("sensor_msgs/msg/LaserScan", 20) and topics["/odom"] == ("nav_msgs/msg/Odometry", 20)
    assert topics["/tf"][1] == 20 and topics["/tf_static"][1] == 1
    back = read_laserlog(tmp_path / name)
    assert len(back.scans) == 20 and len(back.odometry) == 20
    np.testing.assert_allclose(back.scan_times(), log.scan_times(), rtol=0, atol=1e-9)
    for a, b in zip(back.scans, log.scans):
        np.testing.assert_allclose(a.scan.ranges, b.scan.ranges, rtol=1e-6)  # float32 on the wire
        np.testing.assert_array_equal(a.scan.intensities, b.scan.intensities)
        assert a.scan.angle_increment == pytest.approx(b.scan.angle_increment, rel=1e-6)
    np.testing.assert_allclose(np.stack([r.pose_xytheta for r in back.odometry]),
                               np.stack([r.pose_xytheta for r in log.odometry]), atol=1e-12)
    inputs, expected = odometry_inputs(back), odometry_inputs(log)
    np.testing.assert_allclose(inputs.laser_in_base_xytheta, [0.2, 0.0, 0.1], atol=1e-12)
    # each scan takes the ODOM message 0.01 s before it: the scan records' own odometry
    np.testing.assert_allclose(inputs.odometry_xytheta, expected.odometry_xytheta, atol=1e-12)
    with pytest.raises(FormatError, match="exists already"):
        write_laserlog(log, tmp_path / name)


def test_convert_clf_to_bag_writes_scans_odometry_and_tf(tmp_path, shared_data):
    lines = []
    with bz2.open(shared_data("laser/mit-csail.clf.bz2"), "rt") as f:
        for line in f:
            lines.append(line)
            if sum(x.startswith("FLASER") for x in lines) == 50:
                break
    clf = tmp_path / "short.clf"
    clf.write_text("".join(lines))
    src, dst, kind = convert_file(clf, tmp_path / "short.bag")
    assert (src.name, dst.name, kind) == ("carmen", "rosbag", "laserlog")
    topics = rosbag.bag_topics(tmp_path / "short.bag")
    assert {t: n for t, (_, n) in topics.items()} == {"/scan": 50, "/odom": 50, "/tf": 50, "/tf_static": 1}
    a = odometry_inputs(read_laserlog(tmp_path / "short.bag"))
    b = odometry_inputs(read_carmen(clf))
    np.testing.assert_allclose(a.odometry_xytheta, b.odometry_xytheta, atol=1e-9)
    np.testing.assert_allclose(a.times, b.times, atol=1e-9)


def test_a_log_without_stamps_cannot_become_a_bag(tmp_path, shared_data):
    with pytest.raises(DataError, match="time >= 0"):
        convert_file(shared_data("laser/loop5.log"), tmp_path / "loop5.bag")


def _tf_msg(sec: int, nanosec: int, parent: str, child: str, x: float):
    from types import SimpleNamespace as NS

    stamp = NS(sec=sec, nanosec=nanosec)
    tf = NS(header=NS(stamp=stamp, frame_id=parent), child_frame_id=child,
            transform=NS(translation=NS(x=x, y=0.0, z=0.0), rotation=NS(x=0.0, y=0.0, z=0.0, w=1.0)))
    return NS(transforms=[tf])


def test_zero_stamped_transforms_take_the_bag_time():
    from types import SimpleNamespace as NS

    from posekit.io.rosbag_laserlog import _transforms

    msgs = {b"zero": _tf_msg(0, 0, "odom", "base_link", 1.0), b"set": _tf_msg(7, 500_000_000, "odom", "base_link", 2.0)}
    reader = NS(deserialize=lambda raw, _type: msgs[raw])
    conn = NS(msgtype="tf2_msgs/msg/TFMessage")
    (t0, parent, child, pose), = _transforms(reader, conn, b"zero", 3_250_000_000)
    assert (t0, parent, child) == (3.25, "odom", "base_link") and pose[0] == 1.0
    (t1, *_), = _transforms(reader, conn, b"set", 3_250_000_000)
    assert t1 == 7.5


def test_static_transforms_are_no_odometry():
    from posekit.io.rosbag_laserlog import _BagContent, _tf_odometry

    content = _BagContent()
    content.tf_static.append((0.0, "map", "base_link", np.array([9.0, 0.0, 0.0])))
    content.tf.extend((0.1 * k, "odom", "base_link", np.array([0.1 * k, 0.0, 0.0])) for k in range(3))
    odom = _tf_odometry(content, "base_link")
    assert [t for t, _ in odom] == [0.0, 0.1, 0.2] and all(p[0] < 1.0 for _, p in odom)


def test_scan_odometry_is_the_last_sample_by_header_stamp_whatever_the_bag_order():
    from posekit.io.rosbag_laserlog import _BagContent, _records

    content = _BagContent()
    for t in (0.25, 1.05):
        content.scans.append((round(t * 1e9), LaserScan(ranges=np.ones(3), angle_min=-0.1, angle_increment=0.1,
                                                       time=t)))
    # the bag holds the samples out of stamp order (as received): 0.0, 1.0, 0.2, 0.5
    odom = [(t, np.array([x, 0.0, 0.0])) for t, x in ((0.0, 0.0), (1.0, 10.0), (0.2, 2.0), (0.5, 5.0))]
    records = _records(content, odom, np.zeros(3))
    scans = [r for r in records if isinstance(r, ScanRecord)]
    assert [r.odom_pose_xytheta[0] for r in scans] == [2.0, 10.0]  # a search of the bag order gives 5.0 for the second
    assert [r.ipc_ts for r in records] == [0.0, 0.2, 0.25, 0.5, 1.0, 1.05]
