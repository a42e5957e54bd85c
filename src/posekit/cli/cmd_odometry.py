"""``posekit odometry LOG``: laser odometry (scan-to-local-map or scan-to-scan) over a 2D log."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from posekit.cli.common import (
    add_log_arguments,
    add_settings_arguments,
    add_subcommand,
    console,
    load_settings,
    progress_bar,
    read_laser_inputs,
)

EXAMPLES = """\
  posekit odometry ../shared/data/laser/intel.clf.bz2
  posekit odometry intel.clf.bz2 --matcher point-to-point --search kdtree --mode scan-to-scan
  posekit odometry fr079.clf.bz2 --fusion ci --set local_map.buffer_scans=30 --out runs
  posekit odometry exp1.dat --config odometry.yml --limit 500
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
    parser.add_argument("log", type=Path, metavar="LOG", help="laser log (any format posekit reads as a laserlog)")
    parser.add_argument("--mode", choices=["scan-to-map", "scan-to-scan"], default=None,
                        help="match against the local map (default) or the previous scan")
    parser.add_argument("--matcher", choices=["point-to-line", "point-to-point"], default=None,
                        help="ICP error metric (default point-to-line)")
    parser.add_argument("--search", choices=["auto", "boxing", "kdtree", "brute"], default=None,
                        help="neighbour search backend (default auto: the faster one in 2D)")
    parser.add_argument("--fusion", choices=["none", "ci"], default=None,
                        help="fuse ICP with odometry by Covariance Intersection (default none)")
    add_log_arguments(parser, odometry_help="odometry source for the initial guesses (default auto)")
    add_settings_arguments(parser, config_help="settings file (see config.yml of a run)",
                           set_example="icp.search.max_distance=0.3")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR",
                        help="results root (default ./results); the run goes to DIR/odometry/<time>")
    parser.add_argument("--plot-scans", type=int, default=400, metavar="N",
                        help="draw at most N scans in the PNG (0: trajectory only)")
    parser.set_defaults(func=run)


def _settings(args: argparse.Namespace):
    from posekit.odometry import OdometryConfig

    dotted = {}
    if args.mode:
        dotted["mode"] = args.mode.replace("-", "_")
    if args.matcher:
        dotted["icp.metric"] = args.matcher.replace("-", "_")
    if args.search:
        dotted["icp.search.backend"] = args.search
    if args.fusion:
        dotted["fusion"] = args.fusion
    return load_settings(OdometryConfig, args, dotted)


def run(args: argparse.Namespace) -> int:
    from posekit.odometry import run_odometry
    from posekit.odometry.report import write_results
    from posekit.results import ResultsDir

    cfg = _settings(args)
    spec, _, inputs = read_laser_inputs(args)
    results = ResultsDir.create(args.out, "odometry")
    results.write_config(cfg)
    t0 = time.perf_counter()
    try:
        with progress_bar(args, f"odometry ({cfg.mode.replace('_', '-')})") as bar:
            result = run_odometry(inputs, cfg, progress=bar)
    except KeyboardInterrupt:
        results.finish("interrupted")
        raise
    seconds = time.perf_counter() - t0
    metrics = write_results(results, result, inputs, cfg, seconds, plot_scans=args.plot_scans,
                            title=f"{args.log.name}: {len(inputs)} scans, {cfg.mode.replace('_', '-')}",
                            extra_metrics={"log": str(args.log), "format": spec.name})
    counts = metrics["status_counts"]
    results.finish("complete")
    out = console()
    out.print(f"[bold]{len(inputs)}[/] scans in {seconds:.1f} s ({metrics['scans_per_second']:.0f} scans/s): "
              + ", ".join(f"{k} {v}" for k, v in counts.items() if v))
    if metrics["failure_reasons"]:
        out.print("failures: " + ", ".join(f"{k} ({v})" for k, v in metrics["failure_reasons"].items()))
    out.print(f"results: {results.path}")
    return 0
