"""The inputs of ``posekit lidar-odometry``: a folder of scans or a ROS bag, as a stream of frames.

``--from scan_folder`` (a folder of ``.pcd``/``.ply``/KITTI ``.bin`` with an optional
``times.txt``, :mod:`posekit.io.scan_folder`) or ``--from rosbag`` (a ROS 1 ``.bag``, a ROS 2 bag
folder or its ``metadata.yaml``/``.db3``/``.mcap``, PointCloud2 topic ``--topic`` or the only one,
:mod:`posekit.io.rosbag_pointcloud`; ``rosbag2``, the registry's name of a ROS 2 bag folder, is
taken too); detected from the path when not given.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from posekit.errors import ArgumentError, DataError
from posekit.io.rosbag_pointcloud import bag_point_cloud_topic, iter_bag_frames
from posekit.io.scan_folder import LidarFrame, open_scan_folder

__all__ = ["LIDAR_INPUT_FORMATS", "LidarInput", "open_lidar_input"]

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
