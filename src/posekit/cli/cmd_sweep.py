"""``posekit sweep SWEEP.yaml``: grid or random search over a command's parameters, ranked."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import add_executor_arguments, print_failures, run_command_tasks, work_folder
from posekit.cli.common import add_subcommand, console

EXAMPLES = """\
  posekit sweep slam-sweep.yaml                     # trials on a local process pool
  posekit sweep slam-sweep.yaml --executor ray --address auto --top 5
A sweep file names the command, its fixed arguments, the metric (FILE:KEY in its results folder),
the goal and the parameters (settings of its --config file, or its --options):

  command: eval-slam
  args: [intel.clf.bz2=intel-corrected.log.gz, --limit, "1500"]
  metric: summary.json:mean.trans_mean
  goal: minimize
  search: grid
  parameters:
    loop.min_score: [0.55, 0.65, 0.75]
    --window: [10, 20]

Every name is checked before the first trial runs.  Results: sweep.json and sweep.csv ranked by
the metric, and each trial's own results folder under trials/.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "sweep", help="grid / random search over a command's parameters (process pool or Ray)",
        description="Run a posekit command once per parameter combination as independent tasks and rank the "
                    "trials by a metric of their results.",
        examples=EXAMPLES,
    )
    parser.add_argument("spec", type=Path, metavar="SWEEP.yaml")
    parser.add_argument("--top", type=int, default=10, metavar="N", help="rows of the ranked table (default 10)")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results root")
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import shutil

    from rich.table import Table

    from posekit.batch import Task
    from posekit.batch.store import fingerprint
    from posekit.batch.sweep import load_sweep, parse_trial, rank_trials, trial_argv, trial_parameters
    from posekit.results import ResultsDir

    spec = load_sweep(args.spec)
    trials = trial_parameters(spec)
    fp = fingerprint({"command": spec.command, "args": spec.args, "config": spec.config,
                      "metric": [spec.metric_file, spec.metric_key], "trials": trials})
    work = work_folder(args, "sweep", fp)
    for i, params in enumerate(trials):  # every trial's command line parses before any runs
        parse_trial(trial_argv(spec.command, spec.args, spec.config, params, work / "trials" / f"trial-{i:04d}")[0])
    tasks = [Task(f"trial-{i:04d}", "posekit.batch.sweep:sweep_trial_task",
                  {"command": spec.command, "args": spec.args, "config": spec.config, "params": params,
                   "metric_file": spec.metric_file, "metric_key": spec.metric_key,
                   "trial_dir": str(work / "trials" / f"trial-{i:04d}")},
                  label=", ".join(f"{k}={v}" for k, v in params.items())) for i, params in enumerate(trials)]
    out = console()
    # a sweep's trial numbers mean something else in another sweep: its durations are scoped by it
    report, _ = run_command_tasks(args, "sweep", tasks, fingerprint=fp, stage="trials", store_dir=work / "tasks",
                                  history_scope=fp)
    done = [{"trial": i, **report.values[t.key]} for i, t in enumerate(tasks) if t.key in report.values]
    ranked = rank_trials(done, spec.goal)
    res = ResultsDir.create(args.out, "sweep")
    shutil.copyfile(args.spec, res.file("sweep.yaml"))
    names = list(spec.parameters)
    res.write_json("sweep.json", {"command": spec.command, "metric": f"{spec.metric_file}:{spec.metric_key}",
                                  "goal": spec.goal, "search": spec.search, "trials": len(trials),
                                  "failed": report.failure_records(), "ranked": ranked,
                                  "best": ranked[0] if ranked else None})
    res.write_text("sweep.csv", ",".join(["rank", "trial", *names, "metric"]) + "\n" + "".join(
        ",".join([str(r + 1), str(t["trial"]), *[str(t["params"][n]) for n in names], repr(t["metric"])]) + "\n"
        for r, t in enumerate(ranked)))
    if report.complete:
        shutil.move(str(work / "trials"), str(res.file("trials")))
        shutil.rmtree(work, ignore_errors=True)
    res.finish("complete" if report.complete else "incomplete", failed=len(report.failures))
    table = Table(title=f"sweep of posekit {spec.command}: {spec.metric_key} ({spec.goal})")
    for c in ("rank", "trial", *names, spec.metric_key):
        table.add_column(c, justify="right")
    for r, t in enumerate(ranked[: args.top]):
        table.add_row(str(r + 1), str(t["trial"]), *[str(t["params"][n]) for n in names], f"{t['metric']:.6g}")
    out.print(table)
    if not report.complete:
        print_failures(out, report.failure_records(), work)
        out.print(f"[bold red]{len(report.failures)} of {len(tasks)} trial(s) failed; the ranking covers the rest")
        return 1
    out.print(f"{len(tasks)} trials; results in {res.path}")
    return 0
