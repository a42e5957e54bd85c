"""The UAV estimator wired together: what runs for every IMU sample and every scan.

Per scan (40 Hz) the blocks of the design run in order, each a step function over the
:class:`EstimatorState` (:func:`process_scan` chains them):

1. :func:`predict_with_imu` -- the pose EKF integrates the IMU samples up to the scan time
   (prediction at 200 Hz); roll/pitch of the prediction level the scan;
2. :func:`measure_altitude` -- the altitude module measures floor and ceiling with the mirror
   beams (variance gate, barometer fallback) and may report a floor transition;
   :func:`fuse_altitude` feeds it to the EKF (or starts the EKF at the first scan);
3. :func:`track_storey` -- rising above the ceiling of the current storey (through a shaft)
   also starts a storey, with a provisional floor that the floor transition later measures;
   each storey has its own map level;
4. :func:`project_scan` -- the 2.5D projection removes floor/ceiling hits and mirror beams;
5. :func:`match_scan` -- ICP (point-to-line) aligns the 2.5D scan with the map of the current
   level, starting from the EKF's (x, y, ψ);
6. :func:`fuse_scan_match` -- the EKF is updated with the ICP pose (gated by its Mahalanobis
   distance);
7. :func:`insert_keyframe` -- the scan becomes a keyframe of the level map after enough motion
   (with ``keyframe_lag``, :func:`insert_pending` puts it in the map that many scans later, its
   heading refined by the matches in between: :mod:`posekit.uav.heading_smoother`).

After the last scan, :func:`close_loops` optimises the pose graph of every map level.  How the
altitude and the scan match reach the pose is a :class:`PoseFusion` strategy: the EKF
(:class:`EkfFusion`) or, for the "ICP alone" ablation, overwriting (:class:`IcpAloneFusion`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError, DataError
from posekit.geometry.euler import euler_zyx_from_matrix, matrix_from_euler_zyx
from posekit.geometry.se3 import se3_from_rotation_translation
from posekit.types.trajectory import Trajectory
from posekit.types.uav_log import UavLog, altitude_from_pressure
from posekit.uav.altitude import AltitudeConfig, AltitudeEstimate, AltitudeEstimator
from posekit.uav.heading_smoother import HeadingRecord
from posekit.uav.keyframe_graph import LevelGraphOutcome, LoopClosureConfig, optimise_level_graphs
from posekit.uav.pose_ekf import PoseEkf, PoseEkfConfig
from posekit.uav.projection import ProjectionConfig, project_25d, tilt_matrix
from posekit.uav.slam import MatchResult, MultiLevelScanMap, ScanMapConfig
from posekit.util.progress import Progress, report

__all__ = [
    "EkfFusion",
    "EstimatorConfig",
    "EstimatorResult",
    "EstimatorState",
    "IcpAloneFusion",
    "PendingKeyframe",
    "PoseFusion",
    "ScanDiagnostics",
    "ScanOutcome",
    "close_loops",
    "fuse_altitude",
    "fuse_scan_match",
    "insert_keyframe",
    "insert_pending",
    "match_covariance",
    "match_scan",
    "measure_altitude",
    "predict_with_imu",
    "process_scan",
    "project_scan",
    "run_estimator",
    "start_estimator",
    "track_storey",
]

log = logging.getLogger(__name__)

_PROGRESS_EVERY = 200  # scans between progress reports


@dataclass(frozen=True)
class EstimatorConfig:
    """All settings of the UAV estimator (loadable from YAML with :func:`posekit.config.load_config`)."""

    use_ekf: bool = True  # False: ablation "ICP alone" (pose = ICP result, altitude = altitude module)
    variance_gate: bool = True  # False: ablation without the MaxVariance gate
    # "boxing" (Chetverikov) or "kdtree": with the compiled ICP engine (numba, core) boxing runs the whole
    # 2D ICP loop compiled, the same poses; intel's first 40 s: 3.5-3.7 s CPU, 5.0-5.8 s with kdtree (issue 24)
    search: str = "boxing"
    init_seconds: float = 1.0  # resting on the ground: gyro bias and tilt from the first samples
    altitude: AltitudeConfig = field(default_factory=AltitudeConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    ekf: PoseEkfConfig = field(default_factory=PoseEkfConfig)
    scan_map: ScanMapConfig = field(default_factory=ScanMapConfig)
    loop_closure: LoopClosureConfig = field(default_factory=LoopClosureConfig)
    max_rejected_updates: int = 20  # laser updates gated out in a row before the filter is reset to the match
    slab_thickness: float = 0.2  # m, assumed until the floor of a storey entered through a shaft is measured
    min_icp_sigma_xy: float = 0.01  # m, floor on the ICP position noise fed to the EKF
    min_icp_sigma_yaw: float = np.radians(0.2)
    min_rest_samples: int = 10  # IMU samples within init_seconds needed to initialise
    storey_floor_clearance: float = 0.1  # m the laser must be above a storey's floor to be in that storey
    min_ceiling_height: float = 1.0  # m above the storey's floor: lower surfaces above are not its ceiling
    shaft_exit_margin: float = 0.1  # m above slab + projection margin: the scan plane sees the walls above
    fallback_icp_sigma_xy: float = 0.02  # m, ICP position noise of a match without a covariance
    fallback_icp_sigma_yaw: float = 0.005  # rad, likewise for yaw
    reset_min_fitness: float = 0.6  # a reset to the scan match needs a match at least this good
    # altitude_accel "interval_mean" rejects rotor vibration (issue 24); degenerate_update "across"
    # leaves the IMU alone along the weak direction of a degenerate match (scan_map.degeneracy_test):
    # with the count-weighted map the long corridor ends 1.7 m off with it, 38.7 m with "full"; no
    # real-plan match but 4 of intel seed 7's is degenerate (docs/uav_worlds.md, issue 24's fifth wave)
    altitude_accel: Literal["interval_mean", "last_sample"] = "interval_mean"  # mean IMU z-accel since the last scan
    degenerate_update: Literal["across", "full"] = "across"  # a corridor's match updates the EKF only across its weak axis, or fully
    # with 8 or 16 the 30 real-plan flights' mean ATE did not move (intel worse, csail better;
    # docs/uav_worlds.md, issue 24's seventh wave)
    keyframe_lag: int = 0  # scans a keyframe waits for the matches after it to refine its heading (posekit.uav.heading_smoother); 0: it enters the map at once

    def __post_init__(self) -> None:
        if not isinstance(self.keyframe_lag, int) or self.keyframe_lag < 0:
            raise ConfigError(f"keyframe_lag: expected a whole number of scans >= 0, got {self.keyframe_lag!r}")


@dataclass(frozen=True, kw_only=True, eq=False)
class EstimatorResult:
    """Trajectory at the scan times and per-scan diagnostics.

    Attributes
    ----------
    trajectory
        ``T_world_body`` at the scan times (world frame fixed at take-off).
    diagnostics
        Per-scan columns (see :class:`ScanDiagnostics`), plus ``altitude_source`` and ``t``.
    storeys
        Floor heights (m) of the storeys found.
    scan_map
        The per-storey maps, keyframes at their optimised poses.
    timings
        Seconds spent (wall and CPU), the real-time factors and the filter resets.
    config
        The settings the estimator ran with.
    graphs
        What the pose graph of each map level did.
    """

    trajectory: Trajectory
    diagnostics: dict[str, NDArray]
    storeys: list[float]
    scan_map: MultiLevelScanMap
    timings: dict[str, float]
    config: EstimatorConfig
    graphs: list[LevelGraphOutcome] = field(default_factory=list)


# -- the per-scan record ------------------------------------------------------------------

_VALUE_COLUMNS = ("x", "y", "z", "roll", "pitch", "yaw", "alt_z", "alt_var", "floor_level", "ceiling_level",
                  "h_down", "h_up", "icp_fitness", "level", "n_points", "icp_observability", "degenerate_axis_deg",
                  "icp_x", "icp_y", "icp_yaw", "gyro_bias_z")
_FLAG_COLUMNS = ("icp_ok", "ekf_icp_used", "down_gated", "up_gated", "baro_used", "keyframe", "icp_degenerate")


@dataclass(frozen=True, kw_only=True)
class ScanOutcome:
    """What the blocks gave for one scan, as the diagnostics record it."""

    altitude: AltitudeEstimate
    match: MatchResult
    used: bool  # the scan match reached the pose
    keyframe: bool
    n_points: int  # points of the 2.5D scan
    level: int  # map level the scan was matched in


@dataclass(kw_only=True)
class ScanDiagnostics:
    """Per-scan columns: pose, altitude module, scan match, flags and the altitude source.

    The scan match's columns are its fitness, observability and weak axis, and its own pose
    ``icp_x``, ``icp_y`` (m), ``icp_yaw`` (rad; NaN where the match was not accepted), beside the
    filter's pose after the update; ``gyro_bias_z`` (rad/s) is the filter's gyro bias about the
    body z axis."""

    values: dict[str, NDArray[np.float64]]
    flags: dict[str, NDArray[np.bool_]]
    sources: NDArray[np.object_]

    @classmethod
    def empty(cls, n: int) -> ScanDiagnostics:
        """Columns for ``n`` scans (NaN, False and empty until stored)."""
        return cls(values={name: np.full(n, np.nan) for name in _VALUE_COLUMNS},
                   flags={name: np.zeros(n, dtype=bool) for name in _FLAG_COLUMNS},
                   sources=np.empty(n, dtype=object))

    def store(self, k: int, ekf: PoseEkf, outcome: ScanOutcome) -> None:
        """Record scan ``k``: the pose after its updates and what the blocks gave."""
        alt, match = outcome.altitude, outcome.match
        roll, pitch, yaw = euler_zyx_from_matrix(ekf.R)
        for name, value in (("x", ekf.p[0]), ("y", ekf.p[1]), ("z", ekf.p[2]), ("roll", roll),
                            ("pitch", pitch), ("yaw", yaw), ("alt_z", alt.z), ("alt_var", alt.var),
                            ("floor_level", alt.floor_level), ("ceiling_level", alt.ceiling_level),
                            ("h_down", alt.h_down), ("h_up", alt.h_up), ("icp_fitness", match.fitness),
                            ("level", outcome.level), ("n_points", outcome.n_points),
                            ("icp_observability", match.observability),
                            ("degenerate_axis_deg", np.nan if match.degenerate_axis is None else
                             np.degrees(np.arctan2(match.degenerate_axis[1], match.degenerate_axis[0]))),
                            ("gyro_bias_z", ekf.b_g[2])):
            self.values[name][k] = value
        if match.accepted:  # the match's own pose (NaN when it was not accepted)
            for name, value in zip(("icp_x", "icp_y", "icp_yaw"), match.xytheta):
                self.values[name][k] = value
        for name, flag in (("icp_ok", match.accepted), ("ekf_icp_used", outcome.used),
                           ("down_gated", alt.down_gated), ("up_gated", alt.up_gated),
                           ("baro_used", alt.source == "baro"), ("keyframe", outcome.keyframe),
                           ("icp_degenerate", match.degenerate_axis is not None)):
            self.flags[name][k] = flag
        self.sources[k] = alt.source

    def as_dict(self, times: NDArray[np.float64]) -> dict[str, NDArray]:
        """All columns in their fixed order, then ``altitude_source`` and the scan times ``t``; the
        columns of the first ``len(times)`` scans (all of them unless the run was stopped)."""
        n = len(times)
        return {**{k: v[:n] for k, v in self.values.items()}, **{k: v[:n] for k, v in self.flags.items()},
                "altitude_source": self.sources[:n], "t": times.copy()}


# -- the state ----------------------------------------------------------------------------

@dataclass(kw_only=True)
class EstimatorState:
    """Everything the estimator carries from one scan to the next.

    Attributes
    ----------
    cfg
        The settings.
    log_data
        The log being processed.
    fusion
        How altitude and scan matches reach the pose (:class:`PoseFusion`).
    altitude, scan_map
        The altitude module and the per-storey maps.
    baro_altitude
        ``(M,)`` barometric altitude (m) of the barometer samples.
    R0, b_g0
        Attitude and gyro bias from the rest before take-off.
    ekf
        The pose filter (``None`` until the first scan gives the altitude).
    imu_index, t_imu
        Next IMU sample to integrate and the time the filter has reached.
    last_a_z
        World vertical acceleration (m/s²) for the altitude filters (``cfg.altitude_accel``).
    storey_ceiling
        Lowest ceiling seen from each storey (by floor height).
    xy_icp, yaw_icp
        The last accepted scan match.
    rejected_run, resets
        Laser updates gated out in a row, and filter resets so far.
    t_icp
        Seconds spent in scan matching.
    diagnostics
        The per-scan record.
    """

    cfg: EstimatorConfig
    log_data: UavLog
    fusion: PoseFusion
    altitude: AltitudeEstimator
    scan_map: MultiLevelScanMap
    baro_altitude: NDArray[np.float64]
    R0: NDArray[np.float64]
    b_g0: NDArray[np.float64]
    diagnostics: ScanDiagnostics
    t_imu: float
    ekf: PoseEkf | None = None
    imu_index: int = 0
    last_a_z: float = 0.0
    storey_ceiling: dict[float, float] = field(default_factory=dict)
    xy_icp: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    yaw_icp: float = 0.0
    rejected_run: int = 0
    resets: int = 0
    t_icp: float = 0.0
    heading: HeadingRecord | None = None
    pending: list[PendingKeyframe] = field(default_factory=list)


@dataclass(frozen=True, kw_only=True)
class PendingKeyframe:
    """A scan chosen as a keyframe, waiting ``keyframe_lag`` scans for the matches after it."""

    k: int  # its scan
    points: NDArray[np.float64]  # (M, 2) its 2.5D points, level frame
    xytheta: NDArray[np.float64]  # the filter's pose at its scan
    level: int  # the map level it belongs to


# -- how measurements reach the pose --------------------------------------------------------

class PoseFusion(Protocol):
    """How the altitude and the scan match update the pose, and where scan matching starts."""

    def fuse_altitude(self, ekf: PoseEkf, alt: AltitudeEstimate) -> None:
        """Take a laser or barometer altitude into the pose."""

    def guess(self, state: EstimatorState, ekf: PoseEkf, k: int) -> NDArray[np.float64]:
        """Start ``(x, y, ψ)`` of scan ``k``'s match."""

    def fuse_match(self, state: EstimatorState, ekf: PoseEkf, t: float, match: MatchResult,
                   cov: NDArray[np.float64]) -> bool:
        """Take an accepted scan match with covariance ``cov`` into the pose; whether it was used."""


