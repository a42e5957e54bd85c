"""``posekit simulate-rover OUT_FOLDER``: write a simulated rover run (3D LiDAR scans, wheel/gyro
odometry, exact truth) as a scan folder; the job is :func:`posekit.apps.simulate_rover.run_simulate_rover`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    load_settings,
    non_negative_int,
    positive_int,
)

EXAMPLES = """\
  posekit simulate-rover rover1 --seed 1 --scans 250
  posekit lidar-odometry rover1 --truth rover1/truth.tum      then estimate it (odometry.tum: the prior)
  posekit lidar-odometry rover1 --truth rover1/truth.tum --no-prior
OUT_FOLDER holds NNNNNN.ply (sensor-frame points with a per-point time), times.txt, odometry.tum
(gyro-corrected wheel odometry with slip), truth.tum (exact sensor poses) and README.md.
"""


def register(subparsers) -> None:
    """Add ``posekit simulate-rover`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "simulate-rover", help="write a simulated rover run (3D LiDAR scans, odometry, truth)",
        description=("Simulate the rover of designs/003 driving over rough terrain with a 32-beam spinning "
                     "LiDAR (skewed sweeps with per-point times), gyro-corrected wheel odometry with slip and "
                     "exact ground truth, and write it as a scan folder for posekit lidar-odometry."),
        examples=EXAMPLES,
    )
    parser.add_argument("output_folder", type=Path, metavar="OUT_FOLDER",
                        help="the scan folder to write (made if needed; must not hold .ply scans)")
    parser.add_argument("--seed", type=non_negative_int, default=None, help="terrain and noise seed (default 0)")
    parser.add_argument("--scans", type=positive_int, default=None, metavar="N",
                        help="sweeps to simulate, 0.2 m apart (default 300)")
    add_settings_arguments(parser, config_help="run settings (YAML with seed, scans)", set_example="seed=2")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and write the folder; say what it holds."""
    from posekit.apps import simulate_rover as app

    settings = load_settings(app.RoverRunSettings, args, {"seed": args.seed, "scans": args.scans})
    s = app.run_simulate_rover(settings, output=args.output_folder, bars=bars(args))
    if not args.quiet:
        console().print(f"wrote {s.results}: {s.scans} scans ({s.points_per_scan:.0f} points each), "
                        f"{s.path_length:.1f} m of driving ({s.sim_seconds:.1f} s to simulate)")
    return 0
