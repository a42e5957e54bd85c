"""Settings of 2D graph SLAM (:func:`posekit.slam.pipeline.run_slam`), with defaults in code."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from posekit.errors import ConfigError
from posekit.graph.robust import ROBUST_METHODS
from posekit.mapping.occupancy_grid import OccupancyGridConfig
from posekit.odometry.config import OdometryConfig
from posekit.registration.config import (
    ConvergenceConfig,
    CovarianceConfig,
    IcpConfig,
    RejectionConfig,
    SearchConfig,
)

__all__ = ["BackendConfig", "CorrelativeConfig", "KeyframeConfig", "LoopClosureConfig", "SlamConfig",
           "local_check_icp_config", "refinement_icp_config"]


def refinement_icp_config() -> IcpConfig:
    """Point-to-line ICP for the refinement: 0.3 m reach, trimmed outliers, Censi covariance on.

    The default of :attr:`LoopClosureConfig.icp` and :attr:`KeyframeConfig.refine_icp`, and the
    registration of the SLAM evaluation (:mod:`posekit.slam.evaluate`).
    """
    return IcpConfig(
        metric="point_to_line",
        search=SearchConfig(backend="auto", max_distance=0.3),
        rejection=RejectionConfig(kind="median", median_factor=3.0, min_distance=0.05),
        convergence=ConvergenceConfig(max_iterations=30, translation_tol=1e-4, rotation_tol=1e-4,
                                      min_fitness=0.3, max_oscillation=0.005, inlier_distance=0.1),
        covariance=CovarianceConfig(enabled=True),
    )


def local_check_icp_config() -> IcpConfig:
    """:func:`refinement_icp_config` without the Censi covariance (cheaper): the local check's ICP."""
    icp = refinement_icp_config()
    return replace(icp, covariance=replace(icp.covariance, enabled=False))


@dataclass(frozen=True)
class KeyframeConfig:
    """When a scan becomes a pose-graph node, and the noise of the edges between nodes.

    Attributes
    ----------
    translation, rotation
        A scan becomes a keyframe when the local-map odometry moved more than this (m) or
        turned more than this (rad) since the last keyframe.
    min_valid_points
        Scans with fewer valid returns never become keyframes (their poses still come from
        the odometry chain).
    sigma_xy_base, sigma_xy_per_m
        Standard deviation (m) of an odometry edge's translation: ``base + per_m * distance``.
    sigma_theta_base, sigma_theta_per_rad, sigma_theta_per_m
        Standard deviation (rad) of its rotation: ``base + per_rad * |dθ| + per_m * distance``.
    max_time_gap
        Consecutive scans further apart than this (s) are reported as a time gap.
    refine_edges
        Re-measure each odometry edge by point-to-line ICP of the new keyframe's scan against the
        scans of the previous ``refine_nodes`` keyframes (current estimates), started from the
        odometry edge.  The ICP pose replaces the edge's measurement when it converges with an
        inlier fraction of at least ``refine_min_fitness``, is not degenerate and lies within
        ``refine_max_shift_xy`` (m) / ``refine_max_shift_theta`` (rad) of the odometry edge.  Off
        by default: on the whole logs it changed the relation error by -0.003 m (fr079), +0.0001 m
        (intel) and +0.009 m (CSAIL, though -0.0007 m on ICP-verified relations) for 6 s of CPU
        on intel; in corridors it also moves edges along the corridor.
    refine_icp
        The ICP of ``refine_edges`` (default :func:`refinement_icp_config`: point-to-line, 0.3 m
        reach, Censi covariance on, which flags corridors).
    interpolate_scans
        Pose of a scan between two keyframes: the keyframe's optimised pose composed with the
        odometry motion since it *and* a share (by distance travelled) of the correction the
        back-end applied to the edge to the next keyframe (False: the keyframe pose and the
        odometry motion only).
    interpolation_rotation_weight
        Metres of path one radian of turning counts for when the share of that correction is
        measured (``translation + weight * |rotation|`` per scan).
    """

    translation: float = 0.5
    rotation: float = 0.4
    min_valid_points: int = 30
    sigma_xy_base: float = 0.01
    sigma_xy_per_m: float = 0.05
    sigma_theta_base: float = 0.005
    sigma_theta_per_rad: float = 0.05
    sigma_theta_per_m: float = 0.01
    max_time_gap: float = 5.0
    refine_edges: bool = False
    refine_nodes: int = 3
    refine_min_fitness: float = 0.6
    refine_max_shift_xy: float = 0.5
    refine_max_shift_theta: float = 0.35
    refine_icp: IcpConfig = field(default_factory=refinement_icp_config)
    interpolate_scans: bool = True
    interpolation_rotation_weight: float = 0.5


