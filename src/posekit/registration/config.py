"""Settings of the ICP pipeline: one frozen dataclass per step, nested in :class:`IcpConfig`.

Every tuning constant of the registration lives here (not buried in code), so a YAML file
loaded with :func:`posekit.config.load_config` can change any of them::

    from posekit.config import load_config
    from posekit.registration import IcpConfig
    cfg = load_config(IcpConfig, {"metric": "point_to_point", "search": {"backend": "kdtree"}})

The steps follow the seven-step ICP of the UAV design: preprocess, search (matching),
weighting, rejection, error metric, minimiser, convergence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

__all__ = [
    "ConvergenceConfig",
    "CovarianceConfig",
    "IcpConfig",
    "MinimizerConfig",
    "PreprocessConfig",
    "RejectionConfig",
    "SearchConfig",
    "WeightingConfig",
]

Metric = Literal["auto", "point_to_point", "point_to_line", "point_to_plane", "gicp"]


@dataclass(frozen=True)
class PreprocessConfig:
    """Step 1: cleaning and reduction of both clouds.

    Attributes
    ----------
    min_range, max_range
        Range gate (m) on the distance of each point from its own frame's origin (the sensor).
        ``max_range=None`` keeps every finite point.
    voxel_size
        Voxel-grid downsampling cell (m); one centroid per occupied cell. 0 turns it off.
        Applied to the source; the target is downsampled at ``target_voxel_size``.
    target_voxel_size
        Voxel cell for the target (m); ``None`` uses ``voxel_size``.
    angular_step
        Keep every ``angular_step``-th point (scan order); 1 keeps all.
    normal_neighbors
        Neighbours (including the point) used by the PCA normal of each target point
        (``None``: 5 in 2D, 10 in 3D).
    normal_radius
        Neighbours farther than this (m) are not used for the normal; a point left with
        fewer than 2 (2D) / 3 (3D) neighbours gets no normal and is not matched by
        point-to-line/plane. ``None``: no radius limit.
    min_points
        Fewer valid points than this in either cloud raise :class:`~posekit.errors.DataError`.
    """

    min_range: float = 0.0
    max_range: float | None = None
    voxel_size: float = 0.0
    target_voxel_size: float | None = None
    angular_step: int = 1
    normal_neighbors: int | None = None
    normal_radius: float | None = None
    min_points: int = 10


@dataclass(frozen=True)
class SearchConfig:
    """Step 2: nearest-neighbour matching.

    Attributes
    ----------
    backend
        ``"boxing"`` (Chetverikov 1991 grid), ``"kdtree"`` (scipy cKDTree), ``"brute"``
        (all pairs, for tests) or ``"auto"``: the faster one in ``bench/icp.py`` — with the
        numba engine boxing (its compiled query beats the k-d tree on intel scans and on the
        3D LiDAR pair; in 3D only while the grid stays small), otherwise the k-d tree (3-7x
        faster than the numpy boxing query), see
        :data:`posekit.registration.target.DEFAULT_SEARCH_COMPILED`.
    max_distance
        Largest distance (m) at which a target point can be a partner at all; the box size of
        the boxing structure. Must cover the initial error.
    box_size
        Side of a box (m) for boxing; ``None`` uses ``max_distance`` (the design's 2D×2D
        neighbourhood fits in the 3×3 boxes).
    max_boxes
        Upper bound on boxes per axis; if the cloud is too large the box side grows.
    workers
        Threads for k-d tree queries and normal estimation (scipy ``workers``; -1: all
        cores). 1 is fastest for 2D scans; large 3D clouds gain from more.
    """

    backend: Literal["auto", "boxing", "kdtree", "brute"] = "auto"
    max_distance: float = 1.0
    box_size: float | None = None
    max_boxes: int = 1024
    workers: int = 1


@dataclass(frozen=True)
class WeightingConfig:
    """Step 3: per-pair weights before the robust kernel.

    ``uniform``: all 1. ``distance``: ``1 - d / max_distance`` (closer pairs count more).
    ``normal_compatibility``: ``max(0, n_s·n_t)`` (needs source normals; pairs whose normals
    disagree by more than ``normal_max_angle`` are dropped).

    ``target_count_prior`` c > 0 also weighs a pair by ``N / (N + c)``, N the returns behind its
    target point (a target built with ``point_counts``, e.g. a map of running means; a target
    without counts is not affected).  A map point averaged from N returns has 1/N the variance
    of one, so the pair's residual variance is σ²(1 + c/N): c = 1 when the scan and each map
    return are equally noisy, a larger c when a point's first returns also carry the pose error
    of the keyframes that added them.  0 turns it off.
    """

    kind: Literal["uniform", "distance", "normal_compatibility"] = "uniform"
    normal_max_angle: float = 0.7853981633974483
    target_count_prior: float = 0.0


@dataclass(frozen=True)
class RejectionConfig:
    """Step 4: pair rejection.

    ``none``: keep every pair found within ``search.max_distance``. ``fixed``: drop pairs
    farther than ``max_distance``. ``trimmed``: keep the ``trim_fraction`` closest pairs.
    ``median``: drop pairs farther than ``median_factor`` × the median distance (never below
    ``min_distance``). ``adaptive``: KISS-ICP's threshold 3σ, σ from the model deviation of
    the previous registrations (see :class:`~posekit.registration.rejection.AdaptiveThreshold`);
    for a single registration ``initial_sigma`` is used.
    """

    kind: Literal["none", "fixed", "trimmed", "median", "adaptive"] = "none"
    max_distance: float = 0.5
    trim_fraction: float = 0.9
    median_factor: float = 3.0
    min_distance: float = 0.05
    initial_sigma: float = 0.3
    min_motion: float = 0.1
    max_sensor_range: float = 30.0


@dataclass(frozen=True)
class MinimizerConfig:
    """Step 6: minimisation.

    ``method``: ``svd`` (closed-form Umeyama/Kabsch, point-to-point only), ``gauss_newton``
    or ``auto`` (SVD for point-to-point, Gauss–Newton otherwise). ``kernel``: robust kernel
    of the Gauss–Newton IRLS weights, ``kernel_scale`` its scale (m).
    """

    method: Literal["auto", "svd", "gauss_newton"] = "auto"
    kernel: Literal["none", "huber", "cauchy", "tukey"] = "cauchy"
    kernel_scale: float = 0.2


@dataclass(frozen=True)
class ConvergenceConfig:
    """Step 7: explicit stop rules (any one stops the loop).

    Attributes
    ----------
    max_iterations
        Hard cap; hitting it means *not converged*.
    translation_tol, rotation_tol
        Converged when one update moves less than these (m, rad) ...
    relative_cost_tol
        ... or when the weighted cost decreases by less than this fraction with the same
        pairs (and the step is below 100× the tolerances).
    max_oscillation
        When the pose returns (every matrix entry within 10× the smaller tolerance) to where
        it was 2–4 iterations earlier while the steps are below this (m or rad), the
        correspondences cycle and no further iteration helps: converged. (Larger cycles run
        into ``max_iterations``.)
    degeneracy_ratio
        Gauss–Newton updates leave out eigen-directions of the Hessian (scaled to metres by
        the RMS source range) weaker than this fraction of the strongest, so an unobservable
        direction (corridor) keeps its initial value instead of drifting; 0 (default) turns
        it off — on real scans it also freezes weak-but-real directions in early iterations
        (0.02 lost 12 % of the exact recoveries on intel scans), so enable it where the
        initial guess is trustworthy (odometry) and corridors are expected.
    min_pairs
        Fewer accepted pairs than this stop the loop as not converged.
    inlier_distance
        A final pair whose error (normal distance, or distance for point-to-point) is within
        this (m) is an inlier: ``fitness`` = inliers / source points, ``rmse`` over inliers.
    min_fitness
        A final inlier fraction below this marks the result not converged (catches wrong
        local minima: on intel scans the wrong minima of a 0.5 m / 15° recovery test left
        16–51 % inliers, every converged consecutive-scan match ≥ 80 %).
    """

    max_iterations: int = 50
    translation_tol: float = 1e-6
    rotation_tol: float = 1e-6
    relative_cost_tol: float = 0.0
    max_oscillation: float = 1e-3
    degeneracy_ratio: float = 0.0
    min_pairs: int = 6
    inlier_distance: float = 0.1
    min_fitness: float = 0.6


@dataclass(frozen=True)
class CovarianceConfig:
    """Censi (2007) covariance of the result.

    ``sigma``: measurement noise (m, one standard deviation) of both clouds; ``enabled``
    turns the computation off (``result.covariance is None``). ``noise_model``: ``range``
    (noise along each beam, i.e. on the range reading; both clouds in their sensor frames) or
    ``isotropic`` (σ on every coordinate, e.g. for a local-map target or downsampled clouds).

    Degeneracy: the Hessian is scaled to metres (rotations × the RMS point range) and every
    eigen-direction whose eigenvalue is below ``degeneracy_ratio`` × the largest is declared
    unobservable (a corridor along its axis). The noise-driven Censi covariance says nothing
    about such a direction — the estimate simply stays near the initial guess — so
    ``degenerate_variance`` (m²; ``None``: the search reach squared, the largest initial error
    ICP can absorb) is added along it and ``result.degenerate`` is set.
    """

    enabled: bool = True
    sigma: float = 0.01
    noise_model: Literal["range", "isotropic"] = "range"
    degeneracy_ratio: float = 0.02
    degenerate_variance: float | None = None


@dataclass(frozen=True)
class IcpConfig:
    """Every setting of :func:`~posekit.registration.icp_2d` / :func:`~posekit.registration.icp_3d`.

    ``metric``: ``point_to_point``, ``point_to_line`` (2D, Censi's PL-ICP error),
    ``point_to_plane`` (3D), ``gicp`` (3D generalized ICP with every point's covariance
    plane-regularised about its PCA normal, both clouds, as small_gicp; no Censi covariance) or ``auto`` (point-to-line in 2D,
    point-to-plane in 3D).

    ``engine``: ``numpy`` (the reference implementation), ``numba`` (compiled inner loops —
    the 2D ICP loop, the boxing search, PCA normals, GICP normal equations — from the
    optional extra ``fast``; see :mod:`posekit.registration.compiled` for what they
    cover — the rest runs numpy) or ``auto`` (numba when installed). Both engines give the
    same answers to rounding; with numba the ``auto`` search is boxing.
    """

    metric: Metric = "auto"
    engine: Literal["auto", "numba", "numpy"] = "auto"
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    weighting: WeightingConfig = field(default_factory=WeightingConfig)
    rejection: RejectionConfig = field(default_factory=RejectionConfig)
    minimizer: MinimizerConfig = field(default_factory=MinimizerConfig)
    convergence: ConvergenceConfig = field(default_factory=ConvergenceConfig)
    covariance: CovarianceConfig = field(default_factory=CovarianceConfig)
