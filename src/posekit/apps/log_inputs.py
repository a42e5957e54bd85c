"""Odometry inputs straight from a laser-log file or scan folder: the boundary between :mod:`posekit.io`
(any registered laser-log format) and :func:`posekit.odometry.odometry_inputs`.  Used by the jobs of
``posekit odometry`` and ``posekit slam`` and by the ``eval-slam`` batch tasks."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from posekit.errors import DataError
from posekit.io.registry import FormatSpec, detect, get_format
from posekit.odometry.pipeline import OdometryInputs, odometry_inputs
from posekit.util.progress import Progress

__all__ = ["read_odometry_inputs"]


def read_odometry_inputs(path: str | os.PathLike[str], *, fmt: str | None = None, odometry: str = "auto",
                         first: int = 0, limit: int | None = None, progress: Progress | None = None,
                         scan_topic: str | None = None,
                         odom_topic: str | None = None) -> tuple[FormatSpec, Any, OdometryInputs]:
    """Read a laser log into odometry inputs cut to ``first`` / ``limit`` scans.

    Parameters
    ----------
    path
        The log, of any registered laser-log format (a ROS 2 bag is a folder), or a folder of planar
        scans with ``times.txt`` and an optional ``odometry.tum`` (format ``laser_scan_folder``,
        :mod:`posekit.io.laser_scan_folder`).
    fmt
        A format name (``posekit info --formats``) to skip detection.
    odometry
        Odometry source: ``auto``, ``odom``, ``ticks``, ``scan`` or ``none``
        (:func:`posekit.odometry.odometry_inputs`).
    first, limit
        Skip the first ``first`` scans, keep at most ``limit`` of the rest (``None``: all).
    progress
        Receives the bytes read.
    scan_topic, odom_topic
        ROS bags only: the ``sensor_msgs/LaserScan`` topic and the ``nav_msgs/Odometry`` topic (or
        ``/tf``); each auto-detected when ``None`` and the bag has exactly one
        (:func:`posekit.io.rosbag_laserlog.read_laserlog`).

    Returns
    -------
    tuple
        ``(format spec, laserlog, inputs)``; the scans whose time goes backwards are left out
        (named in ``inputs.notes``).

    Raises
    ------
    DataError
        The file is missing, its format holds no laser scans, a topic was given for a file that
        is not a bag, or no scan is left after the cut.
    """
    p = Path(path)
    if not (p.is_file() or p.is_dir()):
        raise DataError(f"{p}: log file not found")
    spec = get_format(fmt) if fmt else detect(p, kind="laserlog")
    if "laserlog" not in spec.readers:
        hint = ": its scans are 3D (posekit lidar-odometry reads them)" if spec.name == "scan_folder" else ""
        raise DataError(f"{p}: format {spec.name} holds no laser scans{hint}")
    topics = {k: v for k, v in (("scan_topic", scan_topic), ("odom_topic", odom_topic)) if v is not None}
    if topics and spec.name not in ("rosbag", "rosbag2"):
        raise DataError(f"{p}: --{next(iter(topics)).replace('_', '-')} applies to ROS bags, not {spec.name} files")
    laserlog = spec.readers["laserlog"](p, progress=progress, **topics)
    inputs: OdometryInputs = odometry_inputs(laserlog, odometry=odometry)
    inputs = inputs.subset(first, None if limit is None else first + limit).without_backward_times()
    if len(inputs) == 0:
        raise DataError(f"{p}: no scans left after --first {first} --limit {limit}")
    return spec, laserlog, inputs
