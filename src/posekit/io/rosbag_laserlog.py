"""2D laser logs in ROS 1 / ROS 2 bags: ``sensor_msgs/LaserScan`` + odometry + TF, both ways.

Reading (:func:`read_laserlog`) gives the :class:`~posekit.types.laserlog.LaserLog` every laser-log
job takes (``posekit odometry``, ``posekit slam``), as a CARMEN log would:

- one :class:`ScanRecord` per message of the LaserScan topic (``scan_topic``, auto-detected when
  the bag has exactly one), its time the header stamp;
- the odometry from a ``nav_msgs/Odometry`` topic (``odom_topic``, auto-detected when unique) or,
  without one (or with ``odom_topic="/tf"``), from the ``/tf`` transforms ``odom -> base`` (the
  base frame is the parent of the scan's frame in ``/tf_static``, else ``base_link``); each message
  becomes an :class:`OdometryRecord` (``[x, y, yaw]``), placed before a scan of the same stamp;
- the laser mount ``T_base_laser`` from ``/tf_static`` (or ``/tf``) ``base -> laser frame``
  (zero when the frames coincide or no transform is found, with a warning in the latter case);
- each scan record carries the robot's odometry pose of the last odometry message stamped at or
  before the scan (by header stamp, whatever the messages' order in the bag; as CARMEN logs record
  it; the first message for earlier scans) and the laser
  pose (that pose ⊕ the mount), so the scan-record odometry of CARMEN logs applies unchanged.
  Not interpolated: where odometry and scan stamps jitter (the shared ``intel.bag``: both up to
  0.9 s out of order), interpolating between out-of-order samples puts 1,753 of its 13,631 scans
  more than 1 cm from the odometry the CLF logs with them, the last sample 404 (and SLAM on the bag
  scores 0.019 m instead of failing at 5.8 m); with odometry at the scan stamps (``mit-csail.bag``)
  both are exact.

Records follow the bag's time order.  Writing (:func:`write_laserlog`, ``posekit convert LOG
out.bag``) stores a laser log's scans as ``/scan`` (frame ``laser``), its odometry (``ODOM``
records, else the scans' odometry poses) as ``/odom`` (``odom -> base_link``) plus the same
transforms on ``/tf``, and the mount on ``/tf_static``; reading it back gives the same scans,
times (to the nanosecond) and odometry (to float32 for the ranges).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.geometry.se2 import xytheta_between, xytheta_compose
from posekit.io._rosbag_common import (
    LASER_SCAN,
    ODOMETRY,
    laser_scan_from_msg,
    new_bag_writer,
    open_bag,
    stamp_of,
)
from posekit.io._rosbag_messages import MessageFactory
from posekit.types.laserlog import LaserLog, OdometryRecord, Record, ScanRecord
from posekit.util.optional import require
from posekit.util.progress import Progress, report

__all__ = ["TF", "read_laserlog", "write_laserlog"]

log = logging.getLogger(__name__)

TF = "tf2_msgs/msg/TFMessage"
_TF_STATIC = "/tf_static"
_TF_TOPICS = ("/tf", _TF_STATIC)
#: A mount offset recovered from a laser log's odometry and laser poses farther than this (m) from
#: the robot's origin is implausible (the poses are unrelated): the bag is written with no mount.
MAX_MOUNT_OFFSET_M = 5.0


def _yaw(q: Any) -> float:
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _unique_topic(reader: Any, path: Path, msgtype: str, topic: str | None, option: str) -> str | None:
    """The topic to read: ``topic`` checked, or the only one of ``msgtype`` (None when there is none)."""
    types = {c.topic: c.msgtype for c in reader.connections}
    if topic is not None:
        if topic not in types:
            raise FormatError(path, f"no topic {topic!r} ({option}); topics: {sorted(types.items())}")
        if types[topic] != msgtype:
            raise FormatError(path, f"topic {topic!r} ({option}) holds {types[topic]}, expected {msgtype}")
        return topic
    found = sorted(t for t, m in types.items() if m == msgtype)
    if len(found) > 1:
        raise FormatError(path, f"several {msgtype} topics {found}: choose one with {option}")
    return found[0] if found else None


def _transforms(reader: Any, conn: Any, raw: bytes, t_ns: int) -> Iterator[tuple[float, str, str, np.ndarray]]:
    """``(stamp, parent, child, [x, y, yaw])`` of every transform of a TFMessage (a zero header stamp
    becomes the bag time ``t_ns``, as :func:`stamp_of` does)."""
    msg = reader.deserialize(raw, conn.msgtype)
    for tf in msg.transforms:
        t = stamp_of(tf, t_ns)
        tr = tf.transform.translation
        yield t, tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/"), np.array(
            [tr.x, tr.y, _yaw(tf.transform.rotation)])


class _BagContent:
    """What one pass over a bag collects: scans, odometry samples, dynamic (``/tf``) and static
    (``/tf_static``) transforms."""

    def __init__(self) -> None:
        self.scans: list[tuple[int, Any]] = []  # (bag time ns, LaserScan), scan frame in scan_frames
        self.scan_frames: set[str] = set()
        self.odom: list[tuple[float, np.ndarray]] = []
        self.base_frames: set[str] = set()
        self.tf: list[tuple[float, str, str, np.ndarray]] = []
        self.tf_static: list[tuple[float, str, str, np.ndarray]] = []


def _collect(reader: Any, path: Path, scan_topic: str, odom_topic: str | None,
             progress: Progress | None) -> _BagContent:
    wanted = {scan_topic, *_TF_TOPICS} | ({odom_topic} if odom_topic else set())
    conns = [c for c in reader.connections if c.topic in wanted]
    total = sum(c.msgcount for c in conns)
    out = _BagContent()
    for k, (conn, t_ns, raw) in enumerate(reader.messages(connections=conns)):
        if k % 512 == 0:
            report(progress, k, total)
        if conn.topic == scan_topic:
            msg = reader.deserialize(raw, conn.msgtype)
            out.scans.append((t_ns, laser_scan_from_msg(msg, t_ns)))
            out.scan_frames.add(msg.header.frame_id.lstrip("/"))
        elif conn.topic == odom_topic:
            msg = reader.deserialize(raw, conn.msgtype)
            p = msg.pose.pose
            out.odom.append((stamp_of(msg, t_ns), np.array([p.position.x, p.position.y, _yaw(p.orientation)])))
            out.base_frames.add(msg.child_frame_id.lstrip("/"))
        elif conn.msgtype == TF:
            target = out.tf_static if conn.topic == _TF_STATIC else out.tf
            target.extend(_transforms(reader, conn, raw, t_ns))
    report(progress, total, total)
    return out


def _mount_and_base(content: _BagContent, path: Path) -> tuple[np.ndarray, str]:
    """``T_base_laser`` ``[x, y, yaw]`` and the base frame's name."""
    laser = next(iter(content.scan_frames)) if len(content.scan_frames) == 1 else ""
    base = next(iter(content.base_frames)) if len(content.base_frames) == 1 else ""
    if laser and base and laser == base:
        return np.zeros(3), base
    edges = [(parent, pose) for _, parent, child, pose in [*content.tf_static, *content.tf] if child == laser]
    if base:
        edges = [e for e in edges if e[0] == base] or edges
    if edges:
        parent, pose = edges[0]
        return np.where(np.abs(pose) < 1e-12, 0.0, pose), base or parent
    if laser:
        log.warning("%s: no transform to the scans' frame %r: the laser is taken to sit at the robot's origin",
                    path, laser)
    return np.zeros(3), base or "base_link"


