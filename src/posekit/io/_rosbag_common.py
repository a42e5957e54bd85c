"""What the ROS bag modules share: opening a bag, message stamps, LaserScan messages (``rosbags``)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.types.scan import LaserScan
from posekit.util.optional import require

__all__ = ["IMU", "LASER_SCAN", "ODOMETRY", "POINT_CLOUD2", "laser_scan_from_msg", "new_bag_writer", "open_bag",
           "stamp_of"]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
IMU = "sensor_msgs/msg/Imu"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"


def _errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError)


def _bag_paths(path: Path) -> list[Path]:
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            raise FormatError(path, "folder is not a ROS 2 bag (no metadata.yaml)")
        return [path]
    name = path.name.lower()
    if name.endswith(".bag"):
        return [path]
    if name == "metadata.yaml" or name.endswith((".db3", ".mcap")):
        if not (path.parent / "metadata.yaml").exists():
            raise FormatError(path, "a ROS 2 storage file needs the bag's metadata.yaml beside it")
        return [path.parent]
    raise FormatError(path, "not a ROS bag: expected a .bag file, a ROS 2 bag folder, its metadata.yaml, "
                            ".db3 or .mcap")


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator[Any]:
    require("rosbags", extra="ros", purpose="reading ROS bags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such file or folder")
    errors = _errors()
    try:
        reader = AnyReader(_bag_paths(path), default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except errors as exc:
        raise FormatError(path, f"cannot open bag: {exc}") from None
    try:
        yield reader
    except errors as exc:
        raise FormatError(path, f"corrupt bag: {exc}") from None
    finally:
        reader.close()


def stamp_of(msg: Any, bag_time_ns: int) -> float:
    stamp = msg.header.stamp
    if stamp.sec == 0 and stamp.nanosec == 0:
        return bag_time_ns * 1e-9
    return stamp.sec + stamp.nanosec * 1e-9


def laser_scan_from_msg(msg: Any, bag_time_ns: int = 0) -> LaserScan:
    """A ``sensor_msgs/LaserScan`` message as a :class:`LaserScan`.

    Finite readings above ``range_max`` are "no return" in ROS (drivers write the sensor's code,
    e.g. SICK 81.91 m with ``range_max`` 80 m) and become ``+inf`` (REP-117), as the CARMEN reader
    does; NaN, ±Inf and readings below ``range_min`` are kept.
    """
    intensities = np.asarray(msg.intensities, dtype=np.float64)
    ranges = np.array(msg.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ranges[np.isfinite(ranges) & (ranges > float(msg.range_max))] = np.inf
    has_intensities = intensities.size == ranges.size and intensities.size > 0
    return LaserScan(ranges=ranges, angle_min=float(msg.angle_min),
                     angle_increment=float(msg.angle_increment), time=stamp_of(msg, bag_time_ns),
                     range_min=float(msg.range_min), range_max=float(msg.range_max),
                     intensities=intensities if has_intensities else None)


@contextlib.contextmanager
def new_bag_writer(path: Path) -> Iterator[Any]:
    """An open rosbags writer of a new bag at ``path`` (``.bag``: ROS 1, else a ROS 2 folder).

    The bag is written beside the target and renamed into place when the block ends without an
    error, so a failure leaves nothing behind; an existing ``path`` is refused.
    """
    import os
    import shutil
    import tempfile

    if path.exists():
        raise FormatError(path, "exists already; rosbags writers only create new bags")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        tmp = tmp_dir / path.name
        if path.suffix.lower() == ".bag":
            from rosbags.rosbag1 import Writer as Writer1

            writer: Any = Writer1(tmp)
        else:
            from rosbags.rosbag2 import Writer as Writer2

            writer = Writer2(tmp, version=9)
        with writer:
            yield writer
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
