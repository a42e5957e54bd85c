"""Bag-of-words methods as query × reference similarity matrices: FAB-MAP posterior and TF-IDF.

The vocabulary and the Chow–Liu tree are learned on the reference images (the map), never on
the queries.  FAB-MAP's similarity of query ``q`` to reference ``r`` is the posterior
``p(L_r | Z_q)`` over the candidate references and a new place (uniform prior, the new place
from the sampled training places, :class:`posekit.places.fabmap.FabMap`); TF-IDF's is DBoW2's
L1 score (:class:`posekit.places.tfidf.TfIdf`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

from posekit.places.chow_liu import learn_chow_liu
from posekit.places.fabmap import FabMap, FabMapConfig
from posekit.places.features import FeatureConfig, ImageFeatures, available_feature, extract
from posekit.places.tfidf import TfIdf
from posekit.places.vocabulary import build_vocabulary

log = logging.getLogger(__name__)

__all__ = ["MIN_DESCRIPTORS", "BowConfig", "BowModel", "bow_model", "fabmap_similarity", "local_features", "tfidf_similarity"]


@dataclass(frozen=True, kw_only=True)
class BowConfig:
    """Local features, vocabulary size and FAB-MAP settings of the bag-of-words methods."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    n_words: int = 1000
    vocabulary_method: str = "auto"
    fabmap: FabMapConfig = field(default_factory=FabMapConfig)
    seed: int = 0


@dataclass(frozen=True, kw_only=True)
class BowModel:
    """Word counts of the queries ``(Q, V)`` and references ``(R, V)`` over a reference vocabulary."""

    query_bags: NDArray[np.float64]
    reference_bags: NDArray[np.float64]
    words: int


def local_features(images: Sequence[NDArray], config: FeatureConfig) -> list[ImageFeatures]:
    """Local features (SURF or SIFT, :mod:`posekit.places.features`) of each grey image."""
    return [extract(np.asarray(im, dtype=np.uint8), config) for im in images]


#: Fewer reference descriptors than this make no vocabulary (blank or tiny images).
MIN_DESCRIPTORS = 8


def bow_model(query: list[ImageFeatures], reference: list[ImageFeatures], config: BowConfig) -> BowModel | None:
    """Vocabulary from the reference features; word counts of both sets.

    None (and a warning) when the references hold fewer than :data:`MIN_DESCRIPTORS` local
    features in all: there is nothing to build words from.
    """
    blocks = [f.descriptors for f in reference if len(f.descriptors)]
    dim = reference[0].descriptors.shape[1] if reference else 128
    descriptors = np.vstack(blocks) if blocks else np.empty((0, dim), np.float32)
    if len(descriptors) < MIN_DESCRIPTORS:
        log.warning("the %d reference images hold %d local features in all: no vocabulary, the bag-of-words "
                    "methods score 0", len(reference), len(descriptors))
        return None
    n_words = max(2, min(config.n_words, len(descriptors) // 4))
    vocabulary = build_vocabulary(descriptors, n_words, feature=available_feature(config.features.kind),
                                  method=config.vocabulary_method, seed=config.seed)
    return BowModel(query_bags=np.stack([vocabulary.bag(f.descriptors) for f in query]),
                    reference_bags=np.stack([vocabulary.bag(f.descriptors) for f in reference]),
                    words=vocabulary.size)


def tfidf_similarity(model: BowModel) -> NDArray[np.float64]:
    """DBoW2 L1 score ``(Q, R)`` in [0, 1] with idf from the references.

    ``s = 1 − ½ ‖v − w‖₁`` is evaluated on the query's words only:
    ``‖v − w‖₁ = ‖w‖₁ + Σ_{i ∈ words(v)} (|v_i − w_i| − |w_i|)``, so a query costs
    ``R × (its distinct words)`` instead of ``R × V``.  An image without words (a blank wall:
    no features) has no evidence and scores 0 against everything; DBoW2's formula would give it
    0.5, more than most true matches, so that one image would win every query.
    """
    tfidf = TfIdf(model.reference_bags)
    r = np.stack([tfidf.vector(b) for b in model.reference_bags])
    r_norm = np.abs(r).sum(axis=1)
    out = np.empty((len(model.query_bags), len(r)))
    for k, bag in enumerate(model.query_bags):
        v = tfidf.vector(bag)
        words = np.flatnonzero(v)
        w = r[:, words]
        out[k] = 1.0 - 0.5 * (r_norm + (np.abs(v[words] - w) - np.abs(w)).sum(axis=1))
        if len(words) == 0:
            out[k] = 0.0
    out[:, r_norm == 0] = 0.0
    return out


def fabmap_similarity(model: BowModel, config: FabMapConfig, valid: NDArray[np.bool_] | None = None
                      ) -> NDArray[np.float64]:
    """FAB-MAP posterior ``(Q, R)`` of each reference given each query (0 where ``valid`` is False)."""
    ref_z = model.reference_bags > 0
    fab = FabMap(learn_chow_liu(ref_z), ref_z, config)
    for z in ref_z:
        fab.add_place(z)
    places = fab.places
    out = np.zeros((len(model.query_bags), len(ref_z)))
    for q, bag in enumerate(model.query_bags > 0):
        ll = fab.log_likelihoods(bag, places)
        ok = np.ones(len(ll), dtype=bool) if valid is None else valid[q]
        if not ok.any():
            continue
        joint = np.r_[ll[ok], fab.new_place_log_likelihood(bag)]
        out[q, ok] = np.exp(joint - logsumexp(joint))[:-1]
    return out
