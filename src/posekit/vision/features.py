"""Keypoint detection and description with OpenCV (SIFT, ORB, BRISK, AKAZE, SURF if present).

Keypoints are returned as plain arrays (:class:`Features`) so that the rest of posekit never
touches ``cv2.KeyPoint`` objects: pixel positions ``(N, 2)``, the keypoint *size* (diameter of
the meaningful neighbourhood, px; the design's "radius" histograms use ``size / 2``), the
orientation (degrees), the response, the octave and the descriptors ``(N, D)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError, DependencyError

__all__ = [
    "DETECTORS",
    "Features",
    "available_detectors",
    "detect_features",
    "is_binary_descriptor",
    "make_detector",
    "surf_available",
]

DETECTORS = ("sift", "orb", "brisk", "akaze", "surf")
_BINARY = {"orb", "brisk", "akaze"}


@dataclass(frozen=True)
class Features:
    """Keypoints and descriptors of one image.

    Attributes
    ----------
    pixels : (N, 2) keypoint centres (x right, y down), pixels.
    size : (N,) keypoint diameter, pixels.
    angle_deg : (N,) orientation, degrees (-1 when the detector has none).
    response : (N,) detector response.
    octave : (N,) int, pyramid octave as OpenCV packs it.
    descriptors : (N, D) float32 (SIFT, SURF) or uint8 (ORB, BRISK, AKAZE).
    detector : name of the detector.
    image_size : ``(width, height)``.
    seconds : detection + description time.
    """

    pixels: np.ndarray
    size: np.ndarray
    angle_deg: np.ndarray
    response: np.ndarray
    octave: np.ndarray
    descriptors: np.ndarray
    detector: str
    image_size: tuple[int, int]
    seconds: float = 0.0

    def __len__(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def binary(self) -> bool:
        return is_binary_descriptor(self.detector)

    def subset(self, index: np.ndarray) -> Features:
        """Features at ``index`` (bool mask or integer indices)."""
        return Features(self.pixels[index], self.size[index], self.angle_deg[index], self.response[index],
                        self.octave[index], self.descriptors[index], self.detector, self.image_size, self.seconds)


def is_binary_descriptor(detector: str) -> bool:
    """Whether the detector's descriptors are compared by Hamming distance."""
    return detector.lower() in _BINARY


def _contrib_factory(key: str):
    """The ``*_create`` function of BRISK/AKAZE/SURF in this OpenCV build, or ``None``."""
    import cv2

    name = {"brisk": "BRISK_create", "akaze": "AKAZE_create", "surf": "SURF_create"}[key]
    for module in (cv2, getattr(cv2, "xfeatures2d", None)):
        factory = getattr(module, name, None) if module is not None else None
        if factory is None:
            continue
        try:
            factory()
        except cv2.error:  # e.g. SURF compiled out (non-free)
            continue
        return factory
    return None


def surf_available() -> bool:
    """True when the installed OpenCV has the non-free SURF detector."""
    return _contrib_factory("surf") is not None


def available_detectors() -> tuple[str, ...]:
    """The detectors of :data:`DETECTORS` that this OpenCV build provides."""
    return tuple(d for d in DETECTORS if d in ("sift", "orb") or _contrib_factory(d) is not None)


def make_detector(name: str, *, max_features: int = 0):
    """An OpenCV ``Feature2D`` for ``name`` (``max_features`` = 0: the detector's default).

    Raises
    ------
    DependencyError
        BRISK/AKAZE (in opencv-contrib since OpenCV 5) or SURF (non-free) missing from this OpenCV
        build; the message names the package and the alternative detector.
    DataError
        Unknown name.
    """
    import cv2

    key = name.lower()
    if key == "sift":
        return cv2.SIFT_create(nfeatures=max_features)  # type: ignore[attr-defined]
    if key == "orb":
        return cv2.ORB_create(nfeatures=max_features or 2000)  # type: ignore[attr-defined]
    if key in ("brisk", "akaze", "surf"):
        factory = _contrib_factory(key)
        if factory is None:
            if key == "surf":
                text = (f"SURF is not in this OpenCV build ({cv2.__version__}): it is non-free and missing from "
                        "every pip wheel, opencv-contrib-python-headless included (build OpenCV with "
                        "OPENCV_ENABLE_NONFREE to get it); use detector='sift' or detector='akaze' instead")
            else:
                text = (f"{key.upper()} is not in this OpenCV build ({cv2.__version__}; OpenCV >= 5 moved it to "
                        "opencv-contrib); install opencv-contrib-python-headless in place of "
                        "opencv-python-headless, or use detector='orb' (binary) or detector='sift'")
            err = DependencyError("opencv-contrib-python-headless", "peers", f"{key.upper()} features")
            err.args = (text,)
            raise err
        if key == "surf":
            return factory(hessianThreshold=400)
        return factory()
    raise DataError(f"unknown feature detector {name!r}: expected one of {', '.join(DETECTORS)}")


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    if image is None or not isinstance(image, np.ndarray) or image.size == 0:
        raise DataError("feature detection needs a non-empty image array")
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim != 2:
        raise DataError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")
    return image


def detect_features(image: np.ndarray, detector: str = "sift", *, max_features: int = 0,
                    mask: np.ndarray | None = None) -> Features:
    """Detect keypoints and compute descriptors on the grayscale version of ``image``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) BGR uint8.
    detector : one of :data:`DETECTORS`.
    max_features : cap on the number of keypoints (0 = detector default; ORB defaults to 2000).
    mask : optional (H, W) uint8, non-zero where keypoints may be found.

    Returns
    -------
    Features (possibly empty: check ``len(features)``).
    """
    gray = _gray(image)
    det = make_detector(detector, max_features=max_features)
    t0 = time.perf_counter()
    kps, desc = det.detectAndCompute(gray, mask)
    seconds = time.perf_counter() - t0
    n = len(kps)
    binary = is_binary_descriptor(detector)
    if desc is None or n == 0:
        width = 0 if binary else 128
        desc = np.zeros((0, width), dtype=np.uint8 if binary else np.float32)
        kps = []
        n = 0
    pix = np.array([k.pt for k in kps], dtype=np.float64).reshape(n, 2)
    return Features(
        pixels=pix,
        size=np.array([k.size for k in kps], dtype=np.float64),
        angle_deg=np.array([k.angle for k in kps], dtype=np.float64),
        response=np.array([k.response for k in kps], dtype=np.float64),
        octave=np.array([k.octave for k in kps], dtype=np.int64),
        descriptors=desc,
        detector=detector.lower(),
        image_size=(gray.shape[1], gray.shape[0]),
        seconds=seconds,
    )
