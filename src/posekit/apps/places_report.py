"""Results of ``posekit places``: matrices, closures, precision-recall and a picture of the matrix.

:func:`write_places_results` writes ``probabilities.npy`` / ``.csv`` (the chosen method's
matrix), ``closures.csv`` and, unless ``plot`` is off, ``probabilities.png`` (the matrix, and
the precision-recall curves of every method when the ground truth is known); it returns the
metrics (feature, vocabulary size, timings, recall at precision 1 and closures of each method).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.places.evaluate import PrCurve, precision_recall
from posekit.places.pipeline import PlacesResult
from posekit.results import ResultsDir
from posekit.util.atomic import atomic_write
from posekit.util.figures import save_figure

__all__ = ["write_places_results"]

#: The closure columns of ``closures.csv``.
_CLOSURE_FIELDS = ["query", "match", "probability", "matches", "inliers", "accepted", "reason"]


def _matrix_csv(matrix: np.ndarray) -> str:
    buffer = io.StringIO()
    np.savetxt(buffer, matrix, delimiter=",", fmt="%.6g")
    return buffer.getvalue()


def _closures_csv(closures: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=_CLOSURE_FIELDS)
    writer.writeheader()
    for row in closures:
        writer.writerow(row)
    return buffer.getvalue()


def _accepted_queries(closures: list[dict], n: int) -> np.ndarray:
    """(n,) whether query image ``i`` (1-based in the closures) has an accepted closure."""
    accepted = np.zeros(n, dtype=bool)
    for c in closures:
        accepted[c["query"] - 1] |= c["accepted"]
    return accepted


def _geometric_label(method: str) -> str:
    return f"{method} + geometric check"


def _curves(result: PlacesResult, method: str, truth: np.ndarray, accepted: np.ndarray) -> dict[str, PrCurve]:
    """The precision-recall curve of every method, and of ``method`` with the geometric check."""
    curves = {name: precision_recall(matrix, truth) for name, matrix in result.probabilities.items()}
    curves[_geometric_label(method)] = precision_recall(result.probabilities[method], truth, accepted=accepted)
    return curves


def _method_rows(result: PlacesResult, method: str, accepted: np.ndarray,
                 curves: Mapping[str, PrCurve] | None) -> dict[str, dict]:
    """Per method: closures accepted (the chosen method only) and, with truth, recall at precision 1."""
    rows: dict[str, dict] = {}
    for name in result.probabilities:
        row: dict = {"accepted": int(accepted.sum()) if name == method else None}
        if curves is not None:
            row["recall_at_p1"] = curves[name].recall_at_precision(1.0)
        rows[name] = row
    if curves is not None:
        rows[_geometric_label(method)] = {"recall_at_p1": curves[_geometric_label(method)].recall_at_precision(1.0),
                                          "accepted": int(accepted.sum())}
    return rows


def _draw_pr(ax, curves: Mapping[str, PrCurve], method: str) -> None:
    geometric = _geometric_label(method)
    for name, curve in curves.items():
        if name != geometric:
            ax.plot(curve.recall, curve.precision, label=name)
    ax.plot(curves[geometric].recall, curves[geometric].precision, "k--", label=geometric)
    ax.set_xlabel("recall (loop queries)")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("precision-recall")


def _figure(results: ResultsDir, P: np.ndarray, method: str, curves: Mapping[str, PrCurve] | None) -> None:
    """``probabilities.png``: the matrix and, with truth, the precision-recall curves."""
    matplotlib.use("Agg")
    with_truth = curves is not None
    fig, axes = plt.subplots(1, 2 if with_truth else 1, figsize=(12 if with_truth else 6, 5))
    axes = np.atleast_1d(axes)
    im = axes[0].imshow(P, cmap="viridis", vmin=0, vmax=max(float(P.max()), 1e-9))
    axes[0].set_title(f"{method}: p(image i closes a loop with image j)")
    axes[0].set_xlabel("j (earlier image)")
    axes[0].set_ylabel("i (query image)")
    fig.colorbar(im, ax=axes[0], fraction=0.046)
    if curves is not None:
        _draw_pr(axes[1], curves, method)
    fig.tight_layout()
    save_figure(fig, results.file("probabilities.png"), dpi=100)


def write_places_results(results: ResultsDir, result: PlacesResult, method: str, truth: np.ndarray | None, *,
                         plot: bool = True) -> dict:
    """Write the matrices, closures and figure of one run; return its metrics.

    Parameters
    ----------
    results
        The run folder.
    result
        What :func:`posekit.places.pipeline.run_places` returned.
    method
        The probability matrix to write and draw (a key of ``result.probabilities``).
    truth
        ``(n, n)`` ground-truth loop matrix, or ``None``.
    plot
        Draw ``probabilities.png``.
    """
    P = result.probabilities[method]
    with atomic_write(results.file("probabilities.npy"), "wb") as handle:
        np.save(handle, P, allow_pickle=False)
    results.write_text("probabilities.csv", _matrix_csv(P))
    results.write_text("closures.csv", _closures_csv(result.closures))
    accepted = _accepted_queries(result.closures, len(P))
    curves = _curves(result, method, truth, accepted) if truth is not None else None
    if plot:
        _figure(results, P, method, curves)
    return {"feature": result.feature, "words": result.vocabulary.size, "timings": result.timings,
            "methods": _method_rows(result, method, accepted, curves)}
