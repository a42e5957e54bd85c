"""Place recognition between two traverses, or within one (loop closures), by any method.

:func:`match_traverses` scores every query image against every reference image with one method
(:data:`posekit.places.similarity.METHODS`), optionally sequence-matches the matrix (SeqSLAM,
:mod:`.seqslam`) and applies the precision gate (:mod:`.precision_gate`).
:func:`match_loop` does the same within one sequence: every image is a query against the images
before it, except the last ``exclude_recent`` (the camera is still there; not a loop).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError
from posekit.places.bow_similarity import (
    BowConfig,
    bow_model,
    fabmap_similarity,
    local_features,
    tfidf_similarity,
)
from posekit.places.cohog import CohogConfig, cohog_descriptors, cohog_similarity
from posekit.places.features import ImageFeatures
from posekit.places.hog import HogConfig, hog_descriptors
from posekit.places.precision_gate import GateConfig, GateResult, gate_matches
from posekit.places.seqslam import SeqSlamConfig, seqslam_similarity
from posekit.places.similarity import METHODS, cosine_similarity, fuse, masked

__all__ = ["LocalFeatures", "VprConfig", "VprResult", "loop_candidates", "match_loop", "match_traverses", "similarity_matrix"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class VprConfig:
    """Method, descriptor, sequence and gate settings of a place-recognition run.

    Attributes
    ----------
    method : one of :data:`~posekit.places.similarity.METHODS`.
    fusion : the methods whose z-scored matrices ``fusion`` averages.
    hog, cohog, bow : the settings of each method.
    hog_center : subtract the mean reference HOG before the cosine.
    seqslam : sequence matching (``seqslam.length`` 0: off).
    gate : the fundamental-matrix check of the top-k references (``gate.top_k`` 0: off).
    exclude_recent : loop mode: the last N images before a query are not candidates.
    """

    method: str = "fusion"
    fusion: tuple[str, ...] = ("hog", "cohog", "tfidf")
    hog: HogConfig = field(default_factory=HogConfig)
    hog_center: bool = True
    cohog: CohogConfig = field(default_factory=CohogConfig)
    bow: BowConfig = field(default_factory=BowConfig)
    seqslam: SeqSlamConfig = field(default_factory=lambda: SeqSlamConfig(length=15))
    gate: GateConfig = field(default_factory=GateConfig)
    exclude_recent: int = 10

    def check(self) -> None:
        """Raise :class:`ConfigError` for an unknown method or fusion member."""
        if self.method not in METHODS:
            raise ConfigError(f"unknown place-recognition method {self.method!r}; use one of {', '.join(METHODS)}")
        bad = [m for m in self.fusion if m not in METHODS or m == "fusion"]
        if bad or not self.fusion:
            raise ConfigError(f"fusion members must be among {', '.join(METHODS[:-1])}, got {list(self.fusion)}")
        if self.exclude_recent < 0:
            raise ConfigError(f"exclude_recent must be ≥ 0, got {self.exclude_recent}")
        self.seqslam.check()


@dataclass(frozen=True, kw_only=True)
class VprResult:
    """What a run computed.

    Attributes
    ----------
    similarity : ``(Q, R)`` the final matrix (method, then SeqSLAM when on); NaN: not a candidate.
    raw : ``{method: (Q, R)}`` each computed method's matrix before sequence matching.
    gate : the precision gate's outcome, or None when it is off.
    timings : seconds per stage (``features_<method>_s``, ``similarity_<method>_s``, ``seqslam_s``, ``gate_s``).
    """

    similarity: NDArray[np.float64]
    raw: dict[str, NDArray[np.float64]]
    gate: GateResult | None
    timings: dict[str, float]


class LocalFeatures:
    """Local features of the query and reference images, computed once on first use (BoW and the gate share them).

    ``same``: the queries are the references (loop mode), so their features are computed once.
    """

    def __init__(self, query: Sequence[NDArray], reference: Sequence[NDArray], cfg: VprConfig, same: bool):
        self._query, self._reference, self._cfg, self._same = query, reference, cfg, same
        self._cache: tuple[list[ImageFeatures], list[ImageFeatures]] | None = None

    def get(self) -> tuple[list[ImageFeatures], list[ImageFeatures]]:
        """``(query features, reference features)``."""
        if self._cache is None:
            ref = local_features(self._reference, self._cfg.bow.features)
            self._cache = (ref if self._same else local_features(self._query, self._cfg.bow.features), ref)
        return self._cache


def similarity_matrix(method: str, query: Sequence[NDArray], reference: Sequence[NDArray], cfg: VprConfig,
                      valid: NDArray[np.bool_] | None = None, *, timings: dict[str, float] | None = None,
                      features: LocalFeatures | None = None) -> NDArray[np.float64]:
    """The ``(Q, R)`` similarity of one non-fusion method (NaN where ``valid`` is False)."""
    timings = timings if timings is not None else {}
    t0 = time.process_time()
    if method == "hog":
        q = hog_descriptors(query, cfg.hog)
        r = q if query is reference else hog_descriptors(reference, cfg.hog)
        timings["features_hog_s"] = time.process_time() - t0
        t0 = time.process_time()
        S = cosine_similarity(q, r, center=cfg.hog_center)
    elif method == "cohog":
        cq = cohog_descriptors(query, cfg.cohog)
        cr = cq if query is reference else cohog_descriptors(reference, cfg.cohog)
        timings["features_cohog_s"] = time.process_time() - t0
        t0 = time.process_time()
        S = cohog_similarity(cq, cr, cfg.cohog)
    elif method in ("tfidf", "fabmap"):
        feats = features or LocalFeatures(query, reference, cfg, query is reference)
        fq, fr = feats.get()
        model = bow_model(fq, fr, cfg.bow)
        timings[f"features_{method}_s"] = time.process_time() - t0
        t0 = time.process_time()
        if model is None:  # no local features to make words of: no evidence
            S = np.zeros((len(query), len(reference)))
        elif method == "tfidf":
            S = tfidf_similarity(model)
        else:
            S = fabmap_similarity(model, cfg.bow.fabmap, valid)
    else:
        raise ConfigError(f"unknown place-recognition method {method!r}; use one of {', '.join(METHODS)}")
    timings[f"similarity_{method}_s"] = time.process_time() - t0
    return masked(S, valid)


def _run(query: Sequence[NDArray], reference: Sequence[NDArray], cfg: VprConfig,
         valid: NDArray[np.bool_] | None) -> VprResult:
    cfg.check()
    timings: dict[str, float] = {}
    features = LocalFeatures(query, reference, cfg, query is reference)
    members = cfg.fusion if cfg.method == "fusion" else (cfg.method,)
    raw = {m: similarity_matrix(m, query, reference, cfg, valid, timings=timings, features=features)
           for m in members}
    S = masked(fuse(raw), valid) if cfg.method == "fusion" else raw[cfg.method]
    t0 = time.process_time()
    S = masked(seqslam_similarity(S, cfg.seqslam), valid)
    timings["seqslam_s"] = time.process_time() - t0
    gate = None
    if cfg.gate.top_k > 0:
        t0 = time.process_time()
        fq, fr = features.get()
        gate = gate_matches(S, fq, fr, cfg.gate)
        timings["gate_s"] = time.process_time() - t0
    return VprResult(similarity=S, raw=raw, gate=gate, timings=timings)


def match_traverses(query: Sequence[NDArray], reference: Sequence[NDArray], config: VprConfig | None = None
                    ) -> VprResult:
    """Score the query images ``(Q)`` against the reference images ``(R)`` (grey arrays)."""
    return _run(list(query), list(reference), config or VprConfig(), None)


def loop_candidates(n: int, exclude_recent: int) -> NDArray[np.bool_]:
    """``(n, n)``: image j is a loop candidate of image i when ``j < i − exclude_recent``."""
    i = np.arange(n)
    return i[None, :] < i[:, None] - exclude_recent


def match_loop(images: Sequence[NDArray], config: VprConfig | None = None) -> VprResult:
    """Score every image of one sequence against its earlier images (see :func:`loop_candidates`)."""
    cfg = config or VprConfig()
    images = list(images)
    return _run(images, images, cfg, loop_candidates(len(images), cfg.exclude_recent))
