"""``posekit demo``: the built-in multi-floor UAV mission, end to end (no data needed); the job is
:func:`posekit.apps.demo.run_demo`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    add_write_argument,
    bars,
    console,
    load_settings,
    non_negative_int,
    positive_float,
    show_in_rerun,
)

EXAMPLES = """\
  posekit demo                               office world, seed 0, whole mission (~6 min of flight)
  posekit demo --world warehouse --seed 3    the three-storey layout
  posekit demo --world intel                 a building made from the Intel lab's floor plan
  posekit demo --fault mirror_occluded       inject a fault (laser_dropout, mirror_occluded, baro_step, imu_bias)
  posekit demo --duration 60 --no-plot       the first minute, no figures
  posekit demo --write flight.uavlog         also keep the simulated log (replay it with posekit fly)
  posekit demo --set ekf.accel_noise=0.08 -o runs
The run folder DIR/demo/<time>/ holds report.md, trajectory.tum / .kitti, diagnostics.csv, the
per-storey maps (map_level<k>.pgm + .yaml), metrics.json (errors, timings), config.yml (the
estimator settings) and the figures (trajectory_3d.png, altitude_and_errors.png, map_level<k>.png).
"""

#: The built-in worlds and fault scenarios (posekit.apps.uav_mission.WorldName / FaultName).
WORLDS = ("office", "warehouse", "long_corridor", "intel", "fr079", "csail", "infinite_corridor")
FAULTS = ("none", "laser_dropout", "mirror_occluded", "baro_step", "imu_bias")
#: The options of the simulated flight (posekit.apps.uav_mission.MissionSettings).
MISSION_OPTIONS = ("world", "seed", "fault", "duration")


def _snake_case(value: str) -> str:
    """A fault name as config.yml spells it (the old ``mirror-occluded`` is still understood)."""
    return value.replace("-", "_")


def register(subparsers) -> None:
    """Add ``posekit demo`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "demo", help="run the built-in multi-floor UAV mission (simulation + estimator + report)",
        description="Simulate a quadrotor with a mirrored laser, IMU and barometer flying through a "
                    "multi-storey building, estimate its 6-DoF pose and the per-floor maps, and write a "
                    "results folder with a report (trajectory vs ground truth, altitude and floor over "
                    "time, maps, error table, timings).",
        examples=EXAMPLES,
    )
    add_mission_arguments(parser)
    add_write_argument(parser, what="the simulated log",
                       help="also write the simulated log to FILE, a .uavlog folder (replay it with posekit fly)")
    add_output_argument(parser)
    add_plot_argument(parser, what="the figures (report.md then says they were skipped)")
    add_settings_arguments(parser, config_help="estimator settings (YAML: the config.yml of an earlier demo or "
                           "fly run)", set_example="ekf.accel_noise=0.08")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """``--world``, ``--seed``, ``--fault``, ``--duration``: the simulated flight (None: not given)."""
    parser.add_argument("--world", choices=WORLDS, default=None,
                        help="world and its mission: built in, office (2 storeys, default) or warehouse (3); "
                             "or built from a real floor plan in ../shared/data (intel, fr079, csail, "
                             "infinite_corridor: 2 storeys, glass, people, Hokuyo artefacts)")
    parser.add_argument("--seed", type=non_negative_int, default=None, metavar="N", help="simulation seed (default 0)")
    parser.add_argument("--fault", type=_snake_case, choices=FAULTS, default=None,
                        help="fault scenario (default none): laser_dropout (60-62 s), mirror_occluded (downward "
                             "mirror, 40-55 s), baro_step (barometer +2 m at 30 s, no laser 80-84 s), imu_bias "
                             "(gyro z bias +0.02 rad/s at 50 s)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="S",
                        help="cut the flight after S seconds (default: the whole mission)")


def mission_options(args: argparse.Namespace) -> dict:
    """The mission options given on the command line (the ones left out are not in the mapping)."""
    return {name: getattr(args, name) for name in MISSION_OPTIONS if getattr(args, name) is not None}


def run(args: argparse.Namespace) -> int:
    """Fly the mission; print the error table."""
    from posekit.apps import demo as app

    settings = load_settings(app.EstimatorConfig, args)
    s = app.run_demo(settings, **mission_options(args), save_log=args.write, output=args.output,
                     bars=bars(args), plot=args.plot)
    if not args.quiet:
        print_summary(s.errors, s.timings, s.results, s.sim_seconds)
    show_in_rerun(args, s.results)
    return 0


def print_summary(errors, timings: dict, path: Path, sim_seconds: float | None = None) -> None:
    """The error table of a flight against its goals, and where its results are."""
    from rich.table import Table

    out = console()
    table = Table(title="posekit demo: UAV pose estimation on the built-in mission")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("goal", justify="right")
    rows = [
        ("horizontal ATE (RMSE)", f"{100 * errors.horizontal_ate_rmse:.1f} cm", "≤ 5 cm"),
        ("yaw error (max)", f"{errors.yaw_max_deg:.2f}°", "≤ 1°"),
        ("altitude error (RMS)", f"{100 * errors.altitude_rmse:.1f} cm", "≤ 3 cm"),
        ("altitude error over furniture (RMS)", f"{100 * errors.altitude_rmse_over_furniture:.1f} cm", "≤ 3 cm"),
        ("storeys found / true", f"{errors.storeys_detected} / {errors.storeys_true}", "equal"),
        ("map levels", str(errors.map_levels), "one per storey"),
        ("estimator speed", f"{timings['real_time_factor']:.1f}× real time", "≥ 10×"),
    ]
    if sim_seconds is not None:
        rows.append(("simulation time", f"{sim_seconds:.1f} s", ""))
    for row in rows:
        table.add_row(*row)
    out.print(table)
    out.print(f"results: {path}  (report.md, maps, trajectory.tum, metrics.json)")
