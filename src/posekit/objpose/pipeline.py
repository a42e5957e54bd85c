"""Object pose pipeline: foreground mask + depth -> points -> Scaling Series -> ICP -> validation."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import binary_erosion, label

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse
from posekit.objpose.likelihood import FreeSpace
from posekit.objpose.models import ObjectModel
from posekit.objpose.scaling_series import ScalingSeriesConfig, scaling_series
from posekit.objpose.subsample import stratified_subset
from posekit.objpose.validation import ValidationConfig, surface_fraction, validate_pose
from posekit.registration import IcpConfig, icp_3d
from posekit.registration.config import ConvergenceConfig, Metric, RejectionConfig, SearchConfig
from posekit.types.camera import CameraIntrinsics

__all__ = ["ObjectPose", "PoseConfig", "estimate_pose", "estimate_pose_from_points", "points_from_mask"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PoseConfig:
    """Settings of :func:`estimate_pose`."""

    scaling_series: ScalingSeriesConfig = field(default_factory=ScalingSeriesConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    erode_px: int = 1                   #: shrink the mask (mixed depth at object borders)
    max_depth: float = 4.0              #: m
    icp: bool = True
    icp_max_distance: float = 0.02      #: m, correspondence reach of the ICP refinement
    icp_iterations: int = 50
    icp_translation_tol: float = 1e-5   #: m; ICP has converged when a step moves less than this ...
    icp_rotation_tol: float = 1e-5      #: rad; ... and turns less than this
    icp_relative_cost_tol: float = 1e-4  #: ... or when the cost falls by less than this fraction
    model_samples: int = 8000           #: model surface samples used as the ICP target
    icp_metric: Metric = "point_to_point"  #: or "point_to_plane" (weak along a cylinder axis)
    max_points: int = 1500              #: foreground points (voxel-stratified) used by ICP; validation uses all
    restarts: int = 2                   #: extra Scaling Series runs when validation fails
    free_space: bool = True             #: use the depth image as negative information
    free_space_margin: float = 0.01     #: m
    try_flips: bool = True              #: on a first rejected pose, also try it turned over (model x, y)
    icp_min_fitness: float = 0.3        #: the ICP refinement's minimum fraction of paired points
    flip_seed: int = 12345              #: seed of the turned-over poses' ICP samples (not the restarts')
    centre_offset: float = 0.5          #: start the centre this × the model radius behind the points' centroid
    extent_warning: float = 2.5         #: log when the points span more than this × the model diameter


@dataclass(frozen=True)
class ObjectPose:
    """Result: ``T_camera_model`` (4, 4), validation, per-stage timings (s)."""

    T_camera_model: np.ndarray | None
    valid: bool
    inlier_fraction: float
    reason: str
    n_points: int
    timings: dict[str, float]
    sampling_inlier_fraction: float = 0.0
    icp_converged: bool = False
    icp_reason: str = ""

    def __bool__(self) -> bool:
        return self.valid

    def to_dict(self) -> dict:
        T = None if self.T_camera_model is None else self.T_camera_model.tolist()
        return {"valid": self.valid, "reason": self.reason, "inlier_fraction": self.inlier_fraction,
                "sampling_inlier_fraction": self.sampling_inlier_fraction, "icp_converged": self.icp_converged,
                "icp_reason": self.icp_reason,
                "n_points": self.n_points, "T_camera_model": T, "timings_s": self.timings}


def points_from_mask(depth: np.ndarray, mask: np.ndarray, camera: CameraIntrinsics, *,
                     erode_px: int = 0, max_depth: float = np.inf) -> np.ndarray:
    """Back-project the masked pixels with valid depth: ``(N, 3)`` camera-frame points (m)."""
    depth = np.asarray(depth, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if depth.shape != mask.shape:
        raise DataError(f"depth {depth.shape} and colour/mask {mask.shape} have different sizes")
    if camera.width is not None and (camera.width, camera.height) != (depth.shape[1], depth.shape[0]):
        raise DataError(f"camera is {camera.width}x{camera.height} but the images are "
                        f"{depth.shape[1]}x{depth.shape[0]}")
    if erode_px > 0 and mask.any():
        mask = binary_erosion(mask, structure=np.ones((2 * erode_px + 1,) * 2, bool))
    ok = mask & np.isfinite(depth) & (depth > 0) & (depth < max_depth)
    v, u = np.nonzero(ok)
    z = depth[v, u]
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)


def _largest_region(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected region of a binary image mask."""
    lab, n = label(mask, structure=np.ones((3, 3), bool))
    if n <= 1:
        return mask
    counts = np.bincount(lab.ravel())
    counts[0] = 0
    return lab == np.argmax(counts)