class EkfFusion:
    """The EKF: Kalman updates, gated laser updates and a reset after a run of rejections."""

    def fuse_altitude(self, ekf: PoseEkf, alt: AltitudeEstimate) -> None:
        ekf.update_altitude(alt.z, alt.var)

    def guess(self, state: EstimatorState, ekf: PoseEkf, k: int) -> NDArray[np.float64]:
        return np.array([ekf.p[0], ekf.p[1], ekf.yaw])

    def fuse_match(self, state: EstimatorState, ekf: PoseEkf, t: float, match: MatchResult,
                   cov: NDArray[np.float64]) -> bool:
        cfg = state.cfg
        x, y, yaw = match.xytheta
        keep = None
        if match.degenerate_axis is not None and cfg.degenerate_update == "across":
            # a corridor: the scan pins the pose across it and the yaw, the IMU carries it along it
            ax, ay = match.degenerate_axis
            keep = np.array([[-ay, ax, 0.0], [0.0, 0.0, 1.0]])
        used = ekf.update_pose_2d(x, y, yaw, cov, keep=keep)
        state.rejected_run = 0 if used else state.rejected_run + 1
        if state.rejected_run >= cfg.max_rejected_updates and match.fitness >= cfg.reset_min_fitness:
            # the filter has lost the laser: trust a good match again rather than drift on the IMU
            log.warning("t = %.1f s: %d laser updates rejected in a row; resetting x, y, yaw to the "
                        "scan match", t, state.rejected_run)
            ekf.reset_pose_2d(x, y, yaw, cov)
            state.rejected_run = 0
            state.resets += 1
            return True
        return used


