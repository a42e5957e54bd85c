"""The ``posekit train`` job: the recognition database of many models, trained as a batch.

The models (files, folders of them, ``.txt`` lists: :func:`~posekit.batch.train_tasks.collect_models`)
are rendered in batches of ``views_per_task`` views, then each model's cloud is fused
(:func:`~posekit.batch.train_tasks.train_batch`); the database, identical to a single-process
:func:`~posekit.recognition.train.train_database`, is the one file written.  Finished tasks are
kept in ``DB.parts/`` beside it until the database is written, so an interrupted or partly
failed run continues with ``resume=True``.  No results folder: the database is the product.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.apps.run_folder import ProgressFactory, no_progress
from posekit.batch.executor import BatchStatus, Executor
from posekit.batch.job_support import BatchFailed, StageBars, executor_name, job_executor
from posekit.batch.train_tasks import collect_models, train_batch
from posekit.recognition.database import ViewDatabase, save_database
from posekit.recognition.pipeline_config import TrainingConfig

# TrainingConfig is listed because it is this job's settings class (--config / --set).
__all__ = ["TrainFailed", "TrainSummary", "TrainingConfig", "run_train"]


class TrainFailed(BatchFailed):
    """Some models failed (their finished tasks and the other models' are kept for ``resume``);
    the database was not written.  ``failed_models``: model file → the first line of its error;
    ``models``: how many models the batch had; ``work`` is ``DB.parts``."""

    def __init__(self, failures: list[dict[str, Any]], *, failed_models: dict[str, str], models: int,
                 work: Path, database: Path) -> None:
        super().__init__(f"{len(failed_models)} of {models} model(s) failed; {database} not written", failures,
                         tasks=models, work=work)
        self.failed_models = failed_models
        self.models = models


@dataclass(frozen=True, kw_only=True)
class TrainSummary:
    """What was trained.

    Attributes
    ----------
    results
        The database file written.
    database
        The database.
    executor
        Where the tasks ran, e.g. ``local x2``.
    tasks, resumed
        Tasks of both stages (views, models); of them, taken from an earlier run.
    seconds
        Wall time of the training (s).
    """

    results: Path
    database: ViewDatabase
    executor: str
    tasks: int
    resumed: int
    seconds: float


def run_train(settings: TrainingConfig | None = None, *, models: Sequence[str | os.PathLike[str]],
              write: str | os.PathLike[str], views_per_task: int = 20, bars: ProgressFactory = no_progress,
              executor: Executor | None = None, workers: int | None = None, retries: int = 2, resume: bool = False,
              on_update: Callable[[str, BatchStatus], None] | None = None,
              allow_outside: bool = False) -> TrainSummary:
    """Train the database of ``models`` and write it to ``write`` (see the module notes).

    Parameters
    ----------
    settings
        The training views (default :class:`~posekit.recognition.pipeline_config.TrainingConfig`);
        ``units: auto`` leaves each model's units to its file, else the training's rule.
    models
        Model files (``.ply .obj .stl .off .pcd``), folders of them, ``.txt`` lists of them.
    write
        The database file (``.npz``); its finished tasks are kept in ``<write>.parts/``.
    views_per_task
        Views rendered by one task.
    bars
        The progress factory (a bar per stage: ``views``, then ``models``).
    executor, workers
        Where the tasks run (left open for the caller); ``None``: a local pool of ``workers`` or,
        without ``workers``, inline (one task at a time in this process).
    retries, resume
        Retries of a task that fails unexpectedly; reuse the finished tasks of an earlier run.
    on_update
        Receives ``(stage, status)`` for every :class:`~posekit.batch.BatchStatus` (the CLI's batch display).
    allow_outside
        Accept paths in a ``.txt`` list that leave the list's folder (``../``; refused by default).

    Raises
    ------
    TrainFailed
        Some models failed; the database is not written, the finished tasks are kept.
    """
    settings = settings or TrainingConfig()
    units = None if settings.units == "auto" else settings.units
    paths = collect_models(models, allow_outside=allow_outside)
    database = Path(write)
    parts = database.with_name(database.name + ".parts")
    t0 = time.perf_counter()
    with job_executor(executor, workers) as ex, StageBars(bars, forward=on_update) as stages:
        tb = train_batch(paths, ex, settings, units=units, views_per_task=views_per_task, store_root=parts,
                         resume=resume, retries=retries, on_update=stages)
        where = executor_name(ex)
    if tb.database is None:
        raise TrainFailed(tb.views.failure_records() + tb.fuse.failure_records(), failed_models=tb.failed_models,
                          models=len(paths), work=parts, database=database)
    save_database(tb.database, database)
    shutil.rmtree(parts, ignore_errors=True)
    return TrainSummary(results=database, database=tb.database, executor=where,
                        tasks=len(tb.views.values) + len(tb.fuse.values), resumed=tb.views.resumed + tb.fuse.resumed,
                        seconds=time.perf_counter() - t0)
