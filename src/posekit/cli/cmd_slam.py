"""``posekit slam LOG``: 2D graph SLAM over a laser log, writing a results folder."""

from __future__ import annotations

import argparse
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
  posekit slam ../shared/data/laser/intel.clf.bz2
  posekit slam intel.clf.bz2 --relations ../shared/data/laser/relations/intel.relations
  posekit slam fr079.clf.bz2 --reference ../shared/data/laser/radish_corrected/freiburg-079-corrected.log.gz
  posekit slam intel.clf.bz2 --limit 2000 --set loop.min_score=0.65 --out runs
  posekit slam exp1.dat --odometry none        # scan matching only
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "slam", help="2D graph SLAM with loop closure over a laser log",
        description=("Local-map laser odometry makes keyframes; older keyframes near the new one (by the "
                     "graph's uncertainty) are verified as loop closures by branch-and-bound correlative "
                     "matching and ICP; a max-mixture pose graph is re-optimised online. Writes "
                     "trajectory.tum/.kitti (the robot's base_link poses), trajectory_laser.tum, odometry.tum, "
                     "graph.g2o, map.png, map.pgm+map.yaml, trajectory.png, closures.csv, metrics.json, "
                     "report.md, config.yml (and relations_worst.png with --relations). Ctrl-C stops the run "
                     "after the current scan and writes the results of the scans processed so far "
                     "(status.json: interrupted)."),
        examples=EXAMPLES,
    )
    parser.add_argument("log", type=Path, metavar="LOG", help="laser log (any format posekit reads as a laserlog)")
    add_log_arguments(parser, odometry_help="odometry source (default auto; none: scan matching only)")
    parser.add_argument("--relations", type=Path, metavar="FILE",
                        help="Kümmerle et al. (2009) ground-truth relations of the log (t1 t2 x y z roll pitch yaw): "
                             "score the robot trajectory on them (all, local, revisit, share above 0.5 m) and draw "
                             "the worst on the map (relations_worst.png)")
    parser.add_argument("--reference", type=Path, metavar="CORRECTED_LOG",
                        help="GMapping-corrected Radish log of the same run: relations drawn from GMapping's poses "
                             "and the loop closures' precision/recall (a diagnostic, not ground truth)")
    parser.add_argument("--window", type=float, default=20.0,
                        help="relations at most this far apart (s) are local, the rest revisits (and the window of "
                             "the relations drawn from --reference)")
    add_settings_arguments(parser, config_help="settings file (see config.yml of a run)",
                           set_example="loop.min_score=0.65")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR",
                        help="results root (default ./results); the run goes to DIR/slam/<time>")
    parser.set_defaults(func=run)


def _settings(args: argparse.Namespace):
    from posekit.slam import SlamConfig

    return load_settings(SlamConfig, args)


def run(args: argparse.Namespace) -> int:
    import time

    from posekit.results import ResultsDir
    from posekit.slam import SlamPipeline, run_slam
    from posekit.slam.report import write_results
    from posekit.util.interrupt import graceful_interrupt

    cfg = _settings(args)
    relations = None
    if args.relations is not None:  # read first: a bad file fails before the run, naming its line
        from posekit.errors import DataError
        from posekit.io.relations import read_relations

        if not args.relations.is_file():
            raise DataError(f"{args.relations}: relations file not found")
        relations = read_relations(args.relations)
    spec, laserlog, inputs = read_laser_inputs(args)
    skipped = dict(getattr(laserlog, "skipped", {}) or {})
    results = ResultsDir.create(args.out, "slam")
    results.write_config(cfg)
    pipeline = SlamPipeline(cfg, has_odometry=inputs.odometry_xytheta is not None)
    t0, c0 = time.perf_counter(), time.process_time()
    interrupted = False
    try:
        # the first Ctrl-C stops between two scans (a consistent state to write), a second at once
        with graceful_interrupt("Ctrl-C: stopping after the current scan (again to abort at once)") as stop, \
                progress_bar(args, "slam", unit="scans") as bar:
            result = run_slam(inputs, cfg, progress=bar, pipeline=pipeline, stop=stop)
        interrupted = result.interrupted
    except KeyboardInterrupt:
        interrupted = True
        if not pipeline.odo_poses:
            results.finish("interrupted", scans_processed=0)
            raise
        result = pipeline.result()
    if interrupted:
        console().print("[yellow]interrupted: writing the results of the scans processed so far[/]")
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    extra = {"log": str(args.log), "format": spec.name, "odometry_source": inputs.odometry_source,
             "reader_skipped": skipped, "slam_wall_s": seconds, "slam_cpu_s": cpu}
    if "truncated last line" in skipped:
        result.messages.append(f"{args.log} ends inside its last line: that line was dropped")
    if args.reference is not None and not interrupted:
        extra["evaluation"] = _evaluate(args, inputs, result, results.file("closures_off_reference.png"))
    scans = inputs.scans[: len(result.times)]
    with progress_bar(args, "map") as bar:
        metrics = write_results(results, result, scans, cfg, title=f"{args.log.name}: {len(result.times)} scans",
                                extra_metrics=extra, progress=bar, relations=relations,
                                relations_source=None if relations is None else str(args.relations),
                                window=args.window)
    results.finish("interrupted" if interrupted else "complete", scans_processed=len(result.times),
                   scans_total=len(inputs))
    out = console()
    unmatched = metrics["scans_unmatched"]
    out.print(f"[bold]{len(result.times)}[/] scans ({unmatched} not matched by the front end), "
              f"{len(result.keyframes)} keyframes, {metrics['closures_in_graph']} loop closures in {seconds:.1f} s "
              f"(cpu {cpu:.1f} s)")
    for msg in result.messages[:8]:
        out.print(f"[yellow]note:[/] {msg}")
    if "evaluation" in extra:
        e = extra["evaluation"]
        verified = (f" ({e['verified_trans_mean']:.3f} ± {e['verified_trans_std']:.3f} m over the "
                    f"{e['verified_relations']['kept']} ICP-verified ones)" if "verified_trans_mean" in e else "")
        out.print(f"Kümmerle relation error: {e['trans_mean']:.3f} ± {e['trans_std']:.3f} m, "
                  f"{e['rot_mean_deg']:.2f} ± {e['rot_std_deg']:.2f} deg over {e['relations']} relations{verified}; "
                  f"loop closures precision {e['closures']['precision']} (adjudicated "
                  f"{e['closures']['precision_adjudicated']}), recall {e['closures']['recall']}")
    if "kummerle" in metrics:
        out.print(f"Kümmerle relations ({args.relations.name}): {metrics['kummerle']['line']}")
    out.print(f"results: {results.path}")
    return 130 if interrupted else 0


def _evaluate(args, inputs, result, figure) -> dict:
    from posekit.batch.slam_tasks import score_slam

    return score_slam(inputs, result, args.reference, window=args.window, closures_figure=figure)