@dataclass(frozen=True)
class CorrelativeConfig:
    """Multi-resolution correlative scan matching (branch and bound, as in Cartographer).

    Attributes
    ----------
    resolution
        Cell size of the likelihood grid (m).
    sigma
        Width (m) of the Gaussian likelihood around each submap point.
    depth
        Levels of the branch-and-bound tree: the coarsest level steps ``2**depth`` cells.
    max_points
        The scan is subsampled to at most this many points (evenly, by index).
    max_range
        Points farther than this (m) from the sensor are dropped; also sets the angular step
        ``acos(1 - res² / (2 r²))`` with ``r`` the farthest remaining point.
    min_angular_step
        Smallest angular step (rad).
    min_points
        Fewer scan points within ``max_range`` than this raise :class:`~posekit.errors.DataError`.
    submap_margin
        Submap points farther than ``max_range + window + submap_margin`` (m, per axis) from the
        window's centre are left out of the likelihood grid (they can never score).
    engine
        ``"auto"``: the compiled branch and bound (:mod:`posekit.slam.correlative_kernels`) when
        numba imports, else the numpy loop; ``"numba"`` / ``"numpy"`` force one (the same search).
    """

    resolution: float = 0.05
    sigma: float = 0.05
    depth: int = 5
    max_points: int = 200
    max_range: float = 15.0
    min_angular_step: float = 0.004
    min_points: int = 3
    submap_margin: float = 1.0
    engine: str = "auto"

    def __post_init__(self) -> None:
        if self.min_points < 1:
            raise ConfigError(f"correlative.min_points must be >= 1, got {self.min_points}")


@dataclass(frozen=True)
class LoopClosureConfig:
    """Candidates, verification and refinement of loop closures.

    Attributes
    ----------
    enabled
        Search for loop closures at all.
    min_node_gap
        Only nodes at least this many keyframes older than the new one are candidates.
    min_path_length
        ... and at least this far back along the path (m).
    sigma_gate
        A candidate is an older node whose estimated distance to the new node is below
        ``search_radius + sigma_gate * σ``, σ the relative translation uncertainty along the
        graph's most certain path, growing with the loop's length
        (:func:`posekit.slam.loop_candidates.path_uncertainty`); the rotation window is
        ``sigma_gate`` times the relative rotation uncertainty.
    lever_arm
        Distance (m) at which an edge's rotation noise is turned into translation variance when
        the most certain path is chosen (:func:`~posekit.slam.loop_candidates.path_uncertainty`).
    search_radius
        Base distance (m) within which older nodes are candidates.
    max_window_xy, min_window_xy
        Half-size (m) of the correlative search window (``sigma_gate * σ`` clipped to these).  8 m:
        wide enough for the drift of a few hundred metres of laser odometry; on intel, fr079
        and mit-csail it changed no result and no time against 4 m (their windows stay smaller).
    max_window_theta, min_window_theta
        Half-size (rad) of its angular window.
    max_candidates
        At most this many candidates (nearest first) are verified per new node.
    every_n_nodes
        Search only at every n-th new node (speed).
    submap_nodes
        The submap of a candidate joins the scans of the nodes within this many keyframes of it.
    source_nodes
        The new node's scan is joined with those of this many previous keyframes.
    min_score
        Smallest accepted correlative score (mean likelihood of the scan points, 0..1).
    max_ambiguity, ambiguity_radius
        Reject when a translation ``ambiguity_radius`` to twice that (m) away from the best pose
        scores more than ``max_ambiguity`` times the best score (the scan slides along a corridor).
    icp
        The ICP refinement of a correlative match (default :func:`refinement_icp_config`).
    min_icp_fitness
        Smallest accepted ICP inlier fraction of the refinement.
    max_icp_shift_xy, max_icp_shift_theta
        Largest accepted difference (m, rad) between the correlative and the ICP pose.
    reject_degenerate
        Reject closures whose ICP Hessian is degenerate (a corridor).
    sigma_xy, sigma_theta
        Standard deviations (m, rad) of an accepted closure's edge.
    skip_after_accept
        After an accepted closure, skip this many new nodes before searching again.
    reverse_check
        Verify an accepted closure the other way round too: the candidate's scans against the
        new node's recent submap, in a small window (``reverse_window_xy``, ``reverse_window_theta``)
        around the inverse closure; both must pass and agree within ``reverse_max_xy`` (m) and
        ``reverse_max_theta`` (rad).  Catches matches that only fit one-sided (repetitive rooms).
    local_check
        Re-fit an accepted closure by ICP of the same scans against only the candidate's own scan
        and its ``local_check_nodes`` neighbours on each side, started from the closure; when
        that converges with an inlier fraction of at least ``local_min_fitness`` more than
        ``local_max_xy`` (m) / ``local_max_theta`` (rad) away, the closure is rejected (it was
        fitted to a submap that is itself bent, a compromise between inconsistent scans).  Too
        little overlap to converge leaves the closure as it is.
    local_check_icp
        The ICP of the local check (default :func:`local_check_icp_config`: the refinement's
        without the covariance).
    direct_chi2
        A verified closure whose χ² at the current estimate (with its own information) is at most
        this enters the robust back-end at once; a larger one (the end of a long loop, where a
        correct closure looks like an outlier until it has pulled the graph) waits for a second
        closure that agrees with it (:mod:`posekit.slam.closure_gate`).  76 is where the
        max-mixture back-end's null component takes over with its defaults.
    confirm_nodes
        A waiting closure is dropped when no agreeing closure is verified within this many
        further keyframes.
    confirm_max_xy, confirm_max_theta
        Two closures agree when their cycle through the current estimates is within these (m, rad).
    confirm_window_xy, confirm_window_theta
        Half-size (m, rad) of the correlative window searched around the pose a waiting closure
        predicts for each new keyframe (older nodes within ``search_radius`` of that pose are the
        candidates).
    """

    enabled: bool = True
    min_node_gap: int = 20
    min_path_length: float = 8.0
    sigma_gate: float = 3.0
    lever_arm: float = 3.0
    search_radius: float = 2.0
    max_window_xy: float = 8.0
    min_window_xy: float = 1.0
    max_window_theta: float = 0.5
    min_window_theta: float = 0.2
    max_candidates: int = 2
    every_n_nodes: int = 1
    submap_nodes: int = 6
    source_nodes: int = 2
    min_score: float = 0.65
    max_ambiguity: float = 0.9
    ambiguity_radius: float = 0.3
    icp: IcpConfig = field(default_factory=refinement_icp_config)
    min_icp_fitness: float = 0.5
    max_icp_shift_xy: float = 0.15
    max_icp_shift_theta: float = 0.05
    reject_degenerate: bool = True
    sigma_xy: float = 0.03
    sigma_theta: float = 0.01
    skip_after_accept: int = 0
    reverse_check: bool = False
    reverse_window_xy: float = 0.3
    reverse_window_theta: float = 0.1
    reverse_max_xy: float = 0.1
    reverse_max_theta: float = 0.03
    local_check: bool = True
    local_check_nodes: int = 2
    local_min_fitness: float = 0.5
    local_max_xy: float = 0.08
    local_max_theta: float = 0.025
    local_check_icp: IcpConfig = field(default_factory=local_check_icp_config)
    direct_chi2: float = 76.0
    confirm_nodes: int = 15
    confirm_max_xy: float = 0.15
    confirm_max_theta: float = 0.05
    confirm_window_xy: float = 0.5
    confirm_window_theta: float = 0.1


