"""What every job shares: its results folder, its progress bars.

A job opens its folder with :func:`open_run` (``config.yml`` written first, so an interrupted run
still says how it was configured) and closes it with :func:`finish_run` (``metrics.json``, then
``status.json``).  Used as ``with recorded_run(...) as results:`` a failure or Ctrl-C inside the
block marks the folder ``failed`` / ``interrupted`` before the exception goes on.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping
from typing import Any, Protocol

from posekit.errors import PosekitError, clip_message
from posekit.results import ResultsDir
from posekit.util.progress import NullProgress, Progress

__all__ = ["ProgressFactory", "finish_run", "no_progress", "open_run", "recorded_run"]


class ProgressFactory(Protocol):
    """``bars(description, unit="")`` gives a context manager yielding a :class:`Progress`: the CLI
    draws rich bars, a library caller passes nothing (:func:`no_progress`)."""

    def __call__(self, description: str, unit: str = "") -> contextlib.AbstractContextManager[Progress]: ...


def no_progress(description: str, unit: str = "") -> contextlib.AbstractContextManager[Progress]:
    """A progress factory that draws nothing."""
    return contextlib.nullcontext(NullProgress())


def open_run(output: str | os.PathLike[str], command: str, settings: Any) -> ResultsDir:
    """``output/command/<time>/`` with the resolved settings (a dataclass) in ``config.yml``."""
    results = ResultsDir.create(output, command)
    results.write_config(settings)
    return results


def finish_run(results: ResultsDir, metrics: Mapping[str, Any], state: str = "complete", **status: Any) -> None:
    """Write ``metrics.json`` and mark the run ``state`` in ``status.json``."""
    results.write_json("metrics.json", dict(metrics))
    results.finish(state, **status)


@contextlib.contextmanager
def recorded_run(output: str | os.PathLike[str], command: str, settings: Any) -> Iterator[ResultsDir]:
    """:func:`open_run` as a context: an error or Ctrl-C inside marks the folder before it goes on
    (``failed`` runs do not become ``latest``; a folder that cannot be marked -- a full disk --
    leaves the first error to go on)."""
    results = open_run(output, command, settings)
    try:
        yield results
    except KeyboardInterrupt:
        _mark(results, "interrupted")
        raise
    except PosekitError as exc:
        _mark(results, "failed", error=clip_message(str(exc)))
        raise
    except BaseException as exc:  # a bug or the system (a full disk): still no folder left "running"
        _mark(results, "failed", error=clip_message(f"{type(exc).__name__}: {exc}"))
        raise


def _mark(results: ResultsDir, state: str, **extra: Any) -> None:
    with contextlib.suppress(OSError, PosekitError):
        results.finish(state, **extra)
