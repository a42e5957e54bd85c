"""Scan-to-scan laser odometry: register every scan against the previous accepted one.

The previous scan is the target in its own sensor frame, so the registration returns the
relative motion directly (initial guess: the odometry increment).  When a registration fails
the odometry increment is used and the reference scan is replaced by the current one (matching
across a gap only gets harder).  Drift grows faster than with a local map, which is why
scan-to-map is the default; this mode is the baseline.
"""

from __future__ import annotations

import time

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta
from posekit.odometry.config import OdometryConfig
from posekit.odometry.result import StepDiagnostics
from posekit.odometry.step import ConstantVelocity, match_with_fallbacks, register
from posekit.registration import Target, build_target

__all__ = ["ScanToScanOdometry"]


class ScanToScanOdometry:
    """Streaming scan-to-scan odometry; call :meth:`step` once per scan."""

    def __init__(self, config: OdometryConfig | None = None) -> None:
        self.config = config or OdometryConfig(mode="scan_to_scan")
        self.pose: np.ndarray | None = None
        self._reference: Target | None = None
        self._reference_points = 0
        self.velocity = ConstantVelocity(self.config.failure.reset_after)

    def _set_reference(self, points: np.ndarray) -> bool:
        try:
            self._reference = build_target(points, dim=2, config=self.config.icp)
            self._reference_points = len(self._reference)
            return True
        except DataError:
            self._reference = None
            self._reference_points = 0
            return False

    def step(self, index: int, time_s: float, points: np.ndarray, increment: np.ndarray) -> StepDiagnostics:
        """Process one scan (arguments as :meth:`LocalMapOdometry.step`)."""
        cfg = self.config
        n_valid = len(points)
        if self.pose is None:
            self.pose = np.zeros(3)
            inserted = n_valid >= cfg.min_valid_points and self._set_reference(points)
            return StepDiagnostics.first_scan(index, time_s, self.pose, n_valid, cfg.min_valid_points,
                                              map_points=self._reference_points, map_scans=int(inserted),
                                              inserted=inserted)
        prev = self.pose
        t0 = time.perf_counter()
        T_prev = se2_from_xytheta(prev)

        def attempt(inc: np.ndarray):
            if n_valid < cfg.min_valid_points:
                return None, f"too few valid points: {n_valid} < {cfg.min_valid_points}", None
            if self._reference is None:
                return None, "no reference scan (the previous scan had too few points)", None
            try:
                res = register(points, self._reference, se2_from_xytheta(inc), cfg)
            except DataError as exc:
                return None, f"registration error: {exc}", None
            return res, None, T_prev @ res.T_target_source

        # the reference is the previous scan, so the guess is the last matched motion itself
        outcome, result = match_with_fallbacks(prev, increment, self.velocity.motion, attempt, None, cfg)
        seconds = time.perf_counter() - t0
        self.pose = outcome.pose
        self.velocity.update(prev, self.pose, outcome.accepted)
        inserted = False
        if n_valid >= cfg.min_valid_points:
            inserted = self._set_reference(points)
        return StepDiagnostics.of_step(index, time_s, outcome, self.pose, n_valid, result,
                                       map_points=self._reference_points,
                                       map_scans=int(self._reference is not None), inserted=inserted,
                                       icp_seconds=seconds)