class IcpAloneFusion:
    """Ablation "ICP alone": the pose is the scan match, the altitude the altitude module's."""

    def fuse_altitude(self, ekf: PoseEkf, alt: AltitudeEstimate) -> None:
        ekf.p[2] = alt.z

    def guess(self, state: EstimatorState, ekf: PoseEkf, k: int) -> NDArray[np.float64]:
        if k == 0:
            return np.array([ekf.p[0], ekf.p[1], ekf.yaw])
        return np.r_[state.xy_icp, state.yaw_icp]

    def fuse_match(self, state: EstimatorState, ekf: PoseEkf, t: float, match: MatchResult,
                   cov: NDArray[np.float64]) -> bool:
        ekf.p[:2] = match.xytheta[:2]
        roll, pitch, _ = euler_zyx_from_matrix(ekf.R)
        ekf.R = matrix_from_euler_zyx(roll, pitch, match.xytheta[2])
        return True


# -- setting up -----------------------------------------------------------------------------

def _initial_attitude(imu: NDArray, seconds: float, min_samples: int) -> tuple[NDArray, NDArray]:
    """Tilt from the mean specific force and gyro bias from the mean rate while resting."""
    rest = imu[imu[:, 0] <= imu[0, 0] + seconds]
    if len(rest) < min_samples:
        raise DataError(f"need at least {seconds} s of IMU data at rest before take-off to initialise")
    f = rest[:, 4:7].mean(axis=0)
    roll = np.arctan2(f[1], f[2])
    pitch = np.arctan2(-f[0], np.hypot(f[1], f[2]))
    return matrix_from_euler_zyx(roll, pitch, 0.0), rest[:, 1:4].mean(axis=0)


