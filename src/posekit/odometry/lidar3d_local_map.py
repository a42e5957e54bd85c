"""3D scan-to-local-map LiDAR odometry: the rover's Algorithm 1 (``designs/003`` §3.2) on 3D scans.

The structure mirrors the 2D :mod:`posekit.odometry.local_map`; per scan ``S`` at time ``t``:

1. clean ``S`` (non-finite points and the range gate ``[min_range, max_range]``), and, when it has
   per-point times, *deskew* it: each point is moved to the scan's frame with the caller's twist
   over the sweep (wheel odometry / gyro, :mod:`posekit.odometry.lidar3d_prior`) or else the
   constant-velocity motion of the last two poses (KISS-ICP's motion compensation);
2. predict the pose ``P``: the caller's increment (wheel odometry / gyro), or else the motion
   model ``prediction``: ``constant_step`` (default, the last relative motion per scan) or
   ``constant_velocity`` (the last motion per second scaled by the time step);
3. downsample (map voxel for the map, 1.5× for the registration) and register the scan against
   the buffer's map from ``P`` (:func:`posekit.registration.icp_3d`, point-to-plane by default, or GICP), with
   KISS-ICP's *adaptive threshold*: pairs beyond 3σ are rejected and the robust kernel's scale is
   σ/3, σ the RMS deviation between predicted and registered motion so far;
4. a failed registration (too few points, too few inliers, no convergence) is retried with the
   initial (wide) threshold from the prediction, from the last motion per scan and from no
   motion (the most inliers wins); if every retry fails the scan keeps the prediction, is counted as failed and does not touch the map; after ``reset_after`` failures
   in a row the map restarts from the current scan;
5. the scan joins the circular buffer when it moved more than ``insert_translation`` or turned
   more than ``insert_rotation`` from the last inserted scan; the map's k-d tree and normals are
   rebuilt only then.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_exp, se3_inverse, se3_log, transform_points
from posekit.geometry.so3 import project_to_so3
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.odometry.scan_buffer import ScanBuffer
from posekit.registration import (
    ConvergenceConfig,
    CovarianceConfig,
    IcpConfig,
    IcpResult,
    MinimizerConfig,
    PosePrior,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
    Target,
    build_target,
    icp_3d,
)
from posekit.registration.preprocess import voxel_downsample

__all__ = ["Lidar3dOdometry", "Lidar3dStep", "LidarLocalMap", "clean_scan", "deskew_points"]


def clean_scan(points: np.ndarray, times: np.ndarray | None, min_range: float,
               max_range: float) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Drop non-finite points (and their times) and points outside ``[min_range, max_range]`` (m).

    Returns the kept ``(K, 3)`` points, their ``(K,)`` times (or ``None``) and the number of
    non-finite points dropped.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DataError(f"a scan must be (N, 3) points, got shape {pts.shape}")
    finite = np.all(np.isfinite(pts), axis=1)
    if times is not None:
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        if times.shape[0] != pts.shape[0]:
            raise DataError(f"{times.shape[0]} point times for {pts.shape[0]} points")
        finite &= np.isfinite(times)
    r = np.linalg.norm(np.where(finite[:, None], pts, 0.0), axis=1)
    keep = finite & (r >= min_range) & (r <= max_range)
    return pts[keep], (times[keep] if times is not None else None), int(np.count_nonzero(~finite))


def deskew_points(points: np.ndarray, times: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """Move each point into the scan frame under a constant body velocity.

    Parameters
    ----------
    points
        ``(N, 3)`` points, each in the sensor frame at its own measurement time (m).
    times
        ``(N,)`` measurement time of each point relative to the scan's time stamp (s).
    twist
        ``(6,)`` body velocity ``[v, ω]`` (m/s, rad/s): the sensor pose at ``t`` is
        ``T(stamp) · exp(t · twist)``.

    Returns
    -------
    ndarray
        ``(N, 3)`` the points in the sensor frame at the scan's stamp.
    """
    T = se3_exp(times[:, None] * np.asarray(twist, dtype=np.float64)[None, :])
    return np.einsum("nij,nj->ni", T[:, :3, :3], points) + T[:, :3, 3]


@dataclass(frozen=True, kw_only=True)
class Lidar3dStep:
    """What one scan did.

    Attributes
    ----------
    index, time
        Scan index and time stamp (s).
    T_world_sensor
        ``(4, 4)`` the estimated sensor pose (odometry frame = the first scan's frame).
    status
        ``first``, ``ok``, ``retried`` (ok after the wide-threshold retry), ``failed`` (pose from
        the motion model) or ``skipped`` (too few valid points).
    reason
        Why a registration failed or a scan was skipped (empty when ok).
    points
        ``(K, 3)`` the cleaned (and deskewed) points in the sensor frame (m), for maps.
    n_raw, n_nonfinite, n_source
        Points read, non-finite points dropped, points registered.
    iterations, fitness, rmse, sigma
        ICP iterations, inlier share, inlier RMS (m), the adaptive σ used (m).
    map_points, map_scans, inserted
        Size of the local map after the step, and whether this scan joined it.
    seconds
        CPU time of the step (s, ``time.process_time``).
    """

    index: int
    time: float
    T_world_sensor: np.ndarray
    status: str
    reason: str
    points: np.ndarray
    n_raw: int
    n_nonfinite: int
    n_source: int
    iterations: int
    fitness: float
    rmse: float
    sigma: float
    map_points: int
    map_scans: int
    inserted: bool
    seconds: float


class LidarLocalMap(ScanBuffer):
    """A circular buffer of world-frame scans with a target rebuilt only when the buffer changes."""

    def __init__(self, config: Lidar3dOdometryConfig, icp: IcpConfig) -> None:
        super().__init__(config.buffer_scans)
        self.config = config
        self._icp = icp

    def to_world(self, points_sensor: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """``(M, 3)`` sensor-frame points (already map-voxel downsampled) seen from ``T_world_sensor``."""
        return transform_points(pose, points_sensor)

    def build_target(self, points_world: np.ndarray) -> Target:
        cfg = self.config
        return build_target(points_world, "kdtree", dim=3, config=self._icp, voxel_size=cfg.map_voxel,
                            max_distance=3.0 * cfg.initial_sigma, normals=cfg.metric == "point_to_plane")

    def needs_insertion(self, T_world_sensor: np.ndarray) -> bool:
        if self.last_inserted_pose is None:
            return True
        rel = se3_inverse(self.last_inserted_pose) @ T_world_sensor
        angle = math.acos(min(1.0, max(-1.0, (float(np.trace(rel[:3, :3])) - 1.0) / 2.0)))
        return bool(np.linalg.norm(rel[:3, 3]) > self.config.insert_translation
                    or angle > self.config.insert_rotation)


def _deviation(T_dev: np.ndarray, max_range: float) -> float:
    """KISS-ICP's model deviation ``‖Δt‖ + 2 r_max sin(|Δθ| / 2)`` (m)."""
    angle = math.acos(min(1.0, max(-1.0, (float(np.trace(T_dev[:3, :3])) - 1.0) / 2.0)))
    return float(np.linalg.norm(T_dev[:3, 3])) + 2.0 * max_range * math.sin(angle / 2.0)


class Lidar3dOdometry:
    """Streaming 3D scan-to-local-map odometry; call :meth:`step` once per scan, in time order."""

    def __init__(self, config: Lidar3dOdometryConfig | None = None) -> None:
        self.config = config or Lidar3dOdometryConfig()
        cfg = self.config
        self._icp = IcpConfig(
            metric=cfg.metric, preprocess=PreprocessConfig(min_points=10),
            search=SearchConfig(backend="kdtree", max_distance=3.0 * cfg.initial_sigma),
            rejection=RejectionConfig(kind="adaptive", initial_sigma=cfg.initial_sigma),
            minimizer=MinimizerConfig(method="gauss_newton", kernel="cauchy"),
            convergence=ConvergenceConfig(max_iterations=cfg.max_iterations, translation_tol=cfg.tolerance,
                                          rotation_tol=cfg.tolerance, min_fitness=cfg.min_fitness),
            covariance=CovarianceConfig(enabled=False))
        self.map = LidarLocalMap(cfg, self._icp)
        self.poses: list[np.ndarray] = []
        self.times: list[float] = []
        self.failures_in_a_row = 0
        self._dev_sq = 0.0
        self._dev_n = 0

    @property
    def sigma(self) -> float:
        """The adaptive threshold's σ (m)."""
        cap = self.config.max_sigma or math.inf
        if self._dev_n == 0:
            return min(self.config.initial_sigma, cap)
        return min(max(math.sqrt(self._dev_sq / self._dev_n), self.config.min_sigma), cap)

    def _velocity(self) -> tuple[np.ndarray, float]:
        """Body twist ``(6,)`` per second of the last motion, and the time step it spans (s)."""
        if len(self.poses) < 2:
            return np.zeros(6), 0.0
        dt = self.times[-1] - self.times[-2]
        rel = se3_inverse(self.poses[-2]) @ self.poses[-1]
        return se3_log(rel) / max(dt, 1e-9), dt

    def _pose_prior(self, pred: np.ndarray, increment: np.ndarray | None) -> PosePrior | None:
        """The increment's Gaussian prior on the registered pose (``prior_*`` settings), or ``None``."""
        cfg = self.config
        s_t, s_r, s_y = cfg.prior_translation_sigma, cfg.prior_tilt_sigma, cfg.prior_yaw_sigma
        if increment is None or not (s_t or s_r or s_y):
            return None
        if cfg.prior_young_scans and len(self.map) >= cfg.prior_young_scans:
            return None
        return PosePrior.from_sigmas(pred, np.array([s_t, s_t, s_t, s_r, s_r, s_y]), cfg.prior_pair_sigma)

    def _register(self, source: np.ndarray, T0: np.ndarray, sigma: float,
                  prior: PosePrior | None = None) -> IcpResult:
        icp = replace(self._icp, rejection=replace(self._icp.rejection, initial_sigma=sigma),
                      minimizer=replace(self._icp.minimizer, kernel_scale=sigma / 3.0),
                      convergence=replace(self._icp.convergence, inlier_distance=3.0 * sigma))
        res = icp_3d(source, self.map.target(), T0, icp, rejection_sigma=sigma, prior=prior)
        if not res and res.reason.startswith("max_iterations") and res.fitness >= self.config.min_fitness:
            # KISS-ICP takes the last iterate too: a slow tail of tiny updates is not a failure
            res = replace(res, converged=True, reason=res.reason + " (accepted: fitness ok)")
        return res

    def step(self, index: int, time_s: float, points: np.ndarray, point_times: np.ndarray | None = None,
             increment: np.ndarray | None = None, twist: np.ndarray | None = None) -> Lidar3dStep:
        """Process one scan.

        Parameters
        ----------
        index, time_s
            Scan index and time stamp (s); stamps must increase.
        points
            ``(N, 3)`` the scan in the sensor frame (m); NaN/inf points are dropped and counted.
        point_times
            ``(N,)`` time of each point relative to ``time_s`` (s), for deskewing; ``None``: none.
            The pose returned is the sensor pose at ``time_s`` and the points are deskewed to it,
            so ``time_s`` must be the instant the point times are measured from (the scan
            readers give the middle of the sweep for both).
        increment
            ``(4, 4)`` predicted motion since the previous scan (previous sensor frame), e.g. from
            a gyro; ``None``: the ``prediction`` motion model (default ``constant_step``).
        twist
            ``(6,)`` body velocity ``[v, ω]`` (m/s, rad/s) of the sensor during this sweep, e.g.
            from wheel odometry and a gyro, for deskewing; ``None``: the constant velocity of the
            last two poses.

        Raises
        ------
        DataError
            Wrong shapes, a non-finite twist, or a time stamp not after the previous one.
        """
        cfg = self.config
        c0 = time.process_time()
        if self.times and not time_s > self.times[-1]:
            raise DataError(f"scan {index}: time {time_s!r} is not after the previous scan's "
                            f"{self.times[-1]!r}; scans must be in increasing time order")
        raw = np.asarray(points, dtype=np.float64)
        pts, ptimes, n_nonfinite = clean_scan(raw, point_times, cfg.min_range, cfg.max_range)
        velocity, _ = self._velocity()
        if twist is not None:
            twist = np.asarray(twist, dtype=np.float64)
            if twist.shape != (6,) or not np.all(np.isfinite(twist)):
                raise DataError(f"scan {index}: the twist must be 6 finite numbers [v, w], got {twist!r}")
        if cfg.deskew and ptimes is not None and (twist is not None or len(self.poses) >= 2):
            pts = deskew_points(pts, ptimes, velocity if twist is None else twist)
        if not self.poses:
            pred = np.eye(4)
        elif increment is not None:
            pred = self.poses[-1] @ np.asarray(increment, dtype=np.float64)
        elif cfg.prediction == "constant_step" and len(self.poses) >= 2:
            pred = self.poses[-1] @ se3_exp(se3_log(se3_inverse(self.poses[-2]) @ self.poses[-1]))
        else:
            pred = self.poses[-1] @ se3_exp(velocity * (time_s - self.times[-1]))
        common = {"index": index, "time": float(time_s), "points": pts, "n_raw": int(raw.shape[0]),
                      "n_nonfinite": n_nonfinite}
        if len(pts) < cfg.min_points:
            return self._finish(pred, "skipped", f"too few valid points: {len(pts)} < {cfg.min_points}",
                                None, 0, pts, c0, common, accepted=False)
        mapped = voxel_downsample(pts, cfg.map_voxel)
        if len(self.map) == 0:  # nothing registered yet (or only skipped scans): this one starts the map
            return self._finish(pred, "first", "", None, 0, mapped, c0, common, accepted=True)
        source = voxel_downsample(pts, cfg.source_voxel)
        prior = self._pose_prior(pred, increment)
        status, reason, res = "ok", "", self._register(source, pred, self.sigma, prior)
        if not res:
            retry = self._retry(source, pred, prior)
            status, reason, res = ("retried", "", retry) if retry else ("failed", res.reason, retry)
        T = res.T_target_source if res else pred
        if res:
            self._update_sigma(pred, T)
        return self._finish(T, status, reason, res, len(source), mapped, c0, common, accepted=bool(res))

    def _retry(self, source: np.ndarray, pred: np.ndarray, prior: PosePrior | None = None) -> IcpResult:
        """Register again with the initial (wide) threshold from three guesses -- the prediction,
        the last motion per scan, no motion (a time gap or a stop breaks the velocity model) --
        and keep the converged result with the most inliers (else the first attempt)."""
        guesses = [pred]
        if len(self.poses) >= 2:
            guesses.append(self.poses[-1] @ se3_exp(se3_log(se3_inverse(self.poses[-2]) @ self.poses[-1])))
        guesses.append(self.poses[-1])
        results = [self._register(source, g, self.config.initial_sigma, prior) for g in guesses]
        good = [r for r in results if r]
        return max(good, key=lambda r: r.fitness) if good else results[0]

    def _update_sigma(self, pred: np.ndarray, T: np.ndarray) -> None:
        motion = se3_inverse(self.poses[-1]) @ T
        if np.linalg.norm(motion[:3, 3]) >= self.config.min_motion:
            d = _deviation(se3_inverse(pred) @ T, self.config.max_range)
            self._dev_sq += d * d
            self._dev_n += 1

    def _finish(self, T: np.ndarray, status: str, reason: str, res: IcpResult | None, n_source: int,
                mapped: np.ndarray, c0: float, common: dict, *, accepted: bool) -> Lidar3dStep:
        inserted = False
        if accepted:
            self.failures_in_a_row = 0
            if self.map.needs_insertion(T):
                self.map.insert(mapped, T)
                inserted = True
        elif status != "skipped" or len(self.map) == 0:
            self.failures_in_a_row += 1
            restart = len(self.map) == 0 or self.failures_in_a_row >= self.config.reset_after
            if restart and len(mapped) >= self.config.min_points:
                self.map.clear()
                self.map.insert(mapped, T)
                inserted, self.failures_in_a_row = True, 0
        T = np.array(T, dtype=np.float64)
        T[:3, :3] = project_to_so3(T[:3, :3])  # keep the chain of products exactly rigid
        self.poses.append(T)
        self.times.append(common["time"])
        return Lidar3dStep(
            T_world_sensor=self.poses[-1], status=status, reason=reason, n_source=n_source,
            iterations=res.iterations if res is not None else 0,
            fitness=float(res.fitness) if res is not None else float("nan"),
            rmse=float(res.rmse) if res is not None else float("nan"), sigma=self.sigma,
            map_points=self.map.n_points, map_scans=len(self.map), inserted=inserted,
            seconds=time.process_time() - c0, **common)
