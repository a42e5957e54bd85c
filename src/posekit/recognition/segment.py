"""Scene preprocessing and segmentation: the configured filters in order, the dominant plane,
then Euclidean clusters (design §4.6.1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from posekit.recognition.clustering import euclidean_clusters
from posekit.recognition.filters import (
    finite_rows,
    pass_through,
    radius_outlier_removal,
    statistical_outlier_removal,
    voxel_grid,
)
from posekit.recognition.pipeline_config import FilterStep, SegmentationConfig
from posekit.recognition.plane import PlaneResult, fit_dominant_plane

__all__ = ["Segmentation", "apply_filters", "segment_scene"]


def apply_filters(points: np.ndarray, steps: tuple[FilterStep, ...]) -> np.ndarray:
    """Run the filter steps in order on ``(N, 3)`` points; returns the filtered points."""
    pts = np.asarray(points, dtype=np.float64)
    finite = finite_rows(pts)
    if not finite.all():
        pts = np.compress(finite, pts, axis=0)
    for s in steps:
        if s.kind == "voxel_grid":
            pts, _ = voxel_grid(pts, s.leaf, mode=s.mode)
        elif s.kind == "pass_through":
            pts = pts[pass_through(pts, s.axis, s.min, s.max, negative=s.negative)]
        elif s.kind == "radius_outlier":
            pts = pts[radius_outlier_removal(pts, s.radius, s.min_neighbors)]
        elif s.kind == "statistical_outlier":
            pts = pts[statistical_outlier_removal(pts, s.mean_k, s.std_mul)]
    return pts


@dataclass(frozen=True)
class Segmentation:
    """``points`` (N, 3) after filtering; ``plane`` (None when not searched, falsy when none
    found); ``object_points`` the non-plane points; ``clusters`` index arrays into
    ``object_points``, largest first; ``n_too_large`` clusters dropped for their size."""

    points: np.ndarray
    plane: PlaneResult | None
    object_points: np.ndarray
    clusters: list[np.ndarray]
    n_too_large: int
    notes: list[str] = field(default_factory=list)


def segment_scene(points: np.ndarray, cfg: SegmentationConfig, rng: np.random.Generator) -> Segmentation:
    """Remove the dominant plane (if configured and found) and cluster the rest."""
    notes: list[str] = []
    plane = None
    obj = points
    if cfg.remove_plane and len(points) >= 3:
        plane = fit_dominant_plane(points, cfg.plane_threshold, max_iterations=cfg.plane_iterations,
                                   min_inliers=cfg.plane_min_inliers, rng=rng)
        if plane:
            dist = plane.distances(points)
            keep = dist > max(cfg.plane_threshold, cfg.plane_margin)
            if not cfg.above_plane_only:
                keep |= dist < -max(cfg.plane_threshold, cfg.plane_margin)
            obj = points[keep]
        else:
            notes.append(f"no dominant plane: {plane.reason}; clustering all points")
    clusters, too_large = euclidean_clusters(obj, cfg.cluster_tolerance, min_size=cfg.min_cluster_size,
                                             max_size=cfg.max_cluster_size) if len(obj) else ([], 0)
    if too_large:
        notes.append(f"{too_large} cluster(s) above max_cluster_size={cfg.max_cluster_size} points ignored")
    return Segmentation(points, plane, obj, clusters, too_large, notes)
