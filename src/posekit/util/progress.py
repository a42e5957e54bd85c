"""Progress reporting that library code can call and the CLI can display.

Library functions take an optional ``progress`` argument: a :class:`Progress` object (or
``None``).  They call ``progress.update(done, total)`` with counts in any unit (bytes,
scans, iterations).  The library never draws anything itself; the CLI passes a
:class:`RichProgress` that draws a bar on a terminal, and tests pass nothing.
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import TYPE_CHECKING, Protocol, Self

if TYPE_CHECKING:
    from rich.progress import Progress as _RichBarType
    from rich.progress import TaskID

__all__ = ["NullProgress", "Progress", "RichProgress", "report"]


class Progress(Protocol):
    """Anything with ``update(done, total)``; ``total`` may be ``None`` when unknown."""

    def update(self, done: float, total: float | None = None) -> None: ...


class NullProgress:
    """Progress sink that ignores every update."""

    def update(self, done: float, total: float | None = None) -> None:
        return None


def report(progress: Progress | None, done: float, total: float | None = None) -> None:
    """Forward an update to ``progress`` if one was given."""
    if progress is not None:
        progress.update(done, total)


class RichProgress:
    """A rich progress bar used by the CLI; disabled when quiet or when stderr is not a TTY.

    Use as a context manager::

        with RichProgress("reading intel.clf.bz2", unit="B") as bar:
            read_carmen(path, progress=bar)
    """

    def __init__(self, description: str, *, enabled: bool | None = None, unit: str = "") -> None:
        self.description = description
        self.unit = unit
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._progress: _RichBarType | None = None
        self._task: TaskID | None = None

    def __enter__(self) -> Self:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as _RichBar

            columns = [TextColumn("{task.description}"), BarColumn()]
            columns.append(MofNCompleteColumn() if self.unit != "B" else TextColumn("{task.percentage:>5.1f}%"))
            columns += [TimeElapsedColumn(), TimeRemainingColumn()]
            bar = _RichBar(*columns, console=Console(stderr=True), transient=False)
            self._progress = bar
            bar.__enter__()
            self._task = bar.add_task(self.description, total=None)
        return self

    def update(self, done: float, total: float | None = None) -> None:
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=done, total=total)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._progress is not None:
            self._progress.__exit__(exc_type, exc, tb)
