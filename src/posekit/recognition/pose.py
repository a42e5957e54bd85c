"""Pose hypotheses, ICP refinement and verification (design §4.6.3–4.6.4).

A matched view gives a 6-DoF guess: the roll axes (ray to the centroid, or the mean normal)
of the view and of the cluster are rotated onto +z, the CRH correlation gives the roll θ
about it, and the centroids fix the translation::

    R_camera_view = R_s⁻¹ · Rz(θ) · R_v,   t = c_s − R_camera_view · c_v,
    T_camera_object = T_camera_view · T_view_model

Each roll peak is one hypothesis. ICP (point-to-plane, :func:`posekit.registration.icp_3d`)
registers the view's points (object frame) to the cluster. Verification: ``inlier_fraction``
= posed model points within ``inlier_distance`` of the cluster, ``explained_fraction`` =
cluster points within that distance of the posed fused model; MSE = mean squared distance of
the inliers (m²), as the design's table 5.5–5.9.

:func:`verify_visible` is the occlusion-aware form used by the pipeline: the model points
are those of the fused model a camera at the origin sees at the hypothesised pose (not the
training view's, which was seen from up to a view spacing away), and the points hidden by
other objects (:class:`~posekit.recognition.occlusion.OccluderDepth`) are left out of the
inlier fraction; ``visible_fraction`` is the share left in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from posekit.recognition.crh import rotation_to_z, rotation_z
from posekit.recognition.occlusion import OccluderDepth
from posekit.recognition.pipeline_config import VisibilityConfig
from posekit.recognition.views import CameraModel, render_points

__all__ = ["Verification", "initial_pose", "transform", "verify", "verify_visible", "visible_model_points"]


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a ``(4, 4)`` transform to ``(N, 3)`` points."""
    return points @ T[:3, :3].T + T[:3, 3]


def initial_pose(c_scene: np.ndarray, R_scene_axis: np.ndarray, c_view: np.ndarray,
                 R_view_axis: np.ndarray, roll: float, T_view_model: np.ndarray) -> np.ndarray:
    """``T_camera_object`` (4, 4) of one hypothesis (see the module notes)."""
    R = R_scene_axis.T @ rotation_z(roll) @ R_view_axis
    T_cam_view = np.eye(4)
    T_cam_view[:3, :3] = R
    T_cam_view[:3, 3] = c_scene - R @ c_view
    return T_cam_view @ T_view_model


def visible_model_points(model_points: np.ndarray, T_camera_object: np.ndarray,
                         pixel: float = 0.002, config: VisibilityConfig | None = None) -> np.ndarray:
    """The fused model points (object frame) a camera at the origin would see at
    ``T_camera_object``, by the splat z-buffer of :func:`~posekit.recognition.views.render_points`
    with pixels of about ``pixel`` metres at the object (render settings ``config``, default
    :class:`~posekit.recognition.pipeline_config.VisibilityConfig`)."""
    cfg = config or VisibilityConfig()
    pc = transform(T_camera_object, model_points)
    c = pc.mean(axis=0)
    dist = float(np.linalg.norm(c))
    radius = float(np.linalg.norm(pc - c, axis=1).max())
    if dist <= radius:  # camera inside the object's sphere: nothing sensible to cull
        return model_points
    T_virtual = np.eye(4)
    T_virtual[:3, :3] = rotation_to_z(c)
    width = int(np.clip(np.ceil(2 * cfg.margin * radius / pixel), cfg.min_width, cfg.max_width))
    fov = float(np.degrees(2 * np.arctan(cfg.margin * radius / (dist - radius))))
    view = render_points(model_points, T_virtual @ T_camera_object,
                         CameraModel(width, width, min(fov, cfg.max_fov_deg)),
                         depth_tolerance=cfg.depth_tolerance * pixel)
    return model_points[view.index]


@dataclass(frozen=True)
class Verification:
    """Geometric cues of a posed hypothesis (see the module notes)."""

    inlier_fraction: float
    explained_fraction: float
    mse: float
    n_model: int
    n_scene: int
    visible_fraction: float = 1.0

    def passes(self, min_inlier: float, min_explained: float, min_visible: float = 0.0) -> bool:
        return (self.inlier_fraction >= min_inlier and self.explained_fraction >= min_explained
                and self.visible_fraction >= min_visible)

    @property
    def score(self) -> float:
        """``inlier_fraction × explained_fraction`` (1 for a model that fits its cluster)."""
        return self.inlier_fraction * self.explained_fraction