@dataclass(frozen=True)
class BackendConfig:
    """Robust pose-graph back-end.

    Attributes
    ----------
    robust
        Robust method for loop edges (one of :data:`posekit.graph.robust.ROBUST_METHODS`;
        max-mixtures by default).
    optimize_every
        Re-optimise incrementally after this many new loop closures (and at the end).
    iterations
        Gauss-Newton iterations per incremental re-optimisation.
    rel_tol
        An incremental re-optimisation stops when a step lowers the cost by less than this
        fraction (:attr:`posekit.graph.solver.SolverOptions.rel_tol`).
    final_iterations
        Iterations of the final optimisation.
    """

    robust: str = "max_mixture"
    optimize_every: int = 1
    iterations: int = 5
    rel_tol: float = 1e-4
    final_iterations: int = 30

    def __post_init__(self) -> None:
        if self.robust not in ROBUST_METHODS:
            raise ConfigError(f"backend.robust must be one of {', '.join(ROBUST_METHODS)}, got {self.robust!r}")


def _default_grid() -> OccupancyGridConfig:
    return OccupancyGridConfig(resolution=0.05)


@dataclass(frozen=True)
class SlamConfig:
    """Every setting of 2D graph SLAM.

    Attributes
    ----------
    odometry
        Local-map laser odometry (the front end; the rover's Algorithm 1).
    keyframes, correlative, loop, backend
        See :class:`KeyframeConfig`, :class:`CorrelativeConfig`, :class:`LoopClosureConfig`,
        :class:`BackendConfig`.
    grid
        Occupancy grid of the final map (re-rendered from the optimised poses).
    map_every_scan
        Render the map from every scan (True) or from the keyframes only (False).
    """

    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    correlative: CorrelativeConfig = field(default_factory=CorrelativeConfig)
    loop: LoopClosureConfig = field(default_factory=LoopClosureConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    grid: OccupancyGridConfig = field(default_factory=_default_grid)
    map_every_scan: bool = False