def start_estimator(log_data: UavLog, cfg: EstimatorConfig) -> EstimatorState:
    """Check the log, initialise attitude and gyro bias at rest, and set up the blocks.

    Parameters
    ----------
    log_data
        The flight's sensor streams.
    cfg
        The estimator settings.

    Returns
    -------
    EstimatorState
        The state before the first scan (the EKF starts there, with its altitude).
    """
    alt_cfg = cfg.altitude if cfg.variance_gate else replace(cfg.altitude, max_variance=np.inf)
    map_cfg = replace(cfg.scan_map, search=cfg.search)
    log_data.check()
    imu, baro = log_data.imu, log_data.baro
    R0, b_g0 = _initial_attitude(imu, cfg.init_seconds, cfg.min_rest_samples)
    altitude = AltitudeEstimator(log_data.laser, alt_cfg)
    scan_map = MultiLevelScanMap(map_cfg)
    scan_map.level_for(0.0)
    fusion: PoseFusion = EkfFusion() if cfg.use_ekf else IcpAloneFusion()
    return EstimatorState(cfg=cfg, log_data=log_data, fusion=fusion, altitude=altitude, scan_map=scan_map,
                          baro_altitude=altitude_from_pressure(baro[:, 1]) if len(baro) else np.empty(0),
                          R0=R0, b_g0=b_g0, diagnostics=ScanDiagnostics.empty(len(log_data.scan_times)),
                          t_imu=imu[0, 0],
                          heading=HeadingRecord(len(log_data.scan_times)) if cfg.keyframe_lag > 0 else None)


