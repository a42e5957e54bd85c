"""``posekit sweep CONFIG.yaml``: a grid or random search over named parameters of a command.

The sweep file::

    command: eval-slam                 # a posekit command that writes a results folder
    args: [intel.clf.bz2=intel-corrected.log.gz, --limit, "1500"]
    config: base.yaml                  # optional settings file the parameters override
    metric: summary.json:mean.trans_mean   # FILE:KEY.PATH inside the command's results folder
    goal: minimize                     # or maximize
    search: grid                       # grid (every combination) or random (``samples`` draws)
    samples: 8
    seed: 0
    parameters:
      loop.min_score: [0.55, 0.65, 0.75]   # a setting of the command's settings file (dotted)
      --window: [10, 20]                   # or one of its --options
      frontend.max_range: {low: 20, high: 40}          # random search: uniform
      loop.search_radius: {low: 2, high: 10, log: true, int: false}

Every name is checked before any trial runs (a setting against the command's settings
dataclass, an option against its argument parser), so a typo fails at once with the list of
known names.  Each trial is one task: the command runs in the worker with a trial settings file
and its own results root; a batch command inside a trial runs its tasks inline.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import ConfigError, DataError

__all__ = ["SweepSpec", "load_sweep", "metric_value", "parse_trial", "rank_trials", "sweep_trial_task", "trial_argv",
           "trial_parameters"]

log = logging.getLogger(__name__)

#: The settings dataclass behind each command's --config file.
COMMAND_CONFIGS = {
    "slam": "posekit.slam:SlamConfig", "eval-slam": "posekit.slam:SlamConfig",
    "odometry": "posekit.odometry:OdometryConfig",
    "recognize": "posekit.recognition.pipeline_config:RecognitionConfig",
    "eval-recognition": "posekit.recognition.pipeline_config:RecognitionConfig",
    "fly": "posekit.uav.pipeline:EstimatorConfig", "demo": "posekit.uav.pipeline:EstimatorConfig",
    "obstacles": "posekit.vision.pipeline_config:ObstaclesConfig",
}
_RESULT_ROOT_OPTIONS = ("--out", "--output")


@dataclass(frozen=True)
class SweepSpec:
    command: str
    args: list[str]
    metric_file: str
    metric_key: str
    goal: str
    search: str
    samples: int
    seed: int
    parameters: dict[str, Any]
    config: dict[str, Any]
    source: str


def _subparser(command: str):
    from posekit.cli.main import build_parser

    parser = build_parser()
    choices = next(a for a in parser._subparsers._group_actions if hasattr(a, "choices")).choices
    if command not in choices:
        raise ConfigError(f"unknown command {command!r}; posekit has {sorted(choices)}")
    return choices[command]


def _config_class(command: str):
    from posekit.batch.executor import resolve_function

    ref = COMMAND_CONFIGS.get(command)
    return None if ref is None else resolve_function(ref)


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and check a sweep file (see the module notes)."""
    from posekit.config import read_yaml_mapping

    p = Path(path)
    data = read_yaml_mapping(p, "sweep file")
    if data is None:
        raise ConfigError(f"{p}: the sweep file is empty; it needs command, metric and parameters")
    known = {"command", "args", "config", "metric", "goal", "search", "samples", "seed", "parameters"}
    extra = sorted(set(data) - known)
    if extra:
        raise ConfigError(f"{p}: unknown key(s) {extra}; a sweep file has {sorted(known)}")
    for key in ("command", "metric", "parameters"):
        if key not in data:
            raise ConfigError(f"{p}: missing '{key}'")
    command = str(data["command"])
    sub = _subparser(command)
    if not any(o in sub._option_string_actions for o in _RESULT_ROOT_OPTIONS):
        raise ConfigError(f"{p}: command {command!r} writes no results folder (no --out); it cannot be swept")
    metric = str(data["metric"])
    mfile, sep, mkey = metric.partition(":")
    if not sep or not mfile or not mkey:
        raise ConfigError(f"{p}: metric must be FILE:KEY.PATH (e.g. summary.json:mean.trans_mean), got {metric!r}")
    goal = str(data.get("goal", "minimize"))
    if goal not in ("minimize", "maximize"):
        raise ConfigError(f"{p}: goal must be minimize or maximize, got {goal!r}")
    search = str(data.get("search", "grid"))
    if search not in ("grid", "random"):
        raise ConfigError(f"{p}: search must be grid or random, got {search!r}")
    params = data["parameters"]
    if not isinstance(params, dict) or not params:
        raise ConfigError(f"{p}: parameters must be a non-empty mapping of name → values")
    args = [str(a) for a in (data.get("args") or [])]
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
    spec = SweepSpec(command, args, mfile, mkey, goal, search, samples, seed, dict(params), base, str(p))
    _check_parameters(spec, sub)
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


