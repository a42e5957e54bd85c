"""Surface normals by local PCA (design §4.3), oriented towards the viewpoint.

The normal of a point is the eigenvector of the smallest eigenvalue of the covariance of its
neighbours (k nearest or all within a radius); curvature is PCL's surface variation
``λ0 / (λ0 + λ1 + λ2)``. The sign is chosen so that ``n · (viewpoint − p) >= 0``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ConfigError, DataError

__all__ = ["estimate_normals"]


def _pca(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, v = np.linalg.eigh(cov)  # ascending eigenvalues
    normals = v[:, :, 0]
    total = w.sum(axis=1)
    curvature = np.where(total > 0, w[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    return normals, curvature


def estimate_normals(points: np.ndarray, *, k: int | None = None, radius: float | None = None,
                     viewpoint: np.ndarray | None = None, tree: cKDTree | None = None,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Normals and curvature of every point.

    Parameters
    ----------
    points
        ``(N, 3)`` finite points (m), in the frame of ``viewpoint``.
    k, radius
        Neighbourhood: ``k`` nearest neighbours (self included) or all points within
        ``radius`` (m). Exactly one must be given.
    viewpoint
        ``(3,)`` sensor origin in the points' frame (default the origin).
    tree
        Optional k-d tree over ``points`` (shared with other steps).

    Returns
    -------
    normals : ndarray
        ``(N, 3)`` unit normals; NaN rows where fewer than 3 neighbours were found.
    curvature : ndarray
        ``(N,)`` surface variation in [0, 1/3]; NaN where the normal is NaN.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DataError(f"points must have shape (N, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise DataError("estimate_normals needs finite points; filter NaN rows first")
    if (k is None) == (radius is None):
        raise ConfigError("give exactly one of k or radius for normal estimation")
    n = len(pts)
    normals = np.full((n, 3), np.nan)
    curvature = np.full(n, np.nan)
    if n < 3:
        return normals, curvature
    tree = tree if tree is not None else cKDTree(pts)
    if k is not None:
        kk = int(min(max(k, 3), n))
        _, nb = tree.query(pts, k=kk)
        q = pts[nb]  # (N, k, 3)
        mean = q.mean(axis=1)
        d = q - mean[:, None, :]
        cov = np.einsum("nki,nkj->nij", d, d) / kk
        normals, curvature = _pca(cov)
    else:
        assert radius is not None  # exactly one of k and radius, checked above
        if not radius > 0:
            raise ConfigError(f"normal radius must be > 0, got {radius}")
        lists = tree.query_ball_point(pts, radius)
        counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=n)
        flat = np.fromiter((i for x in lists for i in x), dtype=np.int64, count=int(counts.sum()))
        owner = np.repeat(np.arange(n), counts)
        q = pts[flat]
        s1 = np.zeros((n, 3))
        np.add.at(s1, owner, q)
        s2 = np.zeros((n, 3, 3))
        np.add.at(s2, owner, q[:, :, None] * q[:, None, :])
        ok = counts >= 3
        c = np.maximum(counts, 1)[:, None]
        mean = s1 / c
        cov = s2 / c[:, :, None] - mean[:, :, None] * mean[:, None, :]
        nrm, curv = _pca(cov[ok])
        normals[ok] = nrm
        curvature[ok] = curv
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64).reshape(3)
    flip = np.einsum("ij,ij->i", normals, vp - pts) < 0
    normals[flip] *= -1.0
    return normals, curvature
