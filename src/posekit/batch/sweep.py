"""``posekit sweep CONFIG.yaml``: a grid or random search over named parameters of a job.

The sweep file::

    command: eval-slam                 # a command with a job (posekit.batch.jobs.JOBS)
    inputs:                            # the job's inputs, by keyword (paths relative to the cwd)
      logs: [intel.clf.bz2]
      truth: [intel.relations]
      limit: 1500
    config: base.yaml                  # optional settings file the parameters override
    metric: summary.json:mean.trans_mean   # FILE:KEY.PATH inside the job's results folder
    goal: minimize                     # or maximize
    search: grid                       # grid (every combination) or random (``samples`` draws)
    samples: 8
    seed: 0
    parameters:
      loop.min_score: [0.55, 0.65, 0.75]   # a setting of the job's settings dataclass (dotted)
      window: [10, 20]                     # or one of its inputs
      frontend.max_range: {low: 20, high: 40}          # random search: uniform
      loop.search_radius: {low: 2, high: 10, log: true, int: false}

Every name is checked before any trial runs (a setting against the job's settings dataclass, an
input against the job function's keywords), so a typo fails at once with the list of known
names.  Each trial is one task: the job runs in the worker with the trial's settings and its own
results root; a batch job inside a trial runs its tasks inline.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.report_md import format_value
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.batch.executor import BatchStatus, Executor, Task
from posekit.batch.history import TaskHistory
from posekit.batch.job_support import run_job_tasks
from posekit.batch.jobs import job_spec
from posekit.batch.store import TaskStore, fingerprint
from posekit.config import load_config, override, read_yaml_mapping
from posekit.errors import ConfigError, DataError
from posekit.results import ResultsDir

__all__ = ["SweepSpec", "SweepSummary", "load_sweep", "metric_value", "rank_trials", "run_sweep", "sweep_trial_task",
           "trial_parameters", "trial_settings"]

log = logging.getLogger(__name__)

@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A checked sweep file."""

    command: str
    inputs: dict[str, Any]
    metric_file: str
    metric_key: str
    goal: str
    search: str
    samples: int
    seed: int
    parameters: dict[str, Any]
    config: dict[str, Any]
    source: str


def _sweep_header(p: Path, data: dict[str, Any]) -> tuple[str, str, str, str]:
    """command, metric file, metric key and goal, checked."""
    known = {"command", "inputs", "config", "metric", "goal", "search", "samples", "seed", "parameters"}
    if "args" in data:
        raise ConfigError(f"{p}: 'args' (a command line) is gone: give the job's inputs as a mapping under "
                          "'inputs:', e.g. inputs: {{log: intel.clf.bz2, limit: 1500}}")
    extra = sorted(set(data) - known)
    if extra:
        raise ConfigError(f"{p}: unknown key(s) {extra}; a sweep file has {sorted(known)}")
    for key in ("command", "metric", "parameters"):
        if key not in data:
            raise ConfigError(f"{p}: missing '{key}'")
    metric = str(data["metric"])
    mfile, sep, mkey = metric.partition(":")
    if not sep or not mfile or not mkey:
        raise ConfigError(f"{p}: metric must be FILE:KEY.PATH (e.g. summary.json:mean.trans_mean), got {metric!r}")
    goal = str(data.get("goal", "minimize"))
    if goal not in ("minimize", "maximize"):
        raise ConfigError(f"{p}: goal must be minimize or maximize, got {goal!r}")
    return str(data["command"]), mfile, mkey, goal


