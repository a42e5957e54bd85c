"""``posekit sweep SWEEP.yaml``: grid or random search over a command's parameters, ranked."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import (
    BatchProgress,
    add_executor_arguments,
    executor_from_args,
    print_failures,
)
from posekit.cli.common import add_output_argument, add_subcommand, console, positive_int

EXAMPLES_TEMPLATE = """\
  posekit sweep slam-sweep.yaml                     # trials on a local process pool
  posekit sweep slam-sweep.yaml --executor ray --address auto --top 5
A sweep file names the command (one with a job: {jobs}), the job's fixed inputs, the metric (FILE:KEY in its results folder), the goal and the
parameters (settings of its config.yml, dotted, or inputs of the job):

  command: eval-slam
  inputs: {logs: [intel.clf.bz2], truth: [intel.relations], limit: 1500}
  metric: summary.json:mean.trans_mean
  goal: minimize
  search: grid
  parameters:
    loop.min_score: [0.55, 0.65, 0.75]
    window: [10, 20]

Every name is checked before the first trial runs.  Results: sweep.json and sweep.csv ranked by
the metric, and each trial's own results folder under trials/.
"""
#: The commands a sweep can run (``posekit.batch.jobs.JOBS``; a test keeps the two equal), named
#: here so that ``posekit -h`` does not import the batch layer.
SWEEPABLE = ("calibrate", "demo", "eval-recognition", "eval-slam", "fly", "lidar-map", "lidar-odometry", "objpose",
             "obstacles", "odometry", "optimize", "places", "recognize", "signs", "slam", "traj")
EXAMPLES = EXAMPLES_TEMPLATE.replace("{jobs}", ", ".join(SWEEPABLE))


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "sweep", help="grid / random search over a command's parameters (process pool or Ray)",
        description="Run a posekit command once per parameter combination as independent tasks and rank the "
                    "trials by a metric of their results.",
        examples=EXAMPLES,
    )
    parser.add_argument("spec", type=Path, metavar="SWEEP.yaml", help="the sweep file (see the examples)")
    parser.add_argument("--top", type=positive_int, default=10, metavar="N", help="rows of the ranked table (default 10)")
    add_output_argument(parser)
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from posekit.batch.sweep import run_sweep

    with executor_from_args(args) as executor, BatchProgress(args) as progress:
        s = run_sweep(args.spec, output=args.output, executor=executor, retries=args.retries, resume=args.resume,
                      on_update=lambda status: progress("trials", status))
    spec, names = s.spec, list(s.spec.parameters)
    table = Table(title=f"sweep of posekit {spec.command}: {spec.metric_key} ({spec.goal})")
    for c in ("rank", "trial", *names, spec.metric_key):
        table.add_column(c, justify="right")
    for r, t in enumerate(s.ranked[: args.top]):
        table.add_row(str(r + 1), str(t["trial"]), *[str(t["params"][n]) for n in names], f"{t['metric']:.6g}")
    out = console()
    out.print(table)
    if not s.complete:
        print_failures(out, s.failures, s.work,
                       f"{len(s.failures)} of {s.trials} trial(s) failed; the ranking covers the rest")
        return 1
    out.print(f"{s.trials} trials; results in {s.results}")
    return 0
