"""The ``posekit fly`` job: the UAV estimator on a recorded (or simulated) log.

Reads the ``.uavlog`` folder (:mod:`posekit.io.uavlog`), runs the mirrored-laser + IMU +
barometer estimator (:func:`posekit.uav.pipeline.run_estimator`), scores it when the log holds
ground truth (:func:`posekit.uav.evaluate.evaluate_flight`; over furniture and per storey when
the log names a built-in world) and writes the run folder: what
:func:`posekit.apps.uav_report.write_flight_results` writes, plus ``config.yml`` (the
:class:`~posekit.uav.pipeline.EstimatorConfig`), ``metrics.json`` and ``status.json``.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.uav_report import write_flight_results
from posekit.io.uavlog import read_uavlog
from posekit.sim.world import WORLD_NAMES, World, world_by_name
from posekit.types.uav_log import UavLog
from posekit.uav.evaluate import FlightErrors, evaluate_flight
from posekit.uav.pipeline import EstimatorConfig, run_estimator
from posekit.util.interrupt import graceful_interrupt

# EstimatorConfig is listed because it is this job's settings class (what config.yml holds).
__all__ = ["EstimatorConfig", "FlySummary", "run_fly"]


@dataclass(frozen=True, kw_only=True)
class FlySummary:
    """What a ``fly`` run found; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    log
        The log flown.
    scans
        Laser scans estimated.
    storeys
        Floor heights (m) of the storeys found.
    errors
        Errors against the log's ground truth (``None`` without one).
    timings
        Seconds spent and the real-time factors (:attr:`posekit.uav.pipeline.EstimatorResult.timings`).
    metrics
        The contents of ``metrics.json``.
    interrupted
        The run was stopped (Ctrl-C, SIGTERM) before the last scan; the folder holds the scans so far.
    """

    results: Path
    log: Path
    scans: int
    storeys: list[float]
    errors: FlightErrors | None
    timings: dict[str, float]
    metrics: dict[str, Any]
    interrupted: bool = False


STOP_MESSAGE = "Ctrl-C: stopping after the current scan (again to abort at once)"


def _built_in_world(log: UavLog) -> World | None:
    """The built-in world the log names in its metadata (a simulated log), else ``None``."""
    name = log.meta.get("world")
    return world_by_name(name) if name in WORLD_NAMES else None


def run_fly(settings: EstimatorConfig | None = None, *, log: str | os.PathLike[str],
            output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
            plot: bool = True, graceful: bool = False) -> FlySummary:
    """Estimate the flight in the log folder ``log`` and write ``output/fly/<time>/``.

    Parameters
    ----------
    settings
        Estimator settings (defaults: :class:`~posekit.uav.pipeline.EstimatorConfig`).
    log
        A posekit UAV log folder (``docs/formats.md``).
    output, bars, plot
        The results root; the progress factory; draw the figures of the report.
    graceful
        The first Ctrl-C or SIGTERM stops the estimator after the current scan; the folder then
        holds the trajectory, maps and errors of the scans so far and is marked ``interrupted``.

    Raises
    ------
    FormatError
        The log folder is missing a stream or holds a malformed one.
    """
    settings = settings or EstimatorConfig()
    source = Path(log)
    flight = read_uavlog(source)
    with recorded_run(output, "fly", settings) as results:
        with (graceful_interrupt(STOP_MESSAGE) if graceful else contextlib.nullcontext(None)) as request, \
                bars(f"estimating {source.name}") as bar:
            result = run_estimator(flight, settings, bar, stop=request)
        scans = len(result.trajectory)
        interrupted = scans < len(flight.scan_times)
        errors = None
        if flight.ground_truth is not None:
            errors = evaluate_flight(result, flight.ground_truth, _built_in_world(flight))
        metrics = write_flight_results(results, result, truth=flight.ground_truth, errors=errors,
                                       extra={"log": str(source), **flight.meta, "interrupted": interrupted},
                                       plot=plot)
        finish_run(results, metrics, "interrupted" if interrupted else "complete", scans_processed=scans)
    return FlySummary(results=results.path, log=source, scans=scans, storeys=list(result.storeys),
                      errors=errors, timings=dict(result.timings), metrics=metrics, interrupted=interrupted)