# -- the blocks, per scan ----------------------------------------------------------------------

def predict_with_imu(state: EstimatorState, t: float) -> NDArray[np.float64]:
    """1. Integrate the IMU up to scan time ``t``; the roll/pitch rotation that levels the scan."""
    imu = state.log_data.imu
    j = int(np.searchsorted(imu[:, 0], t, side="right"))
    chunk = imu[state.imu_index:j]
    state.imu_index = j
    ekf = state.ekf
    if ekf is None:
        return tilt_matrix(state.R0)
    if len(chunk):
        state.t_imu = ekf.propagate(chunk, state.t_imu)
        if state.cfg.altitude_accel == "interval_mean":
            state.last_a_z = ekf.mean_vertical_acceleration()
        else:
            state.last_a_z = ekf.vertical_acceleration(chunk[-1, 4:7])
        ekf.propagate_covariance()
    return tilt_matrix(ekf.R)


def measure_altitude(state: EstimatorState, t: float, ranges: NDArray[np.float64],
                     R_tilt: NDArray[np.float64]) -> AltitudeEstimate:
    """2a. Floor and ceiling from the mirror beams (or the barometer) at scan time ``t``."""
    baro = state.log_data.baro
    b = int(np.searchsorted(baro[:, 0], t, side="right")) - 1 if len(baro) else -1
    alt = state.altitude.update(t, ranges, R_tilt, state.last_a_z,
                                float(state.baro_altitude[b]) if b >= 0 else None)
    if alt.new_storey is not None:
        log.info("floor transition at t = %.1f s: new storey at z = %.2f m", t, alt.new_storey)
    return alt


