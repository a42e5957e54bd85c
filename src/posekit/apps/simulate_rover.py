"""The ``posekit simulate-rover`` job: write a simulated rover run as a scan folder.

Simulates :func:`posekit.sim.rover_lidar.simulate_rover_run` (a 32-beam spinning LiDAR at 10 Hz
over rough terrain, skewed sweeps with per-point times, gyro-corrected wheel odometry with slip,
exact truth) and writes it with :func:`posekit.sim.rover_export.write_rover_scan_folder`:
``NNNNNN.ply`` + ``times.txt`` (what ``posekit lidar-odometry`` reads), ``odometry.tum`` (its
odometry prior), ``truth.tum`` (for ``--truth``) and ``README.md``.  No results folder: the scan
folder is the product.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from posekit.apps.run_folder import ProgressFactory, no_progress
from posekit.errors import ConfigError
from posekit.sim.rover_export import write_rover_scan_folder
from posekit.sim.rover_lidar import RoverLidarConfig, simulate_rover_run

__all__ = ["RoverRunSettings", "SimulateRoverSummary", "run_simulate_rover"]


@dataclass(frozen=True)
class RoverRunSettings:
    """Settings of ``posekit simulate-rover``.

    Attributes
    ----------
    seed
        Terrain, sensor noise and odometry noise come from this seed.
    scans
        Sweeps to simulate (10 per second at 2 m/s: 0.2 m each).
    """

    seed: int = 0
    scans: int = 300

    def __post_init__(self) -> None:
        if self.scans < 2:
            raise ConfigError(f"scans must be >= 2, got {self.scans}")


@dataclass(frozen=True, kw_only=True)
class SimulateRoverSummary:
    """What was written: the folder, its ``scans``, mean ``points_per_scan``, the ``path_length``
    (m) and the seconds the simulation took (``sim_seconds``)."""

    results: Path
    scans: int
    points_per_scan: float
    path_length: float
    sim_seconds: float


def run_simulate_rover(settings: RoverRunSettings | None = None, *, output: str | os.PathLike[str],
                       bars: ProgressFactory = no_progress) -> SimulateRoverSummary:
    """Simulate the run of ``settings`` and write the scan folder ``output`` (module notes).

    Raises
    ------
    DataError
        ``output`` already holds ``.ply`` scans.
    """
    settings = settings or RoverRunSettings()
    config = replace(RoverLidarConfig(), scans=settings.scans)
    t0 = time.perf_counter()
    with bars("simulating", unit="scans") as bar:
        run = simulate_rover_run(config, seed=settings.seed, progress=bar)
    seconds = time.perf_counter() - t0
    folder = write_rover_scan_folder(run, Path(output), config,
                                     note=f"Seed {settings.seed}, {settings.scans} sweeps, default RoverLidarConfig.")
    steps = run.T_world_sensor[1:, :3, 3] - run.T_world_sensor[:-1, :3, 3]
    return SimulateRoverSummary(results=folder, scans=len(run.scans),
                                points_per_scan=float(sum(len(s) for s in run.scans) / len(run.scans)),
                                path_length=float(sum((steps ** 2).sum(axis=1) ** 0.5)), sim_seconds=seconds)
