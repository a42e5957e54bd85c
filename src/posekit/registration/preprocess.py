"""ICP step 1: preprocessing — invalid readings, range gating, downsampling, normals.

Everything is vectorised numpy; the functions never modify their input arrays.

REP-117 (ROS) encodes invalid laser readings in the range value: ``NaN`` (erroneous),
``+Inf`` (no return, nothing within range), ``-Inf`` (too close); readings outside
``[range_min, range_max]`` are also invalid. :func:`points_from_ranges` turns a scan into
points keeping only the valid beams; :func:`valid_points` drops non-finite points from a plain
array.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.registration.compiled import kernels, pca_normals

__all__ = [
    "angular_downsample",
    "as_points",
    "estimate_normals",
    "points_from_ranges",
    "range_gate",
    "range_mask",
    "remove_duplicates",
    "valid_mask",
    "valid_points",
    "voxel_downsample",
    "voxel_sums",
]

log = logging.getLogger(__name__)


def as_points(cloud: Any, dim: int, *, name: str = "points") -> np.ndarray:
    """A ``(N, dim)`` float64 array from an array-like or an object with ``points()``.

    Parameters
    ----------
    cloud
        ``(N, dim)`` array-like (sensor frame, m), or a :class:`posekit.types.scan.LaserScan`
        (anything with a ``points()`` method returning ``(N, 2)``; 2D scans used in 3D get z=0),
        or a :class:`posekit.types.cloud.PointCloud` (its ``xyz``).
    dim
        2 or 3.

    Raises
    ------
    DataError
        When the array is not ``(N, dim)``.
    """
    if hasattr(cloud, "points") and callable(cloud.points):
        cloud = cloud.points()
    elif hasattr(cloud, "xyz") and not isinstance(cloud, np.ndarray):
        cloud = cloud.xyz
    arr = np.asarray(cloud, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == 2 and dim == 3:
        arr = np.column_stack([arr, np.zeros(len(arr))])
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise DataError(f"{name}: expected an array of shape (N, {dim}), got shape {arr.shape}")
    return arr


def points_from_ranges(
    ranges: np.ndarray,
    angles: np.ndarray,
    *,
    range_min: float = 0.0,
    range_max: float = np.inf,
) -> np.ndarray:
    """Points ``(K, 2)`` (sensor frame, m) of the valid beams of a planar scan.

    A reading is valid when finite (REP-117: NaN, ±Inf are invalid) and
    ``range_min <= r < range_max`` (a reading equal to the maximum range means "no return"
    in CARMEN logs).

    Parameters
    ----------
    ranges
        ``(N,)`` ranges (m).
    angles
        ``(N,)`` beam angles (rad, counter-clockwise from the sensor x axis).

    Raises
    ------
    DataError
        When ``ranges`` and ``angles`` differ in length.
    """
    r = np.asarray(ranges, dtype=np.float64).ravel()
    a = np.asarray(angles, dtype=np.float64).ravel()
    if r.shape != a.shape:
        raise DataError(f"scan has {r.size} ranges but {a.size} beam angles")
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r >= range_min) & (r < range_max)
    r, a = r[ok], a[ok]
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def valid_points(points: np.ndarray, *, name: str = "points") -> np.ndarray:
    """The rows of ``points`` whose coordinates are all finite (a copy only when some are not)."""
    ok = valid_mask(points, name=name)
    return points if ok is None else points[ok]


def valid_mask(points: np.ndarray, *, name: str = "points") -> np.ndarray | None:
    """Which rows ``(N,)`` :func:`valid_points` keeps; ``None`` when it keeps every one."""
    if np.isfinite(points).all():  # one reduction instead of a per-row one in the common case
        return None
    ok = np.isfinite(points).all(axis=1)
    log.debug("%s: dropped %d non-finite points of %d", name, int((~ok).sum()), len(points))
    return ok


def range_gate(points: np.ndarray, min_range: float = 0.0, max_range: float | None = None) -> np.ndarray:
    """Points whose distance from the frame origin (the sensor) is in ``[min_range, max_range]``."""
    ok = range_mask(points, min_range, max_range)
    return points if ok is None else points[ok]


def range_mask(points: np.ndarray, min_range: float = 0.0, max_range: float | None = None) -> np.ndarray | None:
    """Which points ``(N,)`` :func:`range_gate` keeps; ``None`` when it keeps every one."""
    if min_range <= 0.0 and max_range is None:
        return None
    r2 = np.einsum("ij,ij->i", points, points)
    ok = r2 >= min_range * min_range
    if max_range is not None:
        ok &= r2 <= max_range * max_range
    return ok


def _cell_keys(points: np.ndarray, size: float) -> np.ndarray:
    """One int64 key per point for the voxel of side ``size`` holding it."""
    ijk = np.floor(points.T * (1.0 / size)).astype(np.int64)  # (d, N): contiguous rows, fast reductions
    key = ijk[0] - ijk[0].min()
    for axis in range(1, points.shape[1]):
        c = ijk[axis]
        lo = c.min()
        key = key * (int(c.max()) - int(lo) + 1) + (c - lo)
    return key


def voxel_downsample(points: np.ndarray, voxel_size: float, *, compiled: bool = False) -> np.ndarray:
    """One point per occupied voxel of side ``voxel_size`` (m): the centroid of its points.

    The output is ordered by voxel (x-major), not by the input order. ``voxel_size <= 0``
    returns the input unchanged. ``compiled``: the numba kernel
    (:func:`.compiled_preprocess.voxel_centroids`, the same array bit for bit; needs the
    optional extra ``fast``; large sparse clouds still run the numpy code, faster there).
    """
    if voxel_size <= 0.0 or len(points) == 0:
        return points
    if compiled:
        out = kernels(required=True).voxel_centroids(np.ascontiguousarray(points, dtype=np.float64),
                                                     1.0 / voxel_size)
        if len(out):
            return out
    key = _cell_keys(points, voxel_size)
    order = np.argsort(key)
    sorted_key = key[order]
    new = np.empty(len(key), dtype=bool)
    new[0] = True
    np.not_equal(sorted_key[1:], sorted_key[:-1], out=new[1:])
    label = np.empty(len(key), dtype=np.int64)
    label[order] = np.cumsum(new) - 1
    m = int(label.max()) + 1
    counts = np.bincount(label, minlength=m).astype(np.float64)
    return np.column_stack([np.bincount(label, weights=points[:, a], minlength=m) / counts
                            for a in range(points.shape[1])])


def voxel_sums(points: np.ndarray, values: np.ndarray, voxel_size: float) -> np.ndarray:
    """The sum of ``values`` ``(N,)`` over the points ``(N, d)`` of each occupied voxel, in the
    order of :func:`voxel_downsample`'s output (``voxel_size <= 0``: ``values`` unchanged)."""
    if voxel_size <= 0.0 or len(points) == 0:
        return values
    _, label = np.unique(_cell_keys(points, voxel_size), return_inverse=True)
    return np.bincount(label.ravel(), weights=values)


