"""Settings of the 3D LiDAR mapping back-end (``posekit lidar-map``): keyframes, loops, graph.

Every tuning constant of :mod:`posekit.slam.lidar3d_keyframes`, :mod:`posekit.slam.lidar3d_loops`
and :mod:`posekit.slam.lidar3d_mapping` is a field of :class:`Lidar3dMappingConfig`, so it reaches
``config.yml``, ``--set mapping.KEY=VALUE`` and a sweep.  One default for every dataset (the
simulated rover laps and the real MulRan keyframes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from posekit.errors import ConfigError

__all__ = ["Lidar3dMappingConfig"]


@dataclass(frozen=True)
class Lidar3dMappingConfig:
    """Every setting of the keyframe pose graph with loop closures.

    Attributes
    ----------
    warmup_scans
        The run's first scans never become keyframes nor enter a submap: the odometry cannot
        deskew its first two sweeps (no velocity yet) and registers the next ones against a map of
        those (simulated rover: up to 4° of yaw error between scans 2 and 3, which a loop to the
        first keyframe would carry into the graph).
    keyframe_translation, keyframe_rotation
        A registered scan becomes a keyframe when it is farther than this (m) or turned more than
        this (rad) from the last keyframe (odometry poses).
    submap_scans, submap_distance
        A keyframe's submap holds the registered scans at most ``submap_scans`` positions before or
        after it and at most ``submap_distance`` (m of path) from it, in the keyframe's frame
        (odometry relative poses, exact enough over a few metres).
    submap_voxel
        Voxel side of the submaps (m).
    submap_range
        Only points within this distance of their sensor enter a submap (m): far returns are
        sparse and register poorly.
    odom_sigma_translation, odom_sigma_rotation
        Odometry edge model, per metre travelled between the keyframes: standard deviation of
        each translation component (m per m) and of each rotation component (rad per m).
    odom_min_sigma_translation, odom_min_sigma_rotation
        Floors of those standard deviations (m, rad), for keyframes taken after a turn in place.
    loop_min_separation
        Two keyframes are a loop candidate only when the path between them is longer than this (m).
    loop_drift_rate
        Drift model of the candidate gate: the relative position uncertainty of two keyframes grows
        as ``loop_drift_rate`` × the path length between them (m per m, one sigma per axis).
    loop_gate_sigmas
        Candidates lie within ``loop_base_radius + loop_gate_sigmas × σ(path)`` of each other in the
        current graph estimate (a Mahalanobis gate on the isotropic drift covariance) ...
    loop_base_radius, loop_max_radius
        ... (m), never farther than ``loop_max_radius`` (the submaps must overlap).
    loop_max_candidates
        At most this many candidates (the nearest) per new keyframe.
    verify_max_distance, verify_inlier_distance
        Correspondence reach of the coarse registration (m), and the inlier distance of the final
        fine one (m; the fine reach is 3× this).
    verify_min_fitness, verify_max_rmse
        A verified loop needs this inlier share of the source submap and at most this point-to-plane
        RMS over the inliers (m).
    verify_yaw_step
        When the registration from the graph's guess fails, coarse search over yaw offsets every
        this many radians around the guess (0: no search).
    loop_sigma_translation, loop_sigma_rotation
        Information of a verified loop edge: standard deviation of each translation (m) and rotation
        (rad) component.
    robust
        Back-end for the loop edges: ``max_mixture`` (default, with a null hypothesis; Olson &
        Agarwal 2012) or ``none`` (every verified loop trusted: for comparison).
    mm_null_weight
        Weight of the max-mixture null hypothesis.
    loop_support_window
        Two loops support each other (and enter the back-end's least-squares start together) when
        their ends are at most this many keyframes apart and their cycle through the odometry
        closes within its 99.9 % chi-square gate.
    """

    warmup_scans: int = 5
    keyframe_translation: float = 2.0
    keyframe_rotation: float = math.radians(15.0)
    submap_scans: int = 5
    submap_distance: float = 5.0
    submap_voxel: float = 0.3
    submap_range: float = 40.0
    odom_sigma_translation: float = 0.01
    odom_sigma_rotation: float = math.radians(0.05)
    odom_min_sigma_translation: float = 0.02
    odom_min_sigma_rotation: float = math.radians(0.1)
    loop_min_separation: float = 30.0
    loop_drift_rate: float = 0.02
    loop_gate_sigmas: float = 3.0
    loop_base_radius: float = 2.0
    loop_max_radius: float = 15.0
    loop_max_candidates: int = 2
    verify_max_distance: float = 2.0
    verify_inlier_distance: float = 0.3
    verify_min_fitness: float = 0.5
    verify_max_rmse: float = 0.12
    verify_yaw_step: float = math.radians(30.0)
    loop_sigma_translation: float = 0.05
    loop_sigma_rotation: float = math.radians(0.3)
    robust: str = "max_mixture"
    mm_null_weight: float = 1e-3
    loop_support_window: int = 5

    def __post_init__(self) -> None:
        positive = ("keyframe_translation", "keyframe_rotation", "submap_voxel", "submap_range",
                    "odom_sigma_translation", "odom_sigma_rotation", "odom_min_sigma_translation",
                    "odom_min_sigma_rotation", "loop_drift_rate", "loop_max_radius", "verify_max_distance",
                    "verify_inlier_distance", "verify_max_rmse", "loop_sigma_translation", "loop_sigma_rotation")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"mapping.{name} must be a finite number > 0, got {value!r}")
        for name in ("submap_distance", "loop_min_separation", "loop_gate_sigmas", "loop_base_radius",
                     "verify_yaw_step"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"mapping.{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if self.warmup_scans < 0 or self.submap_scans < 0 or self.loop_max_candidates < 1 or self.loop_support_window < 1:
            raise ConfigError("mapping.warmup_scans and mapping.submap_scans must be >= 0, mapping.loop_max_candidates and "
                              "mapping.loop_support_window >= 1")
        if not 0 <= self.verify_min_fitness <= 1 or not 0 < self.mm_null_weight < 1:
            raise ConfigError("mapping.verify_min_fitness must be in [0, 1] and mapping.mm_null_weight in (0, 1)")
        if self.verify_yaw_step > math.pi:
            raise ConfigError(f"mapping.verify_yaw_step is in radians and must be <= pi (0 = no yaw search), "
                              f"got {self.verify_yaw_step!r}")
        if self.robust not in ("max_mixture", "none"):
            raise ConfigError(f"mapping.robust must be max_mixture or none, got {self.robust!r}")
