"""Settings of laser odometry (scan-to-scan and scan-to-local-map), with defaults in code."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from posekit.errors import ConfigError
from posekit.odometry.motion_model import MotionNoise
from posekit.registration.config import (
    ConvergenceConfig,
    CovarianceConfig,
    IcpConfig,
    RejectionConfig,
    SearchConfig,
)

__all__ = ["FailureConfig", "LocalMapConfig", "OdometryConfig"]


@dataclass(frozen=True)
class LocalMapConfig:
    """The rover's local map (``designs/003`` Algorithm 1).

    Attributes
    ----------
    buffer_scans
        Capacity of the circular buffer (scans); the oldest scan drops out when it is full.
    insert_translation, insert_rotation
        A scan joins the map only when the pose moved more than this (m) or turned more than
        this (rad) since the last inserted scan.
    voxel_size
        Voxel-grid cell (m) applied to the map each time it is rebuilt (0: off).
    """

    buffer_scans: int = 15
    insert_translation: float = 0.3
    insert_rotation: float = 0.15
    voxel_size: float = 0.05

    def __post_init__(self) -> None:
        if self.buffer_scans < 1:
            raise ConfigError(f"local_map.buffer_scans must be >= 1, got {self.buffer_scans}")


@dataclass(frozen=True)
class FailureConfig:
    """When a registration counts as failed (then odometry is used for that scan).

    Attributes
    ----------
    max_correction_translation, max_correction_rotation
        Largest accepted difference (m, rad) between the ICP pose and the odometry
        prediction; beyond it the match is taken as a false minimum.
    min_fitness
        Smallest accepted inlier fraction.
    reset_after
        After this many consecutive failures the local map is cleared and restarted from the
        current scan at the odometry pose (0: never).
    retry_guesses
        When the match from the odometry guess is rejected, try the constant-velocity guess
        too (see :func:`posekit.odometry.step.match_with_fallbacks`).
    distinct_guess_translation, distinct_guess_rotation
        The constant-velocity guess is tried only when it differs from the odometry guess by more
        than this (m, rad).
    cycle_translation, cycle_rotation
        A registration that hit the iteration limit while alternating between poses closer
        than this (m, rad) counts as converged (see :func:`posekit.odometry.step.register`);
        0 turns the check off.
    cycle_iterations
        ICP iterations run from the result that hit the limit to see whether it cycles.
    compare_translation, compare_rotation
        When the constant-velocity guess lies farther than this (m, rad) from the odometry
        guess, both are registered and the accepted match with the higher fitness is kept,
        even when the odometry guess's match passed (wheels that report the wrong motion lead
        ICP into a false minimum inside the gate); ``inf`` turns it off.
    large_correction_translation, large_correction_rotation, large_correction_min_fitness
        A match farther than this (m, rad) from its guess must have at least this inlier
        fraction: a large correction with few inliers is a false minimum.  (The ROS bag of
        intel, scan 11552: 0.48 m from the guess with 39 % inliers, inside the 0.5 m gate; on a
        CPU with AVX-512 it was accepted and bent the last 400 s of the log by 7 m.)
    """

    max_correction_translation: float = 0.5
    max_correction_rotation: float = 0.35
    min_fitness: float = 0.3
    reset_after: int = 10
    retry_guesses: bool = True
    distinct_guess_translation: float = 0.01
    distinct_guess_rotation: float = 0.01
    cycle_translation: float = 0.002
    cycle_rotation: float = 0.002
    cycle_iterations: int = 2
    compare_translation: float = 0.1
    compare_rotation: float = 0.1
    large_correction_translation: float = 0.2
    large_correction_rotation: float = 0.17
    large_correction_min_fitness: float = 0.5


def _default_icp() -> IcpConfig:
    return IcpConfig(
        metric="point_to_line",
        search=SearchConfig(backend="auto", max_distance=0.8),
        rejection=RejectionConfig(kind="median", median_factor=3.0, min_distance=0.05),
        convergence=ConvergenceConfig(max_iterations=20, translation_tol=1e-4, rotation_tol=1e-4, min_fitness=0.3,
                                      max_oscillation=0.005),
        covariance=CovarianceConfig(enabled=False),
    )


@dataclass(frozen=True)
class OdometryConfig:
    """Every setting of :func:`posekit.odometry.run_odometry`.

    Attributes
    ----------
    mode
        ``scan_to_map`` (Algorithm 1: match against the local map) or ``scan_to_scan``
        (match each scan against the previous one).
    fusion
        ``none``: take the ICP pose; ``ci``: fuse the ICP motion with the odometry motion by
        Covariance Intersection (``ci_method`` chooses ω).
    ci_method
        ``det``, ``trace`` or ``fast`` (see :mod:`posekit.fusion.intersection`).
    min_valid_points
        A scan with fewer valid points is not matched (flagged; odometry used).
    icp
        Registration settings: point-to-line, the default 2D search backend, 0.8 m reach,
        median rejection, stop at 0.1 mm / 1e-4 rad (CSM's tolerances) or on a 2-cycle of the
        correspondences moving less than 5 mm / 0.005 rad, at most 20 iterations.
        The Censi covariance is computed only when ``fusion="ci"`` needs it.
    local_map, failure, motion_noise
        See :class:`LocalMapConfig`, :class:`FailureConfig`,
        :class:`~posekit.odometry.motion_model.MotionNoise`.
    """

    mode: Literal["scan_to_map", "scan_to_scan"] = "scan_to_map"
    fusion: Literal["none", "ci"] = "none"
    ci_method: Literal["det", "trace", "fast"] = "det"
    min_valid_points: int = 20
    icp: IcpConfig = field(default_factory=_default_icp)
    local_map: LocalMapConfig = field(default_factory=LocalMapConfig)
    failure: FailureConfig = field(default_factory=FailureConfig)
    motion_noise: MotionNoise = field(default_factory=MotionNoise)

    def __post_init__(self) -> None:
        if self.fusion == "ci" and not self.icp.covariance.enabled:
            object.__setattr__(self, "icp", replace(self.icp, covariance=replace(self.icp.covariance, enabled=True)))
