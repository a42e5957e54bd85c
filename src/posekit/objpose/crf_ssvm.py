"""Structured-SVM learning of the CRF weights (design 003 §5.1), by 1-slack cutting planes.

The CRF scores a labelling ``y`` (1 = foreground) of image ``x`` by ``theta . Psi(x, y)`` with

``Psi(x, y) = (1/N) [ sum_i y_i g_i,  sum_i y_i,  -sum_(i,j) e_ij [y_i != y_j] ]``

(``g_i``: the standardised unary features of :func:`~posekit.objpose.crf_features.unary_features`,
``e_ij``: the contrast factors of :func:`~posekit.objpose.segmentation.contrast_weights`,
``N`` pixels), so ``theta = (w_D, bias, w_V)`` and MAP inference is the graph cut that
:func:`~posekit.objpose.segmentation.graph_cut` solves. Learning minimises

``1/2 |theta|^2 + C xi  s.t.  theta . (1/n) sum_k [Psi(x_k, y_k) - Psi(x_k, y'_k)] >= (1/n) sum_k D(y_k, y'_k) - xi``

for all labellings ``y'`` (Joachims, Finley & Yu 2009, the 1-slack formulation; Szummer, Kohli &
Hoiem 2008 for graph-cut CRFs), with ``w_V >= 0`` so that every cut stays submodular. The loss
``D`` is a Hamming loss, by default the class-balanced ``(FN / n_fg + FP / n_bg) / 2``
(``loss="balanced"``), or ``(FN + FP) / (2 n_fg)`` (``loss="foreground"``: errors counted
against the object's size, weighing a false positive like a false negative as F1 does; it did
better on the generated scenes and worse on the real mOSD images, see ``bench.objpose``). Both split over pixels, so the most violated labelling (loss-augmented
inference) is again one exact graph cut per training image. The small quadratic programme over the working set is solved by SLSQP.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from posekit.errors import ConfigError, DataError
from posekit.objpose.crf_features import unary_features
from posekit.objpose.segmentation import ColourModel, contrast_weights, graph_cut, lab_from_rgb

__all__ = ["SsvmResult", "fit_ssvm"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class SsvmResult:
    """Learned weights in raw feature units (``w`` (F,), ``bias``, ``pairwise``) and the trace."""

    w: np.ndarray
    bias: float
    pairwise: float
    iterations: int
    converged: bool
    objective: float
    training_loss: float       #: mean Hamming loss (as learned) of the MAP labellings at the end


@dataclass
class _Example:
    g: np.ndarray          # (N, F) standardised features
    y: np.ndarray          # (N,) bool truth
    ex: np.ndarray         # (H, W-1) contrast factors
    ey: np.ndarray         # (H-1, W)
    shape: tuple[int, int]
    loss_unary: np.ndarray  # (N,) N * (per-pixel loss of labelling 1 minus labelling 0)
    c_fn: float             # loss of one false negative / one false positive
    c_fp: float

    def psi(self, y: np.ndarray) -> np.ndarray:
        n = len(y)
        yy = y.reshape(self.shape)
        cut = float((self.ex * (yy[:, 1:] != yy[:, :-1])).sum() + (self.ey * (yy[1:] != yy[:-1])).sum())
        yf = y.astype(np.float64)
        return np.concatenate([yf @ self.g, [float(yf.sum()), -cut]]) / n

    def loss(self, y: np.ndarray) -> float:
        return float(self.c_fn * np.sum(self.y & ~y) + self.c_fp * np.sum(~self.y & y))

    def infer(self, theta: np.ndarray, *, loss_augmented: bool) -> np.ndarray:
        u = self.g @ theta[:-2] + theta[-2]
        if loss_augmented:
            u = u + self.loss_unary
        return graph_cut(u.reshape(self.shape), self.ex, self.ey, max(0.0, float(theta[-1]))).ravel()


def _solve_qp(dpsi: np.ndarray, losses: np.ndarray, C: float, theta0: np.ndarray) -> tuple[np.ndarray, float]:
    """``min 1/2 |theta|^2 + C xi`` s.t. ``dpsi @ theta >= losses - xi``, ``xi >= 0``, ``theta[-1] >= 0``."""
    d = dpsi.shape[1]
    x0 = np.append(theta0, max(0.0, float(np.max(losses - dpsi @ theta0))))
    cons = [{"type": "ineq", "fun": lambda x: dpsi @ x[:d] - losses + x[d], "jac": lambda x: np.c_[dpsi, np.ones(len(dpsi))]}]
    bounds = [(None, None)] * (d - 1) + [(0.0, None), (0.0, None)]
    res = minimize(lambda x: 0.5 * x[:d] @ x[:d] + C * x[d], x0,
                   jac=lambda x: np.append(x[:d], C), bounds=bounds, constraints=cons, method="SLSQP",
                   options={"maxiter": 500, "ftol": 1e-12})
    x = res.x
    xi = max(float(x[d]), float(np.max(losses - dpsi @ x[:d])), 0.0)
    return x[:d], xi


def fit_ssvm(images: list[np.ndarray], masks: list[np.ndarray], colours: ColourModel, *, C: float = 1e4,
             loss: str = "balanced", max_iterations: int = 150, tol: float = 1e-3,
             features: list[np.ndarray] | None = None) -> SsvmResult:
    """Structured-SVM CRF weights from ``(H, W, 3)`` uint8 images and ``(H, W)`` bool masks.

    Parameters
    ----------
    C
        Weight of the (1-slack) margin violation against ``1/2 |theta|^2``.
    loss
        ``"foreground"`` or ``"balanced"`` Hamming loss (see the module docstring).
    tol
        Stop when the most violated constraint exceeds the working set's slack by less than
        this (in units of the balanced loss).
    features
        The images' :func:`~posekit.objpose.crf_features.unary_features`, when already computed.
    """
    if loss not in ("foreground", "balanced"):
        raise ConfigError(f"structured SVM loss must be 'foreground' or 'balanced', got {loss!r}")
    if len(images) != len(masks) or not images:
        raise DataError(f"structured SVM needs matching images and masks, got {len(images)} and {len(masks)}")
    labs = [lab_from_rgb(im) for im in images]
    feats = features if features is not None else [unary_features(im, colours, lab=lab)
                                                   for im, lab in zip(images, labs, strict=True)]
    X = np.concatenate([f.reshape(-1, f.shape[-1]) for f in feats])
    mu, sd = X.mean(0), X.std(0) + 1e-9
    examples = []
    ys = [np.asarray(m, bool).ravel() for m in masks]
    if not any(y.any() for y in ys) or all(y.all() for y in ys):
        raise DataError("structured SVM needs both foreground and background pixels in the training images")
    for f, m, lab, y in zip(feats, masks, labs, ys, strict=True):
        if np.shape(m) != f.shape[:2]:
            raise DataError(f"image {f.shape[:2]} and mask {np.shape(m)} differ in size")
        ex, ey, _ = contrast_weights(lab)
        n, n_fg = y.size, int(y.sum())
        c_fn = 1.0 / (2.0 * max(1, n_fg))
        c_fp = c_fn if loss == "foreground" else 1.0 / (2.0 * max(1, n - n_fg))
        loss_unary = n * np.where(y, -c_fn, c_fp)
        examples.append(_Example(((f.reshape(-1, f.shape[-1]) - mu) / sd), y, ex, ey, m.shape, loss_unary,
                                 c_fn, c_fp))
    psi_true = [e.psi(e.y) for e in examples]
    d = X.shape[1] + 2
    theta, xi = np.zeros(d), 0.0
    rows: list[np.ndarray] = []
    losses: list[float] = []
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        dp, ls = np.zeros(d), 0.0
        for e, pt in zip(examples, psi_true, strict=True):
            yhat = e.infer(theta, loss_augmented=True)
            dp += pt - e.psi(yhat)
            ls += e.loss(yhat)
        dp /= len(examples)
        ls /= len(examples)
        violation = ls - float(dp @ theta)
        if violation <= xi + tol:
            converged = True
            break
        rows.append(dp)
        losses.append(ls)
        theta, xi = _solve_qp(np.array(rows), np.array(losses), C, theta)
    objective = 0.5 * float(theta @ theta) + C * xi
    train_loss = float(np.mean([e.loss(e.infer(theta, loss_augmented=False)) for e in examples]))
    log.info("structured SVM: %d iterations, objective %.4g, training loss %.4f", it, objective, train_loss)
    a = theta[:-2] / sd
    return SsvmResult(w=a, bias=float(theta[-2] - a @ mu), pairwise=max(0.0, float(theta[-1])), iterations=it,
                      converged=converged, objective=objective, training_loss=train_loss)
