"""ROS 1 (``.bag``) and ROS 2 (sqlite3 ``.db3`` / ``.mcap``) bags through ``rosbags``.

Needs the optional extra ``ros`` (``pip install 'posekit[ros]'``); no ROS installation.  A ROS 2
bag is a folder with ``metadata.yaml``: pass the folder (format ``rosbag2``), its
``metadata.yaml`` or its storage file (format ``rosbag``, which also covers ROS 1 ``.bag`` files).  Messages are read with :class:`rosbags.highlevel.AnyReader`, whose type names are ROS 2
style for both versions (``sensor_msgs/msg/LaserScan``); bags without embedded definitions use
the ``ROS2_HUMBLE`` typestore (all four message types are identical across distributions).

Supported messages and what they become:

- ``sensor_msgs/LaserScan`` -> :class:`posekit.types.scan.LaserScan` (ranges keep their
  REP-117 NaN/±Inf; empty ``intensities`` become ``None``);
- ``sensor_msgs/Imu`` -> :class:`posekit.types.imu.ImuSeries` (REP-145 covariance conventions);
- ``sensor_msgs/PointCloud2`` -> :class:`posekit.types.cloud.PointCloud` (any field layout,
  either endianness, row padding; ``intensity`` -> ``intensities``, packed ``rgb``/``rgba`` ->
  ``colors``, every other field kept in ``fields``, per-point ``t``/``time`` included);
- ``nav_msgs/Odometry`` -> :class:`posekit.types.trajectory.Trajectory` (``T_frame_child``),
  and back with :func:`write_odometry` (so ``posekit convert traj.tum traj.bag`` works);
- ``LaserScan`` + ``Odometry`` (or ``/tf``) + ``/tf_static`` -> a
  :class:`~posekit.types.laserlog.LaserLog` and back (:mod:`posekit.io.rosbag_laserlog`: the
  ``laserlog`` kind, so ``posekit slam run.bag`` and ``posekit convert LOG out.bag`` work).

Times are the message ``header.stamp`` in seconds (the bag's receive time only when the stamp
is zero).  Readers stream: ``iter_*`` functions hold one message at a time.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.io._rosbag_common import (
    IMU,
    LASER_SCAN,
    ODOMETRY,
    POINT_CLOUD2,
    laser_scan_from_msg,
    new_bag_writer,
    open_bag,
    stamp_of,
)
from posekit.io.registry import FormatSpec
from posekit.io.rosbag_laserlog import read_laserlog, write_laserlog
from posekit.types.cloud import PointCloud
from posekit.types.imu import ImuSample, ImuSeries, covariance_from_rep145
from posekit.types.scan import LaserScan
from posekit.types.trajectory import Trajectory
from posekit.util.optional import require
from posekit.util.progress import Progress, report

__all__ = [
    "FORMATS",
    "bag_topics",
    "imu_sample_from_msg",
    "iter_laser_scans",
    "iter_point_clouds",
    "laser_scan_from_msg",
    "point_cloud_from_msg",
    "read_imu",
    "read_laser_scans",
    "read_odometry",
    "write_odometry",
]

log = logging.getLogger(__name__)

# sensor_msgs/PointField datatypes
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """``{topic: (msgtype, message count)}`` of a bag."""
    with open_bag(path) as reader:
        return {name: (info.msgtype or "?", int(info.msgcount)) for name, info in reader.topics.items()}


def _connections(reader: Any, path: Path, msgtype: str, topic: str | None) -> list[Any]:
    if topic is not None:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            known = sorted({c.topic for c in reader.connections})
            raise DataError(f"{path}: no topic {topic!r}; topics: {known}")
        wrong = [c for c in conns if c.msgtype != msgtype]
        if wrong:
            raise DataError(f"{path}: topic {topic!r} holds {wrong[0].msgtype}, not {msgtype}")
        return conns
    conns = [c for c in reader.connections if c.msgtype == msgtype]
    topics = sorted({c.topic for c in conns})
    if not topics:
        raise DataError(f"{path}: no {msgtype} topic; topics: "
                        f"{sorted((c.topic, c.msgtype) for c in reader.connections)}")
    if len(topics) > 1:
        raise DataError(f"{path}: several {msgtype} topics {topics}: choose one with topic=")
    return conns


def _messages(path: str | Path, msgtype: str, topic: str | None,
              progress: Progress | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(bag time ns, deserialised message)`` of one topic in bag order."""
    path = Path(path)
    with open_bag(path) as reader:
        conns = _connections(reader, path, msgtype, topic)
        total = sum(c.msgcount for c in conns)
        for k, (conn, t_ns, raw) in enumerate(reader.messages(connections=conns)):
            if k % 256 == 0:
                report(progress, k, total)
            yield t_ns, reader.deserialize(raw, conn.msgtype)
        report(progress, total, total)


