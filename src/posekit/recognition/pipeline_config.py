"""Settings of the recognition pipeline (training and recognition), loadable from YAML.

The scene filters are a list applied **in the order given** (design §4.1: "algorithm type and
order of execution")::

    filters:
      - {kind: pass_through, axis: z, min: 0.3, max: 1.6}
      - {kind: voxel_grid, leaf: 0.005, mode: centroid}
      - {kind: statistical_outlier, mean_k: 20, std_mul: 2.0}
    segmentation: {plane_threshold: 0.01, cluster_tolerance: 0.02, min_cluster_size: 100}
    matching: {descriptor: esf, metric: l1, sweep_objects: 3}   # sweep_objects: 0 -> k-NN views (k: 5)

Load with ``posekit.config.load_config(RecognitionConfig, "pipeline.yaml")``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

__all__ = ["FilterStep", "IcpStageConfig", "MatchingConfig", "NormalConfig", "PoseConfig",
           "RecognitionConfig", "SegmentationConfig", "TrainingConfig", "VerificationConfig",
           "VisibilityConfig", "default_filters"]


@dataclass(frozen=True)
class FilterStep:
    """One scene filter. ``kind`` picks the filter; the other fields are its parameters.

    ``voxel_grid``: ``leaf`` (m), ``mode`` centroid|centre. ``pass_through``: ``axis``,
    ``min``, ``max`` (m), ``negative``. ``radius_outlier``: ``radius`` (m), ``min_neighbors``.
    ``statistical_outlier``: ``mean_k``, ``std_mul``.
    """

    kind: Literal["voxel_grid", "pass_through", "radius_outlier", "statistical_outlier"]
    leaf: float = 0.005
    mode: Literal["centroid", "centre"] = "centroid"
    axis: Literal["x", "y", "z"] = "z"
    min: float = float("-inf")
    max: float = float("inf")
    negative: bool = False
    radius: float = 0.02
    min_neighbors: int = 5
    mean_k: int = 20
    std_mul: float = 2.0


def default_filters() -> tuple[FilterStep, ...]:
    return (FilterStep(kind="voxel_grid", leaf=0.005),)


@dataclass(frozen=True)
class NormalConfig:
    """Normals: ``k`` nearest neighbours, or ``radius`` (m) when set (wins over ``k``)."""

    k: int = 15
    radius: float | None = None


@dataclass(frozen=True)
class SegmentationConfig:
    """Dominant plane (RANSAC) then Euclidean clustering.

    ``remove_plane``: off for scenes without a support. ``plane_margin`` (m): points up to
    this far above the plane are also removed (touching the table). ``above_plane_only``:
    keep only points on the sensor side of the plane. ``max_cluster_size`` ``None``: no limit.
    """

    remove_plane: bool = True
    plane_threshold: float = 0.01
    plane_iterations: int = 1000
    plane_min_inliers: int = 500
    plane_margin: float = 0.0
    above_plane_only: bool = True
    cluster_tolerance: float = 0.02
    min_cluster_size: int = 100
    max_cluster_size: int | None = 25000


@dataclass(frozen=True)
class MatchingConfig:
    """Descriptor and k-NN view retrieval. ``backend`` brute|kdtree (k-d tree: L1/L2 only).
    ``per_object``: besides the ``k`` nearest views, the ``per_object`` nearest views of every
    object (brute force) give hypotheses too, so an object whose views all rank behind
    another object's still gets verified (0: off, the design's plain k-NN).
    ``sweep_objects``: when > 0, the view sweep (:mod:`~posekit.recognition.hypotheses`)
    replaces the k nearest views: the ``sweep_objects`` objects whose nearest view is nearest
    get hypotheses from **every** one of their views, ranked per object by the prescore; the
    descriptor then picks the objects and their order, the geometry the viewpoint (0: the
    design's k-NN views, with ``k`` and ``per_object``). ``sweep_fallback_score``: when no
    hypothesis of those objects passes verification with at least this score, the remaining
    objects are swept too and the better fit kept (the descriptor ranked the glue of one
    LM-O scene last of 8; correct detections there scored ≥ 0.9, wrong ones ≤ 0.4; 0: only
    when none passes, above 1: always every object)."""

    descriptor: Literal["vfh", "esf", "cvfh"] = "esf"
    cvfh_tolerance: float = 0.015
    metric: Literal["l1", "l2", "chi2"] = "l1"
    k: int = 5
    per_object: int = 1
    backend: Literal["brute", "kdtree"] = "brute"
    esf_samples: int = 20000
    sweep_objects: int = 3
    sweep_fallback_score: float = 0.8


@dataclass(frozen=True)
class PoseConfig:
    """Initial poses: centroid + axis alignment + CRH roll peaks (``max_roll_peaks`` per k-NN
    view; ``sweep_rolls`` per view in the view sweep). ``prescore_cell`` (m): the cell of the
    distance grids the view sweep's prescore reads. ``align_hypotheses``: per object, that
    many of the sweep's best (by the initial prescore) get ``align_iterations`` batched
    point-to-point ICP iterations on ``align_points`` of their probe points (an even stride)
    and are ranked again (0: off)."""

    roll_axis: Literal["view_ray", "mean_normal"] = "view_ray"
    max_roll_peaks: int = 5
    roll_peak_ratio: float = 0.8
    phase_only: bool = False
    sweep_rolls: int = 3
    prescore_cell: float = 0.005
    align_hypotheses: int = 32
    align_iterations: int = 3
    align_points: int = 64


@dataclass(frozen=True)
class IcpStageConfig:
    """ICP refinement of the hypotheses, coarse to fine, then a fine stage for the winner.

    Per hypothesis, ICP registers ``source_points`` points of the matched view (an even
    stride through them) to the voxelised cluster in stages: the reach of stage ``i`` is
    ``schedule[i] × max_distance`` (m). Stage 0 is a probe of ``probe_iterations`` with
    ``probe_metric`` (point-to-point by default: its closed-form step stays stable from the
    20–40° errors of a coarse view match, where a point-to-plane Gauss–Newton step
    overshoots), the later stages ``metric`` (point-to-point: the lean loop of
    :mod:`~posekit.recognition.refine`; point-to-plane: :func:`posekit.registration.icp_3d`); a
    hypothesis with fewer than half the required inliers (within 2 × the inlier distance)
    after it is rejected without further work. The later stages share ``iterations``; a
    stage ends early when an update moves less than ``tolerance`` (m and rad).
    ``max_hypotheses``: per cluster, only the hypotheses whose initial pose puts
    ``prescore_points`` view points closest to the cluster (mean distance, truncated at
    ``max_distance``) are refined — with the k-NN views; the view sweep refines
    ``per_object_hypotheses`` per candidate object instead, in rounds.
    The winner gets a final stage: at most ``fine_max_points`` of the full-resolution scene
    points around it (an even stride) registered point-to-plane onto the fused model (object
    frame; pairs within ``fine_max_distance``, ``fine_iterations``) — scene to model, so a
    partial cluster (cut by the image border, occluded) does not pull the pose;
    a hypothesis that verifies with a score from ``polish_min_score`` up to the acceptance
    score gets the same stage on its cluster's points before it is judged (above 1: never).

    ``min_pairs``: the pairs an ICP stage needs within its reach (fewer: the stage failed);
    ``normal_neighbors``: the neighbours of the normals of the point-to-plane targets.
    The probe stage's early rejection counts the source points within ``probe_check_factor`` ×
    ``verification.inlier_distance`` of the cluster and needs ``probe_min_inlier_factor`` ×
    ``verification.min_inlier_fraction`` of them. The polish needs ``polish_min_points`` scene
    points; the winner's final stage takes the full-resolution points within
    ``fine_crop_factor`` × ``fine_max_distance`` of the box around cluster and posed model, and
    its pose is kept when the inlier fraction drops by at most ``fine_max_inlier_drop``.
    """

    enabled: bool = True
    max_hypotheses: int = 6
    per_object_hypotheses: int = 4
    probe_iterations: int = 8
    probe_metric: Literal["point_to_point", "point_to_plane"] = "point_to_point"
    metric: Literal["point_to_point", "point_to_plane"] = "point_to_point"
    max_distance: float = 0.02
    iterations: int = 20
    schedule: tuple[float, ...] = (1.0, 0.5, 0.25)
    source_points: int = 120
    tolerance: float = 1e-5
    prescore_points: int = 64
    fine_max_distance: float = 0.005
    fine_iterations: int = 15
    fine_max_points: int = 1000
    polish_min_score: float = 0.4
    min_pairs: int = 6
    normal_neighbors: int = 10
    probe_check_factor: float = 2.0
    probe_min_inlier_factor: float = 0.5
    polish_min_points: int = 10
    fine_crop_factor: float = 2.0
    fine_max_inlier_drop: float = 0.05


@dataclass(frozen=True)
class VisibilityConfig:
    """The splat z-buffer that finds the fused model points visible at a hypothesised pose
    (:func:`~posekit.recognition.pose.visible_model_points`): a virtual camera looking at the
    posed model's centre, its field of view ``margin`` × the model's radius about the centre
    (at most ``max_fov_deg``), ``2 × margin × radius / pixel`` pixels across (clipped to
    ``min_width``–``max_width``), a point visible within ``depth_tolerance`` × the pixel of
    the nearest surface."""

    margin: float = 1.2
    min_width: int = 16
    max_width: int = 600
    max_fov_deg: float = 170.0
    depth_tolerance: float = 2.0


@dataclass(frozen=True)
class VerificationConfig:
    """Hypothesis verification: a model point is an inlier within ``inlier_distance`` (m) of
    the scene cluster; a cluster point is explained within the same distance of the posed
    model. A hypothesis is kept when both fractions reach their minimum.

    ``occlusion_aware``: the model points are those of the fused model visible from the
    sensor at the hypothesised pose, and those hidden behind the object points of the scene
    (more than ``inlier_distance``) do not count
    (:func:`~posekit.recognition.pose.verify_visible`); at least ``min_visible_fraction`` of
    the visible model must remain. Off: the matched view's points are scored as they are
    (:func:`~posekit.recognition.pose.verify`). ``select``: among the hypotheses that pass,
    keep the highest ``score`` (inlier × explained fraction, ties by MSE) or, as the design,
    the minimum ``mse``. ``accept_score``: a cluster's remaining hypotheses are skipped once
    one passes with at least this score (above 1: refine them all; 0.95 rather than 0.9:
    on one LM-O scene the can turned by 180° about its axis verified at 0.93, its true pose,
    found by a later hypothesis, at 0.99). ``visibility``: the render of the visible model."""

    enabled: bool = True
    inlier_distance: float = 0.005
    min_inlier_fraction: float = 0.6
    min_explained_fraction: float = 0.6
    occlusion_aware: bool = True
    min_visible_fraction: float = 0.3
    accept_score: float = 0.95
    select: Literal["score", "mse"] = "score"
    visibility: VisibilityConfig = field(default_factory=VisibilityConfig)


@dataclass(frozen=True)
class RecognitionConfig:
    """Everything ``posekit recognize`` does, in order. ``max_median_range`` (m): a scene whose
    median point range is larger is refused as "probably millimetres" (mixed units), the median
    taken over an even sample of about ``units_check_points`` points. ``max_extent_factor``: a
    cluster more than this × the largest model diameter across is not matched.
    ``default_leaf`` (m): the scene's voxel leaf (verification, occlusion cells) when no
    ``voxel_grid`` filter sets one (the training default). ``optical_axis``: the sensor's
    viewing direction in its frame (:mod:`.sensor_frame`): ``plus_z``, ``minus_z`` (OpenGL /
    PCL-visualiser clouds) or ``auto`` (−z when no sensor pose or ``VIEWPOINT`` says otherwise
    and at least ``min_axis_fraction`` of the points have z < 0). ``units``: the scene cloud's units
    (``m``, ``cm``, ``mm``), or ``auto``: mm when the median range exceeds ``max_median_range``
    and, read as mm, lies within ``mm_median_range`` (m; else the scene is refused: give
    ``--units``); the scene is scaled to metres, poses come out in metres. ``size_warning_factor`` /
    ``min_model_size`` (m): a trained model larger than this × the scene's extent, smaller than
    ``min_model_size``, or (nothing detected) this × smaller than the clusters is reported as
    implausible (wrong units?)."""

    filters: tuple[FilterStep, ...] = field(default_factory=default_filters)
    normals: NormalConfig = field(default_factory=NormalConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    icp: IcpStageConfig = field(default_factory=IcpStageConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)
    seed: int = 0
    max_median_range: float = 50.0
    mm_median_range: tuple[float, float] = (0.1, 20.0)
    units_check_points: int = 20000
    max_extent_factor: float = 1.5
    default_leaf: float = 0.005
    optical_axis: Literal["auto", "plus_z", "minus_z"] = "auto"
    min_axis_fraction: float = 0.95
    units: Literal["auto", "m", "cm", "mm"] = "auto"
    size_warning_factor: float = 5.0
    min_model_size: float = 0.005


@dataclass(frozen=True)
class TrainingConfig:
    """Training views. ``units``: "m", "mm", "cm" or "auto" (mm when the model's bounding box
    diagonal exceeds ``auto_mm_above`` units). ``level``/``kind``/``drop_nadir``: see
    :func:`~posekit.recognition.views.icosphere_viewpoints` (level 2 vertices, drop_nadir:
    the design's 161 views). ``distance_factor``: camera distance = factor × the model's
    bounding radius. ``voxel`` (m): view clouds are downsampled like the scene (use the same
    leaf as the scene's voxel filter). A rendered sample is visible within ``depth_tolerance``
    × the model's pixel (at least ``min_depth_tolerance``, m) of the nearest surface; the CVFH
    regions of a view grow within ``cvfh_tolerance_factor`` × ``voxel``; the fused model of a
    mesh (or of a point model of more than ``fuse_thin_above`` points) is thinned to a voxel
    grid of ``voxel / fused_voxel_divisor``."""

    kind: Literal["vertices", "faces"] = "faces"
    level: int = 1
    drop_nadir: bool = False
    width: int = 150
    height: int = 150
    fov_deg: float = 57.0
    distance_factor: float = 3.0
    surface_samples: int = 60000
    voxel: float = 0.005
    units: Literal["auto", "m", "mm", "cm"] = "auto"
    auto_mm_above: float = 5.0
    min_view_points: int = 30
    normals: NormalConfig = field(default_factory=NormalConfig)
    esf_samples: int = 20000
    seed: int = 0
    depth_tolerance: float = 2.0
    min_depth_tolerance: float = 0.002
    cvfh_tolerance_factor: float = 3.0
    fused_voxel_divisor: float = 2.5
    fuse_thin_above: int = 50000
