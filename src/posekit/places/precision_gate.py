"""The precision gate: a fundamental-matrix check of each query's top-k references.

For every query the ``top_k`` most similar references are verified in order of similarity by
:func:`posekit.places.geometric.verify_pair` (local features, ratio test, RANSAC fundamental
matrix, enough inliers).  The first reference that passes becomes the query's match; its
confidence is its similarity (``confidence="similarity"``, the default) or the pair's number of
epipolar inliers (``"inliers"``, the geometric evidence).  A query none of whose candidates passes
proposes nothing.  The gate
trades recall@1 for precision: a wrong top match that fails the check no longer costs precision.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from posekit.places.features import ImageFeatures
from posekit.places.geometric import GeometricCheckConfig, verify_pair

__all__ = ["GateConfig", "GateResult", "gate_matches"]


@dataclass(frozen=True, kw_only=True)
class GateConfig:
    """``top_k`` candidates verified per query (0: gate off), the confidence of a verified match
    (``"inliers"`` or ``"similarity"``) and the geometric check."""

    top_k: int = 0
    confidence: Literal["inliers", "similarity"] = "similarity"
    geometric: GeometricCheckConfig = field(default_factory=GeometricCheckConfig)


@dataclass(frozen=True, kw_only=True)
class GateResult:
    """The gated matches.

    Attributes
    ----------
    similarity : ``(Q, R)`` NaN except at each query's verified reference (its confidence).
    match : ``(Q,)`` 0-based verified reference, −1 when none passed.
    inliers : ``(Q,)`` epipolar inliers of the verified pair (0 when none).
    checked : pairs verified in all.
    """

    similarity: NDArray[np.float64]
    match: NDArray[np.int64]
    inliers: NDArray[np.int64]
    checked: int


def gate_matches(S: NDArray[np.float64], query: list[ImageFeatures], reference: list[ImageFeatures],
                 config: GateConfig) -> GateResult:
    """Verify each query's ``top_k`` references of ``S`` ``(Q, R)`` (NaN: no candidate)."""
    n_q = S.shape[0]
    ranked = np.where(np.isfinite(S), S, -np.inf)
    order = np.argsort(-ranked, axis=1, kind="stable")[:, : max(1, config.top_k)]
    gated = np.full(S.shape, np.nan)
    match = np.full(n_q, -1, dtype=np.int64)
    inliers = np.zeros(n_q, dtype=np.int64)
    checked = 0
    for q in range(n_q):
        for r in order[q]:
            if not np.isfinite(ranked[q, r]):
                break
            checked += 1
            check = verify_pair(query[q], reference[r], config.geometric)
            if check.accepted:
                gated[q, r] = float(check.inliers) if config.confidence == "inliers" else S[q, r]
                match[q], inliers[q] = r, check.inliers
                break
    return GateResult(similarity=gated, match=match, inliers=inliers, checked=checked)
