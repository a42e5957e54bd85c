"""Colour segmentation: Lab histogram back-projection, optionally smoothed by a graph-cut CRF.

:class:`ColourModel` holds a foreground and a background colour histogram in CIE Lab, learned
from labelled images. ``log_odds`` back-projects both onto a new image; a pixel is foreground
when ``log n_fg(x) - log n_bg(x) > threshold`` (histogram counts). The threshold is fitted on the training pixels
(the value maximising F1), so no tuning constant is hidden.

:func:`segment` with ``crf_weight > 0`` solves the binary pairwise CRF
``E(y) = sum_i D_i(y_i) + sum_(i,j) w_V exp(-beta ||x_i - x_j||^2) [y_i != y_j]`` on the
4-connected grid exactly by graph cuts (PyMaxflow); unary ``D_i`` = the back-projected log odds
(minus the threshold). The exponential contrast term is the usual submodular contrast-sensitive
form: a literal ``w_V ||x_i - x_j||^2`` would make cuts cheapest between *similar* colours.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.util.atomic import atomic_write_bytes
from posekit.util.optional import require

__all__ = ["ColourModel", "contrast_weights", "graph_cut", "lab_from_rgb", "segment", "segment_unary",
           "segmentation_scores"]

_BINS = (8, 16, 16)


def lab_from_rgb(rgb: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 sRGB -> CIE Lab (D65): L in [0, 100], a and b in about [-128, 127].

    Evaluated through a 256-entry linearisation table and a cube-root table-free formula.
    """
    srgb = np.arange(256) / 255.0
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    rgb_lin = lin[np.asarray(rgb, dtype=np.uint8)]
    M = np.array([[0.4124564, 0.3575761, 0.1804375],
                  [0.2126729, 0.7151522, 0.0721750],
                  [0.0193339, 0.1191920, 0.9503041]]) / np.array([0.95047, 1.0, 1.08883])[:, None]
    xyz = rgb_lin @ M.T
    d = 6.0 / 29.0
    f = np.where(xyz > d ** 3, np.cbrt(xyz), xyz / (3 * d * d) + 4.0 / 29.0)
    return np.stack([116.0 * f[..., 1] - 16.0, 500.0 * (f[..., 0] - f[..., 1]),
                     200.0 * (f[..., 1] - f[..., 2])], axis=-1)


def _bin_index(lab: np.ndarray) -> np.ndarray:
    L = np.clip((lab[..., 0] / 100.0 * _BINS[0]).astype(int), 0, _BINS[0] - 1)
    a = np.clip(((lab[..., 1] + 128.0) / 256.0 * _BINS[1]).astype(int), 0, _BINS[1] - 1)
    b = np.clip(((lab[..., 2] + 128.0) / 256.0 * _BINS[2]).astype(int), 0, _BINS[2] - 1)
    return (L * _BINS[1] + a) * _BINS[2] + b


@dataclass(frozen=True)
class ColourModel:
    """Foreground/background Lab histograms (log pixel counts) and the decision threshold."""

    name: str
    log_fg: np.ndarray
    log_bg: np.ndarray
    threshold: float

    @classmethod
    def fit(cls, images: list[np.ndarray], masks: list[np.ndarray], *, name: str = "object",
            prior_count: float = 1.0) -> ColourModel:
        """Learn from ``(H, W, 3)`` uint8 RGB images and ``(H, W)`` bool foreground masks.

        The log odds are of pixel *counts* (class posterior odds, the class priors of the
        training images included), with ``prior_count`` pseudo-pixels of background and a
        hundredth of that of foreground in every bin, so a colour never seen in training is
        background (log odds -4.6) rather than favoured by the smaller foreground total.
        """
        n = int(np.prod(_BINS))
        fg, bg = np.full(n, 0.01 * prior_count), np.full(n, prior_count)
        idx_all, y_all = [], []
        for rgb, mask in zip(images, masks, strict=True):
            if rgb.shape[:2] != mask.shape:
                raise DataError(f"image {rgb.shape[:2]} and mask {mask.shape} differ in size")
            idx = _bin_index(lab_from_rgb(rgb)).ravel()
            m = mask.ravel().astype(bool)
            fg += np.bincount(idx[m], minlength=n)
            bg += np.bincount(idx[~m], minlength=n)
            idx_all.append(idx)
            y_all.append(m)
        if fg.sum() <= n * 0.01 * prior_count:
            raise DataError("colour model training needs foreground pixels; every mask is empty")
        log_fg, log_bg = np.log(fg), np.log(bg)
        # threshold: maximise F1 on the training pixels
        score = (log_fg - log_bg)[np.concatenate(idx_all)]
        y = np.concatenate(y_all)
        cands = np.unique(np.quantile(score, np.linspace(0.0, 0.999, 200)))
        f1 = []
        for c in cands:
            pred = score > c
            tp = np.sum(pred & y)
            f1.append(2 * tp / max(1, pred.sum() + y.sum()))
        return cls(name, log_fg, log_bg, float(cands[int(np.argmax(f1))]))

    def log_odds(self, rgb: np.ndarray) -> np.ndarray:
        """``(H, W)`` back-projected log odds ``log n_fg(colour) - log n_bg(colour)``."""
        return self.log_odds_lab(lab_from_rgb(rgb))

    def log_odds_lab(self, lab: np.ndarray) -> np.ndarray:
        """:meth:`log_odds` of an image already converted by :func:`lab_from_rgb`."""
        return (self.log_fg - self.log_bg)[_bin_index(lab)]

    def save(self, path: str | Path) -> None:
        buf = io.BytesIO()
        np.savez(buf, name=self.name, log_fg=self.log_fg, log_bg=self.log_bg, threshold=self.threshold)
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> ColourModel:
        try:
            z = np.load(path)
            model = cls(str(z["name"]), z["log_fg"], z["log_bg"], float(z["threshold"]))
        except (OSError, KeyError, ValueError) as exc:
            raise FormatError(path, f"expected a colour model .npz (name, log_fg, log_bg, threshold): {exc}") from exc
        if model.log_fg.shape != (int(np.prod(_BINS)),):
            raise FormatError(path, f"expected {int(np.prod(_BINS))} histogram bins, got {model.log_fg.shape}")
        return model


