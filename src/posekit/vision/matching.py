"""Descriptor matching and outlier filtering.

Stages, each optional and applied in this order (:class:`MatchConfig`):

1. nearest neighbours by brute force (``bf``) or FLANN (KD-trees for float descriptors, LSH for
   binary ones);
2. Lowe's ratio test (best / second-best distance < ``ratio``);
3. cross-check (keep mutual nearest neighbours only);
4. the design's Algorithm 2: keep matches whose distance is below ``K × d_min`` (``d_min`` the
   smallest distance among the matches so far);
5. the epipolar constraint: with a known fundamental matrix (from known poses) matches whose
   Sampson distance exceeds the threshold are dropped, otherwise RANSAC estimates ``F``.

The per-stage counts are kept so that reports can show how each filter acts.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from posekit.errors import DataError
from posekit.vision.features import Features

__all__ = ["MatchConfig", "Matches", "match_features", "min_distance_filter", "sampson_distance"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MatchConfig:
    """Settings of :func:`match_features`.

    Attributes
    ----------
    matcher : ``"bf"`` or ``"flann"``.
    ratio : Lowe ratio threshold, ``None`` to skip.
    cross_check : keep mutual best matches only.
    min_distance_factor : the ``K`` of the design's Algorithm 2 (it uses 3–4), ``None`` to skip.
    min_distance_floor : lower bound of ``K × d_min`` (so that ``d_min = 0`` keeps exact ties).
    epipolar : ``True`` applies the epipolar stage (known ``F`` if given, RANSAC otherwise).
    epipolar_threshold_px : Sampson distance / RANSAC threshold, pixels.
    ransac_confidence : RANSAC confidence.
    """

    matcher: Literal["bf", "flann"] = "bf"
    ratio: float | None = 0.8
    cross_check: bool = False
    min_distance_factor: float | None = None
    min_distance_floor: float = 0.0
    epipolar: bool = True
    epipolar_threshold_px: float = 1.5
    ransac_confidence: float = 0.999


@dataclass(frozen=True, kw_only=True)
class Matches:
    """Matched keypoints between image 1 and image 2.

    Attributes
    ----------
    index1, index2 : (M,) int indices into the two :class:`Features`.
    distance : (M,) descriptor distance (L2 or Hamming).
    pixels1, pixels2 : (M, 2) matched keypoint positions, pixels.
    stage_counts : number of matches after each stage (``nearest``, ``ratio``, ``cross_check``,
        ``min_distance``, ``epipolar``).
    F : (3, 3) fundamental matrix used or estimated (``x2ᵀ F x1 = 0``), or ``None``.
    valid : False when no usable match remains; ``reason`` says why.
    """

    index1: np.ndarray
    index2: np.ndarray
    distance: np.ndarray
    pixels1: np.ndarray
    pixels2: np.ndarray
    stage_counts: dict[str, int] = field(default_factory=dict)
    F: np.ndarray | None = None
    valid: bool = True
    reason: str = ""

    def __len__(self) -> int:
        return int(self.index1.shape[0])


def _norm(binary: bool):
    import cv2

    return cv2.NORM_HAMMING if binary else cv2.NORM_L2


def _knn(desc1: np.ndarray, desc2: np.ndarray, binary: bool, matcher: str,
         k: int) -> tuple[np.ndarray, np.ndarray]:
    """(n1, k) indices and distances (inf where fewer than k neighbours)."""
    import cv2

    m: cv2.DescriptorMatcher
    index: dict[str, bool | int | float | str]
    if matcher == "bf":
        m = cv2.BFMatcher(_norm(binary), crossCheck=False)
    elif matcher == "flann":
        if binary:
            index = {"algorithm": 6, "table_number": 6, "key_size": 12, "multi_probe_level": 1}  # LSH
        else:
            index = {"algorithm": 1, "trees": 5}  # KD-tree
        m = cv2.FlannBasedMatcher(index, {"checks": 50})
        if not binary:
            desc1 = desc1.astype(np.float32)
            desc2 = desc2.astype(np.float32)
    else:
        raise DataError(f"unknown matcher {matcher!r}: expected 'bf' or 'flann'")
    raw = m.knnMatch(desc1, desc2, k=k)
    n1 = desc1.shape[0]
    idx = np.full((n1, k), -1, dtype=np.int64)
    dist = np.full((n1, k), np.inf)
    for row in raw:
        for j, mm in enumerate(row[:k]):
            idx[mm.queryIdx, j] = mm.trainIdx
            dist[mm.queryIdx, j] = mm.distance
    return idx, dist


def min_distance_filter(distance: np.ndarray, factor: float, floor: float = 0.0) -> np.ndarray:
    """The design's Algorithm 2: mask of matches with ``distance <= max(factor·d_min, floor)``.

    Parameters
    ----------
    distance : (M,) descriptor distances.  factor : ``K`` (design: 3–4).

    Returns
    -------
    (M,) bool.
    """
    distance = np.asarray(distance, dtype=np.float64)
    if distance.size == 0:
        return np.zeros(0, dtype=bool)
    threshold = max(factor * float(np.min(distance)), floor)
    return distance <= threshold


def sampson_distance(F: np.ndarray, pixels1: np.ndarray, pixels2: np.ndarray) -> np.ndarray:
    """(M,) first-order geometric distance (px) of each match to the epipolar constraint."""
    h1 = np.column_stack([pixels1, np.ones(len(pixels1))])
    h2 = np.column_stack([pixels2, np.ones(len(pixels2))])
    Fx1 = h1 @ F.T
    Ftx2 = h2 @ F
    num = np.einsum("ni,ni->n", h2, Fx1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def match_features(
    features1: Features,
    features2: Features,
    config: MatchConfig | None = None,
    *,
    F: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> Matches:
    """Match two feature sets and filter the matches.

    Parameters
    ----------
    features1, features2 : from the same detector.
    config : the stages to apply (defaults: BF, ratio 0.8, epipolar RANSAC).
    F : known fundamental matrix (``x2ᵀ F x1 = 0``, e.g. from
        :func:`posekit.vision.triangulation.fundamental_from_poses`); replaces RANSAC.
    rng : seeds OpenCV's RANSAC for reproducible results.

    Returns
    -------
    Matches; ``valid`` is False with a ``reason`` when a stage leaves nothing (the counts
    show which).

    Raises
    ------
    DataError
        Descriptors of different detectors or widths.
    """
    import cv2

    cfg = config or MatchConfig()
    if features1.detector != features2.detector or features1.descriptors.shape[1:] != features2.descriptors.shape[1:]:
        raise DataError(
            f"cannot match {features1.detector} descriptors {features1.descriptors.shape} with "
            f"{features2.detector} descriptors {features2.descriptors.shape}"
        )
    counts: dict[str, int] = {"features1": len(features1), "features2": len(features2)}

    def empty(reason: str, Fm=None) -> Matches:
        z = np.zeros(0, dtype=np.int64)
        return Matches(index1=z, index2=z.copy(), distance=np.zeros(0), pixels1=np.zeros((0, 2)),
                       pixels2=np.zeros((0, 2)), stage_counts=counts, F=Fm, valid=False, reason=reason)

    if len(features1) == 0 or len(features2) == 0:
        which = "image 1" if len(features1) == 0 else "image 2"
        return empty(f"no features detected in {which}")
    binary = features1.binary
    k = 2 if (cfg.ratio is not None and len(features2) >= 2) else 1
    idx, dist = _knn(features1.descriptors, features2.descriptors, binary, cfg.matcher, k)
    keep = idx[:, 0] >= 0
    counts["nearest"] = int(keep.sum())
    if k == 2:
        with np.errstate(invalid="ignore"):
            keep &= dist[:, 0] < cfg.ratio * dist[:, 1]
        counts["ratio"] = int(keep.sum())
    i1 = np.nonzero(keep)[0]
    i2 = idx[i1, 0]
    d = dist[i1, 0]
    if cfg.cross_check and len(i1):
        back, _ = _knn(features2.descriptors, features1.descriptors, binary, cfg.matcher, 1)
        mutual = back[i2, 0] == i1
        i1, i2, d = i1[mutual], i2[mutual], d[mutual]
        counts["cross_check"] = len(i1)
    if cfg.min_distance_factor is not None and len(i1):
        m = min_distance_filter(d, cfg.min_distance_factor, cfg.min_distance_floor)
        i1, i2, d = i1[m], i2[m], d[m]
        counts["min_distance"] = len(i1)
    if len(i1) == 0:
        return empty("all matches rejected by the descriptor filters (" + ", ".join(f"{k}={v}" for k, v in counts.items()) + ")")
    p1 = features1.pixels[i1]
    p2 = features2.pixels[i2]
    F_used: np.ndarray | None = None
    if cfg.epipolar:
        if F is not None:
            F_used = np.asarray(F, dtype=np.float64)
            m = sampson_distance(F_used, p1, p2) <= cfg.epipolar_threshold_px
        else:
            if len(i1) < 8:
                return empty(f"only {len(i1)} matches before RANSAC, the fundamental matrix needs >= 8")
            gen = rng if rng is not None else np.random.default_rng(0)
            cv2.setRNGSeed(int(gen.integers(0, 2**31 - 1)))
            F_est, mask = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, cfg.epipolar_threshold_px, cfg.ransac_confidence)
            if F_est is None or mask is None or F_est.shape != (3, 3):
                return empty("RANSAC found no fundamental matrix consistent with the matches")
            F_used = F_est
            m = mask.ravel().astype(bool)
        i1, i2, d, p1, p2 = i1[m], i2[m], d[m], p1[m], p2[m]
        counts["epipolar"] = len(i1)
        if len(i1) == 0:
            return empty("all matches rejected by the epipolar constraint", F_used)
    log.debug("matching stages: %s", counts)
    return Matches(index1=i1, index2=i2, distance=d, pixels1=p1, pixels2=p2, stage_counts=counts, F=F_used,
                   valid=True, reason="")
