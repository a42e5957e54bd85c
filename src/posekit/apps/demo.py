"""The ``posekit demo`` job: the built-in multi-floor UAV mission, end to end (no data needed).

Simulates the mission of a built-in world (:func:`posekit.apps.uav_mission.run_mission`: a
quadrotor with a mirrored laser, IMU and barometer), estimates its 6-DoF pose and per-floor maps,
scores them against the simulated ground truth and writes the run folder: what
:func:`posekit.apps.uav_report.write_flight_results` writes, plus ``config.yml`` (the
:class:`~posekit.uav.pipeline.EstimatorConfig`), ``metrics.json`` and ``status.json``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.uav_mission import FaultName, MissionSettings, WorldName, check_mission, run_mission
from posekit.apps.uav_report import write_flight_results
from posekit.io.uavlog import write_uavlog
from posekit.uav.evaluate import FlightErrors
from posekit.uav.pipeline import EstimatorConfig

# EstimatorConfig is listed because it is this job's settings class (what config.yml holds).
__all__ = ["DemoSummary", "EstimatorConfig", "run_demo"]


@dataclass(frozen=True, kw_only=True)
class DemoSummary:
    """What a ``demo`` run found; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    mission
        The flight simulated.
    scans
        Laser scans estimated.
    errors
        Errors against the simulated ground truth.
    timings
        Seconds spent and the real-time factors (:attr:`posekit.uav.pipeline.EstimatorResult.timings`).
    sim_seconds
        Seconds the simulation took.
    saved_log
        Where the simulated log was written (``None``: not kept).
    metrics
        The contents of ``metrics.json``.
    """

    results: Path
    mission: MissionSettings
    scans: int
    errors: FlightErrors
    timings: dict[str, float]
    sim_seconds: float
    saved_log: Path | None
    metrics: dict[str, Any]


def run_demo(settings: EstimatorConfig | None = None, *, world: WorldName = "office", seed: int = 0,
             fault: FaultName = "none", duration: float | None = None,
             save_log: str | os.PathLike[str] | None = None, output: str | os.PathLike[str] = Path("results"),
             bars: ProgressFactory = no_progress, plot: bool = True) -> DemoSummary:
    """Fly the built-in mission of ``world`` and write ``output/demo/<time>/``.

    Parameters
    ----------
    settings
        Estimator settings (defaults: :class:`~posekit.uav.pipeline.EstimatorConfig`).
    world, seed, fault, duration
        The flight simulated (:class:`~posekit.apps.uav_mission.MissionSettings`).
    save_log
        Also write the simulated log there (a ``.uavlog`` folder ``posekit fly`` replays).
    output, bars, plot
        The results root; the progress factory; draw the figures of the report.

    Raises
    ------
    ConfigError
        An unknown world or fault (before the run folder is made).
    """
    settings = settings or EstimatorConfig()
    mission = MissionSettings(world=world, seed=seed, fault=fault, duration=duration)
    check_mission(mission)
    with recorded_run(output, "demo", settings) as results:
        with bars("simulating the flight") as sim_bar, bars("estimating the pose") as bar:
            outcome = run_mission(mission, settings, sim_bar, bar)
        saved = write_uavlog(outcome.log, Path(save_log)) if save_log is not None else None
        metrics = write_flight_results(results, outcome.result, truth=outcome.log.ground_truth,
                                       errors=outcome.errors, extra={"world": world, "seed": seed, "faults": fault,
                                              "duration_s": duration},
                                       sim_seconds=outcome.sim_seconds, plot=plot)
        finish_run(results, metrics)
    return DemoSummary(results=results.path, mission=mission, scans=len(outcome.log.scan_times),
                       errors=outcome.errors, timings=dict(outcome.result.timings), sim_seconds=outcome.sim_seconds,
                       saved_log=saved, metrics=metrics)
