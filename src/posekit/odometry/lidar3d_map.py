"""The 3D map of a LiDAR run: a voxel cloud of every scan at its pose, and its crispness.

*Crispness* (no ground truth needed): the mean, over sampled map points, of the RMS distance of
the (at most ``max_neighbors`` nearest) points within ``radius`` to their best-fitting plane (PCA).  Misregistered scans blur
surfaces into slabs and raise it; a perfect map of a planar world gives the sensor noise.  It
is comparable between two trajectories of the same scans (e.g. posekit's and another system's).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ConfigError, DataError
from posekit.geometry.se3 import transform_points
from posekit.registration.preprocess import voxel_downsample

__all__ = ["VoxelMapBuilder", "map_crispness"]


class VoxelMapBuilder:
    """Accumulates scans in the world frame, one centroid per ``voxel`` (m) cell.

    Every ``flush_points`` accumulated points are merged (voxel centroids of centroids), so memory
    stays bounded by the mapped volume.
    """

    def __init__(self, voxel: float, flush_points: int = 2_000_000) -> None:
        if not voxel > 0:
            raise DataError(f"map voxel must be > 0, got {voxel}")
        self.voxel = float(voxel)
        self.flush_points = int(flush_points)
        self._parts: list[np.ndarray] = []
        self._count = 0

    def add(self, points_sensor: np.ndarray, T_world_sensor: np.ndarray) -> None:
        """Add ``(N, 3)`` sensor-frame points seen from the ``(4, 4)`` pose."""
        world = voxel_downsample(transform_points(T_world_sensor, points_sensor), self.voxel)
        self._parts.append(world)
        self._count += len(world)
        if self._count > self.flush_points:
            merged = self.cloud()
            self._parts, self._count = [merged], len(merged)

    def cloud(self) -> np.ndarray:
        """``(M, 3)`` the map (world frame, m)."""
        if not self._parts:
            return np.zeros((0, 3))
        return voxel_downsample(np.concatenate(self._parts), self.voxel)


def map_crispness(points: np.ndarray, *, radius: float = 0.5, max_neighbors: int = 32, samples: int = 5000,
                  min_neighbors: int = 8, seed: int = 0) -> float:
    """Mean local plane thickness of a map (m): see the module notes.

    Parameters
    ----------
    points
        ``(N, 3)`` map points (m).
    radius
        Neighbourhood radius (m).
    max_neighbors
        At most this many nearest points within ``radius`` form a neighbourhood.
    samples
        Points sampled (uniformly, ``seed``) as neighbourhood centres.
    min_neighbors
        Centres with fewer neighbours are skipped.

    Raises
    ------
    DataError
        No centre has ``min_neighbors`` neighbours.
    ConfigError
        ``max_neighbors`` below ``min_neighbors`` or ``min_neighbors`` below 3.
    """
    if min_neighbors < 3 or max_neighbors < min_neighbors:
        raise ConfigError(f"need 3 <= min_neighbors <= max_neighbors, got {min_neighbors}, {max_neighbors}")
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < min_neighbors:
        raise DataError(f"map has {len(pts)} points, too few for its crispness")
    rng = np.random.default_rng(seed)
    centres = pts[rng.choice(len(pts), size=min(samples, len(pts)), replace=False)]
    tree = cKDTree(pts)
    dist, idx = tree.query(centres, k=max_neighbors, distance_upper_bound=radius)
    ok = np.isfinite(dist)
    enough = ok.sum(axis=1) >= min_neighbors
    if not enough.any():
        raise DataError(f"no map point has {min_neighbors} neighbours within {radius} m")
    idx, ok = idx[enough], ok[enough]
    nb = pts[np.where(ok, idx, 0)]  # (S, max_neighbors, 3); padded entries masked below
    w = ok.astype(np.float64)
    n = w.sum(axis=1)
    mean = (nb * w[..., None]).sum(axis=1) / n[:, None]
    d = (nb - mean[:, None, :]) * w[..., None]
    cov = np.einsum("ski,skj->sij", d, d) / n[:, None, None]
    smallest = np.linalg.eigvalsh(cov)[:, 0]
    return float(np.mean(np.sqrt(np.maximum(smallest, 0.0))))
