"""The job of ``posekit obstacles``: obstacle distances from two images at known poses.

Features are matched between the images under the epipolar constraint of the known poses and
ranged by triangulation (or by the design's linear model, for level flight); an obstacle-free
waypoint and a path to it are chosen by the binary programme.  The results folder holds
``obstacles.png`` (image 2 with the ranged keypoints, the waypoint and the path), ``depth.png``
(the sparse depth spread to the keypoints' neighbourhood), ``path.txt``, ``obstacles.json``
(every point), ``metrics.json``, ``config.yml`` and ``status.json``.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from posekit.apps.camera_poses import PoseFrame, read_camera_poses
from posekit.apps.run_folder import finish_run, recorded_run
from posekit.errors import DataError
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.io.image_files import read_image
from posekit.io.opencv_calibration import read_camera_calibration
from posekit.results import ResultsDir
from posekit.util.atomic import atomic_write_bytes
from posekit.vision.annotate import draw_obstacles, encode_png
from posekit.vision.depth_map import depth_image
from posekit.vision.obstacle_linear import solve_design_model
from posekit.vision.path_selection import PathConfig, PathPlan, plan_path
from posekit.vision.sim_camera import R_BODY_CAMERA
from posekit.vision.two_view import TwoViewConfig, TwoViewResult, two_view_obstacles

__all__ = ["DistanceModel", "ObstaclesSettings", "ObstaclesSummary", "run_obstacles"]

#: How the keypoints are ranged: ``triangulation`` (``two_view.method``: optimal, dlt or
#: midpoint) or the design's linear model, ``design`` (eq. 3.5-3.8) or ``design_full``.
DistanceModel = Literal["triangulation", "design", "design_full"]


@dataclass(frozen=True, kw_only=True)
class ObstaclesSettings:
    """What ``config.yml`` of an obstacles run holds.

    Attributes
    ----------
    distance_model : how the keypoints are ranged (see :data:`DistanceModel`).
    pose_frame : what the poses file holds, ``body`` or ``camera`` poses.
    max_tilt_deg : the design's linear model assumes level flight: larger roll or pitch is an error.
    two_view : features, matching and triangulation.  path : waypoint and path selection.
    """

    distance_model: DistanceModel = "triangulation"
    pose_frame: PoseFrame = "body"
    max_tilt_deg: float = 2.0
    two_view: TwoViewConfig = field(default_factory=TwoViewConfig)
    path: PathConfig = field(default_factory=PathConfig)

    @property
    def method(self) -> str:
        """The ranging method by name: the triangulation method, or the linear model."""
        return self.two_view.method if self.distance_model == "triangulation" else self.distance_model


@dataclass(frozen=True, kw_only=True)
class ObstaclesSummary:
    """What an obstacles run found.

    Attributes
    ----------
    matches : matches kept after the epipolar check.  valid_points : those with a valid distance.
    distance_median_m, distance_nearest_m : of the valid points (``None`` without one).
    message : why no point is valid (empty otherwise).
    plan : the waypoint and path (``None`` without a valid point).
    results : the run folder.
    """

    matches: int
    valid_points: int
    distance_median_m: float | None
    distance_nearest_m: float | None
    message: str
    plan: PathPlan | None
    results: Path


@dataclass(frozen=True, kw_only=True)
class _Ranged:
    """Per-match world points, distances from camera 2, validity and why not."""

    points: np.ndarray
    distance: np.ndarray
    valid: np.ndarray
    reason: np.ndarray


@dataclass(frozen=True, kw_only=True)
class _Camera:
    """Camera matrix (3, 3) and OpenCV distortion coefficients."""

    K: np.ndarray
    dist: np.ndarray


def _triangulated(res: TwoViewResult, camera: _Camera, T: np.ndarray, settings: ObstaclesSettings) -> _Ranged:
    """The triangulated points of :func:`two_view_obstacles`."""
    return _Ranged(points=res.points_world, distance=res.distance, valid=res.valid, reason=res.reason)


def _design(res: TwoViewResult, camera: _Camera, T: np.ndarray, settings: ObstaclesSettings, *,
            method: str) -> _Ranged:
    """The design's linear model on the matches (level flight: roll and pitch below the limit)."""
    if not len(res.matches):
        return _triangulated(res, camera, T, settings)
    T_body_camera = np.block([[R_BODY_CAMERA, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
    T_body = T @ np.linalg.inv(T_body_camera)
    roll, pitch, yaw = euler_zyx_from_matrix(T_body[:, :3, :3])
    if np.max(np.abs(np.r_[roll, pitch])) > np.radians(settings.max_tilt_deg):
        raise DataError(f"the design's linear model assumes level flight (roll, pitch < {settings.max_tilt_deg:g} "
                        "deg); use distance_model: triangulation (--method optimal)")
    lin = solve_design_model(res.matches.pixels1, res.matches.pixels2, camera.K, T[0, :3, 3], T[1, :3, 3],
                             yaw[0], yaw[1], method=method)
    return _Ranged(points=lin.points_world, distance=lin.distance, valid=lin.valid, reason=lin.reason)


#: The ranging of each distance model.
_RANGING: dict[str, Callable[..., _Ranged]] = {
    "triangulation": _triangulated,
    "design": functools.partial(_design, method="design"),
    "design_full": functools.partial(_design, method="full"),
}


def _project(points: np.ndarray | None, T_world_camera: np.ndarray, camera: _Camera, *,
             min_depth: float = 0.05) -> np.ndarray | None:
    """Pixels (with distortion) of the world ``points`` in front of the camera, for the picture."""
    if points is None or len(points) == 0 or not np.all(np.isfinite(points)):
        return None
    T_cw = np.linalg.inv(T_world_camera)
    pc = points @ T_cw[:3, :3].T + T_cw[:3, 3]
    pc = pc[pc[:, 2] > min_depth]
    if len(pc) == 0:
        return None
    uv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return uv.reshape(-1, 2)


def _picture(image2: np.ndarray, pix2: np.ndarray, ranged: _Ranged, plan: PathPlan | None,
             T_world_camera2: np.ndarray, camera: _Camera) -> bytes:
    """Image 2 with the keypoints coloured by distance, the waypoint and the path (PNG)."""
    wp_px = path_px = None
    if plan is not None and plan.choice.valid:
        wp_px = _project(plan.waypoint_world[None], T_world_camera2, camera)
        path_px = _project(plan.path_world, T_world_camera2, camera)
    picture = draw_obstacles(image2, pix2, ranged.distance, valid=ranged.valid,
                             waypoint_px=None if wp_px is None else wp_px[0], path_px=path_px)
    return encode_png(picture)


def _depth_png(image2: np.ndarray, pix2: np.ndarray, ranged: _Ranged) -> bytes:
    """The sparse depth map of the valid keypoints, spread to their neighbourhood, in colour (PNG)."""
    depth = depth_image(pix2[ranged.valid], ranged.distance[ranged.valid], (image2.shape[1], image2.shape[0]))
    finite = np.isfinite(depth)
    scaled = np.zeros(depth.shape, np.uint8)
    scaled[finite] = np.clip(255 * (1 - depth[finite] / max(float(np.nanmax(depth)), 1e-9)), 1, 255).astype(np.uint8)
    coloured = cv2.applyColorMap(scaled, cv2.COLORMAP_JET)
    coloured[~finite] = 0
    return encode_png(coloured)


def _report(images: tuple[Path, Path], settings: ObstaclesSettings, res: TwoViewResult, ranged: _Ranged,
            pix2: np.ndarray, plan: PathPlan | None) -> dict:
    """The content of ``obstacles.json``."""
    ok = bool(np.any(ranged.valid))
    report = {
        "image1": str(images[0]), "image2": str(images[1]), "method": settings.method,
        "ok": ok, "message": res.message if not ok else "",
        "features": [len(res.features1), len(res.features2)], "match_stages": res.matches.stage_counts,
        "points": [{"pixel2": p, "point_world": x, "distance_m": d, "valid": bool(v), "reason": r}
                   for p, x, d, v, r in zip(pix2, ranged.points, ranged.distance, ranged.valid, ranged.reason)],
    }
    if plan is not None:
        report["waypoint"] = {"valid": plan.choice.valid, "reason": plan.choice.reason, "eta_m": plan.choice.eta,
                              "waypoint_world": plan.waypoint_world, "goal_world": plan.goal_world,
                              "cost": plan.choice.cost, "solver_s": plan.choice.seconds}
    return report


def _summary(res: TwoViewResult, ranged: _Ranged, message: str, plan: PathPlan | None,
             results: ResultsDir) -> ObstaclesSummary:
    n_valid = int(np.sum(ranged.valid))
    near = ranged.distance[ranged.valid]
    return ObstaclesSummary(matches=len(res.matches), valid_points=n_valid,
                            distance_median_m=float(np.median(near)) if n_valid else None,
                            distance_nearest_m=float(np.min(near)) if n_valid else None,
                            message=message, plan=plan, results=results.path)


def _metrics(summary: ObstaclesSummary) -> dict:
    plan = summary.plan
    return {"matches": summary.matches, "valid_points": summary.valid_points,
            "distance_median_m": summary.distance_median_m, "distance_nearest_m": summary.distance_nearest_m,
            "waypoint_valid": bool(plan is not None and plan.choice.valid),
            "waypoint_world": plan.waypoint_world if plan is not None and plan.choice.valid else None}


def _camera_poses(path: str | os.PathLike[str], frame: PoseFrame) -> np.ndarray:
    T = read_camera_poses(path, frame)
    if len(T) < 2:
        raise DataError(f"{path}: needs the poses of IMG1 and IMG2 (2 lines), found {len(T)}")
    return T[:2]


def run_obstacles(image1: str | os.PathLike[str], image2: str | os.PathLike[str], *,
                  poses: str | os.PathLike[str], camera: str | os.PathLike[str],
                  settings: ObstaclesSettings | None = None,
                  output: str | os.PathLike[str] = Path("results")) -> ObstaclesSummary:
    """Range the keypoints of two images at known poses and write ``output/obstacles/<time>/``.

    Parameters
    ----------
    image1, image2
        The two images; distances are from the camera of ``image2``.
    poses
        TUM file whose first two lines are the poses of the images (``settings.pose_frame``).
    camera
        OpenCV calibration (YAML/XML) of the camera.
    settings
        Ranging, matching and path settings (defaults: :class:`ObstaclesSettings`).
    output
        The results root.

    Raises
    ------
    FormatError
        A file cannot be read.
    DataError
        Fewer than two poses, a zero baseline, images of different sizes, or the linear model on
        a tilted camera.
    """
    settings = settings or ObstaclesSettings()
    with recorded_run(output, "obstacles", settings) as results:
        intrinsics = read_camera_calibration(camera).intrinsics
        cam = _Camera(K=intrinsics.K, dist=np.asarray(intrinsics.distortion_coeffs, dtype=np.float64))
        images = [read_image(image1), read_image(image2)]
        T = _camera_poses(poses, settings.pose_frame)
        res = two_view_obstacles(images[0], images[1], cam.K, cam.dist, T[0], T[1], settings.two_view)
        ranged = _RANGING[settings.distance_model](res, cam, T, settings)
        plan = None
        if np.any(ranged.valid):
            valid = ranged.valid
            plan = plan_path(res.matches.pixels2[valid], ranged.points[valid], cam.K, T[1], settings.path,
                             size_px=res.features2.size[res.matches.index2][valid])
        pix2 = res.features2.pixels[res.matches.index2] if len(res.matches) else np.zeros((0, 2))
        atomic_write_bytes(results.file("obstacles.png"), _picture(images[1], pix2, ranged, plan, T[1], cam))
        if np.any(ranged.valid):
            atomic_write_bytes(results.file("depth.png"), _depth_png(images[1], pix2, ranged))
        report = _report((Path(image1), Path(image2)), settings, res, ranged, pix2, plan)
        if plan is not None:
            results.write_text("path.txt", "".join(f"{x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in plan.path_world))
        results.write_json("obstacles.json", report)
        summary = _summary(res, ranged, report["message"], plan, results)
        finish_run(results, _metrics(summary))
    return summary
