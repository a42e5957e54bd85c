"""ROS message objects for the bag writers (``rosbags`` typestore classes), ROS 1 or ROS 2 flavoured."""

from __future__ import annotations

from typing import Any

import numpy as np

from posekit.types.scan import LaserScan

__all__ = ["MessageFactory"]


class MessageFactory:
    """Builds and serialises the messages of :mod:`posekit.io.rosbag_laserlog`.

    Parameters
    ----------
    typestore
        A ``rosbags`` typestore (``ROS1_NOETIC`` for ROS 1 bags, ``ROS2_HUMBLE`` otherwise).
    ros1
        Serialise as ROS 1 (headers with ``seq``) or CDR.
    """

    def __init__(self, typestore: Any, ros1: bool) -> None:
        self.ts = typestore
        self.types = typestore.types
        self.ros1 = ros1

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        raw = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        return bytes(raw)

    def header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if self.ros1:
            return self.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return self.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _quaternion(self, yaw: float) -> Any:
        return self.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)),
                                                         w=float(np.cos(yaw / 2)))

    def odometry(self, t_ns: int, xytheta: np.ndarray) -> Any:
        """``nav_msgs/Odometry`` ``odom -> base_link`` at ``[x, y, yaw]`` (covariances, twist zero)."""
        t = self.types
        zero3 = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36))
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(xytheta[0]), y=float(xytheta[1]), z=0.0),
            orientation=self._quaternion(float(xytheta[2])))
        return t["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "odom"), child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)), twist=twist)

    def tf(self, transforms: list[tuple[int, str, str, np.ndarray]]) -> Any:
        """``tf2_msgs/TFMessage`` of ``(t_ns, parent, child, [x, y, yaw])`` transforms."""
        t = self.types
        stamped = [t["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(xyt[0]), y=float(xyt[1]), z=0.0),
                rotation=self._quaternion(float(xyt[2]))))
            for t_ns, parent, child, xyt in transforms]
        return t["tf2_msgs/msg/TFMessage"](transforms=stamped)

    def laser_scan(self, t_ns: int, scan: LaserScan) -> Any:
        """``sensor_msgs/LaserScan`` in frame ``laser`` (ranges and intensities as float32)."""
        n = scan.beam_count
        intensities = (np.asarray(scan.intensities, dtype=np.float32) if scan.intensities is not None
                       else np.zeros(0, dtype=np.float32))
        return self.types["sensor_msgs/msg/LaserScan"](
            header=self.header(t_ns, "laser"), angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_min + (n - 1) * scan.angle_increment),
            angle_increment=float(scan.angle_increment), time_increment=0.0, scan_time=0.0,
            range_min=float(scan.range_min), range_max=float(scan.range_max),
            ranges=np.asarray(scan.ranges, dtype=np.float32), intensities=intensities)
