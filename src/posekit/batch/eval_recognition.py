"""The ``posekit eval-recognition`` job: a trained database scored on many scenes as a batch.

One task per scene: a generated table scene (:func:`posekit.batch.recognition_tasks.eval_scene_task`:
the models placed on a table, rendered at one camera tilt with structured-light noise of its own,
recognised, scored) for each of ``tilts`` × ``repeats``, and a recorded scene
(:func:`~posekit.batch.recognition_tasks.eval_recorded_scene_task`) for each of ``scenes``, scored on
its truth file (the k-th ``truth`` belongs to the k-th scene: YAML, object name → 4×4
``T_camera_object`` in metres).  The scores are merged in task order into one confusion matrix
(rows truth, columns prediction) and the ADD / ADI / MSE of the correct detections.

Finished tasks are kept in ``output/eval-recognition/.tasks-<fingerprint>/`` until the results are
written (``resume=True`` reuses them after a failure); the durations of the tasks go to
``output/eval-recognition/task-seconds.json`` so that the next run starts the longest first.  The
run folder ``output/eval-recognition/<time>/`` holds ``evaluation.json``, ``config.yml`` (the
recognition settings) and ``metrics.json``.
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
from posekit.batch.recognition_tasks import load_eval_meshes, read_truth
from posekit.batch.store import TaskStore, file_identity, fingerprint
from posekit.config import config_to_dict
from posekit.errors import ConfigError
from posekit.recognition.database import load_database
from posekit.recognition.evaluate import EvaluationResult, merge_scene_scores
from posekit.recognition.pipeline_config import RecognitionConfig

# RecognitionConfig is listed because it is this job's settings class (--config / --set).
__all__ = ["DESIGN_TILTS_DEG", "EvalRecognitionFailed", "EvalRecognitionSummary", "RecognitionConfig",
           "run_eval_recognition"]

COMMAND = "eval-recognition"
GENERATED_TASK = "posekit.batch.recognition_tasks:eval_scene_task"
RECORDED_TASK = "posekit.batch.recognition_tasks:eval_recorded_scene_task"
#: the design's camera tilts (deg), the scenes generated when neither tilts nor recorded scenes are given
DESIGN_TILTS_DEG = (-45, -30, -15, 0, 15)


class EvalRecognitionFailed(BatchFailed):
    """Some scenes failed (the others are kept for ``resume``); no evaluation was written."""

    def __init__(self, failures: list[dict[str, Any]], *, tasks: int, work: Path) -> None:
        super().__init__(f"{len(failures)} of {tasks} scene(s) failed; no evaluation written", failures,
                         tasks=tasks, work=work)


@dataclass(frozen=True, kw_only=True)
class EvalRecognitionSummary:
    """What the evaluation found.

    Attributes
    ----------
    results
        The run folder.
    executor
        Where the tasks ran, e.g. ``local x2``.
    scenes, resumed
        Scenes in the batch; of them, taken from an earlier run.
    names
        The objects scored (the database's names of the models), in the models' order.
    evaluation
        Confusion matrix, pose errors and times, merged over the scenes in task order.
    metrics
        What ``metrics.json`` holds.
    """

    results: Path
    executor: str
    scenes: int
    resumed: int
    names: list[str]
    evaluation: EvaluationResult
    metrics: dict[str, Any]


def _recorded(scenes: Sequence[str | os.PathLike[str]],
              truth: Sequence[str | os.PathLike[str]]) -> list[tuple[Path, Path]]:
    """``(scene, truth)`` pairs, absolute (workers may run elsewhere); every truth file read once
    here, so a bad one fails before any task runs."""
    if len(truth) != len(scenes):
        raise ConfigError(f"{len(truth)} truth file(s) for {len(scenes)} recorded scene(s): the k-th truth "
                          "belongs to the k-th scene, so give one per scene")
    for t in truth:
        read_truth(t)
    return [(Path(c).absolute(), Path(t).absolute()) for c, t in zip(scenes, truth)]


def report_tables(names: list[str], ev: EvaluationResult) -> list[str]:
    """``report.md``'s confusion matrix (rows truth, columns prediction) and the pose errors of the
    correct detections (ADD / ADI mean in mm, MSE in m²)."""
    cols = [*names, "missed"]
    lines = ["", "## Confusion (rows: truth, columns: prediction)", "",
             "| truth | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    lines += [f"| {n} | " + " | ".join(str(ev.confusion[n].get(c, 0)) for c in cols) + " |" for n in names]
    lines += ["", "## Pose errors of the correct detections", "",
              "| object | correct | ADD mean (mm) | ADD < 0.1 d | ADI mean (mm) | ADI < 0.1 d | MSE mean (m²) |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    for n in names:
        add = format_value(1e3 * float(np.mean(ev.add[n]))) if ev.add[n] else "—"
        adi = format_value(1e3 * float(np.mean(ev.adi[n]))) if ev.adi[n] else "—"
        mse = format_value(float(np.mean(ev.mse[n]))) if ev.mse[n] else "—"
        lines.append(f"| {n} | {ev.confusion[n].get(n, 0)} | {add} | {ev.add_ok[n]} | {adi} | {ev.adi_ok[n]} | {mse} |")
    return lines


def _tasks(tilts: list[float], repeats: int, recorded: list[tuple[Path, Path]], shared: dict[str, Any],
           seed: int) -> list[Task]:
    """The generated scenes (tilt × repeat, numbered in order), then the recorded ones; ``shared``:
    the arguments of every task (database, models, units, settings)."""
    generated = [t for t in tilts for _ in range(repeats)]
    tasks = [Task(f"scene-{k:04d}-tilt{tilt:+.1f}", GENERATED_TASK,
                  {**shared, "tilt": float(tilt), "index": k, "seed": seed}, label=f"tilt {tilt:g} deg, scene {k}")
             for k, tilt in enumerate(generated)]
    tasks += [Task(f"recorded-{k:04d}-{fingerprint([file_identity(c), file_identity(t)])[:8]}", RECORDED_TASK,
                   {**shared, "scene": str(c), "truth": str(t)}, label=str(c))
              for k, (c, t) in enumerate(recorded)]
    return tasks


def _evaluation_json(ev: EvaluationResult, *, tilts: list[float], recorded: list[tuple[Path, Path]],
                     repeats: int, seed: int, scenes: int) -> dict[str, Any]:
    """What ``evaluation.json`` holds."""
    n = max(ev.n_scenes_objects, 1)
    return {"tilts": tilts, "recorded_scenes": [str(c) for c, _ in recorded], "repeats": repeats, "seed": seed,
            "scenes": scenes, "correct": ev.n_correct, "objects_scored": ev.n_scenes_objects,
            "correct_fraction": ev.n_correct / n, "add_ok_fraction": ev.n_add_ok / n, "confusion": ev.confusion,
            "add_m": ev.add, "mse_m2": ev.mse, "add_ok": ev.add_ok, "adi_m": ev.adi, "adi_ok": ev.adi_ok,
            "times_s": ev.times}


def run_eval_recognition(settings: RecognitionConfig | None = None, *, models: Sequence[str | os.PathLike[str]],
                         db: str | os.PathLike[str], units: str | None = None, tilts: Sequence[float] | None = None,
                         scenes: Sequence[str | os.PathLike[str]] = (), truth: Sequence[str | os.PathLike[str]] = (),
                         repeats: int = 1, seed: int = 0, output: str | os.PathLike[str] = Path("results"),
                         bars: ProgressFactory = no_progress, executor: Executor | None = None,
                         workers: int | None = None, retries: int = 2, resume: bool = False,
                         on_update: Callable[[BatchStatus], None] | None = None) -> EvalRecognitionSummary:
    """Score database ``db`` on generated and recorded scenes; writes ``output/eval-recognition/<time>/``.

    Parameters
    ----------
    settings
        Recognition settings of every scene (default :class:`~posekit.recognition.pipeline_config.RecognitionConfig`).
    models, db, units
        The model files the database was trained on (meshes for generated scenes; point models do
        for recorded ones), the database, the models' units (``None``: from the file).
    tilts, repeats, seed
        Camera tilts (deg) of the generated scenes (``None``: :data:`DESIGN_TILTS_DEG`, or none when
        ``scenes`` are given), scenes per tilt, the seed of their noise.
    scenes, truth
        Recorded scenes (point-cloud files) and their truth files, one per scene, in order.
    output, bars
        The results root; the progress factory (a bar of the scenes done).
    executor, workers
        Where the tasks run (left open for the caller); ``None``: a local pool of ``workers`` or,
        without ``workers``, inline (one task at a time in this process, what a sweep trial needs).
    retries, resume
        Retries of a task that fails unexpectedly; reuse the finished tasks of an earlier run.
    on_update
        Receives every :class:`~posekit.batch.BatchStatus` (the CLI's batch display).

    Raises
    ------
    EvalRecognitionFailed
        Some scenes failed; the others are kept for ``resume``.
    """
    settings = settings or RecognitionConfig()
    if repeats < 1:
        raise ConfigError(f"repeats must be >= 1, got {repeats}")
    database = load_database(db)
    paths = [str(Path(p).absolute()) for p in models]  # absolute: workers may run elsewhere
    tilt_list: list[float] = [float(t) for t in tilts] if tilts is not None else ([] if scenes else list(DESIGN_TILTS_DEG))
    # fail fast on a bad model or truth file before any task runs
    meshes = load_eval_meshes(paths, database, units, points_ok=not tilt_list)
    recorded = _recorded(scenes, truth)
    config = config_to_dict(settings)
    fp = fingerprint({"db": file_identity(db), "models": [file_identity(p) for p in models], "units": units,
                      "config": config, "seed": seed})
    root = Path(output) / COMMAND
    work = (root / f".tasks-{fp}").absolute()
    shared = {"db": str(Path(db).absolute()), "models": paths, "units": units, "config": config}
    tasks = _tasks(tilt_list, repeats, recorded, shared, seed)
    store = TaskStore(work, command=COMMAND, fingerprint=fp, resume=resume)
    # the folder from the start: Ctrl-C marks it interrupted, failed tasks mark it failed (and it
    # does not become ``latest``); the finished tasks stay in ``work`` for --resume either way
    with recorded_run(output, COMMAND, settings) as res:
        report, where = run_job_tasks(tasks, stage="scenes", store=store,
                                      history=TaskHistory(root / "task-seconds.json"), executor=executor,
                                      workers=workers, retries=retries, bars=bars, on_update=on_update)
        if not report.complete:
            raise EvalRecognitionFailed(report.failure_records(), tasks=len(tasks), work=work)
        names = list(meshes)
        ev = merge_scene_scores(names, [report.values[t.key] for t in tasks])
        res.write_json("evaluation.json", _evaluation_json(ev, tilts=tilt_list, recorded=recorded, repeats=repeats,
                                                           seed=seed, scenes=len(tasks)))
        n = max(ev.n_scenes_objects, 1)
        metrics = {"executor": where, "scenes": len(tasks), "resumed": report.resumed,
                   "objects_scored": ev.n_scenes_objects, "correct": ev.n_correct, "add_ok": ev.n_add_ok,
                   "adi_ok": ev.n_adi_ok, "correct_fraction": ev.n_correct / n, "add_ok_fraction": ev.n_add_ok / n,
                   "adi_ok_fraction": ev.n_adi_ok / n}
        finish_run(res, metrics, report_sections=report_tables(names, ev))
    shutil.rmtree(work, ignore_errors=True)
    return EvalRecognitionSummary(results=res.path, executor=where, scenes=len(tasks), resumed=report.resumed,
                                  names=names, evaluation=ev, metrics=metrics)