# ------------------------------------------------------------------------- LaserScan


def iter_laser_scans(path: str | Path, *, topic: str | None = None,
                     progress: Progress | None = None) -> Iterator[LaserScan]:
    """Stream the LaserScans of one topic (the only LaserScan topic unless ``topic`` is given)."""
    for t_ns, msg in _messages(path, LASER_SCAN, topic, progress):
        yield laser_scan_from_msg(msg, t_ns)


def read_laser_scans(path: str | Path, *, topic: str | None = None,
                     progress: Progress | None = None) -> list[LaserScan]:
    """All LaserScans of one topic."""
    return list(iter_laser_scans(path, topic=topic, progress=progress))


# ------------------------------------------------------------------------------- Imu


def imu_sample_from_msg(msg: Any, bag_time_ns: int = 0) -> ImuSample:
    """A ``sensor_msgs/Imu`` message as an :class:`ImuSample` (REP-145 covariances)."""
    q_cov, has_q = covariance_from_rep145(msg.orientation_covariance)
    w_cov, has_w = covariance_from_rep145(msg.angular_velocity_covariance)
    a_cov, has_a = covariance_from_rep145(msg.linear_acceleration_covariance)
    q = msg.orientation
    w = msg.angular_velocity
    a = msg.linear_acceleration
    return ImuSample(
        time=stamp_of(msg, bag_time_ns),
        angular_velocity=np.array([w.x, w.y, w.z]) if has_w else np.full(3, np.nan),
        linear_acceleration=np.array([a.x, a.y, a.z]) if has_a else np.full(3, np.nan),
        orientation_quat_xyzw=np.array([q.x, q.y, q.z, q.w]) if has_q else None,
        angular_velocity_covariance=w_cov if has_w else None,
        linear_acceleration_covariance=a_cov if has_a else None,
        orientation_covariance=q_cov if has_q else None,
    )


def read_imu(path: str | Path, *, topic: str | None = None, progress: Progress | None = None) -> ImuSeries:
    """All Imu messages of one topic as an :class:`ImuSeries`."""
    samples = [imu_sample_from_msg(msg, t_ns) for t_ns, msg in _messages(path, IMU, topic, progress)]
    if not samples:
        raise FormatError(path, f"the {IMU} topic holds no messages")
    try:
        return ImuSeries.from_samples(samples)
    except DataError as exc:
        raise FormatError(path, f"Imu messages: {exc}") from None


# ----------------------------------------------------------------------- PointCloud2


