"""The ``posekit eval-slam`` job: SLAM over many laser logs as a batch, one summary.

One task per log (:func:`posekit.batch.slam_tasks.eval_slam_task`: read, local-map odometry, loop
closure, pose graph, the score on the log's truth file when given).  The k-th truth file belongs to
the k-th log: a Kümmerle ``.relations`` file gives the headline score, a GMapping-corrected log the
diagnostic.  Finished tasks are kept in ``output/eval-slam/.tasks-<fingerprint>/`` until the
results are written (``resume=True`` reuses them after a failure); the durations of the tasks go to
``output/eval-slam/task-seconds.json`` so that the next run starts the longest first.

The run folder ``output/eval-slam/<time>/`` holds ``summary.json`` (per-log rows and their means),
``summary.csv``, one robot (base_link) trajectory per log (``<name>.tum``), ``config.yml`` and
``metrics.json``.  It is opened when the batch starts, so a batch stopped by Ctrl-C / SIGTERM says
``interrupted`` in its ``status.json`` and one with failed logs ``failed``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.report_md import format_value
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.batch.executor import BatchStatus, Executor, Task
from posekit.batch.history import TaskHistory
from posekit.batch.job_support import BatchFailed, run_job_tasks
from posekit.batch.store import TaskStore, file_identity, fingerprint
from posekit.config import config_to_dict
from posekit.errors import ConfigError, DataError
from posekit.io.tum import write_tum
from posekit.results import ResultsDir
from posekit.slam import SlamConfig
from posekit.types.trajectory import Trajectory

__all__ = ["EvalSlamFailed", "EvalSlamSummary", "SlamConfig", "run_eval_slam", "summarize"]  # SlamConfig: the settings

COMMAND = "eval-slam"
TASK = "posekit.batch.slam_tasks:eval_slam_task"
SUMMARY_KEYS = ("scans", "keyframes", "closures_in_graph", "slam_wall_s", "slam_cpu_s")
MEAN_KEYS = ("trans_mean", "local_trans_mean", "revisit_trans_mean", "rot_mean_deg", "closure_precision",
             "closure_recall")


class EvalSlamFailed(BatchFailed):
    """Some logs failed (the others are kept for ``resume``); no summary was written."""

    def __init__(self, failures: list[dict[str, Any]], *, tasks: int, work: Path) -> None:
        super().__init__(f"{len(failures)} of {tasks} log(s) failed; no summary written", failures, tasks=tasks,
                         work=work)


@dataclass(frozen=True, kw_only=True)
class EvalSlamSummary:
    """What the batch did; ``summary`` is what ``summary.json`` holds besides the executor.

    Attributes
    ----------
    results
        The run folder.
    executor
        Where the tasks ran, e.g. ``local x2``.
    logs, resumed
        Logs in the batch; of them, taken from an earlier run.
    summary
        ``logs`` (one row per log), ``mean`` and ``total_slam_cpu_s`` (:func:`summarize`).
    metrics
        What ``metrics.json`` holds.
    """

    results: Path
    executor: str
    logs: int
    resumed: int
    summary: dict[str, Any]
    metrics: dict[str, Any]


def _row(v: dict[str, Any]) -> dict[str, Any]:
    """One log's row of the summary: counts, and its score when it had a truth file."""
    row = {k: v[k] for k in ("log", "format", "odometry_source", *SUMMARY_KEYS)}
    kr = v.get("kummerle")
    if kr:
        row.update({"reference": kr["relations_file"], "relations": kr["relations"],
                    "trans_mean": kr["all"]["trans_mean_m"], "trans_std": kr["all"]["trans_std_m"],
                    "rot_mean_deg": kr["all"]["rot_mean_deg"],
                    "local_trans_mean": (kr["local"] or {}).get("trans_mean_m"),
                    "revisit_trans_mean": (kr["revisit"] or {}).get("trans_mean_m"),
                    "over_0_5_m": kr["over_threshold"]})
    ev = v.get("evaluation")
    if ev:
        row.update({"reference": ev["reference"], "relations": ev["relations"], "trans_mean": ev["trans_mean"],
                    "trans_std": ev["trans_std"], "rot_mean_deg": ev["rot_mean_deg"],
                    "closure_precision": ev["closures"]["precision"], "closure_recall": ev["closures"]["recall"]})
    return row


