"""The ``posekit slam`` job: 2D graph SLAM over a laser log, into a results folder.

Reads the log (any registered laser-log format), runs :func:`posekit.slam.run_slam` (local-map
odometry, loop closures verified by branch-and-bound correlative matching and ICP, a max-mixture
pose graph re-optimised online) and writes the run folder (:mod:`posekit.apps.slam_report`):
trajectories, ``graph.g2o``, the map, ``closures.csv``, ``keyframes.csv``, ``report.md``,
``config.yml`` and ``metrics.json``.

With ``truth`` the run is scored (:mod:`posekit.apps.slam_scoring`): a Kümmerle ``.relations`` file
gives the headline score (``metrics["kummerle"]``, ``relations_worst.png``), a GMapping-corrected
log the diagnostic (``metrics["evaluation"]``, ``closures_off_reference.png``).

``stop`` is asked before every scan: when it says so (the CLI's first Ctrl-C), the run ends there
and the folder is written for the scans processed so far (``status.json``: interrupted); a
``KeyboardInterrupt`` inside the loop does the same once at least one scan was processed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.apps.log_inputs import read_odometry_inputs
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.slam_report import write_results
from posekit.apps.slam_scoring import EVALUATION_KEY, SlamTruth, read_truth, score_slam
from posekit.odometry.pipeline import OdometryInputs
from posekit.slam import SlamConfig, SlamPipeline, SlamResult
from posekit.slam import run_slam as slam_over_log
from posekit.util.interrupt import graceful_interrupt

__all__ = ["SlamConfig", "SlamSummary", "run_slam"]  # SlamConfig: the settings class

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class SlamSummary:
    """What a run did; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    scans, scans_total, scans_unmatched
        Scans processed, scans in the (cut) log, scans the front end could not register.
    keyframes, closures_in_graph
        Keyframes of the graph and the loop closures the robust back-end kept.
    seconds, cpu_seconds
        Wall and CPU time of the SLAM loop (s).
    interrupted
        The run was stopped before the last scan (``stop`` or Ctrl-C).
    messages
        Notes on the input and the run.
    truth
        The truth file, when one was given.
    kummerle, evaluation
        The score on a ``.relations`` file / on a GMapping-corrected log (``None`` when not scored).
    """

    results: Path
    scans: int
    scans_total: int
    scans_unmatched: int
    keyframes: int
    closures_in_graph: int
    seconds: float
    cpu_seconds: float
    interrupted: bool
    messages: tuple[str, ...]
    truth: Path | None
    kummerle: dict[str, Any] | None
    evaluation: dict[str, Any] | None
    metrics: dict


@dataclass(frozen=True, kw_only=True)
class _Run:
    """The SLAM loop's outcome."""

    result: SlamResult
    interrupted: bool
    seconds: float
    cpu_seconds: float


STOP_MESSAGE = "Ctrl-C: stopping after the current scan (again to abort at once)"


def _either(*stops: Callable[[], bool] | None) -> Callable[[], bool] | None:
    """A stop test that says stop when any of ``stops`` does (``None`` when there is none)."""
    given = [s for s in stops if s is not None]
    if not given:
        return None
    return lambda: any(s() for s in given)


def _slam_loop(inputs: OdometryInputs, settings: SlamConfig, bars: ProgressFactory,
               stop: Callable[[], bool] | None) -> _Run:
    """SLAM over ``inputs``; a ``KeyboardInterrupt`` after the first scan keeps the scans so far."""
    pipeline = SlamPipeline(settings, has_odometry=inputs.odometry_xytheta is not None)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with bars("slam", unit="scans") as bar:
            result = slam_over_log(inputs, settings, progress=bar, pipeline=pipeline, stop=stop)
        interrupted = result.interrupted
    except KeyboardInterrupt:
        if not pipeline.odo_poses:
            raise  # nothing to write: the folder is marked interrupted
        interrupted = True
        result = pipeline.result()
    return _Run(result=result, interrupted=interrupted, seconds=time.perf_counter() - t0,
                cpu_seconds=time.process_time() - c0)