def segment(rgb: np.ndarray, model: ColourModel, *, crf_weight: float = 0.0, beta: float | None = None) -> np.ndarray:
    """``(H, W)`` bool foreground mask of ``rgb`` (uint8) under ``model``.

    ``crf_weight`` (w_V, in log-odds units) > 0 smooths the labelling by an exact graph cut.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise DataError(f"segment needs an (H, W, 3) colour image, got shape {rgb.shape}")
    lab = lab_from_rgb(rgb)
    unary = model.log_odds_lab(lab) - model.threshold
    return segment_unary(unary, rgb, crf_weight=crf_weight, beta=beta, lab=lab)


def contrast_weights(lab: np.ndarray, beta: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Contrast-sensitive edge factors ``exp(-beta ||x_i - x_j||^2)`` of the 4-connected grid.

    Parameters
    ----------
    lab
        ``(H, W, 3)`` Lab image.
    beta
        Contrast scale; default ``1 / (2 mean ||x_i - x_j||^2)`` over the image's edges.

    Returns
    -------
    ``(H, W-1)`` horizontal and ``(H-1, W)`` vertical factors in (0, 1], and the beta used.
    """
    lab = np.asarray(lab, dtype=np.float32)
    gx = lab[:, 1:] - lab[:, :-1]
    gy = lab[1:] - lab[:-1]
    dx = np.einsum("hwc,hwc->hw", gx, gx)
    dy = np.einsum("hwc,hwc->hw", gy, gy)
    if beta is None:
        beta = 1.0 / (2.0 * max(1e-6, (float(dx.sum()) + float(dy.sum())) / max(1, dx.size + dy.size)))
    return np.exp(-beta * dx).astype(np.float64), np.exp(-beta * dy).astype(np.float64), float(beta)


def graph_cut(unary: np.ndarray, edges_x: np.ndarray, edges_y: np.ndarray, weight: float) -> np.ndarray:
    """Exact MAP of ``max_y sum_i y_i unary_i - weight sum_(i,j) e_ij [y_i != y_j]`` by one max-flow.

    ``unary`` (H, W) foreground log odds; ``edges_x`` (H, W-1) and ``edges_y`` (H-1, W) the
    non-negative edge factors (:func:`contrast_weights`); ``weight >= 0``. Returns the (H, W)
    bool labelling (True = foreground). The graph is built with one vectorised edge insertion.
    """
    maxflow = require("maxflow", extra="objpose", purpose="graph-cut CRF segmentation (PyPI: PyMaxflow)")
    H, W = unary.shape
    n = H * W
    g = maxflow.Graph[float](n, 2 * n)
    g.add_nodes(n)
    idx = np.arange(n, dtype=np.int64).reshape(H, W)
    i = np.concatenate([idx[:, :-1].ravel(), idx[:-1].ravel()])
    j = np.concatenate([idx[:, 1:].ravel(), idx[1:].ravel()])
    cap = weight * np.concatenate([np.ravel(edges_x), np.ravel(edges_y)])
    g.add_edges(i, j, cap, cap)
    # source side = foreground: cost of labelling bg is max(unary, 0), fg is max(-unary, 0)
    u = np.asarray(unary, dtype=np.float64)
    g.add_grid_tedges(idx, np.maximum(u, 0), np.maximum(-u, 0))
    g.maxflow()
    return ~g.get_grid_segments(idx)


def segment_unary(unary: np.ndarray, rgb: np.ndarray, *, crf_weight: float = 0.0,
                  beta: float | None = None, lab: np.ndarray | None = None) -> np.ndarray:
    """Binary CRF labelling of ``(H, W)`` foreground log odds ``unary`` (> 0 = foreground);
    the pairwise contrast term uses the Lab colours of ``rgb`` (or ``lab`` when given, to skip
    the conversion). Exact by graph cut."""
    if crf_weight <= 0:
        return unary > 0
    ex, ey, _ = contrast_weights(lab_from_rgb(rgb) if lab is None else lab, beta)
    return graph_cut(unary, ex, ey, crf_weight)


def segmentation_scores(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Precision, recall, F1 and IoU of a binary segmentation."""
    pred, truth = np.asarray(pred, bool), np.asarray(truth, bool)
    tp = float(np.sum(pred & truth))
    fp, fn = float(np.sum(pred & ~truth)), float(np.sum(~pred & truth))
    prec = tp / max(1.0, tp + fp)
    rec = tp / max(1.0, tp + fn)
    return {"precision": prec, "recall": rec, "f1": 2 * prec * rec / max(1e-12, prec + rec),
            "iou": tp / max(1.0, tp + fp + fn)}