def fuse_altitude(state: EstimatorState, t: float, alt: AltitudeEstimate) -> PoseEkf:
    """2b. The altitude into the pose; the first scan starts the EKF at it.  Returns the EKF."""
    if state.ekf is None:
        state.ekf = PoseEkf(np.array([0.0, 0.0, alt.z]), state.R0, state.b_g0, state.cfg.ekf)
        imu = state.log_data.imu
        state.t_imu = imu[state.imu_index - 1, 0] if state.imu_index > 0 else t
    elif alt.source != "predicted":  # in a short gap the EKF's own IMU prediction carries the altitude
        state.fusion.fuse_altitude(state.ekf, alt)
    return state.ekf


def _storey_below(state: EstimatorState, z_laser: float) -> float:
    """Floor height of the highest known storey below the laser."""
    storeys = state.altitude.storeys
    clearance = state.cfg.storey_floor_clearance
    return max([s for s in storeys if s <= z_laser - clearance] or [min(storeys)])


def _note_ceiling(state: EstimatorState, alt: AltitudeEstimate, floor: float) -> None:
    """The lowest ceiling seen from each storey is its ceiling (in a shaft the next one shows)."""
    if (not alt.up_gated and np.isfinite(alt.ceiling_level)
            and alt.ceiling_level > floor + state.cfg.min_ceiling_height):
        state.storey_ceiling[floor] = min(state.storey_ceiling.get(floor, np.inf), alt.ceiling_level)


def _enter_through_shaft(state: EstimatorState, t: float, floor: float, z_laser: float) -> float:
    """Risen through a shaft above the storey's ceiling: a new storey starts at that ceiling.

    Its floor height stays provisional until the downward beams see it.  Returns the floor of
    the storey the laser is in now.
    """
    cfg = state.cfg
    storeys = state.altitude.storeys
    ceiling = state.storey_ceiling.get(floor, np.inf)
    storey_gap = state.altitude.cfg.storey_min_height
    clear_of_slab = ceiling + cfg.slab_thickness + cfg.projection.margin + cfg.shaft_exit_margin
    if z_laser > clear_of_slab and not any(abs(s - ceiling) < storey_gap for s in storeys if s > floor):
        state.altitude.register_storey(ceiling)
        log.info("t = %.1f s: above the ceiling of storey %.2f m: new storey (provisional floor %.2f m)",
                 t, floor, ceiling)
        return ceiling
    return floor


def _select_level(state: EstimatorState, floor: float) -> None:
    """Switch to the map level of the storey at ``floor``; a provisional floor height made exact."""
    level = state.scan_map.level_for(floor)
    tolerance = state.scan_map.cfg.level_tolerance
    for s_floor in state.altitude.storeys:
        if s_floor != level.z_floor and abs(s_floor - level.z_floor) < tolerance:
            level.z_floor = s_floor


def track_storey(state: EstimatorState, t: float, alt: AltitudeEstimate, ekf: PoseEkf) -> float:
    """3. The storey the laser is in (its floor height, m), switching the map level to it."""
    z_laser = ekf.p[2] + state.log_data.laser.t_body_laser[2]
    floor = _storey_below(state, z_laser)
    _note_ceiling(state, alt, floor)
    floor = _enter_through_shaft(state, t, floor, z_laser)
    _select_level(state, floor)
    return floor


