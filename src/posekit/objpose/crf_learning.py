"""Unary features (colour back-projection + a Gabor bank on luminance) and their learned weights.

Design 003 §5.1: ``D_i(y_i) = w_D · γ_i`` with ``γ_i`` = the foreground and background colour
back-projections and a 4-filter Gabor bank (2 scales × 2 orientations) on the Lab luminance,
and the contrast-sensitive pairwise weight ``w_V``. :meth:`UnaryWeights.fit` learns
``w = (w_D, bias, w_V)`` in one of two ways:

- ``method="ssvm"`` (default): the design's structured SVM, 1-slack cutting planes with exact
  graph-cut loss-augmented inference (:mod:`.crf_ssvm`); all weights jointly, on the
  labelling the CRF actually produces;
- ``method="logistic"``: ``w_D`` and the bias by a logistic regression on (balanced) training
  pixels, then ``w_V`` picked from a short list by the F1 of the graph-cut segmentation of the
  training images. Twenty times cheaper to train, and as good where the colours separate the
  object almost perfectly.

``bench.objpose`` compares both (generated scenes and the real mOSD images): the structured SVM
scores the higher F1 on the held-out real mOSD scenes, which is why it is the default.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.errors import ConfigError, DataError, FormatError
from posekit.objpose.crf_features import gabor_bank, unary_features
from posekit.objpose.crf_ssvm import fit_ssvm
from posekit.objpose.segmentation import (
    ColourModel,
    _bin_index,
    lab_from_rgb,
    segment_unary,
    segmentation_scores,
)
from posekit.util.atomic import atomic_write_bytes

__all__ = ["UnaryWeights"]


@dataclass(frozen=True)
class UnaryWeights:
    """``w_D`` (6,), bias and the pairwise weight ``w_V`` of the CRF."""

    w: np.ndarray
    bias: float
    pairwise: float

    def unary(self, features: np.ndarray) -> np.ndarray:
        """``(H, W)`` foreground log odds (positive = foreground)."""
        return features @ self.w + self.bias

    @classmethod
    def fit(cls, images: list[np.ndarray], masks: list[np.ndarray], colours: ColourModel, *,
            pairwise_grid: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 4.0), max_pixels: int = 40000,
            rng: np.random.Generator | None = None, method: str = "ssvm", C: float = 1e4,
            loss: str = "balanced", max_iterations: int = 150) -> UnaryWeights:
        """Learn the CRF weights from ``(H, W, 3)`` uint8 images and ``(H, W)`` bool masks.

        ``method="ssvm"``: structured SVM (``C``, ``loss``, ``max_iterations``: see
        :func:`~posekit.objpose.crf_ssvm.fit_ssvm`). ``method="logistic"``: logistic regression
        of ``w_D`` on at most ``max_pixels`` balanced training pixels, then ``w_V`` from
        ``pairwise_grid`` by F1.
        """
        if method == "ssvm":

            r = fit_ssvm(images, masks, colours, C=C, loss=loss, max_iterations=max_iterations)
            return cls(r.w, r.bias, r.pairwise)
        if method != "logistic":
            raise ConfigError(f"CRF learning method must be 'ssvm' or 'logistic', got {method!r}")
        rng = np.random.default_rng(0) if rng is None else rng
        feats = [unary_features(im, colours) for im in images]
        X = np.concatenate([f.reshape(-1, f.shape[-1]) for f in feats])
        y = np.concatenate([np.asarray(m, bool).ravel() for m in masks])
        if y.sum() == 0 or y.all():
            raise DataError("CRF learning needs both foreground and background pixels")
        pos, neg = np.nonzero(y)[0], np.nonzero(~y)[0]
        take = min(max_pixels // 2, len(pos), len(neg))
        sel = np.concatenate([rng.choice(pos, take, replace=False), rng.choice(neg, take, replace=False)])
        mu, sd = X[sel].mean(0), X[sel].std(0) + 1e-9
        A = np.c_[(X[sel] - mu) / sd, np.ones(len(sel))]
        t = y[sel].astype(float)
        beta = np.zeros(A.shape[1])
        for _ in range(25):                                   # Newton (IRLS), small ridge
            p = 1 / (1 + np.exp(-A @ beta))
            g = A.T @ (p - t) + 1e-3 * beta
            H = (A * (p * (1 - p))[:, None]).T @ A + 1e-3 * np.eye(len(beta))
            step = np.linalg.solve(H, g)
            beta -= step
            if np.abs(step).max() < 1e-8:
                break
        w = beta[:-1] / sd
        b = float(beta[-1] - (beta[:-1] / sd) @ mu)
        best = None
        for wv in pairwise_grid:
            f1 = np.mean([segmentation_scores(segment_unary(f @ w + b, im, crf_weight=wv), m)["f1"]
                          for f, im, m in zip(feats, images, masks, strict=True)])
            if best is None or f1 > best[0] + 1e-4:
                best = (f1, wv)
        if best is None:
            raise ConfigError("CRF learning needs at least one pairwise weight in pairwise_grid")
        return cls(w, b, float(best[1]))

    def unary_image(self, lab: np.ndarray, colours: ColourModel) -> np.ndarray:
        """:meth:`unary` of an image's features without building them: ``(H, W)`` log odds
        from a :func:`lab_from_rgb` image (the colour terms folded into one table look-up)."""
        import cv2

        w = np.asarray(self.w, dtype=np.float64)
        table = w[0] * colours.log_fg + w[1] * colours.log_bg + self.bias
        out = table[_bin_index(lab)]
        L = np.ascontiguousarray(lab[..., 0] / 100.0, dtype=np.float32)
        for wk, k in zip(w[2:], gabor_bank(), strict=True):
            out += wk * np.abs(cv2.filter2D(L, cv2.CV_32F, k.astype(np.float32), borderType=cv2.BORDER_CONSTANT))
        return out

    def segment(self, rgb: np.ndarray, colours: ColourModel) -> np.ndarray:
        """``(H, W)`` bool foreground by the learned CRF (graph cut when ``pairwise > 0``)."""
        lab = lab_from_rgb(rgb)
        return segment_unary(self.unary_image(lab, colours), rgb, crf_weight=self.pairwise, lab=lab)

    def save(self, path: str | Path) -> None:
        """Write the weights as a .npz (``w``, ``bias``, ``pairwise``), atomically."""
        buf = io.BytesIO()
        np.savez(buf, w=self.w, bias=self.bias, pairwise=self.pairwise)
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> UnaryWeights:
        """Read weights written by :meth:`save`."""
        try:
            z = np.load(path)
            out = cls(np.asarray(z["w"], dtype=np.float64), float(z["bias"]), float(z["pairwise"]))
        except (OSError, KeyError, ValueError) as exc:
            raise FormatError(path, f"expected CRF weights .npz (w, bias, pairwise): {exc}") from exc
        if out.w.shape != (2 + len(gabor_bank()),) or not np.isfinite(out.w).all() or not out.pairwise >= 0:
            raise FormatError(path, f"expected {2 + len(gabor_bank())} finite unary weights and a pairwise "
                                    f"weight >= 0, got shape {out.w.shape} and {out.pairwise}")
        return out
