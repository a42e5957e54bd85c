"""The two-view obstacle pipeline: features → matches → epipolar filter → triangulation.

It reads like the design's Algorithm 1 with the general geometry: the camera poses are known,
so the epipolar constraint comes from the poses (no RANSAC needed); points are triangulated
with full camera rotation and every rejected point keeps its reason.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from posekit.errors import DataError
from posekit.vision.calibration import undistort_pixels
from posekit.vision.features import Features, detect_features
from posekit.vision.matching import MatchConfig, Matches, match_features
from posekit.vision.triangulation import TriangulationResult, fundamental_from_poses, triangulate

__all__ = ["TwoViewConfig", "TwoViewResult", "two_view_obstacles"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TwoViewConfig:
    """Settings of :func:`two_view_obstacles` (all loadable from YAML via ``load_config``).

    Attributes
    ----------
    detector : feature detector (``sift``, ``orb``, ...).
    max_features : keypoint cap (0 = detector default).
    matching : matching stages; the epipolar stage uses the poses' fundamental matrix.
    method : triangulation method (``dlt``, ``optimal``, ``midpoint``).
    min_parallax_deg : reject points seen under a smaller ray angle.
    max_reprojection_px : reject points whose reprojection error exceeds this.
    pixel_sigma : keypoint noise (px) for the per-point covariance.
    """

    detector: str = "sift"
    max_features: int = 0
    matching: MatchConfig = field(default_factory=MatchConfig)
    method: str = "optimal"
    min_parallax_deg: float = 0.5
    max_reprojection_px: float = 2.0
    pixel_sigma: float = 0.5


@dataclass(frozen=True, kw_only=True)
class TwoViewResult:
    """Output of :func:`two_view_obstacles`.

    Attributes
    ----------
    features1, features2 : detected features (pixels as detected, distorted).
    matches : filtered matches (pixels undistorted).
    triangulation : per-match result (``None`` when no match survived).
    points_world : (M, 3) triangulated points, metres.
    distance : (M,) distance from the second camera, metres.
    valid : (M,) per-point validity; ``reason`` (M,) says why not.
    ok : False when the pair gave no valid point; ``message`` says why.
    """

    features1: Features
    features2: Features
    matches: Matches
    triangulation: TriangulationResult | None
    points_world: np.ndarray
    distance: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    ok: bool
    message: str = ""


def _undistorted(features: Features, K: np.ndarray, dist: np.ndarray | None) -> Features:
    if dist is None or not np.any(dist) or len(features) == 0:
        return features
    return replace(features, pixels=undistort_pixels(features.pixels, K, dist))


def two_view_obstacles(
    image1: np.ndarray,
    image2: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None,
    T_world_camera1: np.ndarray,
    T_world_camera2: np.ndarray,
    config: TwoViewConfig | None = None,
    *,
    pose_covariance: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> TwoViewResult:
    """3-D points and distances of the keypoints matched between two images at known poses.

    Parameters
    ----------
    image1, image2 : images of the same size (grey or BGR).
    K : (3, 3) camera matrix.  dist : (5,) distortion or ``None``.
    T_world_camera1, T_world_camera2 : (4, 4) camera poses (OpenCV camera frame).
    pose_covariance : (6, 6) or (2, 6, 6) pose noise for the point covariances.

    Raises
    ------
    DataError
        Images of different sizes, or identical camera positions (zero baseline).
    """
    cfg = config or TwoViewConfig()
    if image1.shape[:2] != image2.shape[:2]:
        raise DataError(f"the two images differ in size: {image1.shape[1]}x{image1.shape[0]} vs "
                        f"{image2.shape[1]}x{image2.shape[0]}")
    T1 = np.asarray(T_world_camera1, dtype=np.float64)
    T2 = np.asarray(T_world_camera2, dtype=np.float64)
    if np.linalg.norm(T1[:3, 3] - T2[:3, 3]) < 1e-9:
        raise DataError("both images were taken at the same camera position (zero baseline): distances are unobservable")
    f1 = detect_features(image1, cfg.detector, max_features=cfg.max_features)
    f2 = detect_features(image2, cfg.detector, max_features=cfg.max_features)
    u1, u2 = _undistorted(f1, K, dist), _undistorted(f2, K, dist)
    F = fundamental_from_poses(K, K, T1, T2)
    matches = match_features(u1, u2, cfg.matching, F=F, rng=rng)
    empty = np.zeros((0, 3))
    if not matches.valid:
        return TwoViewResult(features1=f1, features2=f2, matches=matches, triangulation=None, points_world=empty,
                             distance=np.zeros(0), valid=np.zeros(0, bool), reason=np.zeros(0, str), ok=False,
                             message=matches.reason)
    tri = triangulate(
        np.stack([matches.pixels1, matches.pixels2]), K, np.stack([T1, T2]), method=cfg.method,
        min_parallax_deg=cfg.min_parallax_deg, pixel_sigma=cfg.pixel_sigma, pose_covariance=pose_covariance,
    )
    reason = tri.reason.astype(object)
    reason[(reason == "") & ~(tri.reprojection_error_px <= cfg.max_reprojection_px)] = "large reprojection error"
    valid = reason == ""
    distance = np.linalg.norm(tri.points_world - T2[:3, 3], axis=1)
    ok = bool(np.any(valid))
    message = "" if ok else "no match gave a valid point (" + ", ".join(
        f"{k}: {v}" for k, v in zip(*np.unique(reason.astype(str), return_counts=True))) + ")"
    return TwoViewResult(features1=f1, features2=f2, matches=matches, triangulation=tri,
                         points_world=tri.points_world, distance=distance, valid=valid, reason=reason.astype(str),
                         ok=ok, message=message)
