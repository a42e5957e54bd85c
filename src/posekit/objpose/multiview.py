"""Several views at known camera poses -> fused candidates (:class:`CandidateMap`) -> 6-D poses.

Design 003 §5: the rover segments every image, projects the segmentation onto a discretised
ground map, fuses the views over time so that one-off false detections fade, and only then
estimates the full pose of each candidate. :func:`estimate_poses_multiview` does that:

1. each view's depth is back-projected (every ``stride``-th pixel) into the world frame with
   its ``T_world_camera`` and fused, with its foreground mask, into a :class:`CandidateMap`
   on the world xy plane (z up, REP-103);
2. for every candidate, each view's foreground pixels whose world xy lies within
   ``region_factor * model.radius`` of the candidate centre form that view's object region;
   the view with the most such pixels (the most complete look at the object) gives the pose
   through :func:`~posekit.objpose.pipeline.estimate_pose`; when that pose fails, the next
   views in that order are tried (``view_tries`` in all) and the best result is kept;
3. the pose, mapped into every other view that sees the candidate (at least ``min_points``
   region points), must put its points on the model surface as well: the smallest of those
   on-surface fractions is the *agreement*, and with ``require_agreement`` a pose that another
   view contradicts is marked invalid with the reason;
4. a valid pose that every view agrees with is refined by ICP on the region points of all
   views together (world frame: a fuller view of the surface than any one view), kept when
   the views' mean on-surface fraction does not drop and they all still agree
   (``refine_all_views``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse, transform_points
from posekit.objpose.candidates import Candidate, CandidateMap
from posekit.objpose.models import ObjectModel
from posekit.objpose.pipeline import ObjectPose, PoseConfig, _icp, estimate_pose, points_from_mask
from posekit.objpose.subsample import stratified_subset
from posekit.objpose.validation import surface_fraction
from posekit.types.camera import CameraIntrinsics
from posekit.util.progress import Progress, report

__all__ = ["CandidatePose", "MultiViewConfig", "MultiViewResult", "View", "estimate_poses_multiview",
           "fuse_views"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class View:
    """One registered depth image (m, 0 = hole), its foreground ``mask`` (same size, bool) and
    the camera pose ``T_world_camera`` (4, 4) (world z up)."""

    depth: np.ndarray
    mask: np.ndarray
    camera: CameraIntrinsics
    T_world_camera: np.ndarray

    def __post_init__(self) -> None:
        if np.shape(self.depth) != np.shape(self.mask):
            raise DataError(f"view depth {np.shape(self.depth)} and mask {np.shape(self.mask)} differ in size")
        if np.shape(self.T_world_camera) != (4, 4) or not np.isfinite(self.T_world_camera).all():
            raise DataError(f"view T_world_camera must be a finite (4, 4) matrix, got shape "
                            f"{np.shape(self.T_world_camera)}")


@dataclass(frozen=True)
class MultiViewConfig:
    """Settings of :func:`estimate_poses_multiview` (m)."""

    resolution: float = 0.02          #: ground-map cell size
    p_detect: float = 0.8             #: sensor model of the candidate map (see :class:`CandidateMap`)
    p_false_alarm: float = 0.2
    min_fraction: float = 0.3         #: foreground share that makes a seen cell a hit
    p_candidate: float = 0.7
    min_cells: int = 2
    stride: int = 2                   #: use every stride-th pixel (rows and columns) for the map
    max_range: float = 4.0            #: ignore depth beyond this
    margin: float = 0.1               #: padding of the automatic map extent
    region_factor: float = 1.2        #: object region radius, in model radii, about a candidate
    require_agreement: bool = True
    refine_all_views: bool = True     #: ICP of the validated pose on all views' region points
    view_tries: int = 3               #: views tried per candidate (most region pixels first) until one validates
    pose: PoseConfig = field(default_factory=PoseConfig)


@dataclass(frozen=True, kw_only=True)
class CandidatePose:
    """A fused candidate and the pose estimated for it.

    ``pose.T_camera_model`` is in the camera of ``views[view_index]`` (after the refinement on
    all views, when it was kept); ``T_world_model`` the same pose in the world frame; ``agreement`` the smallest on-surface fraction of the other
    views' region points under that pose (NaN when no other view sees the candidate) and
    ``views_seen`` how many views had at least ``min_points`` region points.
    """

    candidate: Candidate
    view_index: int
    pose: ObjectPose
    T_world_model: np.ndarray | None
    agreement: float
    views_seen: int
    valid: bool
    reason: str

    def to_dict(self) -> dict:
        return {"xy_world_m": self.candidate.xy.tolist(), "probability": self.candidate.probability,
                "cells": self.candidate.cells, "view": self.view_index, "valid": self.valid, "reason": self.reason,
                "agreement": None if not np.isfinite(self.agreement) else self.agreement,
                "views_seen": self.views_seen,
                "T_world_model": None if self.T_world_model is None else self.T_world_model.tolist(),
                "pose": self.pose.to_dict()}


@dataclass(frozen=True, kw_only=True)
class MultiViewResult:
    """The fused map, its candidates (most probable first) and one pose per candidate."""

    candidate_map: CandidateMap
    poses: list[CandidatePose]
    timings: dict[str, float]

    @property
    def valid_poses(self) -> list[CandidatePose]:
        return [p for p in self.poses if p.valid]


def _world_points(view: View, stride: int, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Back-projected pixels of one view (every stride-th), world frame, and their labels."""
    depth = np.asarray(view.depth, dtype=np.float64)[::stride, ::stride]
    mask = np.asarray(view.mask, dtype=bool)[::stride, ::stride]
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0) & (depth < max_range))
    z = depth[v, u]
    cam = view.camera
    uu, vv = u * stride, v * stride
    pts = np.stack([(uu - cam.cx) / cam.fx * z, (vv - cam.cy) / cam.fy * z, z], axis=1)
    return transform_points(np.asarray(view.T_world_camera, dtype=np.float64), pts), mask[v, u]


