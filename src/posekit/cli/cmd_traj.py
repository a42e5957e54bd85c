"""``posekit traj EST... --truth REF``: APE or RPE of trajectories against a reference, with evo's
options; the job is :func:`posekit.apps.traj.run_traj`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_from_argument,
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    add_truth_argument,
    bars,
    console,
    finite_float,
    load_settings,
    non_negative_float,
    positive_float,
    positive_int,
    show_in_rerun,
)
from posekit.eval.trajectory_options import ALIGN_METHODS, DELTA_UNIT_NAMES, POSE_RELATIONS

EXAMPLES = """\
  posekit traj estimated.txt --truth groundtruth.txt                       # evo_ape tum gt est
  posekit traj est.txt --truth gt.txt --align se3 --pose-relation angle_deg # evo_ape ... -a -r angle_deg
  posekit traj est.txt --truth gt.txt --align sim3 --n-align 100            # evo_ape ... -as --n_to_align 100
  posekit traj a.tum b.kitti c.g2o --truth gt.tum --metric rpe --delta 1 --delta-unit m
  posekit traj results/demo/latest/trajectory.tum --truth results/demo/latest/groundtruth.tum
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "traj", help="APE / RPE of trajectories against a reference (evo's metrics and options)",
        description=("Match the poses of every estimate EST with the reference's (--truth) by time stamp, "
                     "align them (--align) and take the absolute (ape) or relative (rpe) pose error under a "
                     "pose relation, with the same numbers as evo_ape / evo_rpe.  Inputs: any trajectory "
                     "posekit reads (TUM, KITTI + .times.txt, CARMEN, DP-SLAM, ROS bag nav_msgs/Odometry) "
                     "and pose graphs (g2o, iSAM: vertex poses, time = vertex id).  Writes a results folder: "
                     "metrics.json, errors_<EST>.csv (per pose or pair), trajectories.png (all estimates over "
                     "the reference), errors.png, report.md, config.yml."),
        examples=EXAMPLES,
    )
    parser.add_argument("estimates", type=Path, nargs="+", metavar="EST",
                        help="estimated trajectory file(s); several are drawn in one plot")
    add_truth_argument(parser, help="the reference trajectory (required)", required=True)
    parser.add_argument("--metric", choices=["ape", "rpe"], default=None,
                        help="absolute (default) or relative pose error")
    parser.add_argument("--pose-relation", choices=POSE_RELATIONS,
                        default=None, help="what error of a pose is taken (default trans_part, metres)")
    parser.add_argument("--align", choices=ALIGN_METHODS, default=None,
                        help="align the estimate first (default none, as evo)")
    parser.add_argument("--n-align", type=positive_int, default=None, metavar="N",
                        help="fit the alignment on the first N matched poses (default all)")
    parser.add_argument("--delta", type=positive_float, default=None, metavar="D", help="RPE: pair spacing (default 1)")
    parser.add_argument("--delta-unit", choices=list(DELTA_UNIT_NAMES), default=None,
                        help="RPE: delta in frames (default), metres travelled or seconds")
    parser.add_argument("--all-pairs", action="store_const", const=True, default=None,
                        help="RPE: a pair from every pose instead of consecutive segments")
    parser.add_argument("--pairs-from", choices=["estimate", "reference"], default=None,
                        help="RPE: whose path/clock measures delta (default estimate, as evo)")
    parser.add_argument("--max-diff", type=non_negative_float, default=None, metavar="S",
                        help="largest time difference of matched poses in seconds (default 0.01)")
    parser.add_argument("--t-offset", type=finite_float, default=None, metavar="S",
                        help="seconds added to the estimates' stamps before matching (default 0)")
    add_from_argument(parser, what="every input")
    add_settings_arguments(parser, config_help="settings file (the config.yml of an earlier run)",
                           set_example="max_diff=0.02")
    add_output_argument(parser)
    add_plot_argument(parser, what="trajectories.png and errors.png")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import traj as app

    dotted = {"metric": args.metric, "pose_relation": args.pose_relation, "align": args.align,
              "n_align": args.n_align, "delta": args.delta, "delta_unit": args.delta_unit,
              "all_pairs": args.all_pairs, "pairs_from": args.pairs_from, "max_diff": args.max_diff,
              "t_offset": args.t_offset}
    settings = load_settings(app.TrajSettings, args, dotted)
    s = app.run_traj(settings, truth=args.truth, estimates=args.estimates, fmt=args.fmt, output=args.output,
                     bars=bars(args), plot=args.plot)
    out = console()
    unit = f" ({s.unit})" if s.unit else " (unit-less)"
    out.print(f"[bold]{settings.metric.upper()}[/] {settings.pose_relation}{unit}, align {settings.align}")
    for name, st in s.stats.items():
        out.print(f"  {name}: rmse {st['rmse']:.6g}  mean {st['mean']:.6g}  median {st['median']:.6g}  "
                  f"max {st['max']:.6g}  ({st['n']} compared)")
    out.print(f"results: {s.results}")
    show_in_rerun(args, s.results)
    return 0