def _absolute(value: Any) -> Any:
    """Strings that name an existing file or folder (relative to the working folder) made absolute."""
    if isinstance(value, list):
        return [_absolute(v) for v in value]
    if isinstance(value, str) and value and Path(value).exists():
        return str(Path(value).absolute())
    return value


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and check a sweep file (see the module notes)."""
    p = Path(path)
    data = read_yaml_mapping(p, "sweep file")
    if data is None:
        raise ConfigError(f"{p}: the sweep file is empty; it needs command, metric and parameters")
    command, mfile, mkey, goal = _sweep_header(p, data)
    job_spec(command)  # a command without a job fails here, naming those that have one
    search = str(data.get("search", "grid"))
    if search not in ("grid", "random"):
        raise ConfigError(f"{p}: search must be grid or random, got {search!r}")
    params = data["parameters"]
    if not isinstance(params, dict) or not params:
        raise ConfigError(f"{p}: parameters must be a non-empty mapping of name → values")
    inputs = data.get("inputs") or {}
    if not isinstance(inputs, dict):
        raise ConfigError(f"{p}: inputs must be a mapping of the job's keyword → value, got {inputs!r}")
    inputs = {k: _absolute(v) for k, v in inputs.items()}  # trials may run in another folder
    base: dict[str, Any] = {}
    if data.get("config"):
        cpath = Path(data["config"])
        if not cpath.is_absolute():
            cpath = p.parent / cpath
        base = read_yaml_mapping(cpath, "settings file") or {}
    try:
        samples, seed = int(data.get("samples", 10)), int(data.get("seed", 0))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{p}: samples and seed must be integers ({exc})") from exc
    if samples < 1:
        raise ConfigError(f"{p}: samples must be >= 1, got {samples}")
    spec = SweepSpec(command=command, inputs=dict(inputs), metric_file=mfile, metric_key=mkey, goal=goal,
                     search=search, samples=samples, seed=seed, parameters=dict(params), config=base, source=str(p))
    _check_parameters(spec)
    return spec


def _where(spec: SweepSpec, name: str) -> str:
    """``file:line`` of parameter ``name`` in the sweep file."""
    try:
        lines = Path(spec.source).read_text(encoding="utf-8").splitlines()
    except OSError:
        return spec.source
    for i, line in enumerate(lines, 1):
        if line.strip().startswith((f"{name}:", f"'{name}':", f'"{name}":')):
            return f"{spec.source}:{i}"
    return spec.source


def _parameter_samples(spec: SweepSpec, name: str, values: Any) -> list[Any]:
    if isinstance(values, dict):
        bad = sorted(set(values) - {"low", "high", "log", "int"})
        if bad or "low" not in values or "high" not in values:
            raise ConfigError(f"{_where(spec, name)}: parameter {name}: a range is {{low, high[, log, int]}}, got {values}")
        if spec.search == "grid":
            raise ConfigError(f"{_where(spec, name)}: parameter {name}: ranges need search: random (grid takes lists)")
        return [values["low"], values["high"]]
    if isinstance(values, list) and values:
        return values
    raise ConfigError(f"{_where(spec, name)}: parameter {name}: expected a non-empty list or {{low, high}}")


def _check_parameters(spec: SweepSpec) -> None:
    job = job_spec(spec.command)
    inputs = job.inputs()
    unknown = sorted(set(spec.inputs) - set(inputs))
    if unknown:
        raise ConfigError(f"{spec.source}: inputs {unknown}: the {spec.command} job has no such input; "
                          f"it takes {sorted(inputs)}")
    _, cls = job.resolve()
    base: Any = load_config(cls, spec.config)
    fields = {f.name for f in dataclasses.fields(cls)}
    for name, values in spec.parameters.items():
        samples = _parameter_samples(spec, name, values)
        if name in inputs and name in fields:
            raise ConfigError(f"{_where(spec, name)}: parameter {name} is both a setting and an input of the "
                              f"{spec.command} job, so it cannot be swept by that name (set the input under "
                              "inputs:, or the setting in the config file)")
        if name in inputs:
            continue
        for v in samples:
            try:
                override(base, {name: v})
            except ConfigError as exc:
                raise ConfigError(f"{_where(spec, name)}: parameter {exc} (nor is it an input of the "
                                  f"{spec.command} job: {sorted(inputs)})") from exc
    for params in trial_parameters(spec):  # every trial has what the job needs
        job.check_call({**spec.inputs, **{k: v for k, v in params.items() if k in inputs}}, spec.source)


def trial_parameters(spec: SweepSpec) -> list[dict[str, Any]]:
    """The trials: every combination (grid) or ``samples`` seeded draws (random)."""
    names = list(spec.parameters)
    if spec.search == "grid":
        return [dict(zip(names, combo)) for combo in itertools.product(*(spec.parameters[n] for n in names))]
    rng = np.random.default_rng(spec.seed)
    trials = []
    for _ in range(spec.samples):
        t = {}
        for n in names:
            v = spec.parameters[n]
            if isinstance(v, list):
                t[n] = v[int(rng.integers(len(v)))]
                continue
            lo, hi = float(v["low"]), float(v["high"])
            x = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if v.get("log") else float(rng.uniform(lo, hi))
            t[n] = round(x) if v.get("int") else x
        trials.append(t)
    return trials


def metric_value(results: Path, file: str, key: str) -> float:
    """The number at ``key`` (dotted) in JSON ``file`` of a results folder."""
    path = results / file
    try:
        node: Any = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DataError(f"{path}: the trial wrote no {file} ({exc.strerror})") from exc
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            have = sorted(node) if isinstance(node, dict) else type(node).__name__
            raise DataError(f"{path}: no key {part!r} on the way to {key!r}; found {have}")
        node = node[part]
    if not isinstance(node, (int, float)) or isinstance(node, bool):
        raise DataError(f"{path}: {key} is {node!r}, not a number")
    return float(node)


def trial_settings(command: str, config: dict[str, Any], params: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The settings object of a trial and the parameters that are job inputs."""
    job = job_spec(command)
    inputs = job.inputs()
    _, cls = job.resolve()
    dotted = {k: v for k, v in params.items() if k not in inputs}
    settings: Any = load_config(cls, dict(config))
    return (override(settings, dotted) if dotted else settings), {k: v for k, v in params.items() if k in inputs}