def point_cloud_from_msg(msg: Any) -> PointCloud:
    """A ``sensor_msgs/PointCloud2`` message as a :class:`PointCloud`.

    Raises
    ------
    DataError
        No x/y/z fields, an unknown datatype, or ``data`` shorter than ``height * row_step``.
    """
    n = int(msg.width) * int(msg.height)
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _POINTFIELD_TYPES:
            raise DataError(f"PointField {f.name!r} has unknown datatype {f.datatype}")
        base = order + _POINTFIELD_TYPES[f.datatype]
        names.append(f.name)
        formats.append(base if f.count <= 1 else (base, (int(f.count),)))
        offsets.append(int(f.offset))
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise DataError(f"PointCloud2 lacks fields {missing} (has {names})")
    step = int(msg.point_step)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    data = np.asarray(msg.data, dtype=np.uint8)
    row_bytes = int(msg.width) * step
    need = int(msg.height) * int(msg.row_step) if msg.height > 1 else row_bytes
    if data.size < need or (msg.height > 1 and msg.row_step < row_bytes):
        raise DataError(f"PointCloud2 data holds {data.size} bytes, expected {need} "
                        f"({msg.height} rows of {msg.row_step} bytes, {msg.width} points of {step})")
    if msg.height > 1 and msg.row_step != row_bytes:
        data = data[:need].reshape(int(msg.height), int(msg.row_step))[:, :row_bytes]
    points = np.frombuffer(np.ascontiguousarray(data[: n * step] if msg.height <= 1 else data).tobytes(),
                           dtype=dtype, count=n)
    xyz = np.column_stack([points[c].astype(np.float64) for c in "xyz"])
    intensities = points["intensity"].astype(np.float64) if "intensity" in names else None
    colors = None
    fields: dict[str, np.ndarray] = {}
    for name in names:
        if name in ("x", "y", "z", "intensity"):
            continue
        values = points[name]
        if name in ("rgb", "rgba") and values.dtype.itemsize == 4 and values.ndim == 1:
            # packed 0xAARRGGBB, stored as float32 (PCL's rgb) or uint32 (rgba): reinterpret the bits
            packed = np.ascontiguousarray(values.astype(values.dtype.newbyteorder("="))).view(np.uint32)
            rgb = np.column_stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255]).astype(np.uint8)
            colors = rgb if name == "rgb" else np.column_stack([rgb, (packed >> 24) & 255]).astype(np.uint8)
            continue
        fields[name] = values.astype(values.dtype.newbyteorder("="))
    return PointCloud(xyz=xyz, intensities=intensities, colors=colors, fields=fields,
                      width=int(msg.width), height=int(msg.height))


def iter_point_clouds(path: str | Path, *, topic: str | None = None,
                      progress: Progress | None = None) -> Iterator[tuple[float, PointCloud]]:
    """Stream ``(time, PointCloud)`` of one PointCloud2 topic."""
    for k, (t_ns, msg) in enumerate(_messages(path, POINT_CLOUD2, topic, progress)):
        try:
            cloud = point_cloud_from_msg(msg)
        except DataError as exc:
            raise FormatError(path, f"PointCloud2 message {k}: {exc}") from None
        yield stamp_of(msg, t_ns), cloud


# -------------------------------------------------------------------------- Odometry


def read_odometry(path: str | Path, *, topic: str | None = None,
                  progress: Progress | None = None) -> Trajectory:
    """Poses of one ``nav_msgs/Odometry`` topic as a trajectory ``T_frame_child``.

    Raises
    ------
    FormatError
        No messages, non-increasing stamps or invalid poses (naming the message index).
    """
    times, positions, quats = [], [], []
    for t_ns, msg in _messages(path, ODOMETRY, topic, progress):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        times.append(stamp_of(msg, t_ns))
        positions.append((p.x, p.y, p.z))
        quats.append((q.x, q.y, q.z, q.w))
    if not times:
        raise FormatError(path, f"the {ODOMETRY} topic holds no messages")
    t = np.asarray(times)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FormatError(path, f"Odometry message {i}: stamp {t[i]!r} does not follow {t[i - 1]!r}")
    try:
        return Trajectory.from_positions_quat_xyzw(t, np.asarray(positions), np.asarray(quats))
    except DataError as exc:
        raise FormatError(path, f"Odometry messages: {exc}") from None


