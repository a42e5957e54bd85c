"""What the batch jobs (``run_eval_recognition``, ``run_train``, …) share: where their tasks run,
their progress bars per stage, and one resumable, longest-first batch.

A batch job takes ``executor=None`` (``None``: a local pool of ``workers`` made for the job or,
without ``workers``, inline: one task at a time in this process, what a sweep trial needs), a
progress factory ``bars`` (one bar per stage, for a library caller) and ``on_update`` (every
:class:`~posekit.batch.BatchStatus`, for the command line's batch display).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

from posekit.apps.run_folder import ProgressFactory
from posekit.batch.executor import BatchStatus, Executor, Task, make_executor
from posekit.batch.history import TaskHistory
from posekit.batch.runner import BatchReport, run_batch
from posekit.batch.store import TaskStore
from posekit.errors import DataError
from posekit.util.progress import Progress

__all__ = ["BatchFailed", "StageBars", "executor_name", "job_executor", "run_job_tasks"]


class BatchFailed(DataError):
    """Some tasks of a batch job failed; the finished ones are kept in ``work`` for a resumed run.

    Attributes
    ----------
    failures
        One record per failed task: ``key``, ``input``, ``function``, ``attempts``, ``error``.
    tasks
        How many inputs (logs, scenes, models, trials) the batch had.
    work
        Where the finished tasks are kept.
    """

    def __init__(self, message: str, failures: list[dict[str, Any]], *, tasks: int, work: Path) -> None:
        super().__init__(f"{message} (finished tasks are kept in {work} for a resumed run)")
        self.failures = failures
        self.tasks = tasks
        self.work = work


def job_executor(executor: Executor | None, workers: int | None) -> AbstractContextManager[Executor]:
    """The caller's executor (left open for the caller), else a local pool of ``workers`` or,
    without ``workers``, the inline executor."""
    if executor is not None:
        return nullcontext(executor)
    return make_executor("inline") if workers is None else make_executor("local", workers=workers)


def executor_name(executor: Executor) -> str:
    """``local x2``-style text naming where the tasks ran."""
    return f"{executor.name} x{executor.workers}"


class StageBars:
    """Batch statuses as progress bars of a :class:`~posekit.apps.run_folder.ProgressFactory`:
    a stage's bar opens at its first status (closing the previous stage's), and every status
    also goes on to ``forward`` (``forward(stage, status)``).

    Use as a context manager; call it as ``on_update(stage, status)``.
    """

    def __init__(self, bars: ProgressFactory, *, unit: str = "tasks",
                 forward: Callable[[str, BatchStatus], None] | None = None) -> None:
        self._bars = bars
        self._unit = unit
        self._forward = forward
        self._stage: str | None = None
        self._bar: Progress | None = None
        self._open = contextlib.ExitStack()

    def __enter__(self) -> StageBars:  # noqa: PYI034
        return self

    def __call__(self, stage: str, status: BatchStatus) -> None:
        if stage != self._stage:
            self._open.close()
            self._stage = stage
            self._bar = self._open.enter_context(self._bars(stage, unit=self._unit))
        if self._bar is not None:
            self._bar.update(status.done + status.resumed + status.failed, status.total + status.resumed)
        if self._forward is not None:
            self._forward(stage, status)

    def __exit__(self, *exc: object) -> None:
        self._open.close()


def run_job_tasks(tasks: Sequence[Task], *, stage: str, store: TaskStore, history: TaskHistory,
                  executor: Executor | None, workers: int | None, retries: int, bars: ProgressFactory,
                  on_update: Callable[[BatchStatus], None] | None = None) -> tuple[BatchReport, str]:
    """Run ``tasks`` longest first (costs from ``history``, which then records their durations).

    Parameters
    ----------
    tasks, stage
        The batch and the name of its progress bar.
    store
        Keeps the finished tasks (resume).
    history
        The durations of earlier runs' tasks.
    executor, workers
        Where the tasks run (:func:`job_executor`).
    retries
        Retries of a task that fails unexpectedly.
    bars, on_update
        The progress factory; receives every status.

    Returns
    -------
    tuple
        The :class:`~posekit.batch.BatchReport` and the executor's name (:func:`executor_name`).
    """
    def forward(_: str, status: BatchStatus) -> None:
        if on_update is not None:
            on_update(status)

    with job_executor(executor, workers) as ex, StageBars(bars, unit=stage, forward=forward) as stages:
        report = run_batch(ex, history.with_costs(list(tasks)), store=store, retries=retries,
                           on_update=lambda status: stages(stage, status))
        history.record(report.outcomes)
        return report, executor_name(ex)