def fuse_views(views: list[View], config: MultiViewConfig | None = None, *,
               origin_xy: tuple[float, float] | None = None, size_xy: tuple[float, float] | None = None,
               progress: Progress | None = None) -> CandidateMap:
    """Fuse the views' foreground masks into a :class:`CandidateMap` on the world xy plane.

    Without ``origin_xy``/``size_xy`` (m) the map covers the back-projected points of all
    views plus ``config.margin``.
    """
    cfg = config or MultiViewConfig()
    if not views:
        raise DataError("multi-view fusion needs at least one view")
    clouds = [_world_points(v, max(1, cfg.stride), cfg.max_range) for v in views]
    if origin_xy is None or size_xy is None:
        xy = np.concatenate([c[0][:, :2] for c in clouds])
        if len(xy) == 0:
            raise DataError(f"no view has valid depth below {cfg.max_range} m: nothing to map")
        lo, hi = xy.min(0) - cfg.margin, xy.max(0) + cfg.margin
        origin_xy, size_xy = (float(lo[0]), float(lo[1])), (float(hi[0] - lo[0]), float(hi[1] - lo[1]))
    cmap = CandidateMap(origin_xy, size_xy, cfg.resolution, p_detect=cfg.p_detect,
                        p_false_alarm=cfg.p_false_alarm, min_fraction=cfg.min_fraction)
    for k, (pts, fg) in enumerate(clouds):
        cmap.update(pts, fg)
        report(progress, k + 1, len(views))
    return cmap


def _region_mask(view: View, centre_xy: np.ndarray, radius: float, max_range: float) -> np.ndarray:
    """The view's foreground pixels whose world xy lies within ``radius`` of ``centre_xy``."""
    mask = np.asarray(view.mask, dtype=bool)
    depth = np.asarray(view.depth, dtype=np.float64)
    out = np.zeros_like(mask)
    v, u = np.nonzero(mask & np.isfinite(depth) & (depth > 0) & (depth < max_range))
    if len(v) == 0:
        return out
    z = depth[v, u]
    cam = view.camera
    pts = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], axis=1)
    xy = transform_points(np.asarray(view.T_world_camera, dtype=np.float64), pts)[:, :2]
    near = np.linalg.norm(xy - centre_xy, axis=1) <= radius
    out[v[near], u[near]] = True
    return out


