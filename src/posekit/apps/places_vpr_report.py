"""Results of a place-recognition run: similarity matrix, best matches, VPR scores and figures.

:func:`write_vpr_results` writes

- ``similarity.npy``: the final ``(Q, R)`` float64 similarity (NaN: not a candidate), rows in
  the order of ``matches.csv``;
- ``matches.csv``: per query its image number and file, the best reference's number and file,
  the score, with truth whether it is right, with the gate the verified reference and inliers;
- with truth ``pr_curve.csv`` and, unless ``plot`` is off, ``pr_curve.png`` (the method's curve
  before sequence matching, after it, and gated) and ``similarity.png``;

and returns the metrics: method, timings and, with truth, the VPR scores (recall@1/5/10,
recall@100 %P, AUC-PR) of the final matrix (``scores``), of each method's raw matrix (``raw``)
and of the gated matches (``scores["gated"]``).
"""

from __future__ import annotations

import csv
import io

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.places.image_set import ImageSet
from posekit.places.traverse import VprResult
from posekit.places.vpr_metrics import VprScores, vpr_scores
from posekit.results import ResultsDir
from posekit.util.atomic import atomic_write
from posekit.util.figures import save_figure

__all__ = ["write_vpr_results"]


def _matches_csv(result: VprResult, query: ImageSet, reference: ImageSet, scores: VprScores | None) -> str:
    S = result.similarity
    ranked = np.where(np.isfinite(S), S, -np.inf)
    best = np.argmax(ranked, axis=1)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    header = ["query", "query_file", "reference", "reference_file", "score"]
    header += ["correct"] if scores is not None else []
    header += ["gated_reference", "gated_inliers"] if result.gate is not None else []
    writer.writerow(header)
    for q, r in enumerate(best):
        ok = np.isfinite(ranked[q, r])
        row: list = [int(query.numbers[q]), query.paths[q].name, int(reference.numbers[r]) if ok else "",
                     reference.paths[r].name if ok else "", f"{S[q, r]:.6g}" if ok else ""]
        if scores is not None:
            row.append(int(bool(scores.correct[q])))
        if result.gate is not None:
            g = int(result.gate.match[q])
            row += [int(reference.numbers[g]) if g >= 0 else "", int(result.gate.inliers[q])]
        writer.writerow(row)
    return buffer.getvalue()


def _pr_csv(scores: VprScores) -> str:
    buffer = io.StringIO()
    buffer.write("threshold,precision,recall\n")
    for t, p, r in zip(scores.thresholds, scores.precision, scores.recall):
        buffer.write(f"{t:.6g},{p:.6g},{r:.6g}\n")
    return buffer.getvalue()


def _figures(results: ResultsDir, S: np.ndarray, curves: dict[str, VprScores], method: str) -> None:
    matplotlib.use("Agg")
    fig, ax = plt.subplots(figsize=(6, 5))
    for name, sc in curves.items():
        ax.plot(sc.recall, sc.precision, label=f"{name} (R@1 {sc.recall_at[1]:.2f}, R@100%P {sc.recall_at_100p:.2f})")
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    ax.set_title(f"precision-recall ({method})")
    fig.tight_layout()
    save_figure(fig, results.file("pr_curve.png"), dpi=100)
    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.imshow(np.where(np.isfinite(S), S, np.nan), cmap="viridis", aspect="auto")
    ax.set_xlabel("reference image")
    ax.set_ylabel("query image")
    ax.set_title(f"similarity ({method})")
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    save_figure(fig, results.file("similarity.png"), dpi=100)


def write_vpr_results(results: ResultsDir, result: VprResult, query: ImageSet, reference: ImageSet,
                      truth: np.ndarray | None, *, method: str, plot: bool = True) -> dict:
    """Write the files of one run (see module notes); return its metrics.

    ``truth`` ``(Q, R)`` bool over the usable images (or None).
    """
    with atomic_write(results.file("similarity.npy"), "wb") as handle:
        np.save(handle, result.similarity, allow_pickle=False)
    metrics: dict = {"method": method, "timings_cpu_s": result.timings}
    final = vpr_scores(result.similarity, truth) if truth is not None else None
    results.write_text("matches.csv", _matches_csv(result, query, reference, final))
    if result.gate is not None:
        metrics["gate"] = {"checked_pairs": result.gate.checked, "verified": int((result.gate.match >= 0).sum())}
    if truth is None or final is None:
        return metrics
    curves = {f"{m} (raw)": vpr_scores(S, truth) for m, S in result.raw.items()}
    curves[f"{method} final"] = final
    scores: dict = final.as_dict()
    if result.gate is not None:
        gated = vpr_scores(result.gate.similarity, truth, ks=(1,))
        curves[f"{method} gated"] = gated
        scores["gated"] = gated.as_dict()
    metrics["scores"] = scores
    metrics["raw"] = {m: curves[f"{m} (raw)"].as_dict() for m in result.raw}
    results.write_text("pr_curve.csv", _pr_csv(final))
    if plot:
        _figures(results, result.similarity, curves, method)
    return metrics
