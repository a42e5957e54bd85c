"""The common interface of place recognition: images → descriptors → similarity matrix.

Every method turns a list of query images and a list of reference images into one similarity
matrix ``S`` ``(Q, R)``: row ``q`` scores query ``q`` against every reference, higher is more
alike, NaN marks a reference that is not a candidate (the recent images of a loop).  The
whole-image methods are matrix products of unit descriptors:

- ``hog``: whole-image HOG (:mod:`.hog`), ``S = Q Rᵀ`` after subtracting the reference mean
  descriptor (``center``), which removes what every image of the route shares;
- ``cohog``: CoHOG region matching (:mod:`.cohog`);

the bag-of-words methods (:mod:`.bow_similarity`) give FAB-MAP's posterior and TF-IDF's score;
``fusion`` is the mean of the methods' z-scored matrices (:func:`fuse`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError

__all__ = ["METHODS", "cosine_similarity", "fuse", "masked", "zscore"]

#: Every method name a run accepts.
METHODS = ("hog", "cohog", "tfidf", "fabmap", "fusion")


def cosine_similarity(query: NDArray[np.float32], reference: NDArray[np.float32], *,
                      center: bool = True) -> NDArray[np.float64]:
    """Cosine similarity ``(Q, R)`` of descriptor rows ``(Q, D)`` and ``(R, D)``, one matrix product.

    ``center`` subtracts the mean reference descriptor from both before normalising.
    """
    q = np.asarray(query, dtype=np.float32)
    r = np.asarray(reference, dtype=np.float32)
    if q.ndim != 2 or r.ndim != 2 or q.shape[1] != r.shape[1]:
        raise DataError(f"descriptors {q.shape} and {r.shape} must be (N, D) with the same D")
    if center:
        mean = r.mean(axis=0, keepdims=True)
        q, r = q - mean, r - mean
    q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    r = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    return (q @ r.T).astype(np.float64)


def masked(S: NDArray[np.float64], valid: NDArray[np.bool_] | None) -> NDArray[np.float64]:
    """``S`` with NaN wherever ``valid`` (same shape) is False; ``valid`` None: unchanged."""
    if valid is None:
        return S
    return np.where(valid, S, np.nan)


def zscore(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(S − mean) / std`` over the finite entries of the whole matrix (NaN stays NaN)."""
    finite = np.isfinite(S)
    if not finite.any():
        return S.copy()
    values = S[finite]
    std = float(values.std())
    return (S - float(values.mean())) / (std if std > 0 else 1.0)


def fuse(matrices: Mapping[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """Mean of the z-scored similarity matrices (all ``(Q, R)``), the fusion of methods."""
    if not matrices:
        raise DataError("fusion needs at least one similarity matrix")
    shapes = {m.shape for m in matrices.values()}
    if len(shapes) != 1:
        raise DataError(f"fused similarity matrices differ in shape: {sorted(shapes)}")
    return np.mean(np.stack([zscore(m) for m in matrices.values()]), axis=0)
