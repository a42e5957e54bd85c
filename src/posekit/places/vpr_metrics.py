"""Visual place recognition scores as VPR-Bench reports them (Zaffar et al., IJCV 2021).

Every query proposes its best reference (the largest similarity; NaN entries are never
proposed) with that similarity as its confidence.  The proposal is *right* when the ground truth
accepts that reference for that query (:func:`truth_from_pairs` turns frame-aligned pairs into
the accepted set with a tolerance of ± ``tolerance`` frames).

- **recall@K**: share of the queries that have a true match whose K best references contain an
  accepted one.
- **PR curve**: with the queries sorted by confidence, a threshold τ accepts the queries at or
  above it; precision = right accepted / accepted, recall = right accepted / queries that have a
  true match (a query with no true match that is accepted is a false positive).
- **recall@100 %P**: the largest recall at which precision is exactly 1.
- **AUC-PR**: the trapezoidal area under the curve's (recall, precision) points, as
  ``sklearn.metrics.auc`` computes it in VPR-Bench.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError

__all__ = ["VprScores", "truth_from_pairs", "vpr_scores"]


def truth_from_pairs(pairs: NDArray[np.int64], n_query: int, n_reference: int, *,
                     tolerance: int = 2) -> NDArray[np.bool_]:
    """Accepted references ``(Q, R)`` from 0-based ``(query, reference)`` pairs ``(P, 2)``.

    A reference within ``± tolerance`` frames of a pair's reference is accepted for its query.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    truth = np.zeros((n_query, n_reference), dtype=bool)
    for offset in range(-tolerance, tolerance + 1):
        ref = pairs[:, 1] + offset
        ok = (ref >= 0) & (ref < n_reference) & (pairs[:, 0] >= 0) & (pairs[:, 0] < n_query)
        truth[pairs[ok, 0], ref[ok]] = True
    return truth


@dataclass(frozen=True, kw_only=True)
class VprScores:
    """Scores of one similarity matrix against its ground truth.

    Attributes
    ----------
    recall_at : ``{K: recall@K}``.
    recall_at_100p : recall at precision 1.
    auc_pr : area under the PR curve.
    precision, recall, thresholds : the PR curve, one point per distinct confidence, highest first.
    best : ``(Q,)`` 0-based best reference of each query (−1: no candidate).
    confidence : ``(Q,)`` its similarity (−inf: no candidate).
    correct : ``(Q,)`` whether the best reference is accepted.
    positives : how many queries have a true match.
    """

    recall_at: dict[int, float]
    recall_at_100p: float
    auc_pr: float
    precision: NDArray[np.float64]
    recall: NDArray[np.float64]
    thresholds: NDArray[np.float64]
    best: NDArray[np.int64]
    confidence: NDArray[np.float64]
    correct: NDArray[np.bool_]
    positives: int

    def as_dict(self) -> dict[str, float | int]:
        """The headline numbers, for ``metrics.json``."""
        out: dict[str, float | int] = {f"recall_at_{k}": v for k, v in self.recall_at.items()}
        out.update(recall_at_100p=self.recall_at_100p, auc_pr=self.auc_pr, positives=self.positives,
                   queries=len(self.best))
        return out


def _pr_curve(confidence: NDArray[np.float64], correct: NDArray[np.bool_],
              positives: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    finite = np.isfinite(confidence)
    conf, right = confidence[finite], correct[finite]
    order = np.argsort(-conf, kind="stable")
    conf, right = conf[order], right[order]
    tp = np.cumsum(right)
    accepted = np.arange(1, len(conf) + 1)
    last = np.r_[np.flatnonzero(np.diff(conf) != 0), len(conf) - 1] if len(conf) else np.empty(0, np.int64)
    precision = tp[last] / accepted[last]
    recall = tp[last] / positives
    return precision.astype(np.float64), recall.astype(np.float64), conf[last].astype(np.float64)


def vpr_scores(S: NDArray[np.float64], truth: NDArray[np.bool_], *, ks: Sequence[int] = (1, 5, 10)) -> VprScores:
    """VPR-Bench scores of the similarity matrix ``S`` ``(Q, R)`` against accepted references ``truth`` ``(Q, R)``.

    Raises
    ------
    DataError
        The shapes differ, or no query has a true match.
    """
    S = np.asarray(S, dtype=np.float64)
    truth = np.asarray(truth, dtype=bool)
    if S.ndim != 2 or S.shape != truth.shape:
        raise DataError(f"similarity matrix {S.shape} and ground truth {truth.shape} must have the same (Q, R) shape")
    has_match = truth.any(axis=1)
    positives = int(has_match.sum())
    if positives == 0:
        raise DataError("the ground truth accepts no reference for any query")
    ranked = np.where(np.isfinite(S), S, -np.inf)
    n_q, n_r = S.shape
    rows = np.arange(n_q)
    best = np.argmax(ranked, axis=1)
    confidence = ranked[rows, best]
    best = np.where(np.isfinite(confidence), best, -1)
    correct = np.where(best >= 0, truth[rows, np.maximum(best, 0)], False)
    kmax = min(max(ks), n_r)
    top = np.argsort(-ranked, axis=1, kind="stable")[:, :kmax]
    top_ok = truth[rows[:, None], top] & np.isfinite(ranked[rows[:, None], top])
    recall_at = {int(k): float((top_ok[:, : min(k, n_r)].any(axis=1) & has_match).sum() / positives) for k in ks}
    precision, recall, thresholds = _pr_curve(confidence, correct, positives)
    perfect = precision >= 1.0 - 1e-12
    at_100p = float(recall[perfect].max()) if perfect.any() else 0.0
    trapezoid = getattr(np, "trapezoid", None) or getattr(np, "trapz")  # noqa: B009  (NumPy < 2: only trapz)
    auc = float(trapezoid(precision, recall)) if len(recall) > 1 else 0.0
    return VprScores(recall_at=recall_at, recall_at_100p=at_100p, auc_pr=auc, precision=precision, recall=recall,
                     thresholds=thresholds, best=best.astype(np.int64), confidence=confidence, correct=correct,
                     positives=positives)
