"""The inputs of ``posekit lidar-odometry``: a folder of scans or a ROS bag, as a stream of frames.

``--from scan_folder`` (a folder of ``.pcd``/``.ply``/KITTI ``.bin`` with an optional
``times.txt``, :mod:`posekit.io.scan_folder`) or ``--from rosbag`` (a ROS 1 ``.bag``, a ROS 2 bag
folder or its ``metadata.yaml``/``.db3``/``.mcap``, PointCloud2 topic ``--topic`` or the only one,
:mod:`posekit.io.rosbag_pointcloud`; ``rosbag2``, the registry's name of a ROS 2 bag folder, is
taken too); detected from the path when not given.

The odometry prior (wheel odometry / gyro, ``designs/003`` §3.1), :func:`open_odometry_prior`:
``--odometry FILE`` (a TUM file, or a bag with one ``nav_msgs/Odometry`` topic), else an
``odometry.tum`` inside a scan folder.  It is taken as the sensor's motion (no extrinsic is
applied), in any fixed frame: only its increments are used.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from posekit.errors import ArgumentError, DataError
from posekit.io.rosbag import read_odometry
from posekit.io.rosbag_pointcloud import bag_point_cloud_topic, iter_bag_frames
from posekit.io.scan_folder import LidarFrame, open_scan_folder
from posekit.io.tum import read_tum
from posekit.odometry.lidar3d_prior import check_odometry
from posekit.types.trajectory import Trajectory

__all__ = ["LIDAR_INPUT_FORMATS", "ODOMETRY_FILE", "LidarInput", "open_lidar_input", "open_odometry_prior"]

ODOMETRY_FILE = "odometry.tum"

LIDAR_INPUT_FORMATS = ("scan_folder", "rosbag")


@dataclass(frozen=True, kw_only=True)
class LidarInput:
    """An opened input: its ``kind`` (one of :data:`LIDAR_INPUT_FORMATS`), ``path``, number of
    scans ``count``, the ``topic`` (bags) and ``frames(start)``, a fresh iterator over the scans
    from index ``start`` on (a scan folder reads only those files; a bag, read in order, still
    decodes the messages before ``start``)."""

    kind: str
    path: Path
    count: int
    topic: str | None
    frames: Callable[[int], Iterator[LidarFrame]]


def _is_bag(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith((".bag", ".db3", ".mcap")) or name == "metadata.yaml" or \
        (path.is_dir() and (path / "metadata.yaml").is_file())


def open_lidar_input(path: str | Path, *, fmt: str | None = None, topic: str | None = None,
                     period: float = 0.1) -> LidarInput:
    """Open ``path`` as ``fmt`` (or detect it).

    Raises
    ------
    ArgumentError
        ``fmt`` unknown, or ``topic`` given for a scan folder.
    DataError, FormatError
        Not readable as that input (no scans, no PointCloud2 topic, bad ``times.txt``).
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file or folder")
    kind = {"rosbag2": "rosbag"}.get(fmt or "", fmt) or ("rosbag" if _is_bag(path) else "scan_folder")
    if kind not in LIDAR_INPUT_FORMATS:
        raise ArgumentError(f"unknown input format {kind!r}; expected one of {', '.join(LIDAR_INPUT_FORMATS)}")
    if kind == "scan_folder":
        if topic is not None:
            raise ArgumentError("--topic is for ROS bags; a scan folder has no topics")
        folder = open_scan_folder(path, period=period)
        return LidarInput(kind=kind, path=path, count=len(folder), topic=None, frames=folder.frames_from)
    name, count = bag_point_cloud_topic(path, topic)

    def bag_frames(start: int) -> Iterator[LidarFrame]:
        return (frame for frame in iter_bag_frames(path, topic=name) if frame.index >= start)

    return LidarInput(kind=kind, path=path, count=count, topic=name, frames=bag_frames)


def open_odometry_prior(source: LidarInput, odometry: str | os.PathLike[str] | None = None) -> tuple[Trajectory, Path] | None:
    """The odometry prior of ``source`` and where it came from (module notes), or ``None``.

    Raises
    ------
    DataError, FormatError
        ``odometry`` missing or unreadable (the TUM or bag reader's error, naming file and line
        or message), or holding fewer than two poses.
    """
    if odometry is None:
        if source.kind != "scan_folder" or not (source.path / ODOMETRY_FILE).is_file():
            return None
        path = source.path / ODOMETRY_FILE
    else:
        path = Path(odometry)
        if not path.exists():
            raise DataError(f"{path}: no such odometry file")
    if _is_bag(path):
        traj = read_odometry(path)
    else:
        traj = read_tum(path).as_se3()
    try:
        check_odometry(traj)
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from None
    return traj, path
