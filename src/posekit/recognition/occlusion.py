"""Which posed model points the scene hides: the occlusion test of hypothesis verification.

A model point hidden behind the observed scene cannot be seen, so it must not count against a
hypothesis (Aldoma et al.'s global hypothesis verification removes such points before scoring).
The scene is seen from the sensor at the origin; points are binned by their ray
``(x/z, y/z)`` into square cells of ``cell`` (rad, about one scene voxel at the objects'
depth) and each cell keeps its nearest depth. A model point is occluded when the cell of its
ray (or, with ``spread``, a neighbouring cell) holds an occluder nearer than its own depth
by more than ``margin`` (m), or when its ray leaves the sensor's field of view (an object
cut by the image border).

The occluders are the scene's full-resolution points off the plane (all objects, the
hypothesis' own included; dense, so every cell of an object's silhouette has one), not the
plane: a model sunk into the table must be scored as wrong, not as hidden. The own cluster
hides the model's back (which a coarse render of the model lets through) and another
object's points hide what that object occludes. A model put behind its own cluster is then
mostly hidden, so verification also bounds the hidden share (``min_visible_fraction``) and
asks that the cluster be explained by the model.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OccluderDepth"]

_STRIDE = 2_000_003  # cell key = iu * _STRIDE + iv


class OccluderDepth:
    """Nearest occluder depth per ray cell.

    Parameters
    ----------
    occluders
        ``(N, 3)`` points (camera frame, m) that may hide model points.
    cell
        Cell size in ``x/z`` and ``y/z`` (rad).
    spread
        Each occluder also covers the cells up to ``spread`` away (1: its 3 × 3 block). Off
        by default: on the LM-O scenes a 3 × 3 block made a steep surface hide its own
        visible points and cut the correct detections from 37 to 23 of 40.
    field_of_view
        ``(x/z min, x/z max, y/z min, y/z max)`` of the sensor: a point whose ray leaves it
        is hidden too (an object cut by the image border). :meth:`field_of_view_of` gives it
        from the scene's own points.
    """

    def __init__(self, occluders: np.ndarray, cell: float, spread: int = 0,
                 field_of_view: tuple[float, float, float, float] | None = None) -> None:
        p = np.asarray(occluders, dtype=np.float64).reshape(-1, 3)
        p = p[p[:, 2] > 1e-6]
        self.cell = float(cell)
        self.field_of_view = field_of_view
        if len(p) == 0:
            self._keys = np.zeros(0, dtype=np.int64)
            self._depth = np.zeros(0)
            return
        iu, iv = self._cells(p)
        if spread > 0:  # each occluder also covers the neighbouring cells (sparse oblique surfaces)
            off = np.arange(-spread, spread + 1)
            du, dv = np.meshgrid(off, off, indexing="ij")
            iu = (iu[:, None] + du.ravel()[None, :]).ravel()
            iv = (iv[:, None] + dv.ravel()[None, :]).ravel()
            z = np.repeat(p[:, 2], len(off) ** 2)
        else:
            z = p[:, 2]
        keys = iu * _STRIDE + iv
        order = np.lexsort((z, keys))
        keys, z = keys[order], z[order]
        first = np.r_[True, keys[1:] != keys[:-1]]
        self._keys, self._depth = keys[first], z[first]

    @staticmethod
    def field_of_view_of(points: np.ndarray, inset: float = 0.0) -> tuple[float, float, float, float]:
        """The ray bounds ``(x/z min, x/z max, y/z min, y/z max)`` of ``(N, 3)`` scene points
        (z > 0), shrunk by ``inset`` on every side."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        p = p[p[:, 2] > 1e-6]
        u, v = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        return (float(u.min()) + inset, float(u.max()) - inset, float(v.min()) + inset, float(v.max()) - inset)

    def _cells(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        iu = np.floor(p[:, 0] / p[:, 2] / self.cell).astype(np.int64)
        iv = np.floor(p[:, 1] / p[:, 2] / self.cell).astype(np.int64)
        return iu, iv

    def _key(self, p: np.ndarray) -> np.ndarray:
        iu, iv = self._cells(p)
        return iu * _STRIDE + iv

    def occluded(self, points_camera: np.ndarray, margin: float) -> np.ndarray:
        """``(M,)`` bool: the point lies more than ``margin`` behind an occluder on its ray, or
        outside the field of view."""
        p = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        if len(p) == 0:
            return out
        front = p[:, 2] > 1e-6
        if self.field_of_view is not None:
            z = np.where(front, p[:, 2], 1.0)
            u, v = p[:, 0] / z, p[:, 1] / z
            u0, u1, v0, v1 = self.field_of_view
            out |= front & ((u < u0) | (u > u1) | (v < v0) | (v > v1))
        if len(self._keys) == 0:
            return out
        k = self._key(np.where(front[:, None], p, 1.0))
        pos = np.clip(np.searchsorted(self._keys, k), 0, len(self._keys) - 1)
        hit = front & (self._keys[pos] == k)
        out[hit] |= self._depth[pos[hit]] < p[hit, 2] - margin
        return out