def summarize(values: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-log rows and their means (relation error and closures only over scored logs)."""
    rows = [_row(v) for v in values]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in SUMMARY_KEYS}
    for k in MEAN_KEYS:
        vals = [r[k] for r in rows if r.get(k) is not None]
        if vals:
            mean[k] = float(np.mean(vals))
    return {"logs": rows, "mean": mean, "total_slam_cpu_s": float(sum(r["slam_cpu_s"] for r in rows))}


#: The truth entry of a log that has none (``--truth none``), so that scored and unscored logs mix.
NO_TRUTH = "none"


def _pairs(logs: Sequence[str | os.PathLike[str]],
           truth: Sequence[str | os.PathLike[str]]) -> list[tuple[Path, Path | None]]:
    """``(log, truth or None)``, absolute (workers may run elsewhere), checked."""
    paths = [Path(p).absolute() for p in logs]
    if truth and len(truth) != len(paths):
        raise ConfigError(f"{len(truth)} truth file(s) for {len(paths)} log(s): the k-th truth belongs to the k-th "
                          "log, so give one per log (`none` for a log without), or none at all")
    names = [p.name for p in paths]
    if len(set(names)) != len(names):
        raise DataError(f"log file names must be unique (they name the outputs); repeated: "
                        f"{sorted({n for n in names if names.count(n) > 1})}")
    refs = [None if str(t) == NO_TRUTH else Path(t).absolute() for t in truth] if truth else [None] * len(paths)
    return list(zip(paths, refs))


def _tasks(pairs: list[tuple[Path, Path | None]], inputs: dict[str, Any]) -> list[Task]:
    """One task per log, keyed by its position and its files (a changed file is recomputed on resume)."""
    tasks = []
    for i, (log, ref) in enumerate(pairs):
        key = f"log-{i:04d}-{fingerprint([file_identity(log), file_identity(ref)])[:8]}"
        tasks.append(Task(key, TASK, {"log": str(log), "reference": None if ref is None else str(ref), **inputs},
                          label=str(log)))
    return tasks


def _write_folder(res: ResultsDir, pairs: list[tuple[Path, Path | None]], values: list[dict[str, Any]],
                  summary: dict[str, Any], head: dict[str, Any]) -> None:
    """The per-log trajectories, summary.json and summary.csv."""
    for (log, _), v in zip(pairs, values):
        write_tum(Trajectory.from_xytheta(v["times"], v["poses_xytheta"]), res.file(f"{log.name}.tum"))
    res.write_json("summary.json", {**head, **summary})
    cols = list(dict.fromkeys(k for r in summary["logs"] for k in r))
    res.write_text("summary.csv", ",".join(cols) + "\n" + "".join(
        ",".join("" if r.get(c) is None else str(r.get(c)) for c in cols) + "\n" for r in summary["logs"]))


#: Units of the summary's keys that name none.
REPORT_UNITS = {"trans_mean": "m", "trans_std": "m", "local_trans_mean": "m", "revisit_trans_mean": "m"}
#: The report's per-log columns: (heading, key).
_REPORT_COLUMNS = (("scans", "scans"), ("keyframes", "keyframes"), ("closures", "closures_in_graph"),
                   ("relations", "relations"), ("error (m)", "trans_mean"), ("± (m)", "trans_std"),
                   ("local (m)", "local_trans_mean"), ("revisit (m)", "revisit_trans_mean"),
                   ("> 0.5 m", "over_0_5_m"), ("rotation (°)", "rot_mean_deg"), ("closure precision", "closure_precision"),
                   ("closure recall", "closure_recall"), ("CPU (s)", "slam_cpu_s"))


def report_table(summary: dict[str, Any]) -> list[str]:
    """``report.md``'s table of the logs: one row each (file name, counts, relation error in m,
    rotation in °, closures, CPU s) and their mean; only the columns some log has."""
    rows, mean = summary["logs"], summary["mean"]
    cols = [(h, k) for h, k in _REPORT_COLUMNS if any(r.get(k) is not None for r in rows)]
    lines = ["", "## Logs", "", ("Relation error: Kümmerle et al. (2009) relations for a `.relations` truth file, "
             "relations drawn from GMapping's poses for a corrected log (a diagnostic)."), "",
             "| log | " + " | ".join(h for h, _ in cols) + " |", "|---|" + "---:|" * len(cols)]
    for r in [*rows, {**mean, "log": "**mean**"}]:
        lines.append(f"| {Path(str(r['log'])).name} | " + " | ".join(format_value(r.get(k)) for _, k in cols) + " |")
    return lines


def run_eval_slam(settings: SlamConfig | None = None, *, logs: Sequence[str | os.PathLike[str]],
                  truth: Sequence[str | os.PathLike[str]] = (), odometry: str = "auto", first: int = 0,
                  limit: int | None = None, window: float = 20.0, output: str | os.PathLike[str] = Path("results"),
                  bars: ProgressFactory = no_progress, executor: Executor | None = None, workers: int | None = None,
                  retries: int = 2, resume: bool = False,
                  on_update: Callable[[BatchStatus], None] | None = None) -> EvalSlamSummary:
    """SLAM over every log of ``logs`` as one batch; writes ``output/eval-slam/<time>/`` (module notes).

    Parameters
    ----------
    settings
        SLAM settings of every log (default :class:`~posekit.slam.SlamConfig`).
    logs, truth
        The laser logs (unique file names) and, optionally, one truth file per log, in order.
    odometry, first, limit, window
        As for ``posekit slam``, applied to each log.
    output, bars
        The results root; the progress factory (a bar of the logs done).
    executor
        Where the tasks run (left open for the caller); ``None``: a local process pool of
        ``workers`` made for the batch or, without ``workers``, inline (one task at a time in this
        process, what a sweep trial needs).
    retries, resume
        Retries of a task that fails unexpectedly; reuse the finished tasks of an earlier run.
    on_update
        Receives every :class:`~posekit.batch.BatchStatus` (the CLI's batch display).

    Raises
    ------
    EvalSlamFailed
        Some logs failed; the others are kept for ``resume``.
    """
    settings = settings or SlamConfig()
    pairs = _pairs(logs, truth)
    inputs = {"config": config_to_dict(settings), "odometry": odometry, "first": first, "limit": limit,
              "window": window}
    fp = fingerprint(inputs)
    root = Path(output) / COMMAND
    work = (root / f".tasks-{fp}").absolute()
    tasks = _tasks(pairs, inputs)
    store = TaskStore(work, command=COMMAND, fingerprint=fp, resume=resume)
    # the folder from the start: Ctrl-C marks it interrupted, failed tasks mark it failed (and it
    # does not become ``latest``); the finished tasks stay in ``work`` for --resume either way
    with recorded_run(output, COMMAND, settings) as res:
        report, where = run_job_tasks(tasks, stage="logs", store=store,
                                      history=TaskHistory(root / "task-seconds.json"), executor=executor,
                                      workers=workers, retries=retries, bars=bars, on_update=on_update)
        if not report.complete:
            raise EvalSlamFailed(report.failure_records(), tasks=len(tasks), work=work)
        values = [report.values[t.key] for t in tasks]
        summary = summarize(values)
        _write_folder(res, pairs, values, summary, {"executor": where, "resumed": report.resumed})
        metrics = {"executor": where, "logs": len(tasks), "resumed": report.resumed, "mean": summary["mean"],
                   "total_slam_cpu_s": summary["total_slam_cpu_s"]}
        finish_run(res, metrics, report_sections=report_table(summary), report_units=REPORT_UNITS)
    shutil.rmtree(work, ignore_errors=True)
    return EvalSlamSummary(results=res.path, executor=where, logs=len(tasks), resumed=report.resumed,
                           summary=summary, metrics=metrics)