def sweep_trial_task(command: str, inputs: dict[str, Any], config: dict[str, Any], params: dict[str, Any],
                     metric_file: str, metric_key: str, trial_dir: str) -> dict[str, Any]:
    """Task: run the job of ``command`` with the trial's parameters; return its metric."""
    tdir = Path(trial_dir)
    if tdir.exists():  # an attempt that died half-way: start the trial afresh
        shutil.rmtree(tdir)
    tdir.mkdir(parents=True)
    settings, overrides = trial_settings(command, config, params)
    fn, _ = job_spec(command).resolve()
    summary = fn(settings=settings, output=tdir, **{**inputs, **overrides})
    results = Path(summary.results)
    return {"params": params, "metric": metric_value(results, metric_file, metric_key),
            "results": str(results.relative_to(tdir.parent))}  # relative to the trials/ folder


def rank_trials(trials: list[dict[str, Any]], goal: str) -> list[dict[str, Any]]:
    """Trials sorted best first (ties keep trial order)."""
    sign = 1.0 if goal == "minimize" else -1.0
    return sorted(trials, key=lambda t: (sign * t["metric"], t["trial"]))


@dataclass(frozen=True, kw_only=True)
class SweepSummary:
    """What a sweep did: ``ranked`` trials best first (``trial``, ``params``, ``metric``, ``results``),
    the failed trials' records, and where the finished trials are kept when some failed."""

    results: Path
    spec: SweepSpec
    trials: int
    ranked: list[dict[str, Any]]
    failures: list[dict[str, Any]]
    work: Path | None

    @property
    def complete(self) -> bool:
        return not self.failures


def _trial_tasks(spec: SweepSpec, trials: list[dict[str, Any]], work: Path) -> list[Task]:
    return [Task(f"trial-{i:04d}", "posekit.batch.sweep:sweep_trial_task",
                 {"command": spec.command, "inputs": spec.inputs, "config": spec.config, "params": params,
                  "metric_file": spec.metric_file, "metric_key": spec.metric_key,
                  "trial_dir": str(work / "trials" / f"trial-{i:04d}")},
                 label=", ".join(f"{k}={v}" for k, v in params.items())) for i, params in enumerate(trials)]


def _write_sweep(res: ResultsDir, spec: SweepSpec, trials: int, ranked: list[dict[str, Any]],
                 failures: list[dict[str, Any]]) -> None:
    """sweep.yaml (the file as given), sweep.json and sweep.csv."""
    shutil.copyfile(spec.source, res.file("sweep.yaml"))
    names = list(spec.parameters)
    res.write_json("sweep.json", {"command": spec.command, "metric": f"{spec.metric_file}:{spec.metric_key}",
                                  "goal": spec.goal, "search": spec.search, "trials": trials, "failed": failures,
                                  "ranked": ranked, "best": ranked[0] if ranked else None})
    res.write_text("sweep.csv", ",".join(["rank", "trial", *names, "metric"]) + "\n" + "".join(
        ",".join([str(r + 1), str(t["trial"]), *[str(t["params"][n]) for n in names], repr(t["metric"])]) + "\n"
        for r, t in enumerate(ranked)))


