"""What every job shares: its results folder, its progress bars.

A job opens its folder with :func:`open_run` (``config.yml`` written first, so an interrupted run
still says how it was configured) and closes it with :func:`finish_run` (``metrics.json``, the
report -- ``report.md``, the job's own or the shared one of :mod:`posekit.apps.report_md`, and
``report.html`` beside it -- then ``status.json``).  Used as ``with recorded_run(...) as results:`` a failure or Ctrl-C inside the
block marks the folder ``failed`` / ``interrupted`` before the exception goes on.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, Protocol

from posekit.apps.report_html import write_report_html
from posekit.apps.report_md import generic_report, link_missing_figures
from posekit.errors import PosekitError, clip_message
from posekit.results import ResultsDir, to_jsonable
from posekit.util.progress import NullProgress, Progress

__all__ = ["ProgressFactory", "finish_run", "no_progress", "open_run", "recorded_run", "write_report"]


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


def finish_run(results: ResultsDir, metrics: Mapping[str, Any], state: str = "complete", *,
               report_sections: Sequence[str] = (), report_units: Mapping[str, str] | None = None,
               **status: Any) -> None:
    """Write ``metrics.json``, the report and mark the run ``state`` in ``status.json``.

    The report: a job's own ``report.md`` gets a section linking the figures it does not link; a
    job without one gets :func:`~posekit.apps.report_md.generic_report` (with the job's
    ``report_sections`` and the ``report_units`` of its keys without a unit suffix);
    ``report.html`` (figures embedded) is made from it either way.
    """
    results.write_json("metrics.json", dict(metrics))
    write_report(results, metrics, state, sections=report_sections, units=report_units)
    results.finish(state, **status)


def write_report(results: ResultsDir, metrics: Mapping[str, Any], state: str = "complete", *,
                 sections: Sequence[str] = (), units: Mapping[str, str] | None = None) -> None:
    """``report.md`` (the job's own, completed, or the generic one) and ``report.html`` of a run."""
    own = results.path / "report.md"
    if own.is_file():
        text = own.read_text(encoding="utf-8")
        completed = link_missing_figures(results.path, text)
        if completed != text:
            results.write_text("report.md", completed)
    else:
        results.write_text("report.md", generic_report(results.path, results.path.parent.name, to_jsonable(dict(metrics)),
                                                       state=state, settings=results.settings,
                                                       sections=sections, units=units))
    write_report_html(results)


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