# the usual local optimum of the sampling, as a turn of the model about its own axes: upside
# down (180° about x or y: a cup seen from the side fits its wall either way up). A quarter turn
# about z (a box with its footprint edges swapped) was tried too: ICP then settles, validated,
# several mm off where a fresh Scaling Series run lands within 2 mm, so it is left out.
_FLIPS = (np.diag([1.0, -1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, -1.0, 1.0]))


def _icp(model: ObjectModel, points: np.ndarray, T_camera_model: np.ndarray, cfg: PoseConfig,
         rng: np.random.Generator) -> tuple[np.ndarray, bool, str]:
    """ICP of the points onto model surface samples: the pose, whether it converged and why it stopped."""
    target, _ = model.sample_surface(cfg.model_samples, rng)
    icfg = IcpConfig(metric=cfg.icp_metric,
                     search=SearchConfig(backend="kdtree", max_distance=cfg.icp_max_distance),
                     rejection=RejectionConfig(kind="fixed", max_distance=cfg.icp_max_distance),
                     convergence=ConvergenceConfig(max_iterations=cfg.icp_iterations, min_fitness=cfg.icp_min_fitness,
                                                   inlier_distance=cfg.icp_max_distance,
                                                   translation_tol=cfg.icp_translation_tol,
                                                   rotation_tol=cfg.icp_rotation_tol,
                                                   relative_cost_tol=cfg.icp_relative_cost_tol))
    res = icp_3d(points, target, se3_inverse(T_camera_model), icfg)
    return se3_inverse(res.T_target_source), bool(res.converged), str(res.reason)


def estimate_pose_from_points(model: ObjectModel, points_camera: np.ndarray, config: PoseConfig | None = None,
                              *, t_initial: np.ndarray | None = None, free_space: FreeSpace | None = None,
                              rng: np.random.Generator | None = None) -> ObjectPose:
    """Pose of ``model`` from foreground ``(N, 3)`` camera-frame points (m).

    The Scaling Series and ICP work on a voxel-stratified subset of ``max_points`` points (the
    series' rounds on a smaller one, ``scaling_series.max_points``); validation on all of them.
    """
    cfg = config or PoseConfig()
    rng = np.random.default_rng(0) if rng is None else rng
    timings: dict[str, float] = {}
    pts_all = np.asarray(points_camera, dtype=np.float64)
    n = len(pts_all)
    if n < cfg.validation.min_points:
        return ObjectPose(None, False, 0.0, f"only {n} foreground points with depth "
                                            f"(< {cfg.validation.min_points}): nothing to fit", n, timings)
    extent = float(np.linalg.norm(pts_all.max(0) - pts_all.min(0)))
    if extent > cfg.extent_warning * model.radius * 2:
        log.info("foreground extent %.2f m exceeds the model diameter", extent)
    pts = pts_all[stratified_subset(pts_all, cfg.max_points, rng)] if n > cfg.max_points else pts_all
    t0 = time.perf_counter()
    if t_initial is None:
        c = pts.mean(axis=0)
        t_initial = c + c / np.linalg.norm(c) * cfg.centre_offset * model.radius  # the centre lies behind the surface
    best: tuple | None = None
    for attempt in range(1 + max(0, cfg.restarts)):
        ss = scaling_series(model, pts, t_initial, cfg.scaling_series, free_space=free_space, rng=rng)
        T = ss.T_camera_model
        icp: tuple[bool, str] = (False, "ICP off")
        if cfg.icp:
            t1 = time.perf_counter()
            T_icp, conv, why = _icp(model, pts, T, cfg, rng)
            icp = (conv, why)
            w = 0.5 * cfg.scaling_series.eps_final
            if surface_fraction(model, pts, T_icp, w) >= surface_fraction(model, pts, T, w):
                T = T_icp
            else:
                why = f"ICP result kept out: fewer points within {1000 * w:.0f} mm than the sample's ({icp[1]})"
                icp = (False, why)
            timings["icp"] = timings.get("icp", 0.0) + time.perf_counter() - t1
        v = validate_pose(model, pts_all, T, cfg.validation, free_space=free_space)
        if not v.valid and cfg.try_flips and attempt == 0:
            # the usual wrong answer fits the points about as well upside down: try it turned
            # over (first attempt only: the restarts sample afresh, and rejections stay cheap).
            # Their own generator leaves the restarts' samples as they would be without.
            t1 = time.perf_counter()
            turn_rng = np.random.default_rng(cfg.flip_seed)
            for flip in _FLIPS:
                T_f, conv_f, why_f = _icp(model, pts, T @ flip, cfg, turn_rng) if cfg.icp else (T @ flip, False,
                                                                                                 "ICP off")
                v_f = validate_pose(model, pts_all, T_f, cfg.validation, free_space=free_space)
                if (v_f.valid, v_f.inlier_fraction) > (v.valid, v.inlier_fraction):
                    T, v, icp = T_f, v_f, (conv_f, why_f)
                if v.valid:
                    break
            timings["flips"] = timings.get("flips", 0.0) + time.perf_counter() - t1
        # a validated pose beats any rejected one, then the higher on-surface fraction
        if best is None or (v.valid, v.inlier_fraction) > (best[1].valid, best[1].inlier_fraction):
            best = (T, v, ss, icp)
        if v.valid:
            break
    assert best is not None
    T, v, ss, (converged, reason) = best
    if cfg.icp and not converged:
        log.info("ICP did not converge: %s", reason)
    timings["scaling_series"] = time.perf_counter() - t0 - timings.get("icp", 0.0) - timings.get("flips", 0.0)
    timings["attempts"] = float(attempt + 1)
    timings["scaling_series_rounds"] = float(ss.rounds)
    timings["total_pose"] = time.perf_counter() - t0
    return ObjectPose(T, v.valid, v.inlier_fraction, v.reason, n, timings, ss.inlier_fraction, bool(converged),
                      icp_reason=reason)


