"""**[SIMULATED]** a rover run written as the inputs a user has: a scan folder with odometry and truth.

:func:`write_rover_scan_folder` writes a :class:`~posekit.sim.rover_lidar.RoverRun` as a folder
that ``posekit lidar-odometry`` reads (:mod:`posekit.io.scan_folder`):

- ``000000.ply`` …: one binary PLY per sweep, the sensor-frame points at their ray times (m)
  with a ``time`` field (float32 s from the start of the sweep);
- ``times.txt``: the start of each sweep (s; the readers move a frame's time to the middle of
  its sweep, which is the simulator's stamp);
- ``odometry.tum``: the gyro-corrected wheel odometry with slip of the sensor at its own rate
  (the command's odometry prior);
- ``truth.tum``: the exact sensor poses every ``1 / truth_rate`` s over the run (for ``--truth``,
  which interpolates them at the scans' times);
- ``README.md``: what the folder is and the seed and settings it came from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from posekit.errors import DataError
from posekit.io.ply_write import write_ply
from posekit.io.tum import write_tum
from posekit.sim.rover_lidar import RoverLidarConfig, RoverRun, rover_pose
from posekit.types.cloud import PointCloud
from posekit.types.trajectory import Trajectory
from posekit.util.atomic import atomic_write_text

__all__ = ["write_rover_scan_folder"]


def write_rover_scan_folder(run: RoverRun, folder: str | Path, config: RoverLidarConfig, *, note: str = "",
                            truth_rate: float = 100.0) -> Path:
    """Write ``run`` into ``folder`` (created; module notes) and return its path.

    Parameters
    ----------
    run
        The simulated run.
    folder
        Target folder; it must not hold scans already.
    config
        The settings the run was simulated with (its sweep time and path give the point times and
        the truth).
    note
        A line for the README (e.g. the seed and settings).

    Raises
    ------
    DataError
        ``folder`` already holds ``.ply`` files.
    """
    period = config.lidar.period
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    if any(out.glob("*.ply")):
        raise DataError(f"{out}: already holds .ply scans; write a simulated run into an empty folder")
    for k, (pts, rel) in enumerate(zip(run.scans, run.point_times)):
        cloud = PointCloud(xyz=pts, fields={"time": (rel + period / 2.0).astype(np.float32)})
        write_ply(cloud, out / f"{k:06d}.ply")
    starts = np.asarray(run.times) - period / 2.0
    atomic_write_text(out / "times.txt", "".join(f"{t:.9f}\n" for t in starts))
    t_truth = np.arange(int(np.ceil((run.times[-1] + period) * truth_rate)) + 1) / truth_rate
    write_tum(Trajectory(t_truth, rover_pose(t_truth, run.terrain, config)), out / "truth.tum",
              header="exact sensor poses of the simulated run (world frame)")
    if run.odometry is not None:
        write_tum(Trajectory(run.odometry.times, run.odometry.T_odom_sensor), out / "odometry.tum",
                  header="simulated gyro-corrected wheel odometry with slip of the sensor")
    atomic_write_text(out / "README.md", (
        "# [SIMULATED] rover run (posekit.sim.rover_lidar)\n\n"
        f"{len(run.scans)} sweeps of a 32-beam spinning LiDAR over rough terrain. {note}\n\n"
        "- `NNNNNN.ply`: sensor-frame points with a per-point `time` (s from the sweep start)\n"
        "- `times.txt`: sweep starts (s)\n- `odometry.tum`: wheel odometry with slip + gyro (the prior)\n"
        f"- `truth.tum`: exact sensor poses at {truth_rate:g} Hz\n"))
    return out