def angular_downsample(points: np.ndarray, step: int) -> np.ndarray:
    """Every ``step``-th point in scan order (``step <= 1`` keeps all)."""
    return points if step <= 1 else points[::step]


def remove_duplicates(points: np.ndarray) -> np.ndarray:
    """The points with exact duplicates removed (first occurrence kept, order preserved)."""
    if len(points) < 2:
        return points
    _, first = np.unique(points, axis=0, return_index=True)
    if len(first) == len(points):
        return points
    return points[np.sort(first)]


def estimate_normals(
    points: np.ndarray,
    neighbors: int | None = None,
    radius: float | None = None,
    tree: cKDTree | None = None,
    workers: int = 1,
    compiled: bool = False,
    keep_all: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals by PCA of each point's nearest neighbours (2D: line normal, 3D: plane normal).

    Parameters
    ----------
    points
        ``(N, d)`` points, d = 2 or 3 (m).
    neighbors
        Neighbours used including the point itself (default 5 in 2D, 10 in 3D).
    radius
        Neighbours farther than this (m) are ignored; ``None``: no limit.
    tree
        A ``cKDTree`` already built on ``points`` (saves the build).
    workers
        Threads for the neighbour query (scipy ``workers``).
    compiled
        Do the PCA with the numba kernel (:func:`posekit.registration.compiled.pca_normals`;
        the same answers, optional extra ``fast``) when ``radius`` is ``None``.
    keep_all
        Return the PCA normal (the smallest eigenvector) of every point with enough
        neighbours, also where ``ok`` is False (GICP regularises every point's covariance);
        default: zeros there.

    Returns
    -------
    normals : (N, d) ndarray
        Unit normals (sign arbitrary); rows of zeros where no normal could be estimated.
    ok : (N,) bool ndarray
        Whether the point has a usable normal: enough neighbours and a well-defined direction
        (2D: smallest/largest eigenvalue ≤ 0.3; 3D: the two smallest differ by a factor ≥ 3
        and the middle one is ≥ 1e-4 × the largest, so a 3D "plane" that is really a line —
        neighbours on one LiDAR ring — is refused).
    """
    n, dim = points.shape
    k = neighbors if neighbors is not None else (5 if dim == 2 else 10)
    need = 2 if dim == 2 else 3
    k = max(min(k, n), need)
    if n < need:
        return np.zeros_like(points), np.zeros(n, dtype=bool)
    if tree is None:
        tree = cKDTree(points)
    ub = np.inf if radius is None else radius
    dist, idx = tree.query(points, k=k, distance_upper_bound=ub, workers=workers)
    if compiled and radius is None and not (keep_all and dim == 2):
        return pca_normals(points, idx, keep_all)
    if radius is None:  # fast path: every neighbour found; coordinates gathered one axis at a time
        count = np.full(n, k)
        cols = []
        for a in range(dim):
            c = points[:, a].take(idx)
            c -= c.mean(axis=1, keepdims=True)
            cols.append(c)
    else:
        found = np.isfinite(dist)
        count = found.sum(axis=1)
        idx = np.where(found, idx, np.arange(n)[:, None])  # pad with the point itself (weight 0)
        w = found.astype(np.float64)
        wsum = np.maximum(count, 1)
        cols = []
        for a in range(dim):
            c = points[:, a].take(idx)
            c -= (np.einsum("nk,nk->n", w, c) / wsum)[:, None]
            c *= w
            cols.append(c)
    if dim == 2:
        # Closed-form eigen-decomposition of the 2x2 scatter matrices (much faster than eigh).
        cx, cy = cols
        sxx = np.einsum("nk,nk->n", cx, cx)
        syy = np.einsum("nk,nk->n", cy, cy)
        sxy = np.einsum("nk,nk->n", cx, cy)
        half_tr = 0.5 * (sxx + syy)
        rad = np.hypot(0.5 * (sxx - syy), sxy)
        lam_max, lam_min = half_tr + rad, half_tr - rad
        phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the line (largest eigenvector)
        normals = np.column_stack([-np.sin(phi), np.cos(phi)])
        ok = (count >= need) & (lam_min <= 0.3 * lam_max) & (lam_max > 0)
    else:
        cx, cy, cz = cols
        lam, normals = _smallest_eigen_sym3(
            np.einsum("nk,nk->n", cx, cx), np.einsum("nk,nk->n", cy, cy), np.einsum("nk,nk->n", cz, cz),
            np.einsum("nk,nk->n", cx, cy), np.einsum("nk,nk->n", cx, cz), np.einsum("nk,nk->n", cy, cz))
        ok = (count >= need) & (lam[:, 0] * 3.0 <= lam[:, 1]) & (lam[:, 1] >= 1e-4 * lam[:, 2]) & (lam[:, 2] > 0)
    if keep_all:
        normals[count < need] = 0.0
    else:
        normals[~ok] = 0.0
    return normals, ok


def _smallest_eigen_3x3(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues ``(N, 3)`` (ascending) and the unit eigenvector ``(N, 3)`` of the smallest
    one, for ``(N, 3, 3)`` symmetric matrices (see :func:`_smallest_eigen_sym3`)."""
    return _smallest_eigen_sym3(A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], A[:, 0, 1], A[:, 0, 2], A[:, 1, 2])


def _smallest_eigen_sym3(a00, a11, a22, a01, a02, a12) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form eigen-decomposition of many symmetric 3×3 matrices given by their 6 entries.

    Eigenvalues from the trigonometric solution of the characteristic cubic; the eigenvector
    of the smallest is the largest of the three cross products of rows of ``A - λ I``. Far
    faster than batched ``eigh`` for many small matrices; isotropic matrices get eigenvalues
    (q, q, q) and an arbitrary vector.
    """
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = np.clip(det / (2.0 * safe**3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    lmax = q + 2.0 * p * np.cos(phi)
    lmin = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    lmid = 3.0 * q - lmax - lmin
    d0, d1, d2 = a00 - lmin, a11 - lmin, a22 - lmin  # diagonal of A - lmin I
    # cross products of rows (d0, a01, a02), (a01, d1, a12), (a02, a12, d2)
    c01 = (a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01)
    c02 = (a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02)
    c12 = (d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02)
    n01 = c01[0] ** 2 + c01[1] ** 2 + c01[2] ** 2
    n02 = c02[0] ** 2 + c02[1] ** 2 + c02[2] ** 2
    n12 = c12[0] ** 2 + c12[1] ** 2 + c12[2] ** 2
    use02 = n02 > n01
    best = np.where(use02, n02, n01)
    v01_02 = [np.where(use02, c02[i], c01[i]) for i in range(3)]
    use12 = n12 > best
    best = np.where(use12, n12, best)
    inv = 1.0 / np.sqrt(np.maximum(best, 1e-300))
    v = np.column_stack([np.where(use12, c12[i], v01_02[i]) * inv for i in range(3)])
    return np.column_stack([lmin, lmid, lmax]), v