def project_scan(state: EstimatorState, ranges: NDArray[np.float64], R_tilt: NDArray[np.float64],
                 alt: AltitudeEstimate, floor: float, ekf: PoseEkf) -> NDArray[np.float64]:
    """4. The 2.5D scan ``(M, 2)``: wall points, levelled, floor and ceiling hits removed.

    In a shaft the beams below/above see the other storeys' floors, so the floor and ceiling of
    the storey the laser is in bound the walls too.
    """
    cfg = state.cfg
    storey_floor = floor + (cfg.slab_thickness if state.altitude.is_provisional(floor) else 0.0)
    floor_p = max(alt.floor_level, storey_floor)
    ceiling_p = min(alt.ceiling_level if np.isfinite(alt.ceiling_level) else np.inf,
                    state.storey_ceiling.get(floor, np.inf))
    return project_25d(ranges, state.log_data.laser, R_tilt, ekf.p[2], floor_p,
                       ceiling_p if np.isfinite(ceiling_p) else np.nan, cfg.projection)


def match_scan(state: EstimatorState, k: int, pts: NDArray[np.float64], ekf: PoseEkf) -> MatchResult:
    """5. ICP of the 2.5D scan against the level map, from the fusion's guess (timed)."""
    guess = state.fusion.guess(state, ekf, k)
    t0 = time.perf_counter()
    match = state.scan_map.match(pts, guess)
    state.t_icp += time.perf_counter() - t0
    return match


def fuse_scan_match(state: EstimatorState, t: float, match: MatchResult, ekf: PoseEkf) -> bool:
    """6. An accepted scan match into the pose (its covariance floored); whether it was used."""
    if not match.accepted:
        return False
    cov = match_covariance(state.cfg, match)
    used = state.fusion.fuse_match(state, ekf, t, match, cov)
    state.xy_icp, state.yaw_icp = match.xytheta[:2], match.xytheta[2]
    return used


def match_covariance(cfg: EstimatorConfig, match: MatchResult) -> NDArray[np.float64]:
    """``(3, 3)`` covariance of ``(x, y, ψ)`` with which an accepted match reaches the filter (floored)."""
    if match.covariance is not None:
        cov = match.covariance
    else:
        cov = np.diag([cfg.fallback_icp_sigma_xy**2, cfg.fallback_icp_sigma_xy**2,
                       cfg.fallback_icp_sigma_yaw**2])
    return cov + np.diag([cfg.min_icp_sigma_xy**2, cfg.min_icp_sigma_xy**2, cfg.min_icp_sigma_yaw**2])


def insert_keyframe(state: EstimatorState, k: int, pts: NDArray[np.float64], match: MatchResult, used: bool,
                    ekf: PoseEkf) -> bool:
    """7. The scan as a keyframe of the level map (the first scans of a level seed it); with
    ``keyframe_lag`` it waits for the matches after it, and those whose wait is over enter the map."""
    pose_now = np.array([ekf.p[0], ekf.p[1], ekf.yaw])
    scan_map = state.scan_map
    if scan_map.active.target is None:
        return scan_map.maybe_insert(pts, pose_now, force=True)
    lag = state.cfg.keyframe_lag
    if lag > 0:
        insert_pending(state, last=k, due=k - lag)
    if not (match.accepted and used):
        return False
    if lag <= 0:
        return scan_map.maybe_insert(pts, pose_now)
    last = state.pending[-1].xytheta if state.pending and state.pending[-1].level == scan_map.current else None
    if scan_map.is_keyframe_pose(pose_now, last):
        state.pending.append(PendingKeyframe(k=k, points=pts, xytheta=pose_now, level=scan_map.current))
    return False


def insert_pending(state: EstimatorState, last: int, due: int) -> None:
    """The waiting keyframes of scans up to ``due`` into the map, their heading refined by the
    matches up to scan ``last``; those of a level the UAV has left are dropped."""
    assert state.heading is not None, "keyframe_lag > 0 records the headings"
    while state.pending and state.pending[0].k <= due:
        key = state.pending.pop(0)
        if key.level != state.scan_map.current:
            log.debug("scan %d: keyframe dropped, the UAV left its map level", key.k)
            continue
        pose = np.array([key.xytheta[0], key.xytheta[1], state.heading.smoothed(key.k, last)])
        if state.scan_map.maybe_insert(key.points, pose, force=True):
            state.diagnostics.flags["keyframe"][key.k] = True