def _tf_odometry(content: _BagContent, base: str) -> list[tuple[float, np.ndarray]]:
    """Odometry samples from the dynamic ``/tf`` transforms into ``base`` (``/tf_static`` ones are
    fixed mounts, not motion)."""
    edges = [(t, pose) for t, parent, child, pose in content.tf if child == base and parent != base]
    return sorted(edges, key=lambda e: e[0])


def _odometry_at(times: np.ndarray, odom_t: np.ndarray, odom_xyt: np.ndarray) -> np.ndarray:
    """``(S, 3)`` odometry poses at ``times``: the last sample stamped at or before each time (the
    first sample for earlier times), what a CARMEN log records beside a scan."""
    k = np.clip(np.searchsorted(odom_t, times, side="right") - 1, 0, len(odom_t) - 1)
    return np.array(odom_xyt[k], dtype=np.float64)


def _records(content: _BagContent, odom: list[tuple[float, np.ndarray]], mount: np.ndarray) -> list[Record]:
    scan_times = np.array([s.time for _, s in content.scans])
    odom = sorted(odom, key=lambda sample: sample[0])  # header stamps; a bag's order may differ (stable)
    if odom:
        odom_t = np.array([t for t, _ in odom])
        odom_xyt = np.stack([p for _, p in odom])
        at_scans = _odometry_at(scan_times, odom_t, odom_xyt)
        laser = xytheta_compose(at_scans, mount)
    events: list[tuple[float, int, int]] = [(t, 0, k) for k, (t, _) in enumerate(odom)]
    events += [(float(t), 1, k) for k, t in enumerate(scan_times)]
    records: list[Record] = []
    for t, kind, k in sorted(events):
        if kind == 0:
            records.append(OdometryRecord(pose_xytheta=odom[k][1], ipc_ts=t, message="Odometry"))
        else:
            scan = content.scans[k][1]
            records.append(ScanRecord(scan=scan, laser_pose_xytheta=laser[k] if odom else None,
                                      odom_pose_xytheta=at_scans[k] if odom else None, ipc_ts=scan.time,
                                      message="LaserScan"))
    return records


