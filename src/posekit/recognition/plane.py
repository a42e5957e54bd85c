"""Dominant-plane extraction by seeded RANSAC (design §4.6.1.1).

Three distinct points define a candidate plane; the plane with the most points within
``threshold`` wins (PCL ``SACSegmentation`` with ``SACMODEL_PLANE``), the iteration count
adapts to the inlier ratio as ``log(1-p)/log(1-w³)`` (capped by ``max_iterations``), and the
winner is refined by a least-squares fit to its inliers (PCL's ``optimize_coefficients``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from posekit.errors import ConfigError, DataError

__all__ = ["PlaneResult", "fit_dominant_plane"]


@dataclass(frozen=True, kw_only=True)
class PlaneResult:
    """A fitted plane ``n·p + d = 0`` (``n`` unit, pointing towards the sensor origin).

    ``bool(result)`` is False when no plane with ``min_inliers`` points was found; then
    ``inliers`` is empty and ``reason`` says why.
    """

    normal: np.ndarray
    d: float
    inliers: np.ndarray
    iterations: int
    reason: str = ""

    def __bool__(self) -> bool:
        return len(self.inliers) > 0

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (m) of ``(N, 3)`` points; positive on the sensor side."""
        return np.asarray(points) @ self.normal + self.d


def _fit_lsq(p: np.ndarray) -> tuple[np.ndarray, float]:
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    return n, float(-n @ c)


def fit_dominant_plane(points: np.ndarray, threshold: float, *, max_iterations: int = 1000,
                       probability: float = 0.99, min_inliers: int = 100,
                       rng: np.random.Generator | None = None) -> PlaneResult:
    """Find the plane supported by the most points.

    Parameters
    ----------
    points
        ``(N, 3)`` finite points (m) in the sensor frame.
    threshold
        Inlier distance (m).
    max_iterations, probability
        RANSAC budget and the success probability used to stop early.
    min_inliers
        A plane with fewer inliers is reported as "no plane" (empty result, not an error).
    rng
        Random generator (default ``np.random.default_rng(0)``): the same seed gives the same
        plane.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
        raise DataError("fit_dominant_plane needs finite (N, 3) points")
    if not threshold > 0:
        raise ConfigError(f"plane threshold must be > 0, got {threshold}")
    rng = rng if rng is not None else np.random.default_rng(0)
    n = len(pts)
    empty = np.zeros(0, dtype=np.int64)
    if n < 3:
        return PlaneResult(normal=np.array([0.0, 0.0, 1.0]), d=0.0, inliers=empty, iterations=0,
                           reason=f"only {n} points")
    best_count, best = -1, None
    needed = max_iterations
    it = 0
    batch = 64
    # candidates are scored on a fixed random subset (at most 4000 points); the winner on all
    sub = pts if n <= 4000 else pts[rng.choice(n, 4000, replace=False)]
    scale = n / len(sub)
    while it < min(needed, max_iterations):
        m = min(batch, max_iterations - it)
        s = rng.integers(0, n, size=(m, 3))
        a, b, c = pts[s[:, 0]], pts[s[:, 1]], pts[s[:, 2]]
        nrm = np.cross(b - a, c - a)
        norm = np.linalg.norm(nrm, axis=1)
        good = norm > 1e-12
        nrm = nrm[good] / norm[good, None]
        d = -np.einsum("ij,ij->i", nrm, a[good])
        if len(nrm):
            counts = (np.abs(sub @ nrm.T + d) <= threshold).sum(axis=0) * scale
            j = int(np.argmax(counts))
            if counts[j] > best_count:
                best_count, best = int(counts[j]), (nrm[j], d[j])
                w = best_count / n
                denom = math.log(max(1e-12, 1.0 - w ** 3))
                needed = math.ceil(math.log(1 - probability) / denom) if denom < 0 else 1
        it += m
    if best is None or best_count < min_inliers:
        return PlaneResult(normal=np.array([0.0, 0.0, 1.0]), d=0.0, inliers=empty, iterations=it,
                           reason=f"no plane with >= {min_inliers} inliers (best {max(best_count, 0)})")
    nrm, d = best
    inl = np.flatnonzero(np.abs(pts @ nrm + d) <= threshold)
    if len(inl) < min_inliers:
        return PlaneResult(normal=np.array([0.0, 0.0, 1.0]), d=0.0, inliers=empty, iterations=it,
                           reason=f"no plane with >= {min_inliers} inliers (best {len(inl)})")
    nrm, d = _fit_lsq(pts[inl])
    inl = np.flatnonzero(np.abs(pts @ nrm + d) <= threshold)
    if d < 0:  # normal towards the origin (the sensor): origin has signed distance d
        nrm, d = -nrm, -d
    return PlaneResult(normal=nrm, d=float(d), inliers=inl, iterations=it)
