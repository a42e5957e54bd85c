"""Pose of simple coloured objects (design 003 §5): models, Scaling Series, ICP, validation.

Public API::

    from posekit.objpose import BoxModel, CylinderModel, PointModel, model_from_spec
    from posekit.objpose import ColourModel, segment, estimate_pose, PoseConfig

    colours = ColourModel.fit(train_rgbs, train_masks)          # Lab histograms, threshold
    mask = segment(rgb, colours, crf_weight=2.0)                # graph cut with PyMaxflow
    pose = estimate_pose(model_from_spec("box:0.19x0.26x0.075"), depth_m, mask, camera)
    if pose:                                                    # validated
        T_camera_model = pose.T_camera_model

    # several views at known camera poses -> fused candidates -> a pose per candidate
    from posekit.objpose import View, estimate_poses_multiview
    result = estimate_poses_multiview(model, [View(depth_k, mask_k, camera, T_world_camera_k), ...])
    for cp in result.valid_poses:
        T_world_model = cp.T_world_model

Modules: :mod:`.models` (surface distance of boxes, cylinders, open cups, meshes/point
models), :mod:`.distance_field` (a mesh model's precomputed distance field, read by the
compiled kernel of :mod:`._field_kernels`), :mod:`.subsample` (voxel-stratified point
budgets), :mod:`.likelihood` (inlier-fraction measurement model, free-space check),
:mod:`.scaling_series` (annealed hierarchical particle filter), :mod:`.validation`,
:mod:`.segmentation` (Lab colour histogram back-projection, graph-cut CRF),
:mod:`.crf_learning` (Gabor features, learned unary/pairwise weights), :mod:`.crf_ssvm`
(structured-SVM learning of those weights, the default), :mod:`.candidates` (multi-view
candidate map), :mod:`.multiview` (views at known poses -> candidates -> poses),
:mod:`.scene_gen` (rendered scenes with exact ground truth), :mod:`.metrics` (symmetry-aware
pose errors), :mod:`.pipeline` (mask + depth -> pose), :mod:`.sizing` (box/cylinder sizes from
an object's points on a table).
"""

from posekit.objpose.candidates import Candidate, CandidateMap
from posekit.objpose.models import BoxModel, CylinderModel, ObjectModel, PointModel, model_from_spec
from posekit.objpose.multiview import (
    CandidatePose,
    MultiViewConfig,
    MultiViewResult,
    View,
    estimate_poses_multiview,
)
from posekit.objpose.pipeline import ObjectPose, PoseConfig, estimate_pose, estimate_pose_from_points
from posekit.objpose.segmentation import ColourModel, segment, segmentation_scores

__all__ = ["BoxModel", "Candidate", "CandidateMap", "CandidatePose", "ColourModel", "CylinderModel",
           "MultiViewConfig", "MultiViewResult", "ObjectModel", "ObjectPose", "PointModel", "PoseConfig", "View",
           "estimate_pose", "estimate_pose_from_points", "estimate_poses_multiview", "model_from_spec", "segment",
           "segmentation_scores"]
