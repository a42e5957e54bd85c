"""``posekit fly LOG.uavlog``: run the UAV estimator on a recorded (or simulated) log; the job is
:func:`posekit.apps.fly.run_fly`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.cmd_demo import print_summary
from posekit.cli.common import (
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    load_settings,
    show_in_rerun,
)

EXAMPLES = """\
  posekit simulate-uav flight.uavlog --world office --seed 1
  posekit fly flight.uavlog                      estimate, write results/fly/<time>/
  posekit fly flight.uavlog --config est.yml     with your own settings (the config.yml of a run)
  posekit fly flight.uavlog --set search=boxing --no-plot -o runs
The run folder DIR/fly/<time>/ holds report.md, trajectory.tum / .kitti, diagnostics.csv, the
per-storey maps (map_level<k>.pgm + .yaml), metrics.json (timings, storeys and, when the log holds
ground truth, the errors), config.yml and the figures (trajectory_3d.png, altitude_and_errors.png,
map_level<k>.png).
"""


def register(subparsers) -> None:
    """Add ``posekit fly`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "fly", help="estimate the UAV pose and per-floor maps from a UAV log",
        description="Run the mirrored-laser + IMU + barometer estimator on a posekit UAV log folder "
                    "(format: docs/formats.md). If the log holds ground truth, the report scores it.",
        examples=EXAMPLES,
    )
    parser.add_argument("log", type=Path, metavar="LOG.uavlog",
                        help="posekit UAV log folder (posekit simulate-uav writes one)")
    add_output_argument(parser)
    add_plot_argument(parser, what="the figures (report.md then says they were skipped)")
    add_settings_arguments(parser, config_help="estimator settings (YAML: the config.yml of an earlier fly or "
                           "demo run)", set_example="search=boxing")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Estimate the flight; print the error table (with ground truth) and the run folder."""
    from posekit.apps import fly as app

    settings = load_settings(app.EstimatorConfig, args)
    s = app.run_fly(settings, log=args.log, output=args.output, bars=bars(args), plot=args.plot, graceful=True)
    if not args.quiet:
        if s.errors is not None:
            print_summary(s.errors, s.timings, s.results)
        else:
            console().print(f"results: {s.results}")
    show_in_rerun(args, s.results)
    return 130 if s.interrupted else 0  # Ctrl-C / SIGTERM: the scans so far were written
