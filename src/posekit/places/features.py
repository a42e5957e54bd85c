"""Local features for place recognition: SURF where the installed OpenCV has it, else SIFT.

SURF lives in OpenCV's non-free ``xfeatures2d`` code, which the PyPI wheels do not enable;
the design asks for an open-source SURF, not a re-implementation, so posekit uses SURF when
``cv2.xfeatures2d.SURF_create`` exists and SIFT (free since OpenCV 4.4) otherwise.  The
feature actually used is recorded with every vocabulary and result.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError, FormatError
from posekit.vision.features import surf_available

__all__ = ["FeatureConfig", "ImageFeatures", "available_feature", "extract", "read_gray"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of the local features of the visual words (detector kind and counts)."""

    kind: str = "auto"  # "auto" (SURF if available, else SIFT), "surf", "sift"
    max_features: int = 500
    surf_hessian: float = 400.0
    min_size: int = 32  # images smaller than this on a side are upscaled (tiny Nordland frames)


@dataclass(frozen=True)
class ImageFeatures:
    keypoints_xy: NDArray[np.float64]  # (K, 2) pixels
    descriptors: NDArray[np.float32]  # (K, D)
    kind: str


def available_feature(kind: str = "auto") -> str:
    """The feature that ``kind`` resolves to on this OpenCV ("surf" or "sift")."""
    has_surf = surf_available()  # the contrib wheels have SURF_create but refuse to run it (non-free)
    if kind == "auto":
        return "surf" if has_surf else "sift"
    if kind == "surf" and not has_surf:
        raise ConfigError("SURF is not in this OpenCV build (it is in the non-free xfeatures2d module); "
                          "use --features sift, or an OpenCV built with OPENCV_ENABLE_NONFREE")
    if kind not in ("surf", "sift"):
        raise ConfigError(f"unknown feature '{kind}'; use auto, surf or sift")
    return kind


def read_gray(path: str | os.PathLike[str]) -> NDArray[np.uint8]:
    """Read an image as 8-bit grey; FormatError for a missing, empty or unreadable file."""
    import cv2

    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such image file")
    if path.stat().st_size == 0:
        raise FormatError(path, "image file is empty")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise FormatError(path, "not a readable image (OpenCV could not decode it)")
    return cast(NDArray[np.uint8], image)  # IMREAD_GRAYSCALE decodes to 8 bits


def extract(image: NDArray[np.uint8], config: FeatureConfig | None = None) -> ImageFeatures:
    """Keypoints and descriptors of a grey image (possibly none: an empty result, not an error)."""
    import cv2

    cfg = config or FeatureConfig()
    kind = available_feature(cfg.kind)
    img: np.ndarray = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    scale = 1.0
    if min(img.shape) < cfg.min_size:
        scale = cfg.min_size / min(img.shape)
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    if kind == "surf":
        detector = cv2.xfeatures2d.SURF_create(hessianThreshold=cfg.surf_hessian)  # type: ignore[attr-defined]
    else:
        detector = cv2.SIFT_create(nfeatures=cfg.max_features)  # type: ignore[attr-defined]
    keypoints, descriptors = detector.detectAndCompute(img, None)
    if descriptors is None or len(keypoints) == 0:
        return ImageFeatures(np.empty((0, 2)), np.empty((0, 64 if kind == "surf" else 128), np.float32), kind)
    if len(keypoints) > cfg.max_features:
        order = np.argsort([-k.response for k in keypoints])[: cfg.max_features]
        keypoints = [keypoints[i] for i in order]
        descriptors = descriptors[order]
    xy = np.array([k.pt for k in keypoints], dtype=np.float64) / scale
    return ImageFeatures(xy, descriptors.astype(np.float32), kind)
