"""``posekit simulate-uav OUT.uavlog``: write the simulated log of a built-in mission; the job is
:func:`posekit.apps.simulate_uav.run_simulate_uav`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.cmd_demo import add_mission_arguments, mission_options
from posekit.cli.common import add_settings_arguments, add_subcommand, bars, console, load_settings

EXAMPLES = """\
  posekit simulate-uav flight.uavlog --world warehouse --seed 2 --fault imu_bias
  posekit simulate-uav short.uavlog --duration 30         the first 30 s of the office mission
  posekit simulate-uav flight.uavlog --config mission.yml --set seed=4
  posekit fly flight.uavlog                               then estimate it
OUT.uavlog holds meta.yaml, imu.txt, baro.txt, laser_times.npy, laser_ranges.npy and the ground
truth groundtruth.tum (docs/formats.md).  The settings (--config, --set) are world, seed, fault
and duration.
"""


def register(subparsers) -> None:
    """Add ``posekit simulate-uav`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "simulate-uav", help="write a simulated UAV log (mirrored laser, IMU, barometer)",
        description="Simulate the built-in mission of a built-in world and write the log folder.",
        examples=EXAMPLES,
    )
    parser.add_argument("output_log", type=Path, metavar="OUT.uavlog",
                        help="the log folder to write (made if needed; its files are overwritten)")
    add_mission_arguments(parser)
    add_settings_arguments(parser, config_help="mission settings (YAML with world, seed, fault, duration)",
                           set_example="fault=imu_bias")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and write the log; say what it holds."""
    from posekit.apps import simulate_uav as app

    settings = load_settings(app.MissionSettings, args, mission_options(args))
    s = app.run_simulate_uav(settings, output_log=args.output_log, bars=bars(args))
    if not args.quiet:
        console().print(f"wrote {args.output_log}: {s.scans} scans, {s.imu_samples} IMU samples, "
                        f"{s.duration:.1f} s of flight ({s.sim_seconds:.1f} s to simulate)")
    return 0
