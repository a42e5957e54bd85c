"""Results of ``posekit places``: matrices, closures, PR curves and a picture of the matrix."""

from __future__ import annotations

import csv
import io

import numpy as np

from posekit.places.evaluate import precision_recall
from posekit.places.pipeline import PlacesConfig, PlacesResult
from posekit.results import ResultsDir
from posekit.util.atomic import atomic_write
from posekit.util.figures import save_figure

__all__ = ["write_places_results"]


def _matrix_csv(matrix: np.ndarray) -> str:
    buffer = io.StringIO()
    np.savetxt(buffer, matrix, delimiter=",", fmt="%.6g")
    return buffer.getvalue()


def write_places_results(results: ResultsDir, result: PlacesResult, method: str, gt, config: PlacesConfig) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P = result.probabilities[method]
    with atomic_write(results.file("probabilities.npy"), "wb") as handle:
        np.save(handle, P, allow_pickle=False)
    results.write_text("probabilities.csv", _matrix_csv(P))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["query", "match", "probability", "matches", "inliers", "accepted",
                                                "reason"])
    writer.writeheader()
    for row in result.closures:
        writer.writerow(row)
    results.write_text("closures.csv", buffer.getvalue())
    accepted = np.zeros(len(P), dtype=bool)
    for c in result.closures:
        accepted[c["query"] - 1] |= c["accepted"]
    summary: dict = {"feature": result.feature, "words": result.vocabulary.size, "timings": result.timings,
                     "methods": {}}
    fig, axes = plt.subplots(1, 2 if gt is not None else 1, figsize=(12 if gt is not None else 6, 5))
    axes = np.atleast_1d(axes)
    im = axes[0].imshow(P, cmap="viridis", vmin=0, vmax=max(float(P.max()), 1e-9))
    axes[0].set_title(f"{method}: p(image i closes a loop with image j)")
    axes[0].set_xlabel("j (earlier image)")
    axes[0].set_ylabel("i (query image)")
    fig.colorbar(im, ax=axes[0], fraction=0.046)
    for name, matrix in result.probabilities.items():
        row: dict = {"accepted": int(accepted.sum()) if name == method else None}
        if gt is not None:
            curve = precision_recall(matrix, gt)
            row["recall_at_p1"] = curve.recall_at_precision(1.0)
            axes[1].plot(curve.recall, curve.precision, label=name)
        summary["methods"][name] = row
    if gt is not None:
        curve = precision_recall(P, gt, accepted=accepted)
        summary["methods"][f"{method} + geometric check"] = {"recall_at_p1": curve.recall_at_precision(1.0),
                                                             "accepted": int(accepted.sum())}
        axes[1].plot(curve.recall, curve.precision, "k--", label=f"{method} + geometric check")
        axes[1].set_xlabel("recall (loop queries)")
        axes[1].set_ylabel("precision")
        axes[1].set_xlim(0, 1)
        axes[1].set_ylim(0, 1.05)
        axes[1].legend(fontsize=8)
        axes[1].set_title("precision-recall")
    fig.tight_layout()
    save_figure(fig, results.file("probabilities.png"), dpi=100)
    results.write_json("metrics.json", summary)
    results.write_config(config)
    return summary
