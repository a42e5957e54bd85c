"""``posekit eval-slam LOG[=REFERENCE]...``: SLAM over many logs as a batch, one summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import add_executor_arguments, print_failures, run_command_tasks, work_folder
from posekit.cli.common import add_settings_arguments, add_subcommand, console

EXAMPLES = """\
  posekit eval-slam intel.clf.bz2=relations/intel.relations fr079.clf.bz2=relations/fr079.relations
  posekit eval-slam intel.clf.bz2=radish_corrected/intel-corrected.log.gz fr079.clf.bz2
  posekit eval-slam ../shared/data/laser/radish_corrected/*.log.gz --limit 1000 --workers 2
  posekit eval-slam logs/*.clf --executor ray --address auto --set loop.min_score=0.65
One task per log (read, local-map odometry, loop closure, pose graph).  LOG=FILE.relations scores
LOG on the Kümmerle et al. (2009) ground-truth relations (all, local, revisit, share above 0.5 m:
the headline); LOG=CORRECTED_LOG on relations drawn from GMapping's poses, with loop-closure
precision/recall (a diagnostic).  Writes summary.json, summary.csv and one robot (base_link)
trajectory per log (<name>.tum) to
DIR/eval-slam/<time>/.  Finished logs are kept until the summary is written: after a failure,
fix the input and rerun the same command with --resume.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "eval-slam", help="SLAM over many laser logs (process pool or Ray), one summary",
        description="Run posekit slam over each log as an independent task and summarise accuracy, loop "
                    "closures and time over all of them.",
        examples=EXAMPLES,
    )
    parser.add_argument("logs", nargs="+", metavar="LOG[=REFERENCE]",
                        help="laser logs; LOG=REF scores LOG against REF: a Kümmerle .relations file or a "
                             "GMapping-corrected log")
    parser.add_argument("--odometry", choices=["auto", "odom", "ticks", "scan", "none"], default="auto")
    add_settings_arguments(parser, config_help="SLAM settings file", set_example="loop.min_score=0.65")
    parser.add_argument("--first", type=int, default=0, metavar="N", help="skip the first N scans of each log")
    parser.add_argument("--limit", type=int, default=None, metavar="N", help="at most N scans of each log")
    parser.add_argument("--window", type=float, default=20.0,
                        help="relations at most this far apart (s) are local, the rest revisits (and the "
                             "window of relations drawn from a corrected log)")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results root")
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import shutil

    from posekit.batch import Task
    from posekit.batch.slam_tasks import parse_log_spec, summarize
    from posekit.batch.store import file_identity, fingerprint
    from posekit.cli.common import load_settings
    from posekit.config import config_to_dict
    from posekit.errors import DataError
    from posekit.io.tum import write_tum
    from posekit.results import ResultsDir
    from posekit.slam import SlamConfig
    from posekit.types.trajectory import Trajectory

    settings_cfg = load_settings(SlamConfig, args)
    cfg = config_to_dict(settings_cfg)
    specs = [(log.absolute(), None if ref is None else ref.absolute())  # workers may run elsewhere
             for log, ref in map(parse_log_spec, args.logs)]
    names = [p.name for p, _ in specs]
    if len(set(names)) != len(names):
        raise DataError(f"log file names must be unique (they name the outputs); repeated: "
                        f"{sorted({n for n in names if names.count(n) > 1})}")
    settings = {"config": cfg, "odometry": args.odometry, "first": args.first, "limit": args.limit,
                "window": args.window}
    fp = fingerprint(settings)
    work = work_folder(args, "eval-slam", fp)
    tasks = []
    for i, (log, ref) in enumerate(specs):
        key = f"log-{i:04d}-{fingerprint([file_identity(log), file_identity(ref)])[:8]}"
        tasks.append(Task(key, "posekit.batch.slam_tasks:eval_slam_task",
                          {"log": str(log), "reference": None if ref is None else str(ref), **settings},
                          label=str(log)))
    out = console()
    report, where = run_command_tasks(args, "eval-slam", tasks, fingerprint=fp, stage="logs")
    if not report.complete:
        print_failures(out, report.failure_records(), work)
        out.print(f"[bold red]{len(report.failures)} of {len(tasks)} log(s) failed; no summary written")
        return 1
    values = [report.values[t.key] for t in tasks]
    summary = summarize(values)
    res = ResultsDir.create(args.out, "eval-slam")
    res.write_config(settings_cfg)
    for (log, _), v in zip(specs, values):
        write_tum(Trajectory.from_xytheta(v["times"], v["poses_xytheta"]), res.file(f"{log.name}.tum"))
    res.write_json("summary.json", {"executor": where, "resumed": report.resumed, **summary})
    cols = list(dict.fromkeys(k for r in summary["logs"] for k in r))
    res.write_text("summary.csv", ",".join(cols) + "\n" + "".join(
        ",".join("" if r.get(c) is None else str(r.get(c)) for c in cols) + "\n" for r in summary["logs"]))
    res.finish("complete")
    shutil.rmtree(work, ignore_errors=True)
    _print_table(out, summary)
    out.print(f"{len(tasks)} logs on {where}{f' ({report.resumed} resumed)' if report.resumed else ''}; "
              f"results in {res.path}")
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
    rows = [[Path(r["log"]).name, *[fmt(r.get(k)) for _, k in cols]] for r in summary["logs"]]
    rows.append(["mean", *[fmt(m.get(k)) for _, k in cols]])
    # every number whole: the log names give way first (truncated with …) on a narrow terminal
    table.add_column("log", no_wrap=True, overflow="ellipsis")
    for i, (title, _) in enumerate(cols, start=1):
        width = max(len(title), *(len(row[i]) for row in rows))
        table.add_column(title, justify="right", no_wrap=True, min_width=width)
    for row in rows:
        table.add_row(*row)
    out.print(table)
