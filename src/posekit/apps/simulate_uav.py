"""The ``posekit simulate-uav`` job: write the simulated log of a built-in mission.

Simulates the flight of :class:`~posekit.apps.uav_mission.MissionSettings` (mirrored laser, IMU,
barometer and the ground truth) and writes it as one ``.uavlog`` folder (``docs/formats.md``),
which ``posekit fly`` replays.  No results folder: the log is the product.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from posekit.apps.run_folder import ProgressFactory, no_progress
from posekit.apps.uav_mission import MissionSettings, simulate_mission
from posekit.io.uavlog import write_uavlog

# MissionSettings is listed because it is this job's settings class (--config / --set).
__all__ = ["MissionSettings", "SimulateUavSummary", "run_simulate_uav"]


@dataclass(frozen=True, kw_only=True)
class SimulateUavSummary:
    """What was written.

    Attributes
    ----------
    results
        The log folder written.
    scans, imu_samples
        Laser scans and IMU samples in the log.
    duration
        Seconds of flight.
    sim_seconds
        Seconds the simulation took.
    """

    results: Path
    scans: int
    imu_samples: int
    duration: float
    sim_seconds: float


def run_simulate_uav(settings: MissionSettings | None = None, *, output_log: str | os.PathLike[str],
                     bars: ProgressFactory = no_progress) -> SimulateUavSummary:
    """Simulate the mission of ``settings`` and write its log folder ``output_log``.

    Parameters
    ----------
    settings
        World, seed, fault scenario and duration (defaults: :class:`MissionSettings`).
    output_log
        The ``.uavlog`` folder to write (made if needed; its files are overwritten).
    bars
        The progress factory.

    Raises
    ------
    ConfigError
        An unknown world or fault.
    """
    settings = settings or MissionSettings()
    with bars("simulating") as bar:
        log, seconds = simulate_mission(settings, bar)
    folder = write_uavlog(log, Path(output_log))
    return SimulateUavSummary(results=folder, scans=len(log.scan_times), imu_samples=len(log.imu),
                              duration=log.duration, sim_seconds=seconds)
