"""Geometric verification of a loop closure: epipolar consistency of matched features."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.places.features import ImageFeatures

__all__ = ["GeometricCheck", "GeometricCheckConfig", "verify_pair"]


@dataclass(frozen=True)
class GeometricCheckConfig:
    """Settings of the fundamental-matrix check of a place match: ratio test, RANSAC, inliers."""

    ratio: float = 0.8  # Lowe's ratio test
    ransac_threshold: float = 2.0  # px, distance to the epipolar line
    min_inliers: int = 20
    min_inlier_ratio: float = 0.25
    seed: int = 0


@dataclass(frozen=True)
class GeometricCheck:
    accepted: bool
    matches: int
    inliers: int
    reason: str


def verify_pair(a: ImageFeatures, b: ImageFeatures, config: GeometricCheckConfig | None = None) -> GeometricCheck:
    """Fundamental matrix by RANSAC between two images' features; accepted if enough inliers."""
    import cv2

    cfg = config or GeometricCheckConfig()
    if len(a.descriptors) < 8 or len(b.descriptors) < 8:
        return GeometricCheck(False, 0, 0, "fewer than 8 features in an image")
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    pairs = matcher.knnMatch(a.descriptors, b.descriptors, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < cfg.ratio * p[1].distance]
    if len(good) < 8:
        return GeometricCheck(False, len(good), 0, f"only {len(good)} matches pass the ratio test")
    pa = a.keypoints_xy[[m.queryIdx for m in good]].astype(np.float32)
    pb = b.keypoints_xy[[m.trainIdx for m in good]].astype(np.float32)
    cv2.setRNGSeed(cfg.seed)
    F, mask = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, cfg.ransac_threshold, 0.999)
    if F is None or mask is None:
        return GeometricCheck(False, len(good), 0, "no fundamental matrix found")
    inliers = int(mask.sum())
    ok = inliers >= cfg.min_inliers and inliers >= cfg.min_inlier_ratio * len(good)
    reason = "ok" if ok else f"{inliers} epipolar inliers of {len(good)} matches"
    return GeometricCheck(ok, len(good), inliers, reason)
