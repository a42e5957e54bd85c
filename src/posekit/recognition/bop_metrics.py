"""BOP pose-error metrics that need no rendering: MSSD and MSPD with the objects' symmetries,
and their average recall (Hodaň et al., BOP Challenge 2019/2020).

- MSSD (m): ``min over symmetries S of max over model points x of |T_est x − T_gt S x|``;
  correct below θ ∈ {0.05, 0.10, …, 0.50} × the object's diameter.
- MSPD (px): the same on the image projections; correct below θ ∈ {5, 10, …, 50} px × w / 640.
- Average recall: the mean over the thresholds of the share of estimates below each.

Symmetries come from a BOP ``models_info.json`` entry: ``symmetries_discrete`` (row-major 4 × 4,
translation in the file's unit) and ``symmetries_continuous`` (``axis``, ``offset``), the
continuous ones sampled in ``ceil(π / max_sym_disc_step)`` steps of the full turn, every
discrete one (the identity included) combined with every continuous step.

- VSD (Visible Surface Discrepancy, the "bop19" visibility): the model's depth rendered at the
  estimated and the true pose (:func:`render_model_depth`: a z-buffer of dense surface samples)
  and the test depth image, all as distances from the camera centre; a pixel of the union of
  the two visible masks counts as bad outside their intersection or where the two distances
  differ by at least τ (× the diameter); correct below θ; τ and θ both in {0.05, …, 0.50}, δ =
  15 mm. The BOP average recall is the mean of AR_VSD, AR_MSSD and AR_MSPD.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from posekit.errors import DataError
from posekit.geometry.so3 import so3_exp

__all__ = ["MSPD_THRESHOLDS_PX", "MSSD_THRESHOLD_FRACTIONS", "VSD_FRACTIONS", "average_recall", "mspd", "mssd",
           "render_model_depth", "symmetry_transforms", "vsd", "vsd_average_recall"]

#: MSSD correctness thresholds as fractions of the object diameter (BOP'19)
MSSD_THRESHOLD_FRACTIONS = tuple(np.round(np.arange(0.05, 0.51, 0.05), 2))
#: MSPD correctness thresholds (px) for a 640-pixel-wide image (BOP'19)
MSPD_THRESHOLDS_PX = tuple(float(v) for v in range(5, 51, 5))
#: VSD misalignment tolerances τ and correctness thresholds θ, as fractions (τ of the diameter)
VSD_FRACTIONS = MSSD_THRESHOLD_FRACTIONS


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def symmetry_transforms(model_info: Mapping[str, Any], *, unit_to_m: float = 0.001,
                        max_sym_disc_step: float = 0.01) -> np.ndarray:
    """``(K, 4, 4)`` symmetry transforms of a BOP ``models_info.json`` entry, translations in m.

    Parameters
    ----------
    model_info
        The object's entry: optional ``symmetries_discrete`` (lists of 16 numbers) and
        ``symmetries_continuous`` (dicts with ``axis`` and ``offset``, in the file's unit).
    unit_to_m
        Metres per unit of the file (BOP: mm, 0.001).
    max_sym_disc_step
        A continuous symmetry is sampled in ``ceil(π / max_sym_disc_step)`` steps of 2π.
    """
    discrete = [np.eye(4)]
    for k, flat in enumerate(model_info.get("symmetries_discrete", [])):
        try:
            T = np.asarray(flat, dtype=np.float64).reshape(4, 4).copy()
        except (TypeError, ValueError):
            raise DataError(f"discrete symmetry {k} must hold 16 numbers (a row-major 4x4 transform)") from None
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise DataError(f"a discrete symmetry must be a rigid 4x4 transform, got last row {T[3]}")
        T[:3, 3] *= unit_to_m
        discrete.append(T)
    continuous = [np.eye(4)]
    steps = int(np.ceil(np.pi / max_sym_disc_step))
    for k, sym in enumerate(model_info.get("symmetries_continuous", [])):
        try:
            axis = np.asarray(sym["axis"], dtype=np.float64).reshape(3)
            offset = np.asarray(sym.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3) * unit_to_m
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DataError(f"continuous symmetry {k} must be an object with a 3-vector 'axis' (and 'offset')"
                            ) from None
        if np.linalg.norm(axis) < 1e-12:
            raise DataError("a continuous symmetry needs a non-zero axis")
        axis = axis / np.linalg.norm(axis)
        for i in range(1, steps):  # every symmetry's turns; the identity is already in the list
            R = so3_exp(axis * (2.0 * np.pi * i / steps))
            continuous.append(_pose(R, offset - R @ offset))  # turn about the axis through `offset`
    return np.stack([D @ C for D in discrete for C in continuous])


def _posed(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def mssd(points: np.ndarray, T_est: np.ndarray, T_gt: np.ndarray, symmetries: np.ndarray | None = None) -> float:
    """Maximum Symmetry-aware Surface Distance (m) of ``(N, 3)`` model points (m) between the
    estimated and the true pose ``T_camera_model`` (4, 4), over ``(K, 4, 4)`` symmetries."""
    syms = np.eye(4)[None] if symmetries is None else np.asarray(symmetries, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    est = _posed(T_est, p)
    return float(min(np.linalg.norm(est - _posed(T_gt @ S, p), axis=1).max() for S in syms))


def _project(points_camera: np.ndarray, K: np.ndarray) -> np.ndarray:
    z = points_camera[:, 2:3]
    if (z <= 0).any():
        raise DataError("MSPD needs every model point in front of the camera (z > 0)")
    uv = points_camera @ K.T
    return uv[:, :2] / z


def mspd(points: np.ndarray, K: np.ndarray, T_est: np.ndarray, T_gt: np.ndarray,
         symmetries: np.ndarray | None = None) -> float:
    """Maximum Symmetry-aware Projection Distance (px) of ``(N, 3)`` model points (m) under the
    ``(3, 3)`` intrinsics ``K`` (px), estimated vs. true ``T_camera_model``, over symmetries."""
    syms = np.eye(4)[None] if symmetries is None else np.asarray(symmetries, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    Km = np.asarray(K, dtype=np.float64)
    est = _project(_posed(T_est, p), Km)
    return float(min(np.linalg.norm(est - _project(_posed(T_gt @ S, p), Km), axis=1).max() for S in syms))


def average_recall(errors: Sequence[float] | np.ndarray, thresholds: Sequence[float]) -> float:
    """The mean over ``thresholds`` of the share of ``errors`` strictly below each (a missing
    estimate is an error of ``inf``); 0 for no errors."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if len(e) == 0:
        return 0.0
    th = np.asarray(thresholds, dtype=np.float64)
    return float((e[None, :] < th[:, None]).mean())


def render_model_depth(samples: np.ndarray, T_camera_model: np.ndarray, K: np.ndarray, width: int,
                       height: int) -> np.ndarray:
    """``(height, width)`` depth (m, 0 = no surface) of dense ``(N, 3)`` model surface samples
    (m) at ``T_camera_model``: the nearest sample per pixel (sample densely enough that every
    pixel of the silhouette gets one, e.g. several per pixel footprint)."""
    pc = _posed(T_camera_model, np.asarray(samples, dtype=np.float64))
    z = pc[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    u = np.floor(K[0, 0] * pc[:, 0] / zs + K[0, 2]).astype(np.int64)
    v = np.floor(K[1, 1] * pc[:, 1] / zs + K[1, 2]).astype(np.int64)
    ok = front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    zbuf = np.full(width * height, np.inf)
    np.minimum.at(zbuf, v[ok] * width + u[ok], z[ok])
    return np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(height, width)


def _distance_image(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Depth along the optical axis → distance from the camera centre (0 stays 0)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ray = np.sqrt(1.0 + ((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2)
    return depth * ray


def vsd(depth_test: np.ndarray, depth_est: np.ndarray, depth_gt: np.ndarray, K: np.ndarray, diameter: float, *,
        delta: float = 0.015, tau_fractions: Sequence[float] = VSD_FRACTIONS) -> np.ndarray:
    """``(T,)`` VSD errors in [0, 1], one per misalignment tolerance τ = fraction × ``diameter``.

    Parameters
    ----------
    depth_test
        ``(H, W)`` measured depth (m, 0 or NaN = none).
    depth_est, depth_gt
        ``(H, W)`` the model's depth at the estimated and the true pose (m, 0 = none), e.g. by
        :func:`render_model_depth`.
    K
        ``(3, 3)`` intrinsics (px).
    diameter
        The object's diameter (m).
    delta
        Visibility tolerance (m): a model pixel is visible when it lies at most this far behind
        the measured surface, or where nothing was measured.
    """
    test = np.nan_to_num(np.asarray(depth_test, dtype=np.float64), nan=0.0)
    d_test, d_est, d_gt = (_distance_image(d, K) for d in (test, np.asarray(depth_est, float),
                                                           np.asarray(depth_gt, float)))
    no_test = test <= 0
    vis_gt = (depth_gt > 0) & ((d_gt - d_test <= delta) | no_test)
    vis_est = (depth_est > 0) & ((d_est - d_test <= delta) | no_test)
    vis_est |= vis_gt & (depth_est > 0)
    inter, union = vis_gt & vis_est, vis_gt | vis_est
    n_union = int(union.sum())
    if n_union == 0:
        return np.ones(len(tau_fractions))
    diff = np.abs(d_gt[inter] - d_est[inter]) / diameter
    outside = n_union - int(inter.sum())
    return np.array([(int((diff >= tau).sum()) + outside) / n_union for tau in tau_fractions])


def vsd_average_recall(errors: Sequence[np.ndarray] | np.ndarray,
                       theta_fractions: Sequence[float] = VSD_FRACTIONS) -> float:
    """AR_VSD: the mean recall over every (τ, θ) pair of ``(M, T)`` errors (one row per object
    instance, ``inf`` or 1 for a missing estimate): correct when ``e < θ``."""
    e = np.asarray(errors, dtype=np.float64)
    if e.size == 0:
        return 0.0
    th = np.asarray(theta_fractions, dtype=np.float64)
    return float((e[None, :, :] < th[:, None, None]).mean())
