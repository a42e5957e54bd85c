"""Settings of the 3D LiDAR local-map odometry (the rover's Algorithm 1 on 3D scans).

Every tuning constant of :class:`~posekit.odometry.lidar3d_local_map.Lidar3dOdometry` is a field
here, so it reaches ``config.yml``, ``--set`` and a sweep.  The defaults are one setting for every
dataset (the simulated rover and the real Ouster keyframes alike); the voxel size follows
KISS-ICP's rule of thumb (``max_range / 100``, clamped) unless set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from posekit.errors import ConfigError

__all__ = ["Lidar3dOdometryConfig"]


@dataclass(frozen=True)
class Lidar3dOdometryConfig:
    """Every setting of the 3D local-map odometry.

    Attributes
    ----------
    min_range, max_range
        Points nearer than ``min_range`` (the vehicle itself) or farther than ``max_range`` from
        the sensor are dropped (m).
    voxel_size
        Map voxel side (m); the scan used for registration is downsampled at
        ``source_voxel_factor × voxel_size``.  0: ``clamp(max_range / 100, 0.1, 1.0)``.
    source_voxel_factor
        Source voxel = this × ``voxel_size`` (KISS-ICP registers at 1.5× its map voxel).
    buffer_scans
        Scans in the circular buffer that forms the local map.
    insert_translation, insert_rotation
        A scan joins the buffer when it is farther than this (m) or turned more than this (rad)
        from the last inserted scan.
    metric
        ``point_to_plane`` (default: PCA normals of the map, rebuilt only when the buffer
        changes; ``bench.lidar3d`` simulated drift 0.15 / 0.45 / 0.33 % against GICP's
        0.15 / 1.28 / 0.33 %, MulRan crispness 0.084 m for both at 0.070 vs 0.104 s per scan)
        or ``gicp`` (plane-regularised covariances of scan and map; better on some short runs,
        see ``docs/lidar3d.md``).
    initial_sigma
        σ (m) of the adaptive correspondence threshold until motion has been seen (KISS-ICP: 2).
    min_motion
        Frames that move less than this (m) do not update σ.
    min_sigma
        σ never falls below this (m), so sensor noise always fits in 3σ.
    max_sigma
        σ never rises above this (m); 0: no cap (KISS-ICP has none).  Where σ has grown large, the
        wide robust kernel lets registrations zig-zag and feed σ further (simulated rover seed 1:
        σ reaches 2.5 m).
    max_iterations, tolerance
        ICP iteration cap and convergence tolerance on one update (m and rad).
    min_fitness
        A registration whose inlier share (within 3σ) is below this has failed.
    min_points
        Scans with fewer valid points than this are skipped (counted, pose from the motion model).
    deskew
        Correct each point for the motion during the sweep (needs per-point times), with the
        constant-velocity model of the last two poses.
    reset_after
        After this many failed registrations in a row the local map restarts from the current scan.
    prediction
        ``constant_step`` (default, KISS-ICP's model): the last motion per scan -- the same as
        constant velocity for a sensor streaming at a fixed rate, and right for keyframes taken
        every so many metres (on the MulRan keyframes, with stops of up to 21 s between them, it
        keeps the drift against the shipped poses at 10 % over the first 60 scans where the
        time-scaled model reaches 47 %); ``constant_velocity``: the last motion per second times
        the time step (for a stream with dropped scans).
    prior_translation_sigma, prior_tilt_sigma, prior_yaw_sigma
        Standard deviation per scan (m; rad about the sensor's x/y and z axes) of the caller's
        ``increment`` (wheel odometry / gyro) as a Gaussian prior term in the registration
        (the MAP of the scan's pairs and the increment); 0 leaves that direction to the pairs
        alone; all 0: the increment is only the initial guess.
    prior_pair_sigma
        Standard deviation of one point-to-plane pair residual (m), the unit that weighs the
        prior against the pairs.
    prior_young_scans
        Use the prior term only while the local map holds fewer scans than this (0: always).
        Defaults (one setting, chosen on the five simulated rover seeds of ``bench.lidar3d``,
        ``docs/lidar3d.md``): 2 cm, 0.057° and 0.017° per scan -- about the simulated wheel
        slip and gyro noise plus bias over 0.1 s -- for the first 20 map scans (10 m at the
        0.5 m insertion step), where a young map lets a heading error settle in for the run.
    """

    min_range: float = 1.0
    max_range: float = 100.0
    voxel_size: float = 0.0
    source_voxel_factor: float = 1.5
    buffer_scans: int = 20
    insert_translation: float = 0.5
    insert_rotation: float = math.radians(5.0)
    metric: Literal["point_to_plane", "gicp"] = "point_to_plane"
    initial_sigma: float = 2.0
    min_motion: float = 0.1
    min_sigma: float = 0.05
    max_sigma: float = 0.0
    max_iterations: int = 30
    tolerance: float = 1e-4
    min_fitness: float = 0.3
    min_points: int = 100
    deskew: bool = True
    reset_after: int = 5
    prediction: Literal["constant_velocity", "constant_step"] = "constant_step"
    prior_translation_sigma: float = 0.02
    prior_tilt_sigma: float = 0.001
    prior_yaw_sigma: float = 0.0003
    prior_pair_sigma: float = 0.05
    prior_young_scans: int = 20

    def __post_init__(self) -> None:
        if not (0 <= self.min_range < self.max_range):
            raise ConfigError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")
        if self.voxel_size < 0 or self.source_voxel_factor <= 0:
            raise ConfigError(f"voxel_size must be >= 0 and source_voxel_factor > 0, got "
                              f"{self.voxel_size}, {self.source_voxel_factor}")
        if self.buffer_scans < 1 or self.max_iterations < 1 or self.min_points < 10:
            raise ConfigError("buffer_scans and max_iterations must be >= 1 and min_points >= 10")
        if not (self.initial_sigma > 0 and self.min_sigma > 0 and self.tolerance > 0 and self.max_sigma >= 0):
            raise ConfigError("initial_sigma, min_sigma and tolerance must be > 0, max_sigma >= 0")
        if (min(self.prior_translation_sigma, self.prior_tilt_sigma, self.prior_yaw_sigma,
                self.prior_young_scans) < 0 or not self.prior_pair_sigma > 0):
            raise ConfigError("prior sigmas and prior_young_scans must be >= 0 and prior_pair_sigma > 0")
        if not 0 <= self.min_fitness <= 1:
            raise ConfigError(f"min_fitness must be in [0, 1], got {self.min_fitness}")

    @property
    def map_voxel(self) -> float:
        """The map voxel side actually used (m)."""
        if self.voxel_size > 0:
            return self.voxel_size
        return min(max(self.max_range / 100.0, 0.1), 1.0)

    @property
    def source_voxel(self) -> float:
        """The voxel side of the registered scan (m)."""
        return self.source_voxel_factor * self.map_voxel