def _check_parameters(spec: SweepSpec, sub) -> None:
    from posekit.config import load_config, override

    cls = _config_class(spec.command)
    options = sorted(o for o in sub._option_string_actions if o.startswith("--"))
    for name, values in spec.parameters.items():
        if isinstance(values, dict):
            bad = sorted(set(values) - {"low", "high", "log", "int"})
            if bad or "low" not in values or "high" not in values:
                raise ConfigError(f"{_where(spec, name)}: parameter {name}: a range is {{low, high[, log, int]}}, got {values}")
            if spec.search == "grid":
                raise ConfigError(f"{_where(spec, name)}: parameter {name}: ranges need search: random (grid takes lists)")
            samples = [values["low"], values["high"]]
        elif isinstance(values, list) and values:
            samples = values
        else:
            raise ConfigError(f"{_where(spec, name)}: parameter {name}: expected a non-empty list or {{low, high}}")
        if name.startswith("-"):
            if name not in sub._option_string_actions:
                raise ConfigError(f"{_where(spec, name)}: parameter {name}: `posekit {spec.command}` has no such option; "
                                  f"it has {options}")
            continue
        if cls is None:
            raise ConfigError(f"{_where(spec, name)}: parameter {name}: `posekit {spec.command}` has no settings file; "
                              f"sweep its options instead ({options})")
        base = load_config(cls, spec.config)
        for v in samples:
            try:
                override(base, {name: v})
            except ConfigError as exc:
                raise ConfigError(f"{_where(spec, name)}: parameter {exc}") from exc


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


def trial_argv(spec_command: str, args: list[str], config: dict[str, Any], params: dict[str, Any],
               trial_dir: Path) -> tuple[list[str], str | None]:
    """The command line of a trial and the text of its settings file (``None`` when it sets none)."""
    flags: list[str] = []
    dotted = {}
    for name, value in params.items():
        if name.startswith("-"):
            flags += [name, str(value)]
        else:
            dotted[name] = value
    argv = [spec_command, *args, *flags]
    sub = _subparser(spec_command)
    text = None
    if dotted:
        from posekit.config import dump_config, load_config, override

        text = dump_config(override(load_config(_config_class(spec_command), dict(config)), dotted))
        argv += ["--config", str(trial_dir / "trial-config.yml")]
    root_opt = next(o for o in _RESULT_ROOT_OPTIONS if o in sub._option_string_actions)
    argv += [root_opt, str(trial_dir)]
    if "--executor" in sub._option_string_actions:
        argv += ["--executor", "inline"]
    return argv, text


def parse_trial(argv: list[str]):
    """Parse a trial's command line; a rejected one raises ConfigError with argparse's message."""
    from posekit.cli.main import build_parser

    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        try:
            return build_parser().parse_args(argv)
        except SystemExit as exc:
            raise ConfigError(f"posekit {' '.join(argv)}: arguments rejected: "
                              f"{stderr.getvalue().strip().splitlines()[-1] if stderr.getvalue() else exc}") from exc


def sweep_trial_task(command: str, args: list[str], config: dict[str, Any], params: dict[str, Any],
                     metric_file: str, metric_key: str, trial_dir: str) -> dict[str, Any]:
    """Task: run ``posekit command`` with the trial's parameters; return its metric."""
    import shutil

    tdir = Path(trial_dir)
    if tdir.exists():  # an attempt that died half-way: start the trial afresh
        shutil.rmtree(tdir)
    tdir.mkdir(parents=True)
    argv, text = trial_argv(command, args, config, params, tdir)
    if text is not None:
        (tdir / "trial-config.yml").write_text(text, encoding="utf-8")
    ns = parse_trial(argv)
    ns.quiet = True
    with open(tdir / "output.txt", "w", encoding="utf-8") as fh, contextlib.redirect_stdout(fh):
        rc = int(ns.func(ns) or 0)
    if rc != 0:
        raise DataError(f"posekit {' '.join(argv)} exited with {rc} (see {tdir / 'output.txt'})")
    runs = sorted(q for q in (tdir / command).iterdir() if q.is_dir() and not q.is_symlink()
                  and not q.name.startswith("."))
    if not runs:
        raise DataError(f"posekit {command} wrote no results folder under {tdir / command}")
    return {"params": params, "metric": metric_value(runs[-1], metric_file, metric_key),
            "results": str(runs[-1].relative_to(tdir.parent))}  # relative to the trials/ folder


def rank_trials(trials: list[dict[str, Any]], goal: str) -> list[dict[str, Any]]:
    """Trials sorted best first (ties keep trial order)."""
    sign = 1.0 if goal == "minimize" else -1.0
    return sorted(trials, key=lambda t: (sign * t["metric"], t["trial"]))
