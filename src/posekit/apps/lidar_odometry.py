"""The ``posekit lidar-odometry`` job: 3D LiDAR local-map odometry, the 3D map and the height map.

Reads a folder of scans or a ROS bag (:mod:`posekit.apps.lidar_inputs`), runs
:class:`posekit.odometry.lidar3d_local_map.Lidar3dOdometry` on every scan, accumulates the map
(voxel cloud) and the rover design's height map (Algorithm 2) from the scans at their estimated
poses, and writes the run folder (:mod:`posekit.apps.lidar_report`): ``trajectory.tum``,
``trajectory.kitti`` (+ ``.times.txt``), ``diagnostics.csv``, ``map.ply``, ``map.pcd``,
``height_map.yaml`` (+ ``.pgm``, ``_confidence.pgm``, ``_classes.pgm``), ``height_map.png``,
``trajectory.png``, ``report.md``, ``config.yml``, ``metrics.json``, ``status.json``.

Bad input: non-finite points are dropped (counted); a scan with fewer than
``odometry.min_points`` valid points (an empty scan) is skipped (counted, pose from the motion
model, not mapped); a bag message whose stamp is not after the previous one is skipped
(counted as ``out_of_order``); a ``times.txt`` that does not increase is a format error.
Failed registrations keep the motion model's pose, are counted, and stay out of the maps.

Odometry prior (``use_prior``, on by default): with wheel odometry / gyro beside the scans
(``odometry.tum`` in a scan folder, or ``odometry=`` / ``--odometry FILE``, see
:func:`posekit.apps.lidar_inputs.open_odometry_prior`), each scan is registered from the
odometry's increment since the previous scan and deskewed with its twist over the sweep
(:mod:`posekit.odometry.lidar3d_prior`); scans outside the odometry's span use the motion model.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posekit.apps.lidar_inputs import LidarInput, open_lidar_input, open_odometry_prior
from posekit.apps.lidar_report import LidarRun, write_lidar_results
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.mapping.height_map import HeightMap, HeightMapConfig
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.odometry.lidar3d_local_map import Lidar3dOdometry, Lidar3dStep
from posekit.odometry.lidar3d_map import VoxelMapBuilder
from posekit.odometry.lidar3d_prior import prior_step
from posekit.registration.preprocess import voxel_downsample
from posekit.types.trajectory import Trajectory

__all__ = ["LidarOdometrySettings", "LidarOdometrySummary", "run_lidar_frames", "run_lidar_odometry"]


@dataclass(frozen=True)
class LidarOdometrySettings:
    """Settings of ``posekit lidar-odometry``.

    Attributes
    ----------
    odometry
        The odometry (:class:`~posekit.odometry.lidar3d_config.Lidar3dOdometryConfig`).
    height_map
        Algorithm 2's settings (0.2 m cells by default).
    map_voxel
        Voxel of ``map.ply`` / ``map.pcd`` (m).
    height_map_range
        Only points within this distance of the sensor (m) enter the height map (far returns are
        sparse and grazing).
    period
        Time between scans (s) for a scan folder without ``times.txt``.
    crispness_radius, crispness_neighbors
        Neighbourhood radius (m) and most neighbours of the map crispness.
    truth_max_gap
        A TUM reference is interpolated at a scan's time only between reference poses at most
        this far apart (s); a KITTI reference pairs row ``k`` with scan ``k``.
    use_prior
        Use the odometry prior when the input has one (module notes); ``False``: the motion model.
    sweep
        Duration of one sweep (s): the prior's twist for deskewing is its mean motion over the
        sweep centred on the scan's time.
    """

    odometry: Lidar3dOdometryConfig = field(default_factory=Lidar3dOdometryConfig)
    height_map: HeightMapConfig = field(default_factory=lambda: HeightMapConfig(resolution=0.2))
    map_voxel: float = 0.2
    height_map_range: float = 30.0
    period: float = 0.1
    crispness_radius: float = 0.5
    crispness_neighbors: int = 32
    truth_max_gap: float = 0.25
    use_prior: bool = True
    sweep: float = 0.1


@dataclass(frozen=True, kw_only=True)
class LidarOdometrySummary:
    """What a run did; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    scans, seconds, cpu_per_scan
        Scans read, wall time of the odometry (s) and its CPU time per scan (s).
    status_counts, failure_reasons
        Scans per status (``first``, ``ok``, ``retried``, ``failed``, ``skipped``, ``out_of_order``)
        and why registrations failed or scans were skipped.
    """

    results: Path
    scans: int
    seconds: float
    cpu_per_scan: float
    status_counts: dict[str, int]
    failure_reasons: dict[str, int]
    metrics: dict


def run_lidar_frames(source: LidarInput, settings: LidarOdometrySettings, *, first: int = 0,
                     limit: int | None = None, keep_scans: bool = False, progress=None,
                     prior: Trajectory | None = None) -> LidarRun:
    """Run the odometry and the maps over the frames of ``source`` (scans ``first`` … ``first+limit``),
    from the odometry ``prior`` (SE(3) sensor trajectory) where it covers a scan."""
    odo = Lidar3dOdometry(settings.odometry)
    mapper = VoxelMapBuilder(settings.map_voxel)
    height = HeightMap(settings.height_map)
    steps: list[Lidar3dStep] = []
    kept: list[np.ndarray] = []
    out_of_order = prior_scans = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    total = source.count if limit is None else min(limit, max(source.count - first, 0))
    for frame in source.frames(first):
        if limit is not None and frame.index >= first + limit:
            break
        if odo.times and not frame.time > odo.times[-1]:
            out_of_order += 1
            continue
        increment = twist = None
        if prior is not None:
            increment, twist = prior_step(prior, odo.times[-1] if odo.times else None, frame.time, settings.sweep)
            prior_scans += increment is not None
        step = odo.step(frame.index, frame.time, frame.points, frame.point_times, increment=increment, twist=twist)
        steps.append(step)
        if step.status in ("first", "ok", "retried"):
            mapper.add(step.points, step.T_world_sensor)
            near = step.points[np.linalg.norm(step.points, axis=1) <= settings.height_map_range]
            height.add_scan(near, step.T_world_sensor)
        if keep_scans:
            kept.append(voxel_downsample(step.points, settings.map_voxel))
        if progress is not None:
            progress.update(len(steps) + out_of_order, total)
    return LidarRun(steps=steps, out_of_order=out_of_order, map_points=mapper.cloud(), height_map=height,
                    wall_seconds=time.perf_counter() - wall0, cpu_seconds=time.process_time() - cpu0,
                    scans_kept=kept if keep_scans else None, map_rebuilds=odo.map.rebuilds,
                    prior_scans=prior_scans)


def run_lidar_odometry(settings: LidarOdometrySettings | None = None, *, input: str | os.PathLike[str],
                       fmt: str | None = None, topic: str | None = None, truth: str | os.PathLike[str] | None = None,
                       first: int = 0, limit: int | None = None, output: str | os.PathLike[str] = Path("results"),
                       bars: ProgressFactory = no_progress, plot: bool = True,
                       odometry: str | os.PathLike[str] | None = None) -> LidarOdometrySummary:
    """3D LiDAR odometry over ``input``; writes ``output/lidar-odometry/<time>/`` (module notes).

    Parameters
    ----------
    settings
        :class:`LidarOdometrySettings` (defaults: one setting for every dataset).
    input, fmt, topic
        A scan folder or a ROS bag, ``scan_folder`` / ``rosbag`` to skip detection, the bag's
        PointCloud2 topic (``None``: the only one).
    truth
        A reference trajectory (TUM, or KITTI with one pose per scan of the input) to score
        against: ATE, KITTI drift, and the map crispness with the reference poses.
    first, limit
        Skip the first ``first`` scans; process at most ``limit``.
    output, bars, plot
        The results root, the progress factory, whether to draw the figures.
    odometry
        The odometry prior (a TUM file or a bag with a ``nav_msgs/Odometry`` topic); ``None``:
        ``odometry.tum`` in a scan folder when present.  Ignored when ``settings.use_prior`` is off.
    """
    settings = settings or LidarOdometrySettings()
    source = open_lidar_input(Path(input), fmt=fmt, topic=topic, period=settings.period)
    prior = open_odometry_prior(source, odometry) if settings.use_prior else None
    with recorded_run(output, "lidar-odometry", settings) as results:
        with bars("lidar odometry", unit="scans") as bar:
            run = run_lidar_frames(source, settings, first=first, limit=limit, keep_scans=truth is not None,
                                   progress=bar, prior=None if prior is None else prior[0])
        metrics = write_lidar_results(results, run, source, settings, truth=truth, plot=plot)
        metrics["prior"] = None if prior is None else str(prior[1])
        finish_run(results, metrics)
    return LidarOdometrySummary(results=results.path, scans=len(run.steps) + run.out_of_order,
                                seconds=run.wall_seconds, cpu_per_scan=metrics["cpu_per_scan_s"],
                                status_counts=metrics["status_counts"], failure_reasons=metrics["failure_reasons"],
                                metrics=metrics)
