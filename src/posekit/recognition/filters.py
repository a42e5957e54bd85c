"""Cloud filters of the recognition pipeline (design §4.4): voxel grid, pass-through,
radius and statistical outlier removal.

Every filter takes ``(N, 3)`` points (metres, any frame) and returns the **indices** (or, for
the voxel grid, new points and the voxel of each input point) so callers carry normals,
labels and colours along without copying them through every step. Non-finite points are
never kept.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ConfigError, DataError

__all__ = ["finite_rows", "pass_through", "radius_outlier_removal", "statistical_outlier_removal", "voxel_grid"]


def _points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DataError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


def finite_rows(points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the rows of ``(N, 3)`` points with three finite coordinates (column by
    column: five times faster than ``np.isfinite(points).all(axis=1)`` on a 640 × 480 scene)."""
    return np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])


def voxel_grid(points: np.ndarray, leaf: float, *, mode: str = "centroid",
               min_points_per_voxel: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Downsample to one point per occupied voxel.

    Parameters
    ----------
    points
        ``(N, 3)`` points (m); non-finite rows are dropped.
    leaf
        Voxel edge length (m), > 0. Voxel index = ``floor(p / leaf)`` (PCL's, up to a constant
        offset, so the same voxels as ``pcl::VoxelGrid``).
    mode
        ``"centroid"``: the mean of the voxel's points (PCL's output, follows the surface);
        ``"centre"``: the voxel's geometric centre (cheaper, quantised to the grid).
    min_points_per_voxel
        Voxels with fewer points are dropped.

    Returns
    -------
    out : ndarray
        ``(M, 3)`` downsampled points, ordered by voxel index (deterministic).
    voxel_of_point : ndarray
        ``(N,)`` int: row of ``out`` each input point went to, ``-1`` for dropped points.
    """
    pts = _points(points)
    if not leaf > 0:
        raise ConfigError(f"voxel leaf must be > 0, got {leaf}")
    if mode not in ("centroid", "centre"):
        raise ConfigError(f"voxel mode must be 'centroid' or 'centre', got {mode!r}")
    finite = finite_rows(pts)
    voxel_of_point = np.full(len(pts), -1, dtype=np.int64)
    if not finite.any():
        return np.zeros((0, 3)), voxel_of_point
    p = pts if finite.all() else np.compress(finite, pts, axis=0)
    ijk = np.floor(p / leaf).astype(np.int64)
    ijk0 = ijk - ijk.min(axis=0)
    dims = ijk0.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) >= 2.0 ** 62:
        raise DataError(f"voxel leaf {leaf} m is too small for the cloud's extent (voxel count overflows)")
    key = (ijk0[:, 0] * dims[1] + ijk0[:, 1]) * dims[2] + ijk0[:, 2]
    _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    keep = counts >= min_points_per_voxel
    if mode == "centroid":
        sums = np.stack([np.bincount(inverse, weights=p[:, a], minlength=len(counts)) for a in range(3)], axis=1)
        out = sums / counts[:, None]
    else:
        out = (ijk[first] + 0.5) * leaf
    new_row = np.cumsum(keep) - 1
    mapped = np.where(keep[inverse], new_row[inverse], -1)
    voxel_of_point[np.flatnonzero(finite)] = mapped
    return out[keep], voxel_of_point


def pass_through(points: np.ndarray, axis: str, minimum: float = -np.inf, maximum: float = np.inf,
                 *, negative: bool = False) -> np.ndarray:
    """Indices of the finite points with ``minimum <= p[axis] <= maximum`` (or outside, with
    ``negative``)."""
    pts = _points(points)
    if axis not in ("x", "y", "z"):
        raise ConfigError(f"pass-through axis must be x, y or z, got {axis!r}")
    v = pts[:, "xyz".index(axis)]
    inside = (v >= minimum) & (v <= maximum)
    keep = ~inside if negative else inside
    keep &= finite_rows(pts)
    return np.flatnonzero(keep)


def radius_outlier_removal(points: np.ndarray, radius: float, min_neighbors: int,
                           tree: cKDTree | None = None) -> np.ndarray:
    """Indices of the points with at least ``min_neighbors`` other points within ``radius`` (m).

    ``tree`` may be a k-d tree over exactly ``points`` (shared with other steps)."""
    pts = _points(points)
    if not radius > 0:
        raise ConfigError(f"radius outlier removal needs radius > 0, got {radius}")
    finite = finite_rows(pts)
    idx = np.flatnonzero(finite)
    if len(idx) == 0:
        return idx
    if tree is None or len(idx) != len(pts):
        tree = cKDTree(pts[idx])
    counts = tree.query_ball_point(pts[idx], radius, return_length=True) - 1  # self excluded
    return idx[counts >= min_neighbors]


def statistical_outlier_removal(points: np.ndarray, mean_k: int, std_mul: float,
                                tree: cKDTree | None = None) -> np.ndarray:
    """Indices of the points whose mean distance to their ``mean_k`` nearest neighbours is at
    most ``mean + std_mul · σ`` over all points (σ the sample standard deviation, as PCL)."""
    pts = _points(points)
    if mean_k < 1:
        raise ConfigError(f"statistical outlier removal needs mean_k >= 1, got {mean_k}")
    finite = finite_rows(pts)
    idx = np.flatnonzero(finite)
    if len(idx) <= mean_k:
        return idx
    if tree is None or len(idx) != len(pts):
        tree = cKDTree(pts[idx])
    d, _ = tree.query(pts[idx], k=mean_k + 1)
    mean_d = d[:, 1:].mean(axis=1)
    thr = mean_d.mean() + std_mul * mean_d.std(ddof=1)
    return idx[mean_d <= thr]
