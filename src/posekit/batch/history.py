"""How long tasks took last time, so the next run of the same tasks starts the longest first.

With few tasks of unequal length (a dozen logs, one of which takes a fifth of the work) the
order matters: handed out in input order, a long task that starts last runs alone at the end.
Its cost is not known in advance (a log's SLAM time follows its keyframes, not its size), but a
batch is usually run again — after a fix, in a sweep, on new settings — and the durations of
the previous run are an excellent estimate.  :class:`TaskHistory` keeps them in a small JSON
file beside the command's results (``DIR/<command>/task-seconds.json``), keyed by task key
(which carries a hash of the task's input files).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from posekit.batch.executor import Task, TaskOutcome
from posekit.util.atomic import atomic_write_text

__all__ = ["TaskHistory"]

log = logging.getLogger(__name__)


class TaskHistory:
    """Task key → seconds of its last successful run, stored at ``path``; ``scope`` prefixes the
    keys (a sweep's trial numbers mean something else in another sweep)."""

    def __init__(self, path: str | os.PathLike[str], *, scope: str = "") -> None:
        self.path = Path(path)
        self.scope = f"{scope}/" if scope else ""
        self.seconds: dict[str, float] = {}
        if self.path.exists():
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
                self.seconds = {str(k): float(v) for k, v in data.items()}
            except (OSError, ValueError, AttributeError) as exc:  # a damaged history only costs the order
                log.warning("%s: ignoring unreadable task history (%s)", self.path, exc)

    def with_costs(self, tasks: Sequence[Task]) -> list[Task]:
        """``tasks`` with ``cost`` set from the history where known."""
        return [dataclasses.replace(t, cost=self.seconds.get(self.scope + t.key, t.cost)) for t in tasks]

    def record(self, outcomes: Iterable[TaskOutcome]) -> None:
        """Remember the durations of the successful ``outcomes`` and save the file."""
        for o in outcomes:
            if o.ok:
                self.seconds[self.scope + o.task.key] = round(float(o.seconds), 4)
        atomic_write_text(self.path, json.dumps(self.seconds, indent=1, sort_keys=True) + "\n")
