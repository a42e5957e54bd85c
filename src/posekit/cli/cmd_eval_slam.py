"""``posekit eval-slam LOG... [--truth FILE]...``: SLAM over many logs as a batch, one summary; the
job is :func:`posekit.batch.eval_slam.run_eval_slam`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import (
    BatchProgress,
    add_executor_arguments,
    executor_from_args,
    print_failures,
)
from posekit.cli.common import (
    add_output_argument,
    add_settings_arguments,
    add_subcommand,
    add_truth_argument,
    console,
    load_settings,
    non_negative_int,
    positive_float,
    positive_int,
)
from posekit.cli.table_fit import short_names
from posekit.errors import UsageError

EXAMPLES = """\
  posekit eval-slam intel.clf.bz2 fr079.clf.bz2 --truth relations/intel.relations --truth relations/fr079.relations
  posekit eval-slam intel.clf.bz2 --truth radish_corrected/intel-corrected.log.gz
  posekit eval-slam intel.clf.bz2 fhw.clf --truth relations/intel.relations --truth none   # fhw unscored
  posekit eval-slam ../shared/data/laser/radish_corrected/*.log.gz --limit 1000 --workers 2
  posekit eval-slam logs/*.clf --executor ray --address auto --set loop.min_score=0.65
One task per log (read, local-map odometry, loop closure, pose graph).  The k-th --truth belongs to
the k-th LOG (give one per LOG, or none): a .relations file scores it on the Kümmerle et al. (2009)
ground-truth relations (all, local, revisit, share above 0.5 m: the headline); a GMapping-corrected
log on relations drawn from GMapping's poses, with loop-closure precision/recall (a diagnostic).
Writes summary.json, summary.csv, one robot (base_link) trajectory per log (<name>.tum),
config.yml and metrics.json to DIR/eval-slam/<time>/.  Finished logs are kept until the summary
is written: after a failure, fix the input and rerun the same command with --resume.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "eval-slam", help="SLAM over many laser logs (process pool or Ray), one summary",
        description="Run posekit slam over each log as an independent task and summarise accuracy, loop "
                    "closures and time over all of them.",
        examples=EXAMPLES,
    )
    parser.add_argument("logs", type=Path, nargs="+", metavar="LOG",
                        help="laser logs (any format posekit reads as a laserlog; file names must be unique)")
    add_truth_argument(parser, repeatable=True,
                       help="score the log on FILE: a Kümmerle .relations file or a GMapping-corrected log; "
                            "none for a log scored on nothing")
    parser.add_argument("--odometry", choices=["auto", "odom", "ticks", "scan", "none"], default="auto",
                        help="odometry source of each log (default auto; none: scan matching only)")
    add_settings_arguments(parser, config_help="SLAM settings file", set_example="loop.min_score=0.65")
    parser.add_argument("--first", type=non_negative_int, default=0, metavar="N", help="skip the first N scans of each log")
    parser.add_argument("--limit", type=positive_int, default=None, metavar="N", help="at most N scans of each log")
    parser.add_argument("--window", type=positive_float, default=20.0, metavar="SECONDS",
                        help="relations at most this far apart (s) are local, the rest revisits (and the "
                             "window of relations drawn from a corrected log)")
    add_output_argument(parser)
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from posekit.batch import eval_slam as app

    if args.truth and len(args.truth) != len(args.logs):
        raise UsageError(f"--truth given {len(args.truth)} time(s) for {len(args.logs)} LOG(s): the k-th --truth "
                         "belongs to the k-th LOG, so give one per LOG (or none)")
    settings = load_settings(app.SlamConfig, args)
    out = console()
    try:
        with executor_from_args(args) as executor, BatchProgress(args) as bar:
            s = app.run_eval_slam(settings, logs=args.logs, truth=args.truth, odometry=args.odometry,
                                  first=args.first, limit=args.limit, window=args.window, output=args.output,
                                  executor=executor, retries=args.retries, resume=args.resume,
                                  on_update=lambda status: bar("logs", status))
    except app.EvalSlamFailed as exc:
        print_failures(out, exc.failures, exc.work, f"{len(exc.failures)} of {exc.tasks} log(s) failed; no summary written")
        return 1
    _print_table(out, s.summary)
    out.print(f"{s.logs} logs on {s.executor}{f' ({s.resumed} resumed)' if s.resumed else ''}; "
              f"results in {s.results}")
    return 0


def _print_table(out, summary: dict) -> None:
    from rich import box
    from rich.table import Table

    table = Table(title="eval-slam: relation errors (m), rotation (°), CPU (s)", box=box.SIMPLE_HEAD,
                  padding=(0, 1), pad_edge=False)
    cols = [("scans", "scans"), ("loops", "closures_in_graph"),
            ("err", "trans_mean"), ("local", "local_trans_mean"), ("revisit", "revisit_trans_mean"),
            (">0.5m", "over_0_5_m"), ("rot", "rot_mean_deg"), ("prec.", "closure_precision"),
            ("recall", "closure_recall"), ("cpu", "slam_cpu_s")]
    # only the columns some log has (Kümmerle relations or a corrected log give different ones)
    cols = [c for c in cols if any(r.get(c[1]) is not None for r in summary["logs"])]

    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.0f}" if abs(v) >= 100 else (f"{v:.1f}" if abs(v) >= 1 else f"{v:.3f}")
        return str(v)

    m = summary["mean"]
    rows = [["", *[fmt(r.get(k)) for _, k in cols]] for r in summary["logs"]]
    rows.append(["mean", *[fmt(m.get(k)) for _, k in cols]])
    # every number whole; the log names give way: short and unique (extensions and the common
    # tail dropped, then head…tail), so that the table fits the terminal (80 columns and up)
    widths = [max(len(title), *(len(row[i]) for row in rows)) for i, (title, _) in enumerate(cols, start=1)]
    room = out.width - sum(widths) - 3 * len(cols) - 2  # SIMPLE_HEAD: 1 + 2 padding between columns, 2 edges
    names = short_names([str(r["log"]) for r in summary["logs"]], max(room, 8))
    for row, name in zip(rows, names):
        row[0] = name
    table.add_column("log", no_wrap=True, overflow="ellipsis")
    for (title, _), width in zip(cols, widths):
        table.add_column(title, justify="right", no_wrap=True, min_width=width)
    for row in rows:
        table.add_row(*row)
    out.print(table)
