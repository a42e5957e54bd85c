"""The unary features of the segmentation CRF: colour-bin log counts and Gabor texture.

Shared by the logistic fit (:mod:`posekit.objpose.crf_learning`) and the structured SVM
(:mod:`posekit.objpose.crf_ssvm`).
"""

from __future__ import annotations

import cv2
import numpy as np

from posekit.objpose.segmentation import ColourModel, _bin_index, lab_from_rgb

__all__ = ["gabor_bank", "unary_features"]


def gabor_bank(scales: tuple[float, ...] = (1.5, 3.0), orientations: int = 2) -> list[np.ndarray]:
    """Even (cosine) Gabor kernels, zero mean, unit L1 norm; wavelength 4·sigma."""
    out = []
    for s in scales:
        r = int(np.ceil(3 * s))
        y, x = np.mgrid[-r:r + 1, -r:r + 1].astype(float)
        for k in range(orientations):
            th = np.pi * k / orientations
            xr = x * np.cos(th) + y * np.sin(th)
            g = np.exp(-(x * x + y * y) / (2 * s * s)) * np.cos(2 * np.pi * xr / (4 * s))
            g -= g.mean()
            out.append(g / np.abs(g).sum())
    return out


def unary_features(rgb: np.ndarray, colours: ColourModel, *, lab: np.ndarray | None = None) -> np.ndarray:
    """``(H, W, 6)`` features: log n_fg, log n_bg of the pixel's colour bin, 4 |Gabor| responses.

    ``lab``: the :func:`lab_from_rgb` image when the caller has it already. The Gabor filters
    run as direct float32 correlations (OpenCV; the kernels are symmetric, so correlation =
    convolution), zero padding at the border like ``fftconvolve(mode="same")``.
    """
    lab = lab_from_rgb(rgb) if lab is None else lab
    idx = _bin_index(lab)
    L = np.ascontiguousarray(lab[..., 0] / 100.0, dtype=np.float32)
    gab = [np.abs(cv2.filter2D(L, cv2.CV_32F, k.astype(np.float32), borderType=cv2.BORDER_CONSTANT))
           for k in gabor_bank()]
    return np.stack([colours.log_fg[idx], colours.log_bg[idx], *gab], axis=-1)
