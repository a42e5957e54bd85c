"""``posekit slam LOG``: 2D graph SLAM over a laser log, writing a results folder; the job is
:func:`posekit.apps.slam.run_slam`."""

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
    add_truth_argument,
    bars,
    console,
    load_settings,
    positive_float,
    show_in_rerun,
)

EXAMPLES = """\
  posekit slam ../shared/data/laser/intel.clf.bz2
  posekit slam intel.clf.bz2 --truth ../shared/data/laser/relations/intel.relations
  posekit slam fr079.clf.bz2 --truth ../shared/data/laser/radish_corrected/freiburg-079-corrected.log.gz
  posekit slam intel.clf.bz2 --limit 2000 --set loop.min_score=0.65 -o runs
  posekit slam exp1.dat --odometry none --no-plot        # scan matching only, no figures
  posekit slam run.bag --scan-topic /scan --odom-topic /odom   # a ROS 1 bag (ROS 2: the bag folder)
  posekit slam scans/ --no-plot        # a folder of planar scans (.pcd/.ply/.bin/.csv) + times.txt [+ odometry.tum]
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "slam", help="2D graph SLAM with loop closure over a laser log",
        description=("Local-map laser odometry makes keyframes; older keyframes near the new one (by the "
                     "graph's uncertainty) are verified as loop closures by branch-and-bound correlative "
                     "matching and ICP; a max-mixture pose graph is re-optimised online. Writes "
                     "trajectory.tum/.kitti (the robot's base_link poses), trajectory_laser.tum, odometry.tum, "
                     "graph.g2o, map.png, map.pgm+map.yaml, trajectory.png, closures.csv, keyframes.csv, "
                     "metrics.json, report.md, config.yml (and relations_worst.png with a .relations --truth). "
                     "Ctrl-C stops the run after the current scan and writes the results of the scans processed "
                     "so far (status.json: interrupted)."),
        examples=EXAMPLES,
    )
    parser.add_argument("log", type=Path, metavar="LOG", help="laser log (any format posekit reads as a laserlog), a ROS bag, or a folder of planar scans")
    add_log_arguments(parser, odometry_help="odometry source (default auto; none: scan matching only)")
    parser.add_argument("--scan-topic", metavar="TOPIC", default=None,
                        help="ROS bag: the sensor_msgs/LaserScan topic (default: the only one)")
    parser.add_argument("--odom-topic", metavar="TOPIC", default=None,
                        help="ROS bag: the nav_msgs/Odometry topic, or /tf for the odom -> base transforms "
                             "(default: the only Odometry topic, else /tf)")
    add_truth_argument(parser, help="score the robot trajectory on FILE: Kümmerle et al. (2009) ground-truth "
                                    "relations (a .relations file: all, local, revisit, share above 0.5 m, the worst "
                                    "drawn on the map in relations_worst.png), or a GMapping-corrected Radish log of "
                                    "the same run (relations drawn from GMapping's poses and the loop closures' "
                                    "precision/recall: a diagnostic, not ground truth)")
    parser.add_argument("--window", type=positive_float, default=20.0, metavar="SECONDS",
                        help="relations at most this far apart (s) are local, the rest revisits (and the window of "
                             "the relations drawn from a corrected log)")
    add_plot_argument(parser, what="the figures (map.png, trajectory.png, relations_worst.png, "
                                   "closures_off_reference.png); map.pgm + map.yaml are still written")
    add_settings_arguments(parser, config_help="settings file (see config.yml of a run)",
                           set_example="loop.min_score=0.65")
    add_output_argument(parser)
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import slam as app

    settings = load_settings(app.SlamConfig, args)
    s = app.run_slam(settings, log=args.log, fmt=args.fmt, odometry=args.odometry, first=args.first,
                     limit=args.limit, truth=args.truth, window=args.window, output=args.output, bars=bars(args),
                     plot=args.plot, graceful=True,
                     scan_topic=args.scan_topic, odom_topic=args.odom_topic)
    _print_summary(s)
    show_in_rerun(args, s.results)
    return 130 if s.interrupted else 0


def _print_summary(s) -> None:
    out = console()
    if s.interrupted:
        out.print("[yellow]interrupted: wrote the results of the scans processed so far[/]")
    out.print(f"[bold]{s.scans}[/] scans ({s.scans_unmatched} not matched by the front end), "
              f"{s.keyframes} keyframes, {s.closures_in_graph} loop closures in {s.seconds:.1f} s "
              f"(cpu {s.cpu_seconds:.1f} s)")
    for msg in s.messages[:8]:
        out.print(f"[yellow]note:[/] {msg}")
    if s.evaluation is not None:
        e = s.evaluation
        verified = (f" ({e['verified_trans_mean']:.3f} ± {e['verified_trans_std']:.3f} m over the "
                    f"{e['verified_relations']['kept']} ICP-verified ones)" if "verified_trans_mean" in e else "")
        out.print(f"Kümmerle relation error: {e['trans_mean']:.3f} ± {e['trans_std']:.3f} m, "
                  f"{e['rot_mean_deg']:.2f} ± {e['rot_std_deg']:.2f} deg over {e['relations']} relations{verified}; "
                  f"loop closures precision {e['closures']['precision']} (adjudicated "
                  f"{e['closures']['precision_adjudicated']}), recall {e['closures']['recall']}")
    if s.kummerle is not None:
        out.print(f"Kümmerle relations ({s.truth.name}): {s.kummerle['line']}")
    out.print(f"results: {s.results}")
