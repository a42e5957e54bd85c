"""Scan-to-local-map laser odometry: the rover's Algorithm 1 (``designs/003`` §3.2).

The local map is a circular buffer of the last ``buffer_scans`` inserted scans, in the world
(odometry) frame.  For every new scan ``S`` with odometry prediction ``P``:

1. ``Sp ← downSample(S)`` (the registration's preprocessing);
2. if the buffer is empty, append ``Sp`` at ``P`` and return;
3. ``Pnew ← icp(B, P, Sp)``: register ``Sp`` against the map from the prediction;
4. if the registration failed (see :mod:`posekit.odometry.step`) keep the odometry
   prediction for this scan and do not touch the map (a corrupt map would spoil the following
   scans); after ``failure.reset_after`` consecutive failures the map restarts from the
   current scan;
5. ``Prel ← P_last⁻¹ Pnew`` with ``P_last`` the pose of the last *inserted* scan (the design's
   text: "a certain minimum amount of translation and rotation between the current and the last
   scan in the map"); append ``Sp`` when ``‖t‖ > t_thresh`` or ``|α| > α_thresh``.

The map's search structure is rebuilt only when the buffer changes, so a robot standing still
costs one registration per scan and nothing else.
"""

from __future__ import annotations

import time

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_between
from posekit.odometry.config import OdometryConfig
from posekit.odometry.result import StepDiagnostics
from posekit.odometry.scan_buffer import ScanBuffer
from posekit.odometry.step import ConstantVelocity, match_with_fallbacks, register
from posekit.registration import Target, build_target

__all__ = ["LocalMap", "LocalMapOdometry"]


class LocalMap(ScanBuffer):
    """A circular buffer of scans (world-frame points) with a lazily rebuilt search target."""

    def __init__(self, config: OdometryConfig) -> None:
        super().__init__(config.local_map.buffer_scans)
        self.config = config

    def to_world(self, points_sensor: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """``(M, 2)`` sensor-frame points seen from world ``pose`` ``(3,)``, in the world frame."""
        return transform_points_2d(se2_from_xytheta(pose), points_sensor)

    def build_target(self, points_world: np.ndarray) -> Target:
        cfg = self.config
        return build_target(points_world, dim=2, config=cfg.icp, voxel_size=cfg.local_map.voxel_size)

    def needs_insertion(self, pose: np.ndarray) -> bool:
        if self.last_inserted_pose is None:
            return True
        rel = xytheta_between(self.last_inserted_pose, pose)
        lm = self.config.local_map
        return bool(np.hypot(rel[0], rel[1]) > lm.insert_translation or abs(rel[2]) > lm.insert_rotation)


class LocalMapOdometry:
    """Streaming scan-to-local-map odometry; call :meth:`step` once per scan."""

    def __init__(self, config: OdometryConfig | None = None) -> None:
        self.config = config or OdometryConfig()
        self.map = LocalMap(self.config)
        self.pose: np.ndarray | None = None
        self.failures_in_a_row = 0
        self.velocity = ConstantVelocity(self.config.failure.reset_after)

    def step(self, index: int, time_s: float, points: np.ndarray, increment: np.ndarray) -> StepDiagnostics:
        """Process one scan.

        Parameters
        ----------
        index, time_s
            Scan index and time (s), for the diagnostics.
        points
            ``(M, 2)`` valid scan end points in the laser frame (m).
        increment
            ``(3,)`` predicted motion since the previous scan (previous laser frame).
        """
        cfg = self.config
        n_valid = len(points)
        if self.pose is None:
            self.pose = np.zeros(3)
            inserted = False
            if n_valid >= cfg.min_valid_points:
                self.map.insert(points, self.pose)
                inserted = True
            self.velocity.update(None, self.pose, inserted)
            return StepDiagnostics.first_scan(index, time_s, self.pose, n_valid, cfg.min_valid_points,
                                              map_points=self.map.n_points, map_scans=len(self.map),
                                              inserted=inserted)
        prev = self.pose
        t0 = time.perf_counter()
        T_prev = se2_from_xytheta(prev)

        def attempt(inc: np.ndarray):
            if n_valid < cfg.min_valid_points:
                return None, f"too few valid points: {n_valid} < {cfg.min_valid_points}", None
            if len(self.map) == 0:
                return None, "local map is empty (restarting it)", None
            try:
                res = register(points, self.map.target(), T_prev @ se2_from_xytheta(inc), cfg)
            except DataError as exc:
                return None, f"registration error: {exc}", None
            return res, None, res.T_target_source

        outcome, result = match_with_fallbacks(prev, increment, self.velocity.increment(prev), attempt, T_prev, cfg)
        seconds = time.perf_counter() - t0
        self.pose = outcome.pose
        self.velocity.update(prev, self.pose, outcome.accepted)
        inserted = False
        if outcome.accepted:
            self.failures_in_a_row = 0
            if self.map.needs_insertion(self.pose):
                self.map.insert(points, self.pose)
                inserted = True
        else:
            self.failures_in_a_row += 1
            reset = cfg.failure.reset_after
            if n_valid >= cfg.min_valid_points and (len(self.map) == 0 or
                                                    (reset and self.failures_in_a_row >= reset)):
                self.map.clear()
                self.map.insert(points, self.pose)
                inserted = True
                self.failures_in_a_row = 0
        return StepDiagnostics.of_step(index, time_s, outcome, self.pose, n_valid, result,
                                       map_points=self.map.n_points, map_scans=len(self.map), inserted=inserted,
                                       icp_seconds=seconds)