def verify(model_points_camera: np.ndarray, scene_points: np.ndarray, inlier_distance: float,
           scene_tree: cKDTree | None = None, model_tree_object: cKDTree | None = None,
           T_camera_object: np.ndarray | None = None) -> Verification:
    """Score posed model points (camera frame) against a scene cluster (camera frame).

    ``model_tree_object`` (a k-d tree over the fused model in the object frame) and
    ``T_camera_object`` give the explained fraction against the full model; without them the
    posed points themselves are used."""
    tree = scene_tree if scene_tree is not None else cKDTree(scene_points)
    d, _ = tree.query(model_points_camera, k=1, distance_upper_bound=inlier_distance)
    inl = np.isfinite(d)
    if model_tree_object is not None and T_camera_object is not None:
        q = transform(np.linalg.inv(T_camera_object), scene_points)
        ds, _ = model_tree_object.query(q, k=1, distance_upper_bound=inlier_distance)
    else:
        ds, _ = cKDTree(model_points_camera).query(scene_points, k=1, distance_upper_bound=inlier_distance)
    mse = float(np.mean(d[inl] ** 2)) if inl.any() else float("inf")
    return Verification(float(inl.mean()) if len(inl) else 0.0, float(np.isfinite(ds).mean()) if len(ds) else 0.0,
                        mse, len(model_points_camera), len(scene_points))


def verify_visible(model_points_object: np.ndarray, T_camera_object: np.ndarray, cluster_points: np.ndarray,
                   inlier_distance: float, cluster_tree: cKDTree, model_tree_object: cKDTree, *,
                   pixel: float, occluders: OccluderDepth | None = None,
                   occlusion_margin: float | None = None, unclustered_tree: cKDTree | None = None,
                   visibility: VisibilityConfig | None = None) -> Verification:
    """Occlusion-aware verification (see the module notes).

    Parameters
    ----------
    model_points_object
        ``(M, 3)`` fused model points (object frame, m), e.g. voxelised to the scene's leaf.
    T_camera_object
        The hypothesis (4, 4).
    cluster_points, cluster_tree
        The scene cluster (camera frame, m) and its k-d tree.
    model_tree_object
        k-d tree over the full fused model (object frame) for the explained fraction.
    pixel
        Render pixel (m) of the visibility test.
    occluders, occlusion_margin
        Depth of the other clusters and how far (m, default 2 × ``inlier_distance``) behind
        it a model point counts as hidden.
    unclustered_tree
        k-d tree over the object points that no cluster kept (fragments below the minimum
        cluster size, camera frame): a model point off the cluster but within
        ``inlier_distance`` of one of them is neither inlier nor outlier (the scene saw
        something there, the segmentation cut it off — e.g. a handle 3.5 cm from the body of
        the LM-O can, split off by the missing pixels between them), so it is left out like a
        hidden point.
    visibility
        Settings of the visibility render (default
        :class:`~posekit.recognition.pipeline_config.VisibilityConfig`).
    """
    vis = visible_model_points(model_points_object, T_camera_object, pixel=pixel, config=visibility)
    pc = transform(T_camera_object, vis)
    if occluders is not None:
        hidden = occluders.occluded(pc, 2 * inlier_distance if occlusion_margin is None else occlusion_margin)
        seen = pc[~hidden]
    else:
        seen = pc
    d, _ = cluster_tree.query(seen, k=1, distance_upper_bound=inlier_distance)
    inl = np.isfinite(d)
    if unclustered_tree is not None and not inl.all():
        du, _ = unclustered_tree.query(seen[~inl], k=1, distance_upper_bound=inlier_distance)
        keep = np.ones(len(seen), dtype=bool)
        keep[np.flatnonzero(~inl)[np.isfinite(du)]] = False
        seen, d, inl = seen[keep], d[keep], inl[keep]
    q = transform(np.linalg.inv(T_camera_object), cluster_points)
    ds, _ = model_tree_object.query(q, k=1, distance_upper_bound=inlier_distance)
    mse = float(np.mean(d[inl] ** 2)) if inl.any() else float("inf")
    return Verification(float(inl.mean()) if len(inl) else 0.0, float(np.isfinite(ds).mean()) if len(ds) else 0.0,
                        mse, len(seen), len(cluster_points), len(seen) / max(len(pc), 1))