def _pose_in_view(model: ObjectModel, views: list[View], regions: list[np.ndarray], counts: list[int], best: int,
                  cand: Candidate, seen: int, cfg: MultiViewConfig, rng: np.random.Generator) -> CandidatePose:
    """Pose of the candidate from view ``best``, checked against the other views."""
    min_points = cfg.pose.validation.min_points
    view = views[best]
    pose = estimate_pose(model, view.depth, regions[best], view.camera, cfg.pose, rng=rng)
    T_world_model = None
    agreement = np.nan
    valid, reason = pose.valid, pose.reason
    if pose.T_camera_model is not None:
        T_world_model = np.asarray(view.T_world_camera, dtype=np.float64) @ pose.T_camera_model
        clouds = []                                     # (view index, camera-frame region points)
        for k, (v, reg) in enumerate(zip(views, regions, strict=True)):
            if counts[k] < min_points:
                continue
            pts = points_from_mask(v.depth, reg, v.camera, erode_px=cfg.pose.erode_px, max_depth=cfg.pose.max_depth)
            if len(pts) < min_points:
                continue
            if len(pts) > cfg.pose.max_points:
                pts = pts[stratified_subset(pts, cfg.pose.max_points, rng)]  # as estimate_pose does
            clouds.append((k, pts))

        def on_surface(T_wm: np.ndarray, skip: int | None) -> list[float]:
            w = cfg.pose.validation.surface_width
            return [surface_fraction(model, pts, se3_inverse(np.asarray(views[k].T_world_camera)) @ T_wm, w)
                    for k, pts in clouds if k != skip]

        min_frac = cfg.pose.validation.min_inlier_fraction
        fracs = on_surface(T_world_model, best)
        agreement = float(min(fracs)) if fracs else np.nan
        if valid and cfg.require_agreement and fracs and agreement < min_frac:
            valid = False
            reason = (f"another view disagrees: only {100 * agreement:.0f}% of its points lie on the "
                      f"model surface (< {100 * min_frac:.0f}%)")
        if valid and cfg.refine_all_views and len(clouds) > 1:
            # every view agrees: ICP of all their region points (world frame) to the model, a
            # fuller surface than one view; kept when the views' mean on-surface fraction holds
            t0 = time.perf_counter()
            world = np.concatenate([transform_points(views[k].T_world_camera, pts) for k, pts in clouds])
            if len(world) > cfg.pose.max_points * 2:
                world = world[stratified_subset(world, cfg.pose.max_points * 2, rng)]
            T_ref, _, _ = _icp(model, world, T_world_model, cfg.pose, rng)
            ref_fracs = on_surface(T_ref, best)
            if (np.mean(on_surface(T_ref, None)) >= np.mean(on_surface(T_world_model, None))
                    and (not ref_fracs or min(ref_fracs) >= min_frac)):
                T_world_model = T_ref
                agreement = float(min(ref_fracs)) if ref_fracs else np.nan
                T_cm = se3_inverse(np.asarray(view.T_world_camera, dtype=np.float64)) @ T_ref
                own = [pts for k, pts in clouds if k == best]
                frac = (surface_fraction(model, own[0], T_cm, cfg.pose.validation.surface_width) if own
                        else pose.inlier_fraction)
                pose = replace(pose, T_camera_model=T_cm, inlier_fraction=frac)
            pose = replace(pose, timings={**pose.timings, "multiview_icp": time.perf_counter() - t0})
    return CandidatePose(candidate=cand, view_index=best, pose=pose, T_world_model=T_world_model, agreement=agreement,
                         views_seen=seen, valid=valid, reason=reason)


def estimate_poses_multiview(model: ObjectModel, views: list[View], config: MultiViewConfig | None = None, *,
                             origin_xy: tuple[float, float] | None = None,
                             size_xy: tuple[float, float] | None = None,
                             rng: np.random.Generator | None = None,
                             progress: Progress | None = None) -> MultiViewResult:
    """Candidates fused over ``views`` and the 6-D pose of ``model`` at each (see module doc)."""
    cfg = config or MultiViewConfig()
    rng = np.random.default_rng(0) if rng is None else rng
    t0 = time.perf_counter()
    cmap = fuse_views(views, cfg, origin_xy=origin_xy, size_xy=size_xy)
    timings = {"fusion": time.perf_counter() - t0}
    cands = cmap.candidates(cfg.p_candidate, cfg.min_cells)
    radius = cfg.region_factor * model.radius
    min_points = cfg.pose.validation.min_points
    out: list[CandidatePose] = []
    t1 = time.perf_counter()
    for ci, cand in enumerate(cands):
        regions = [_region_mask(v, cand.xy, radius, cfg.pose.max_depth) for v in views]
        counts = [int(r.sum()) for r in regions]
        seen = sum(c >= min_points for c in counts)
        best: CandidatePose | None = None
        # the view that sees most of the candidate first; the next ones while the pose fails
        for vi in np.argsort(counts)[::-1][: max(1, cfg.view_tries)]:
            vi = int(vi)
            if best is not None and counts[vi] < min_points:
                break
            cp = _pose_in_view(model, views, regions, counts, vi, cand, seen, cfg, rng)
            if best is None or (cp.valid, cp.pose.inlier_fraction) > (best.valid, best.pose.inlier_fraction):
                best = cp
            if best.valid:
                break
        assert best is not None
        out.append(best)
        report(progress, ci + 1, len(cands))
    timings["poses"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    if not cands:
        log.info("no candidate above p = %.2f after %d views", cfg.p_candidate, len(views))
    return MultiViewResult(candidate_map=cmap, poses=out, timings=timings)