def read_laserlog(path: str | os.PathLike[str], *, scan_topic: str | None = None, odom_topic: str | None = None,
                  progress: Progress | None = None) -> LaserLog:
    """A bag's laser scans, odometry and laser mount as a :class:`LaserLog` (see the module notes).

    Parameters
    ----------
    path
        A ROS 1 ``.bag``, a ROS 2 bag folder, its ``metadata.yaml`` or storage file.
    scan_topic
        The ``sensor_msgs/LaserScan`` topic; ``None``: the only one.
    odom_topic
        The ``nav_msgs/Odometry`` topic; ``None``: the only one, else the ``/tf`` transforms;
        ``"/tf"``: the transforms even when an Odometry topic exists; ``"none"``: no odometry.

    Raises
    ------
    FormatError
        No or several LaserScan topics (naming the bag's topics), a topic of another type, an
        unreadable bag.
    """
    p = Path(path)
    with open_bag(p) as reader:
        topic = _unique_topic(reader, p, LASER_SCAN, scan_topic, "--scan-topic")
        if topic is None:
            raise FormatError(p, f"holds no laser scans ({LASER_SCAN}); topics: "
                                 f"{sorted((c.topic, c.msgtype) for c in reader.connections)}")
        use_tf = odom_topic in ("/tf", "tf")
        odometry = None if use_tf or odom_topic == "none" else _unique_topic(reader, p, ODOMETRY, odom_topic,
                                                                              "--odom-topic")
        content = _collect(reader, p, topic, odometry, progress)
    if not content.scans:
        raise FormatError(p, f"topic {topic!r} holds no messages")
    mount, base = _mount_and_base(content, p)
    odom = content.odom if odometry else ([] if odom_topic == "none" else _tf_odometry(content, base))
    if not odom and odom_topic not in (None, "none"):
        raise FormatError(p, f"no odometry on {odom_topic!r} (for /tf: no transform into {base!r})")
    log.info("%s: %d scans on %s, %d odometry poses from %s, laser in %s at %s", p, len(content.scans), topic,
             len(odom), odometry or ("/tf" if odom else "nowhere"), base, mount.tolist())
    return LaserLog.from_records(_records(content, odom, mount), source=str(p))


