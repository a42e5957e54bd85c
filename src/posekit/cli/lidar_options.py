"""The input options that the LiDAR commands (lidar-odometry, lidar-map) share."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from posekit.cli.common import add_from_argument, add_truth_argument, bars, non_negative_int, positive_int

__all__ = ["add_lidar_input_arguments", "lidar_job_arguments"]


def add_lidar_input_arguments(parser: argparse.ArgumentParser) -> None:
    """INPUT (a scan folder or a bag), ``--from``, ``--topic``, the odometry prior (``--odometry``,
    ``--no-prior``), ``--truth`` and the scan range (``--first``, ``--limit``)."""
    parser.add_argument("input", type=Path, metavar="INPUT", help="folder of scans, or a ROS bag")
    add_from_argument(parser, what="INPUT (scan_folder or rosbag)")
    parser.add_argument("--topic", default=None, help="PointCloud2 topic of a bag (default: the only one)")
    parser.add_argument("--odometry", type=Path, default=None, metavar="FILE",
                        help="wheel/gyro odometry of the sensor as the prior: a TUM file or a bag with one "
                             "nav_msgs/Odometry topic (default: odometry.tum inside a scan folder, if any)")
    parser.add_argument("--no-prior", action="store_true",
                        help="ignore any odometry prior and predict with the motion model (use_prior=false)")
    add_truth_argument(parser, help="reference trajectory (TUM, or KITTI with one pose per scan) to score against")
    parser.add_argument("--first", type=non_negative_int, default=0, metavar="N", help="skip the first N scans")
    parser.add_argument("--limit", type=positive_int, default=None, metavar="N", help="process at most N scans")


def lidar_job_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of the LiDAR jobs that :func:`add_lidar_input_arguments` and the common
    options give (input, format, topic, prior, truth, scan range, output, progress, figures)."""
    return {"input": args.input, "fmt": args.fmt, "topic": args.topic, "truth": args.truth, "first": args.first,
            "limit": args.limit, "output": args.output, "bars": bars(args), "plot": args.plot,
            "odometry": args.odometry}
