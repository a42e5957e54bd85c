"""The ``posekit lidar-map`` job: 3D LiDAR odometry, keyframe pose graph with max-mixture loop
closures, and the map and height map rebuilt from the optimised poses.

The odometry and the input layer are ``posekit lidar-odometry``'s
(:func:`posekit.apps.lidar_odometry.run_lidar_frames`, :mod:`posekit.apps.lidar_inputs`: the same
bad-input handling, counts and errors).  Then keyframes and their submaps
(:mod:`posekit.slam.lidar3d_keyframes`), loop candidates gated by an accumulated-drift model and
verified by 3D registration (:mod:`posekit.slam.lidar3d_loops`), the incremental max-mixture SE(3)
graph (:mod:`posekit.slam.lidar3d_mapping`), every scan's pose corrected by the optimised
keyframes, and the map and height map rebuilt from those poses.  The run folder
(:mod:`posekit.apps.lidar_map_report`) holds what ``lidar-odometry`` writes (from the corrected
poses) plus ``graph.g2o``, ``keyframes.tum``, ``trajectory_odometry.tum`` (the odometry's poses), ``loops.csv``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from posekit.apps.lidar_inputs import LidarInput, open_lidar_input, open_odometry_prior
from posekit.apps.lidar_map_report import LidarMapRun, write_lidar_map_results
from posekit.apps.lidar_odometry import LidarOdometrySettings, run_lidar_frames
from posekit.apps.lidar_report import LidarRun
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.io.scan_folder import LidarFrame
from posekit.mapping.height_map import HeightMap
from posekit.odometry.lidar3d_map import VoxelMapBuilder
from posekit.slam.lidar3d_config import Lidar3dMappingConfig
from posekit.slam.lidar3d_keyframes import build_keyframes
from posekit.slam.lidar3d_mapping import LoopEdge, correct_trajectory, map_keyframes
from posekit.types.trajectory import Trajectory

__all__ = ["LidarMapSettings", "LidarMapSummary", "memory_input", "run_lidar_map", "run_lidar_map_frames"]

_MAPPED = ("first", "ok", "retried")


@dataclass(frozen=True)
class LidarMapSettings(LidarOdometrySettings):
    """Settings of ``posekit lidar-map``: those of ``lidar-odometry`` and ``mapping``.

    Attributes
    ----------
    mapping
        Keyframes, loop candidates and their verification, the graph's edge models and back-end
        (:class:`~posekit.slam.lidar3d_config.Lidar3dMappingConfig`).
    """

    mapping: Lidar3dMappingConfig = field(default_factory=Lidar3dMappingConfig)


@dataclass(frozen=True, kw_only=True)
class LidarMapSummary:
    """What a run did; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    scans, keyframes
        Scans read and keyframes made.
    loops_proposed, loops_verified, loops_accepted
        Loop candidates, those the registration verified, those the back-end accepted.
    cpu_per_scan
        CPU time of the whole run per scan (s).
    """

    results: Path
    scans: int
    keyframes: int
    loops_proposed: int
    loops_verified: int
    loops_accepted: int
    cpu_per_scan: float
    metrics: dict


def memory_input(times: np.ndarray, scans: list[np.ndarray], point_times: list[np.ndarray] | None = None, *,
                 name: str = "<memory>") -> LidarInput:
    """Scans held in memory (a simulated run) as a :class:`~posekit.apps.lidar_inputs.LidarInput`:
    ``(S,)`` times (s), per scan ``(N_k, 3)`` sensor-frame points (m) and ``(N_k,)`` point times
    relative to the scan's time (s) or ``None``."""
    times = np.asarray(times, dtype=np.float64)

    def frames(start: int) -> Iterator[LidarFrame]:
        for k in range(start, len(scans)):
            yield LidarFrame(index=k, time=float(times[k]), points=scans[k],
                             point_times=None if point_times is None else point_times[k], source=f"{name}#{k}")

    return LidarInput(kind="scan_folder", path=Path(name), count=len(scans), topic=None, frames=frames)


def _rebuild_maps(odometry: LidarRun, poses: np.ndarray, settings: LidarMapSettings) -> tuple[list, np.ndarray,
                                                                                             HeightMap]:
    """The steps with the corrected poses, the map cloud and the height map from them."""
    mapper = VoxelMapBuilder(settings.map_voxel)
    height = HeightMap(settings.height_map)
    steps = []
    for step, T in zip(odometry.steps, poses):
        steps.append(replace(step, T_world_sensor=T))
        if step.status in _MAPPED:
            mapper.add(step.points, T)
            height.add_scan(step.points[np.linalg.norm(step.points, axis=1) <= settings.height_map_range], T)
    return steps, mapper.cloud(), height