def sweep_report_table(spec: SweepSpec, ranked: list[dict[str, Any]], failures: list[dict[str, Any]],
                       *, max_rows: int = 30) -> list[str]:
    """``report.md``'s ranking: one row per finished trial (its parameters, the metric, a link to
    the trial's own report), best first."""
    names = list(spec.parameters)
    lines = ["", f"## Trials of `posekit {spec.command}`, ranked ({spec.goal} `{spec.metric_file}:{spec.metric_key}`)",
             "", "| rank | trial | " + " | ".join(f"`{n}`" for n in names) + " | metric | report |",
             "|---:|---:|" + "---|" * len(names) + "---:|---|"]
    for r, t in enumerate(ranked[:max_rows]):
        link = f"[report](trials/{t['results']}/report.html)" if t.get("results") else ""
        lines.append(f"| {r + 1} | {t['trial']} | " + " | ".join(format_value(t["params"][n]) for n in names)
                     + f" | {format_value(t['metric'])} | {link} |")
    if len(ranked) > max_rows:
        lines += ["", f"… {len(ranked) - max_rows} more trials in sweep.csv."]
    if failures:
        lines += ["", f"{len(failures)} trial(s) failed (sweep.json lists them)."]
    return lines


def run_sweep(spec_path: str | os.PathLike[str], *, output: str | os.PathLike[str] = Path("results"),
              bars: ProgressFactory = no_progress, executor: Executor | None = None, workers: int | None = None,
              retries: int = 2, resume: bool = False,
              on_update: Callable[[BatchStatus], None] | None = None) -> SweepSummary:
    """Run the sweep of file ``spec_path``: one task per trial, ranked by the metric; writes
    ``output/sweep/<time>/`` with each trial's own results folder under ``trials/`` (module notes).

    Failed trials do not stop the others; the ranking covers the trials that finished and the
    finished ones are kept in ``summary.work`` for a resumed run.
    """
    spec = load_sweep(spec_path)
    trials = trial_parameters(spec)
    for params in trials:  # every trial's settings build before any runs
        trial_settings(spec.command, spec.config, params)
    fp = fingerprint({"command": spec.command, "inputs": spec.inputs, "config": spec.config,
                      "metric": [spec.metric_file, spec.metric_key], "trials": trials})
    root = Path(output) / "sweep"
    work = (root / f".tasks-{fp}").absolute()  # absolute: trials may run elsewhere
    tasks = _trial_tasks(spec, trials, work)
    store = TaskStore(work / "tasks", command="sweep", fingerprint=fp, resume=resume)
    # a sweep's trial numbers mean something else in another sweep: its durations are scoped by it
    report, _ = run_job_tasks(tasks, stage="trials", store=store,
                              history=TaskHistory(root / "task-seconds.json", scope=fp), executor=executor,
                              workers=workers, retries=retries, bars=bars, on_update=on_update)
    done = [{"trial": i, **report.values[t.key]} for i, t in enumerate(tasks) if t.key in report.values]
    ranked = rank_trials(done, spec.goal)
    failures = report.failure_records()
    with recorded_run(output, "sweep", spec) as res:  # config.yml: the checked sweep file
        _write_sweep(res, spec, len(trials), ranked, failures)
        if report.complete:
            shutil.move(str(work / "trials"), str(res.file("trials")))
            shutil.rmtree(work, ignore_errors=True)
        finish_run(res, {"trials": len(trials), "failed": len(failures),
                         "best_metric": ranked[0]["metric"] if ranked else None,
                         "best_params": ranked[0]["params"] if ranked else None},
                   "complete" if report.complete else "incomplete", failed=len(failures),
                   report_sections=sweep_report_table(spec, ranked, failures))
    return SweepSummary(results=res.path, spec=spec, trials=len(trials), ranked=ranked, failures=failures,
                        work=None if report.complete else work)