def process_scan(state: EstimatorState, k: int, t: float) -> None:
    """All blocks for scan ``k`` at time ``t``, in the order of the block diagram."""
    ranges = state.log_data.ranges[k]
    R_tilt = predict_with_imu(state, t)
    alt = measure_altitude(state, t, ranges, R_tilt)
    ekf = fuse_altitude(state, t, alt)
    floor = track_storey(state, t, alt, ekf)
    pts = project_scan(state, ranges, R_tilt, alt, floor, ekf)
    match = match_scan(state, k, pts, ekf)
    prior = (ekf.yaw, float(ekf.P[8, 8])) if state.heading is not None else None
    used = fuse_scan_match(state, t, match, ekf)
    if state.heading is not None and prior is not None:
        measured = (float(match.xytheta[2]), float(match_covariance(state.cfg, match)[2, 2])) if used else None
        state.heading.store(k, prior, (ekf.yaw, float(ekf.P[8, 8])), measured)
    keyframe = insert_keyframe(state, k, pts, match, used, ekf)
    state.diagnostics.store(k, ekf, ScanOutcome(altitude=alt, match=match, used=used, keyframe=keyframe,
                                                n_points=len(pts), level=state.scan_map.current))


# -- after the flight -------------------------------------------------------------------------

def close_loops(state: EstimatorState) -> tuple[list[LevelGraphOutcome], float]:
    """8. Loop closures and pose-graph optimisation of every map level; outcomes and seconds."""
    t0 = time.perf_counter()
    graphs = optimise_level_graphs(state.scan_map, state.cfg.loop_closure)
    return graphs, time.perf_counter() - t0


def _result(state: EstimatorState, elapsed: float, cpu: float, scans: int | None = None) -> EstimatorResult:
    """Close the loops and collect trajectory, diagnostics and timings (of the first ``scans`` scans:
    all of them unless the run was stopped)."""
    n_done = len(state.log_data.scan_times) if scans is None else scans
    if state.pending:  # the last keyframes, refined by the matches there are
        insert_pending(state, last=n_done - 1, due=n_done - 1)
    graphs, t_graph = close_loops(state)
    times = state.log_data.scan_times[:scans]
    v = {k: col[: len(times)] for k, col in state.diagnostics.values.items()}
    R = matrix_from_euler_zyx(v["roll"], v["pitch"], v["yaw"])
    T = se3_from_rotation_translation(R, np.column_stack([v["x"], v["y"], v["z"]]))
    flight_s = float(times[-1] - times[0])
    timings = {"estimator_s": elapsed, "icp_s": state.t_icp, "pose_graph_s": t_graph, "flight_s": flight_s,
               "real_time_factor": flight_s / max(elapsed, 1e-9), "filter_resets": state.resets,
               "estimator_cpu_s": cpu, "real_time_factor_cpu": flight_s / max(cpu, 1e-9)}
    return EstimatorResult(trajectory=Trajectory(times.copy(), T),
                           diagnostics=state.diagnostics.as_dict(times), storeys=list(state.altitude.storeys), scan_map=state.scan_map, timings=timings,
                           config=state.cfg, graphs=graphs)


def run_estimator(log_data: UavLog, config: EstimatorConfig | None = None,
                  progress: Progress | None = None, stop: Callable[[], bool] | None = None) -> EstimatorResult:
    """Estimate the 6-DoF pose of the UAV at every scan of ``log_data``.

    Parameters
    ----------
    log_data
        The flight's sensor streams (starting at rest on the ground, floor in view).
    config
        Estimator settings (defaults: :class:`EstimatorConfig`).
    progress
        Told the scans done every 200 scans.
    stop
        Asked after every scan; when it answers true the run ends there and the result holds the
        scans processed so far (Ctrl-C in ``posekit fly``).

    Returns
    -------
    EstimatorResult
    """
    cfg = config or EstimatorConfig()
    state = start_estimator(log_data, cfg)
    times = log_data.scan_times
    n = len(times)
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    done = 0
    for k, t in enumerate(times):
        process_scan(state, k, t)
        done = k + 1
        if k % _PROGRESS_EVERY == 0:
            report(progress, k, n)
        if stop is not None and stop() and done < n:
            log.warning("stopped after scan %d of %d", done, n)
            break
    report(progress, done, n)
    elapsed = time.perf_counter() - t_start
    cpu = time.process_time() - cpu_start
    return _result(state, elapsed, cpu, done)