def run_lidar_map_frames(source: LidarInput, settings: LidarMapSettings, *, first: int = 0, limit: int | None = None,
                         extra_loops: list[LoopEdge] | None = None, bars: ProgressFactory = no_progress,
                         prior: Trajectory | None = None) -> LidarMapRun:
    """Odometry, loop closures and the rebuilt maps over ``source`` (scans ``first`` … ``first+limit``),
    the odometry from ``prior`` (wheel odometry / gyro, as ``lidar-odometry``) where it covers a scan.

    ``extra_loops`` (keyframe-number pairs with a measured ``T_i_j``) are added to the final solve
    unverified: the false-loop test of the back-end.
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    with bars("lidar odometry", unit="scans") as bar:
        odometry = run_lidar_frames(source, settings, first=first, limit=limit, keep_scans=True, progress=bar,
                                    prior=prior)
    steps = odometry.steps
    odom_poses = np.stack([s.T_world_sensor for s in steps]) if steps else np.zeros((0, 4, 4))
    odometry.trajectory()  # a DataError when nothing was processed
    usable = np.array([s.status in _MAPPED for s in steps])
    warmup = settings.mapping.warmup_scans
    if usable[warmup:].any():  # the odometry's first, least accurate scans stay out of the graph
        usable[:warmup] = False
    keyframes = build_keyframes([s.points for s in steps], np.array([s.time for s in steps]), odom_poses, usable,
                                settings.mapping)
    with bars("loop closure", unit="keyframes") as bar:
        graph = map_keyframes(keyframes, settings.mapping, extra_loops=extra_loops, progress=bar)
    corrected = correct_trajectory(odom_poses, keyframes, graph.T_world_keyframe)
    new_steps, cloud, height = _rebuild_maps(odometry, corrected, settings)
    mapped = LidarRun(steps=new_steps, out_of_order=odometry.out_of_order, map_points=cloud, height_map=height,
                      wall_seconds=time.perf_counter() - wall0, cpu_seconds=time.process_time() - cpu0,
                      scans_kept=odometry.scans_kept, map_rebuilds=odometry.map_rebuilds,
                      prior_scans=odometry.prior_scans)
    return LidarMapRun(odometry=odometry, mapped=mapped, graph=graph)


def run_lidar_map(settings: LidarMapSettings | None = None, *, input: str | os.PathLike[str], fmt: str | None = None,
                  topic: str | None = None, truth: str | os.PathLike[str] | None = None, first: int = 0,
                  limit: int | None = None, output: str | os.PathLike[str] = Path("results"),
                  bars: ProgressFactory = no_progress, plot: bool = True,
                  odometry: str | os.PathLike[str] | None = None) -> LidarMapSummary:
    """3D LiDAR mapping with loop closures over ``input``; writes ``output/lidar-map/<time>/``.

    Parameters
    ----------
    settings
        :class:`LidarMapSettings` (defaults: one setting for every dataset).
    input, fmt, topic
        A scan folder or a ROS bag, ``scan_folder`` / ``rosbag`` to skip detection, the bag's
        PointCloud2 topic (``None``: the only one).
    truth
        A reference trajectory (TUM, or KITTI with one pose per scan of the input): ATE, KITTI
        drift and final position error of the mapped and of the odometry trajectory.
    first, limit
        Skip the first ``first`` scans; process at most ``limit``.
    output, bars, plot
        The results root, the progress factory, whether to draw ``trajectory.png``.
    odometry
        The odometry prior (as ``lidar-odometry``: a TUM file or a bag with ``nav_msgs/Odometry``;
        ``None``: ``odometry.tum`` in a scan folder when present; unused when ``use_prior`` is off).
    """
    settings = settings or LidarMapSettings()
    source = open_lidar_input(Path(input), fmt=fmt, topic=topic, period=settings.period)
    prior = open_odometry_prior(source, None if odometry is None else Path(odometry)) if settings.use_prior else None
    with recorded_run(output, "lidar-map", settings) as results:
        run = run_lidar_map_frames(source, settings, first=first, limit=limit, bars=bars,
                                   prior=None if prior is None else prior[0])
        metrics = write_lidar_map_results(results, run, source, settings, truth=truth, plot=plot)
        metrics["prior"] = None if prior is None else str(prior[1])
        finish_run(results, metrics)
    return LidarMapSummary(results=results.path, scans=metrics["scans"], keyframes=metrics["keyframes"],
                           loops_proposed=metrics["loops_proposed"], loops_verified=metrics["loops_verified"],
                           loops_accepted=metrics["loops_accepted"], cpu_per_scan=metrics["cpu_per_scan_s"],
                           metrics=metrics)
