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
from collections import deque

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_between
from posekit.odometry.config import OdometryConfig
from posekit.odometry.result import StepDiagnostics
from posekit.odometry.step import ConstantVelocity, match_with_fallbacks, register
from posekit.registration import Target, build_target

__all__ = ["LocalMap", "LocalMapOdometry"]


class LocalMap:
    """A circular buffer of scans (world-frame points) with a lazily rebuilt search target."""

    def __init__(self, config: OdometryConfig) -> None:
        self.config = config
        self._scans: deque[np.ndarray] = deque(maxlen=config.local_map.buffer_scans)
        self._target: Target | None = None
        self.last_inserted_pose: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self._scans)

    @property
    def n_points(self) -> int:
        return len(self._target) if self._target is not None else sum(len(s) for s in self._scans)

    def clear(self) -> None:
        self._scans.clear()
        self._target = None
        self.last_inserted_pose = None

    def insert(self, points_sensor: np.ndarray, pose: np.ndarray) -> None:
        """Append a scan's ``(M, 2)`` sensor-frame points seen from world ``pose`` ``(3,)``."""
        self._scans.append(transform_points_2d(se2_from_xytheta(pose), points_sensor))
        self._target = None
        self.last_inserted_pose = np.array(pose, dtype=np.float64)

    def target(self) -> Target:
        if self._target is None:
            cfg = self.config
            self._target = build_target(np.concatenate(list(self._scans)), dim=2, config=cfg.icp,
                                        voxel_size=cfg.local_map.voxel_size)
        return self._target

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