# ------------------------------------------------------------------------------------- writing


def _mount_of(laserlog: LaserLog) -> np.ndarray:
    pairs = [(r.odom_pose_xytheta, r.laser_pose_xytheta) for r in laserlog.scans
             if r.odom_pose_xytheta is not None and r.laser_pose_xytheta is not None]
    if not pairs:
        return np.zeros(3)
    mount = np.median(xytheta_between(np.stack([a for a, _ in pairs]), np.stack([b for _, b in pairs])), axis=0)
    return np.where(np.abs(mount) < 1e-9, 0.0, mount) if np.hypot(mount[0], mount[1]) < MAX_MOUNT_OFFSET_M else np.zeros(3)


def _write_messages(writer: Any, ts: Any, ros1: bool, laserlog: LaserLog, mount: np.ndarray) -> None:
    make = MessageFactory(ts, ros1)
    conns = {name: writer.add_connection(name, msgtype, typestore=ts)
             for name, msgtype in (("/scan", LASER_SCAN), ("/odom", ODOMETRY), ("/tf", TF), ("/tf_static", TF))}
    odom_records = laserlog.odometry
    events: list[tuple[int, int, Any]] = []
    for r in laserlog.records:
        if isinstance(r, OdometryRecord):
            events.append((round(r.ipc_ts * 1e9), 0, r.pose_xytheta))
        elif isinstance(r, ScanRecord):
            events.append((round(r.ipc_ts * 1e9), 1, r.scan))
            if not odom_records and r.odom_pose_xytheta is not None:
                events.append((round(r.ipc_ts * 1e9), 0, r.odom_pose_xytheta))
    events.sort(key=lambda e: (e[0], e[1]))
    first = events[0][0]
    writer.write(conns["/tf_static"], first, make.serialize(make.tf([(first, "base_link", "laser", mount)]), TF))
    for t_ns, kind, item in events:
        if kind == 0:
            writer.write(conns["/odom"], t_ns, make.serialize(make.odometry(t_ns, item), ODOMETRY))
            writer.write(conns["/tf"], t_ns, make.serialize(make.tf([(t_ns, "odom", "base_link", item)]), TF))
        else:
            writer.write(conns["/scan"], t_ns, make.serialize(make.laser_scan(t_ns, item), LASER_SCAN))


def write_laserlog(laserlog: LaserLog, path: str | os.PathLike[str]) -> None:
    """Write a laser log's scans, odometry and TF to a bag (see the module notes).

    ``path`` ending in ``.bag`` gives a ROS 1 bag, anything else a ROS 2 (sqlite3) bag folder; the
    bag is written beside the target and renamed into place, so a failure leaves nothing.

    Raises
    ------
    DataError
        The log has no scans, or a scan time is missing or negative (ROS times cannot be).
    FormatError
        ``path`` exists.
    """
    require("rosbags", extra="ros", purpose="writing ROS bags")
    from rosbags.typesys import Stores, get_typestore

    if not laserlog.scans:
        raise DataError(f"{laserlog.source or 'the log'}: no laser scans to write")
    times = np.array([r.time for r in laserlog.records if isinstance(r, ScanRecord | OdometryRecord)])
    if not np.all(np.isfinite(times)) or times.min() < 0:
        raise DataError(f"{laserlog.source or 'the log'}: every scan and odometry record needs a time >= 0 "
                        "for a bag (this log has missing or negative stamps)")
    p = Path(path)
    ros1 = p.suffix.lower() == ".bag"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if TF not in ts.types:  # tf2_msgs is not among the stores' built-in types
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    with new_bag_writer(p) as writer:
        _write_messages(writer, ts, ros1, laserlog, _mount_of(laserlog))
