"""``posekit odometry LOG``: laser odometry (scan-to-local-map or scan-to-scan) over a 2D log."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from posekit.cli.common import add_subcommand, console, load_settings, progress_bar, read_laser_inputs
from posekit.util.figures import save_figure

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
    parser.add_argument("--odometry", choices=["auto", "odom", "ticks", "scan", "none"], default="auto",
                        help="odometry source for the initial guesses (default auto)")
    parser.add_argument("--config", type=Path, metavar="YAML", help="settings file (see config.yml of a run)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one setting, e.g. icp.search.max_distance=0.3 (repeatable)")
    parser.add_argument("--from", dest="fmt", metavar="FORMAT", help="skip detection: read LOG as FORMAT")
    parser.add_argument("--first", type=int, default=0, metavar="N", help="skip the first N scans")
    parser.add_argument("--limit", type=int, default=None, metavar="N", help="process at most N scans")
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


def _plot(path: Path, result, inputs, max_scans: int, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d

    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    poses = result.poses_xytheta
    if max_scans > 0:
        step = max(1, len(poses) // max_scans)
        pts = [transform_points_2d(se2_from_xytheta(poses[k]), inputs.scans[k].points())
               for k in range(0, len(poses), step)]
        pts = np.concatenate(pts) if pts else np.zeros((0, 2))
        ax.scatter(pts[:, 0], pts[:, 1], s=0.05, c="0.35", linewidths=0, rasterized=True, label="scans")
    if inputs.odometry_xytheta is not None:
        o = inputs.odometry_xytheta
        ax.plot(o[:, 0], o[:, 1], color="tab:orange", lw=0.8, alpha=0.8, label="wheel odometry")
    ax.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=1.0, label="laser odometry")
    bad = np.array([s.status in ("failed", "skipped") for s in result.steps])
    if bad.any():
        ax.scatter(poses[bad, 0], poses[bad, 1], s=6, c="tab:red", label="registration failed (odometry used)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path)


def _csv(result) -> str:
    import csv
    import io

    from posekit.odometry import StepDiagnostics

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(StepDiagnostics.columns())
    for step in result.steps:
        writer.writerow([repr(float(v)) if name in ("time", "x", "y", "theta") else (f"{v:.6g}" if isinstance(v, float) else v)
                         for name, v in zip(StepDiagnostics.columns(), step.row())])
    return buffer.getvalue()


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from posekit.io.kitti import write_kitti
    from posekit.io.tum import write_tum
    from posekit.odometry import run_odometry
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
    traj = result.trajectory()
    write_tum(traj, results.file("trajectory.tum"))
    write_kitti(traj, results.file("trajectory.kitti"))
    results.write_text("diagnostics.csv", _csv(result))
    _plot(results.file("trajectory.png"), result, inputs, args.plot_scans,
          f"{args.log.name}: {len(inputs)} scans, {cfg.mode.replace('_', '-')}")
    counts = result.counts()
    icp_ms = [1000 * s.icp_seconds for s in result.steps if s.status not in ("first", "skipped")]
    metrics = {
        "log": str(args.log), "format": spec.name, "scans": len(inputs), "odometry_source": inputs.odometry_source,
        "mode": cfg.mode, "metric": cfg.icp.metric, "search": cfg.icp.search.backend, "fusion": cfg.fusion,
        "seconds": seconds, "scans_per_second": len(inputs) / seconds if seconds > 0 else None,
        "icp_ms_median": float(np.median(icp_ms)) if icp_ms else None,
        "status_counts": counts, "failure_reasons": result.failure_reasons(),
        "path_length_m": float(np.sum(np.hypot(*np.diff(result.poses_xytheta[:, :2], axis=0).T))),
        "map_insertions": int(sum(s.inserted for s in result.steps)),
    }
    if inputs.odometry_xytheta is not None:
        d = result.poses_xytheta[-1, :2] - inputs.odometry_xytheta[-1, :2]
        metrics["final_offset_from_wheel_odometry_m"] = float(np.hypot(*d))
    results.write_json("metrics.json", metrics)
    results.finish("complete")
    out = console()
    out.print(f"[bold]{len(inputs)}[/] scans in {seconds:.1f} s ({metrics['scans_per_second']:.0f} scans/s): "
              + ", ".join(f"{k} {v}" for k, v in counts.items() if v))
    if metrics["failure_reasons"]:
        out.print("failures: " + ", ".join(f"{k} ({v})" for k, v in metrics["failure_reasons"].items()))
    out.print(f"results: {results.path}")
    return 0
