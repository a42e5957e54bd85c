"""Run a batch of tasks through an executor, with a store for resuming and a final report."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from posekit.batch.executor import BatchStatus, Executor, Task, TaskOutcome
from posekit.batch.store import TaskStore, decode_value, encode_value

__all__ = ["BatchReport", "run_batch"]

log = logging.getLogger(__name__)


@dataclass
class BatchReport:
    """Values of the finished tasks (by key, in task order), the failures, and how many came from
    an earlier run (``resumed``)."""

    values: dict[str, Any]
    failures: list[TaskOutcome] = field(default_factory=list)
    outcomes: list[TaskOutcome] = field(default_factory=list)
    resumed: int = 0

    @property
    def complete(self) -> bool:
        return not self.failures

    def failure_records(self) -> list[dict[str, Any]]:
        return [{"key": f.task.key, "input": f.task.label, "function": f.task.fn, "attempts": f.attempts,
                 "error": f.error} for f in self.failures]


def run_batch(executor: Executor, tasks: Sequence[Task], *, store: TaskStore | None = None, retries: int = 2,
              on_update: Callable[[BatchStatus], None] | None = None) -> BatchReport:
    """Run ``tasks``; results already in ``store`` are reused, new ones saved there as they finish.

    Never raises for a failing task: failures are in the report (and in ``store/failures.json``),
    the other tasks run to the end.
    """
    values: dict[str, Any] = {}
    todo: list[Task] = []
    resumed = 0
    for t in tasks:
        if store is not None and store.has(t.key):
            values[t.key] = store.load(t.key)
            resumed += 1
        else:
            todo.append(t)
    if resumed:
        log.info("resuming: %d of %d tasks already done", resumed, len(tasks))

    def update(st: BatchStatus) -> None:
        st.resumed = resumed
        if on_update is not None:
            on_update(st)

    report = BatchReport({}, resumed=resumed)
    for outcome in executor.run(todo, retries=retries, on_update=update):
        report.outcomes.append(outcome)
        if outcome.ok:
            # stored and in-memory values go through the same encoding, so a resumed batch merges
            # exactly what a fresh one does
            data = encode_value(outcome.value)
            values[outcome.task.key] = decode_value(data)
            if store is not None:
                store.save_bytes(outcome.task.key, data)
        else:
            report.failures.append(outcome)
            log.error("task %s (%s) failed after %d attempt(s): %s", outcome.task.key, outcome.task.label,
                      outcome.attempts, (outcome.error or "").splitlines()[0])
    report.values = {t.key: values[t.key] for t in tasks if t.key in values}
    if store is not None:
        store.write_failures(report.failure_records())
    return report
