"""LiDAR scans from ``sensor_msgs/PointCloud2`` topics of ROS 1 / ROS 2 bags (extra ``ros``: rosbags).

The topic is chosen with ``topic=``, or found when the bag has exactly one PointCloud2 topic; a
bag without one is a :class:`~posekit.errors.DataError` that lists the bag's topics.  Decoding
of a message is :func:`posekit.io.rosbag.point_cloud_from_msg`; per-point times come from a field
``t`` / ``time`` / ``timestamp`` / ``offset_time``
(:func:`posekit.io.scan_folder.sweep_times_from_fields`), measured from the header stamp; they
are returned relative to the middle of the sweep and the frame's time is the header stamp moved
to that middle, as for a scan folder.  :func:`write_point_cloud_bag` writes
such a bag (tests, simulated runs).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from posekit.errors import DataError
from posekit.io._rosbag_common import new_bag_writer
from posekit.io.rosbag import POINT_CLOUD2, bag_topics, iter_point_clouds
from posekit.io.scan_folder import LidarFrame, sweep_times_from_fields
from posekit.util.optional import require

__all__ = ["bag_point_cloud_topic", "iter_bag_frames", "write_point_cloud_bag"]


def bag_point_cloud_topic(path: str | Path, topic: str | None = None) -> tuple[str, int]:
    """The PointCloud2 topic to read and its message count.

    Raises
    ------
    DataError
        ``topic`` is not a PointCloud2 topic of the bag, the bag has none, or several and no
        ``topic`` was given.
    """
    topics = bag_topics(path)
    clouds = {name: count for name, (msgtype, count) in topics.items() if msgtype == POINT_CLOUD2}
    listing = ", ".join(f"{name} ({msgtype})" for name, (msgtype, _) in sorted(topics.items())) or "none"
    if topic is not None:
        if topic not in clouds:
            raise DataError(f"{path}: {topic!r} is not a {POINT_CLOUD2} topic; the bag's topics: {listing}")
        return topic, clouds[topic]
    if not clouds:
        raise DataError(f"{path}: no {POINT_CLOUD2} topic (a 3D LiDAR needs one); the bag's topics: {listing}")
    if len(clouds) > 1:
        raise DataError(f"{path}: several {POINT_CLOUD2} topics {sorted(clouds)}: choose one with --topic")
    name = next(iter(clouds))
    return name, clouds[name]


def iter_bag_frames(path: str | Path, *, topic: str | None = None) -> Iterator[LidarFrame]:
    """Stream the scans of a PointCloud2 topic in bag order as :class:`LidarFrame`.

    A frame's time is the header stamp, moved to the middle of the sweep when the cloud has
    per-point times (see the module notes).
    """
    name, _ = bag_point_cloud_topic(path, topic)
    for k, (stamp, cloud) in enumerate(iter_point_clouds(path, topic=name)):
        xyz = np.asarray(cloud.xyz, dtype=np.float64)
        ptimes, shift = sweep_times_from_fields(cloud.fields, xyz.shape[0])
        yield LidarFrame(index=k, time=float(stamp) + shift, points=xyz, point_times=ptimes, source=f"{name}#{k}")


def _cloud_msg(types, ts, ros1: bool, t_ns: int, points: np.ndarray, times: np.ndarray | None,
               frame_id: str):
    stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    header = (types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id) if ros1
              else types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id))
    names = ["x", "y", "z"] + (["time"] if times is not None else [])
    fields = [types["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1)
              for i, n in enumerate(names)]
    cols = [np.asarray(points, dtype=np.float64)] + ([np.asarray(times).reshape(-1, 1)] if times is not None else [])
    data = np.ascontiguousarray(np.hstack(cols).astype("<f4")).view(np.uint8).reshape(-1)
    n = int(points.shape[0])
    return types["sensor_msgs/msg/PointCloud2"](
        header=header, height=1, width=n, fields=fields, is_bigendian=False, point_step=4 * len(names),
        row_step=4 * len(names) * n, data=data, is_dense=False)


def write_point_cloud_bag(path: str | Path, times: Sequence[float], scans: Sequence[np.ndarray], *,
                          point_times: Sequence[np.ndarray] | None = None, topic: str = "/points",
                          frame_id: str = "lidar") -> None:
    """Write scans as ``sensor_msgs/PointCloud2`` (float32 x y z [time]); ``.bag``: ROS 1, else ROS 2.

    ``times`` (s, >= 0) are the header stamps and bag times; ``point_times`` (s) become a ``time``
    field.  The bag is written beside ``path`` and renamed into place.
    """
    require("rosbags", extra="ros", purpose="writing ROS bags")
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if len(times) != len(scans) or (point_times is not None and len(point_times) != len(scans)):
        raise DataError(f"{len(times)} times for {len(scans)} scans")
    ros1 = path.suffix.lower() == ".bag"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    with new_bag_writer(path) as writer:
        conn = writer.add_connection(topic, POINT_CLOUD2, typestore=ts)
        for k, (t, pts) in enumerate(zip(times, scans)):
            t_ns = round(float(t) * 1e9)
            msg = _cloud_msg(ts.types, ts, ros1, t_ns, np.asarray(pts),
                             None if point_times is None else point_times[k], frame_id)
            raw = ts.serialize_ros1(msg, POINT_CLOUD2) if ros1 else ts.serialize_cdr(msg, POINT_CLOUD2)
            writer.write(conn, t_ns, raw)
