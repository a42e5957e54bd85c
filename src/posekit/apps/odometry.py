"""The ``posekit odometry`` job: laser odometry over a 2D laser log, into a results folder.

Reads the log (any registered laser-log format), registers every scan against a local map of
recent scans or against the previous one (:func:`posekit.odometry.run_odometry`, started from the
wheel odometry) and writes the run folder: ``trajectory.tum``, ``trajectory.kitti`` (+
``.times.txt``), ``diagnostics.csv`` (one row per scan), ``trajectory.png`` (path and scans in the
world frame, unless ``plot=False``), ``config.yml`` and ``metrics.json``.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from posekit.apps.log_inputs import read_odometry_inputs
from posekit.apps.odometry_report import write_results
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.odometry import OdometryConfig
from posekit.odometry import run_odometry as laser_odometry
from posekit.util.interrupt import graceful_interrupt

__all__ = ["OdometryConfig", "OdometrySummary", "run_odometry"]  # OdometryConfig: the settings class

STOP_MESSAGE = "Ctrl-C: stopping after the current scan (again to abort at once)"


@dataclass(frozen=True, kw_only=True)
class OdometrySummary:
    """What a run did; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    scans, seconds, scans_per_second
        Scans registered, the time the odometry took (s) and its rate.
    interrupted
        The run was stopped (Ctrl-C, SIGTERM) before the last scan; the folder holds the scans so far.
    status_counts, failure_reasons
        Scans per registration status (``first``, ``ok``, ``failed``...) and why registrations failed.
    """

    results: Path
    scans: int
    seconds: float
    scans_per_second: float | None
    status_counts: dict[str, int]
    failure_reasons: dict[str, int]
    metrics: dict
    interrupted: bool = False


def run_odometry(settings: OdometryConfig | None = None, *, log: str | os.PathLike[str], fmt: str | None = None,
                 odometry: str = "auto", first: int = 0, limit: int | None = None, plot_scans: int = 400,
                 output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
                 plot: bool = True, scan_topic: str | None = None, odom_topic: str | None = None,
                 graceful: bool = False) -> OdometrySummary:
    """Laser odometry over the log ``log``; writes ``output/odometry/<time>/`` (see the module notes).

    Parameters
    ----------
    settings
        The odometry's settings (default :class:`~posekit.odometry.OdometryConfig`).
    log, fmt
        The laser log and, to skip detection, its format name.
    odometry
        Source of the initial guesses: ``auto``, ``odom``, ``ticks``, ``scan`` or ``none``.
    first, limit
        Skip the first ``first`` scans; process at most ``limit`` (``None``: all).
    plot_scans
        Scans drawn in ``trajectory.png`` at most (0: the trajectory only).
    output, bars, plot
        The results root, the progress factory, and whether to draw ``trajectory.png``.
    scan_topic, odom_topic
        ROS bags: the ``sensor_msgs/LaserScan`` and ``nav_msgs/Odometry`` (or ``/tf``) topics, each
        auto-detected when ``None`` and unique (:func:`posekit.apps.log_inputs.read_odometry_inputs`).
    graceful
        The first Ctrl-C or SIGTERM during the odometry stops it after the current scan; the folder
        is written for the scans so far and marked ``interrupted`` (what ``posekit odometry`` does).
    """
    settings = settings or OdometryConfig()
    path = Path(log)
    with bars(f"reading {path.name}", unit="B") as bar:
        spec, _, inputs = read_odometry_inputs(path, fmt=fmt, odometry=odometry, first=first, limit=limit,
                                               progress=bar, scan_topic=scan_topic, odom_topic=odom_topic)
    mode = settings.mode.replace("_", "-")
    with recorded_run(output, "odometry", settings) as results:
        t0 = time.perf_counter()
        with (graceful_interrupt(STOP_MESSAGE) if graceful else contextlib.nullcontext(None)) as request, \
                bars(f"odometry ({mode})") as bar:
            result = laser_odometry(inputs, settings, progress=bar, stop=request)
        seconds = time.perf_counter() - t0
        interrupted = len(result.times) < len(inputs)
        if interrupted:  # the folder describes the scans processed
            inputs = replace(inputs, times=inputs.times[: len(result.times)], scans=inputs.scans[: len(result.times)],
                             odometry_xytheta=None if inputs.odometry_xytheta is None
                             else inputs.odometry_xytheta[: len(result.times)])
        metrics = write_results(results, result, inputs, settings, seconds, plot_scans=plot_scans, plot=plot,
                                title=f"{path.name}: {len(inputs)} scans, {mode}",
                                extra_metrics={"log": str(Path(path).resolve()), "format": spec.name, "interrupted": interrupted})
        finish_run(results, metrics, "interrupted" if interrupted else "complete", scans_processed=len(inputs))
    return OdometrySummary(results=results.path, scans=len(inputs), seconds=seconds, interrupted=interrupted,
                           scans_per_second=metrics["scans_per_second"], status_counts=metrics["status_counts"],
                           failure_reasons=metrics["failure_reasons"], metrics=metrics)