def run_slam(settings: SlamConfig | None = None, *, log: str | os.PathLike[str], fmt: str | None = None,
             odometry: str = "auto", first: int = 0, limit: int | None = None,
             truth: str | os.PathLike[str] | None = None, window: float = 20.0,
             output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
             plot: bool = True, stop: Callable[[], bool] | None = None, graceful: bool = False,
             scan_topic: str | None = None, odom_topic: str | None = None) -> SlamSummary:
    """SLAM over the log ``log``; writes ``output/slam/<time>/`` (see the module notes).

    Parameters
    ----------
    settings
        SLAM settings (default :class:`~posekit.slam.SlamConfig`).
    log, fmt
        The laser log and, to skip detection, its format name.
    odometry
        Odometry source: ``auto``, ``odom``, ``ticks``, ``scan`` or ``none`` (scan matching only).
    first, limit
        Skip the first ``first`` scans; process at most ``limit`` (``None``: all).
    truth
        A Kümmerle ``.relations`` file or a GMapping-corrected log of the same run to score it on
        (checked, and relations read, before the run).
    window
        Relations at most this far apart (s) are local, the rest revisits (and the window of the
        relations drawn from a corrected log).
    output, bars, plot
        The results root, the progress factory, and whether to draw the figures (``map.pgm`` +
        ``map.yaml`` are written either way).
    stop
        Asked before every scan; True ends the run there (see the module notes).
    graceful
        Handle Ctrl-C during the SLAM loop: the first stops after the current scan and the results
        of the scans so far are written, a second aborts (what ``posekit slam`` does).
    scan_topic, odom_topic
        ROS bags: the ``sensor_msgs/LaserScan`` and ``nav_msgs/Odometry`` (or ``/tf``) topics, each
        auto-detected when ``None`` and unique (:func:`posekit.apps.log_inputs.read_odometry_inputs`).
    """
    settings = settings or SlamConfig()
    path = Path(log)
    known = None if truth is None else read_truth(truth)  # a bad file fails before the run, naming its line
    with bars(f"reading {path.name}", unit="B") as bar:
        spec, laserlog, inputs = read_odometry_inputs(path, fmt=fmt, odometry=odometry, first=first, limit=limit,
                                                      progress=bar, scan_topic=scan_topic, odom_topic=odom_topic)
    if stop is not None and stop():  # stopped while the log was read: nothing to write yet
        raise KeyboardInterrupt
    skipped = dict(getattr(laserlog, "skipped", {}) or {})
    with recorded_run(output, "slam", settings) as results:
        # graceful: the first Ctrl-C during the loop stops between two scans (a consistent state to
        # write), a second at once; reading the log and writing the results keep the usual Ctrl-C
        with graceful_interrupt(STOP_MESSAGE) if graceful else contextlib.nullcontext(None) as request:
            run = _slam_loop(inputs, settings, bars, _either(stop, request))
        result = run.result
        if run.interrupted:
            logger.warning("interrupted: writing the results of the scans processed so far")
        extra = {"log": str(Path(path).resolve()), "format": spec.name, "odometry_source": inputs.odometry_source,
                 "reader_skipped": skipped, "slam_wall_s": run.seconds, "slam_cpu_s": run.cpu_seconds}
        if "truncated last line" in skipped:
            result.messages.append(f"{path} ends inside its last line: that line was dropped")
        if known is not None and known.key == EVALUATION_KEY and not run.interrupted:
            figure = results.file("closures_off_reference.png") if plot else None
            extra[EVALUATION_KEY] = score_slam(inputs, result, known.corrected if known.corrected is not None else known.path,
                                               window=window, closures_figure=figure, source=str(known.path))
        with bars("map") as bar:
            metrics = write_results(results, result, inputs.scans[: len(result.times)], settings,
                                    title=f"{path.name}: {len(result.times)} scans", extra_metrics=extra,
                                    progress=bar, window=window, plot=plot, **_relations(known))
        finish_run(results, metrics, "interrupted" if run.interrupted else "complete",
                   scans_processed=len(result.times), scans_total=len(inputs))
    return SlamSummary(results=results.path, scans=len(result.times), scans_total=len(inputs),
                       scans_unmatched=metrics["scans_unmatched"], keyframes=len(result.keyframes),
                       closures_in_graph=metrics["closures_in_graph"], seconds=run.seconds,
                       cpu_seconds=run.cpu_seconds, interrupted=run.interrupted, messages=tuple(result.messages),
                       truth=None if known is None else known.path, kummerle=metrics.get("kummerle"),
                       evaluation=metrics.get(EVALUATION_KEY), metrics=metrics)


def _relations(known: SlamTruth | None) -> dict[str, Any]:
    """The relations arguments of :func:`~posekit.apps.slam_report.write_results` for a truth file."""
    if known is None or known.relations is None:
        return {"relations": None, "relations_source": None}
    return {"relations": known.relations, "relations_source": str(known.path)}