def estimate_pose(model: ObjectModel, depth: np.ndarray, mask: np.ndarray, camera: CameraIntrinsics,
                  config: PoseConfig | None = None, *, rng: np.random.Generator | None = None) -> ObjectPose:
    """Pose of ``model`` from a depth image (m, 0 = hole) and a foreground mask of the same size.

    The largest connected region of the mask is used (segmentation noise and other objects of
    the same colour elsewhere in the image are dropped). Connectivity is in the image, not in
    3-D, so a cup's front wall and the inside of its far wall stay together.
    """
    cfg = config or PoseConfig()
    if not np.asarray(mask).any():
        return ObjectPose(None, False, 0.0, "no foreground pixels in the segmentation", 0, {})
    mask = np.asarray(mask, dtype=bool)
    if mask.shape == np.shape(depth):
        mask = _largest_region(mask)
    pts = points_from_mask(depth, mask, camera, erode_px=cfg.erode_px, max_depth=cfg.max_depth)
    if len(pts) == 0:
        k = np.ones((2 * cfg.erode_px + 1,) * 2, bool)
        if cfg.erode_px > 0 and not binary_erosion(mask, structure=k).any():
            return ObjectPose(None, False, 0.0, f"the largest foreground region ({int(mask.sum())} px) vanishes "
                                                f"under a {cfg.erode_px}-pixel erosion: too small", 0, {})
        d = np.asarray(depth, dtype=np.float64)[mask]
        far = int(np.count_nonzero(np.isfinite(d) & (d >= cfg.max_depth)))
        if far:
            return ObjectPose(None, False, 0.0, f"all {far} foreground pixels with depth lie at or beyond max_depth "
                                                f"{cfg.max_depth} m: check the depth scale (metres per unit)", 0, {})
        return ObjectPose(None, False, 0.0, "no valid depth under the foreground pixels (depth holes)", 0, {})
    fs = FreeSpace(depth, camera.fx, camera.fy, camera.cx, camera.cy, margin=cfg.free_space_margin, mask=mask) \
        if cfg.free_space else None
    return estimate_pose_from_points(model, pts, cfg, free_space=fs, rng=rng)
