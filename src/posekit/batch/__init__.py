"""Batch work on one machine or a Ray cluster: executors, task stores, and the batch tasks of
``posekit train``, ``eval-slam``, ``eval-recognition`` and ``sweep`` (see docs/scale.md)."""

from posekit.batch.executor import (
    BatchStatus,
    Executor,
    ExecutorError,
    LocalExecutor,
    Task,
    TaskOutcome,
    make_executor,
)
from posekit.batch.runner import BatchReport, run_batch
from posekit.batch.store import TaskStore

__all__ = ["BatchReport", "BatchStatus", "Executor", "ExecutorError", "LocalExecutor", "Task", "TaskOutcome",
           "TaskStore", "make_executor", "run_batch"]
