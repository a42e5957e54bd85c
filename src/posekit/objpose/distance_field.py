"""A precomputed distance field of a sampled model surface: the likelihood's lookup table.

The Scaling Series scores hundreds of poses × hundreds of points per round; a k-d tree query
per point (``PointModel`` of a mesh) cost 2–3 s per pose on real frames. The field is built
once per model: a voxel grid over the samples' bounding box grown by ``margin`` holds, for
every voxel, the index of a surface sample nearest to it (the nearest *occupied* voxel by an
exact Euclidean distance transform, :func:`scipy.ndimage.distance_transform_edt`, then the
sample that occupies it). A query point takes its voxel's sample and its normal and returns
its distance to the disc of radius ``cell`` about that sample in the sample's tangent plane:
on a face the point-to-plane distance (exact where the surface is flat, better than the
distance to the nearest sample, which overestimates by up to half the sample spacing), off a
face's edge up to one voxel short. Points outside the grid are farther than ``margin`` from
every sample and get ``inf`` (no normal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from posekit.errors import DataError, DependencyError
from posekit.util.optional import require

__all__ = ["DistanceField"]

_KERNEL: list = []


def _kernel():
    """The numba kernel of :mod:`._field_kernels`, or ``None`` when numba does not import."""
    if not _KERNEL:
        try:
            require("numba", extra="fast", purpose="the compiled distance-field likelihood")
        except DependencyError:
            _KERNEL.append(None)
        else:
            from posekit.objpose import _field_kernels

            _KERNEL.append(_field_kernels.field_inlier_fractions)
    return _KERNEL[0]


@dataclass(frozen=True, kw_only=True, eq=False)
class DistanceField:
    """Nearest surface sample per voxel of a grid around a model (model frame, m).

    Attributes
    ----------
    origin
        ``(3,)`` corner of voxel ``(0, 0, 0)`` (m).
    cell
        Voxel edge (m).
    shape
        ``(nx, ny, nz)`` voxels.
    nearest
        ``(nx * ny * nz,)`` int32 index into ``samples`` of a sample nearest to each voxel.
    samples, normals
        ``(K, 3)`` surface samples and their unit outward normals.
    """

    origin: np.ndarray
    cell: float
    shape: tuple[int, int, int]
    nearest: np.ndarray
    samples: np.ndarray
    normals: np.ndarray

    @classmethod
    def build(cls, samples: np.ndarray, normals: np.ndarray, *, margin: float, cell: float,
              max_voxels: int = 2_000_000) -> DistanceField:
        """The field of ``(K, 3)`` samples with ``(K, 3)`` normals over their bounding box grown
        by ``margin`` (m), voxels of ``cell`` (m; coarsened until at most ``max_voxels``)."""
        s = np.asarray(samples, dtype=np.float64)
        n = np.asarray(normals, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 3 or len(s) == 0 or n.shape != s.shape:
            raise DataError(f"a distance field needs (K, 3) samples and normals, got {s.shape} and {n.shape}")
        if not (cell > 0 and margin >= 0):
            raise DataError(f"a distance field needs cell > 0 and margin >= 0, got {cell}, {margin}")
        lo = s.min(axis=0) - margin
        span = s.max(axis=0) + margin - lo
        while True:
            shape = np.maximum(np.ceil(span / cell).astype(np.int64), 1)
            if int(np.prod(shape)) <= max_voxels:
                break
            cell *= 1.25
        ijk = np.minimum(((s - lo) / cell).astype(np.int64), shape - 1)
        flat = np.ravel_multi_index(ijk.T, tuple(shape))
        owner = np.full(int(np.prod(shape)), -1, dtype=np.int64)
        owner[flat] = np.arange(len(s))  # one sample per occupied voxel (the last one written)
        empty = (owner < 0).reshape(tuple(shape))
        idx = distance_transform_edt(empty, return_distances=False, return_indices=True)
        nearest_voxel = np.ravel_multi_index(tuple(idx.reshape(3, -1)), tuple(shape))
        nearest = owner[nearest_voxel].astype(np.int32)
        sx, sy, sz = (int(v) for v in shape)
        return cls(origin=lo, cell=float(cell), shape=(sx, sy, sz), nearest=nearest, samples=s, normals=n)

    def query_xyz(self, x: np.ndarray, y: np.ndarray, z: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(dist, nx, ny, nz)`` of model-frame coordinate arrays of one shape (m): the distance
        to the voxel's sample (``inf`` outside the grid) and that sample's normal (0 outside)."""
        nx_, ny_, nz_ = self.shape
        fx = (x - self.origin[0]) / self.cell
        fy = (y - self.origin[1]) / self.cell
        fz = (z - self.origin[2]) / self.cell
        inside = (fx >= 0) & (fx < nx_) & (fy >= 0) & (fy < ny_) & (fz >= 0) & (fz < nz_)
        flat = np.where(inside, (fx.astype(np.int64) * ny_ + fy.astype(np.int64)) * nz_ + fz.astype(np.int64), 0)
        k = self.nearest[flat]
        s, n = self.samples, self.normals
        ux, uy, uz = n[k, 0], n[k, 1], n[k, 2]
        dx, dy, dz = x - s[k, 0], y - s[k, 1], z - s[k, 2]
        normal = dx * ux + dy * uy + dz * uz
        tangential = np.sqrt(np.maximum(dx * dx + dy * dy + dz * dz - normal * normal, 0.0))
        slack = np.maximum(tangential - self.cell, 0.0)  # the sample stands for a disc of radius `cell`
        dist = np.where(inside, np.sqrt(normal * normal + slack * slack), np.inf)
        return dist, np.where(inside, ux, 0.0), np.where(inside, uy, 0.0), np.where(inside, uz, 0.0)

    def inlier_fractions(self, points_camera: np.ndarray, R_camera_model: np.ndarray, t_camera_model: np.ndarray,
                         eps: float, *, grazing: float, visibility: bool) -> np.ndarray | None:
        """``(P,)`` inlier fractions of :func:`~posekit.objpose.likelihood.inlier_fractions` on
        this field by the compiled kernel (:mod:`._field_kernels`); ``None`` without numba (the
        caller's numpy code on :meth:`query_xyz` gives the same numbers)."""
        kernel = _kernel()
        if kernel is None:
            return None
        nx, ny, nz = self.shape
        return kernel(self.origin, self.cell, nx, ny, nz, self.nearest, self.samples, self.normals,
                                      np.ascontiguousarray(points_camera, dtype=np.float64),
                                      np.ascontiguousarray(R_camera_model, dtype=np.float64),
                                      np.ascontiguousarray(t_camera_model, dtype=np.float64), float(eps),
                                      float(grazing), bool(visibility))
