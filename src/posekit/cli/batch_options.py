"""Options and progress display shared by the batch commands (train, eval-slam,
eval-recognition, sweep)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from posekit.cli.common import non_negative_int, positive_int
from posekit.errors import clip_message

__all__ = ["BatchProgress", "add_executor_arguments", "executor_from_args", "print_failures"]


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("batch execution")
    g.add_argument("--executor", choices=["local", "ray", "inline"], default="local",
                   help="local: a process pool on this machine (default); ray: a Ray cluster (extra [ray]); "
                        "inline: one task at a time in this process (debugging)")
    g.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="tasks at a time (default: all CPUs of this machine / of the Ray cluster)")
    g.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="Ray cluster to join (default $RAY_ADDRESS, else a private local cluster)")
    g.add_argument("--retries", type=non_negative_int, default=2, metavar="N",
                   help="retries of a task that fails unexpectedly or whose worker dies (default 2)")
    g.add_argument("--resume", action="store_true",
                   help="reuse the finished tasks of an interrupted run with the same inputs and settings")


def executor_from_args(args: argparse.Namespace):
    from posekit.batch import make_executor

    return make_executor(args.executor, workers=args.workers, address=args.address)


class BatchProgress:
    """A progress bar per batch stage showing tasks done / running / failed (hidden when quiet or
    when stderr is not a terminal)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.enabled = (not getattr(args, "quiet", False)) and sys.stderr.isatty()
        self._bar: Any = None  # a rich Progress while entered and enabled
        self._tasks: dict[str, int] = {}

    def __enter__(self) -> BatchProgress:  # noqa: PYI034
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("running {task.fields[running]} · failed {task.fields[failed]}"
                                            " · retried {task.fields[retried]}"),
                                 TimeElapsedColumn(), console=Console(stderr=True))
            self._bar.__enter__()
        return self

    def __call__(self, stage: str, status) -> None:
        if self._bar is None:
            return
        if stage not in self._tasks:
            self._tasks[stage] = self._bar.add_task(stage, total=status.total + status.resumed,
                                                    running=0, failed=0, retried=0)
        self._bar.update(self._tasks[stage], completed=status.done + status.resumed + status.failed,
                         running=status.running, failed=status.failed, retried=status.retried)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)


def print_failures(out, failures: list[dict], work_dir: Path | None, headline: str = "") -> None:
    """Print the failed tasks (input and error) and how to resume, on stderr (errors show under
    ``-q`` too; ``out`` is the command's console, whose width is kept)."""
    from rich.console import Console
    from rich.table import Table

    out = Console(stderr=True, width=out.width)
    table = Table(title=f"{len(failures)} failed task(s)", show_lines=False)
    for c in ("task", "input", "attempts", "error"):
        table.add_column(c, overflow="fold")
    for f in failures:
        table.add_row(f["key"], f["input"], str(f["attempts"]), clip_message(((f["error"] or "").splitlines() or [""])[0]))
    out.print(table)
    if work_dir is not None:
        out.print(f"finished tasks are kept in {work_dir}{os.sep}; fix the inputs and run the same command "
                  "with --resume to compute only what is missing")
    if headline:
        out.print(f"[bold red]{headline}")