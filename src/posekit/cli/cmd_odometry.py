"""``posekit odometry LOG``: laser odometry (scan-to-local-map or scan-to-scan) over a 2D log; the
job is :func:`posekit.apps.odometry.run_odometry`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_log_arguments,
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    load_settings,
    non_negative_int,
    show_in_rerun,
)

EXAMPLES = """\
  posekit odometry ../shared/data/laser/intel.clf.bz2
  posekit odometry intel.clf.bz2 --matcher point_to_point --search kdtree --mode scan_to_scan
  posekit odometry fr079.clf.bz2 --fusion ci --set local_map.buffer_scans=30 -o runs
  posekit odometry exp1.dat --config odometry.yml --limit 500 --no-plot
  posekit odometry mit-csail.bag --odom-topic /tf                 # a ROS bag, odometry from TF
  posekit odometry scans/ --limit 300     # a folder of planar scans + times.txt [+ odometry.tum]
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "odometry", help="laser odometry over a 2D laser log (CARMEN, Mines, DP-SLAM)",
        description=("Register every scan of LOG against a local map of recent scans (the rover's "
                     "Algorithm 1) or against the previous scan, starting from the wheel odometry, and "
                     "write a results folder: trajectory.tum, trajectory.kitti (+ .times.txt), "
                     "diagnostics.csv (one row per scan), trajectory.png (path and scans in the world "
                     "frame), config.yml and metrics.json."),
        examples=EXAMPLES,
    )
    parser.add_argument("log", type=Path, metavar="LOG", help="laser log (any format posekit reads as a laserlog), a ROS bag, or a folder of planar scans")
    parser.add_argument("--mode", choices=["scan_to_map", "scan_to_scan"], default=None,
                        help="match against the local map (default) or the previous scan")
    parser.add_argument("--matcher", choices=["point_to_line", "point_to_point"], default=None,
                        help="ICP error metric (default point_to_line)")
    parser.add_argument("--search", choices=["auto", "boxing", "kdtree", "brute"], default=None,
                        help="neighbour search backend (default auto: the faster one in 2D)")
    parser.add_argument("--fusion", choices=["none", "ci"], default=None,
                        help="fuse ICP with odometry by Covariance Intersection (default none)")
    add_log_arguments(parser, odometry_help="odometry source for the initial guesses (default auto)")
    parser.add_argument("--scan-topic", metavar="TOPIC", default=None,
                        help="ROS bag: the sensor_msgs/LaserScan topic (default: the only one)")
    parser.add_argument("--odom-topic", metavar="TOPIC", default=None,
                        help="ROS bag: the nav_msgs/Odometry topic, or /tf for the odom -> base transforms "
                             "(default: the only Odometry topic, else /tf)")
    add_settings_arguments(parser, config_help="settings file (see config.yml of a run)",
                           set_example="icp.search.max_distance=0.3")
    add_output_argument(parser)
    parser.add_argument("--plot-scans", type=non_negative_int, default=400, metavar="N",
                        help="draw at most N scans in the PNG (0: trajectory only)")
    add_plot_argument(parser, what="trajectory.png")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import odometry as app

    dotted = {"mode": args.mode, "icp.metric": args.matcher, "icp.search.backend": args.search,
              "fusion": args.fusion}
    settings = load_settings(app.OdometryConfig, args, dotted)
    s = app.run_odometry(settings, log=args.log, fmt=args.fmt, odometry=args.odometry, first=args.first,
                         limit=args.limit, plot_scans=args.plot_scans, output=args.output, bars=bars(args),
                         plot=args.plot, scan_topic=args.scan_topic, odom_topic=args.odom_topic,
                         graceful=True)
    out = console()
    out.print(f"[bold]{s.scans}[/] scans in {s.seconds:.1f} s ({s.scans_per_second:.0f} scans/s): "
              + ", ".join(f"{k} {v}" for k, v in s.status_counts.items() if v))
    if s.failure_reasons:
        out.print("failures: " + ", ".join(f"{k} ({v})" for k, v in s.failure_reasons.items()))
    out.print(f"results: {s.results}")
    show_in_rerun(args, s.results)
    return 130 if s.interrupted else 0  # Ctrl-C / SIGTERM: the scans so far were written