def write_odometry(trajectory: Trajectory, path: str | Path, *, topic: str = "/odom",
                   frame_id: str = "odom", child_frame_id: str = "base_link") -> None:
    """Write a trajectory as ``nav_msgs/Odometry`` messages (covariances and twist zero).

    ``path`` ending in ``.bag`` gives a ROS 1 bag, anything else a ROS 2 (sqlite3) bag folder.
    The bag is written beside the target and renamed into place, so a failure leaves nothing.
    Message stamps and bag times are the trajectory's timestamps (which must be >= 0).
    """
    require("rosbags", extra="ros", purpose="writing ROS bags")
    from rosbags.typesys import Stores, get_typestore

    if len(trajectory) == 0:
        raise DataError("refusing to write an empty trajectory")
    if trajectory.timestamps[0] < 0:
        raise DataError("ROS times cannot be negative")
    path = Path(path)
    ros1 = path.suffix.lower() == ".bag"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = ts.types
    traj = trajectory.as_se3()
    pos, quat = traj.positions, traj.quat_xyzw()
    zero3 = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = types["geometry_msgs/msg/TwistWithCovariance"](
        twist=types["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36))
    with new_bag_writer(path) as writer:
        conn = writer.add_connection(topic, ODOMETRY, typestore=ts)
        for t, p, q in zip(traj.timestamps.tolist(), pos.tolist(), quat.tolist()):
            t_ns = round(t * 1e9)
            stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
            header = (types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id) if ros1
                      else types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id))
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
            msg = types["nav_msgs/msg/Odometry"](
                header=header, child_frame_id=child_frame_id,
                pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=twist)
            raw = ts.serialize_ros1(msg, ODOMETRY) if ros1 else ts.serialize_cdr(msg, ODOMETRY)
            writer.write(conn, t_ns, raw)


# -------------------------------------------------------------------------- registry


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info``: topics with type and count, and the time span."""
    with open_bag(path) as reader:
        summary: dict[str, Any] = {"version": "ROS 2" if reader.is2 else "ROS 1",
                                   "messages": int(sum(i.msgcount for i in reader.topics.values()))}
        if summary["messages"]:
            summary["time start"] = reader.start_time * 1e-9
            summary["duration s"] = reader.duration * 1e-9
        for name, info in sorted(reader.topics.items()):
            summary[f"topic {name}"] = f"{info.msgtype} x {info.msgcount}"
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    name = path.name.lower()
    if name.endswith(".bag"):
        return head.startswith(b"#ROSBAG V2.0")
    if name.endswith(".db3"):
        return head.startswith(b"SQLite format 3") and (path.parent / "metadata.yaml").exists()
    if name.endswith(".mcap"):
        return head.startswith(b"\x89MCAP")
    return b"rosbag2_bagfile_information" in head


def _sniff_folder(path: Path, head: bytes) -> bool:
    metadata = path / "metadata.yaml"
    try:
        return metadata.is_file() and b"rosbag2_bagfile_information" in metadata.read_bytes()[:4096]
    except OSError:
        return False


FORMATS = [
    FormatSpec(
        name="rosbag",
        description="ROS 1 .bag or ROS 2 bag (metadata.yaml + .db3/.mcap), via the optional rosbags; "
                    "sensor_msgs/PointCloud2 3D scans for posekit lidar-odometry",
        suffixes=(".bag", ".db3", ".mcap", "metadata.yaml"),
        summarize=summarize,
        sniff=_sniff,
        readers={"trajectory": read_odometry, "laserlog": read_laserlog, "lidar_scans": iter_point_clouds},
        writers={"trajectory": write_odometry, "laserlog": write_laserlog},
        priority=2,
    ),
    FormatSpec(
        name="rosbag2",
        description="ROS 2 bag folder (metadata.yaml + .db3/.mcap), via the optional rosbags; "
                    "sensor_msgs/PointCloud2 3D scans for posekit lidar-odometry",
        suffixes=(),
        summarize=summarize,
        sniff=_sniff_folder,
        readers={"trajectory": read_odometry, "laserlog": read_laserlog, "lidar_scans": iter_point_clouds},
        writers={"trajectory": write_odometry, "laserlog": write_laserlog},
        folder=True,
    ),
]
