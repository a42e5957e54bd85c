"""ICP step 2 backend: Chetverikov's (1991) "boxing" grid for fixed-radius nearest neighbours.

As the UAV design describes it. The plane (space, in 3D) holding the target points ``L1`` is cut
into boxes of side ``D`` — the search distance — so that every point within ``D`` of a query
lies in the 3×3 (3×3×3) boxes around the query's box.

Pass 1
    1. allocate the ``M×M`` count array ``B``;
    2. scan ``L1``: box indices ``m = floor((x - x_min)/D)``, ``n = floor((y - y_min)/D)``,
       ``B[m, n] += 1``;
    3. fill the index matrix ``I[m, n] = Σ_{(m', n') before (m, n)} B[m', n']`` (row-major).
Pass 2
    1. set ``B`` to zero;
    2. scan ``L1`` again: point ``A_i`` of box (m, n) goes to ``L2[I[m, n] + B[m, n]]``, then
       ``B[m, n] += 1``.  (Vectorised as a stable sort on the box index, which produces exactly
       this ``L2``.)
Query of point ``A``
    1. the box (m, n) of ``A``;
    2. the points of the nine boxes ``(m+i, n+j)``, i, j ∈ {-1, 0, 1}: box (m', n') holds
       ``L2[I[m', n'] : I[m', n'] + B[m', n']]``.  Boxes (m', n-1), (m', n), (m', n+1) are
       consecutive in row-major order, so a row of three boxes is the single slice
       ``L2[I[m', n-1] : I[m', n+1] + B[m', n+1]]`` — three slices per query in 2D, nine in 3D;
    3. keep the points within ``D`` of ``A`` and return the nearest.

The grid is padded with two empty boxes on every side so that queries need no bounds checks;
the box side grows when the cloud would need more than ``max_boxes`` boxes per axis. The grid
is ``M_x × M_y`` (the design's ``M×M`` when the cloud's extent is square: "the regions can be
rectangles"). All queries are answered together without a per-point Python loop.
"""

from __future__ import annotations

import numpy as np

from posekit.errors import ArgumentError
from posekit.registration.compiled import boxing_query, kernels

__all__ = ["BoxingIndex"]


class BoxingIndex:
    """Boxing structure on ``points`` for nearest-neighbour queries within ``max_distance``.

    Parameters
    ----------
    points
        ``(M, d)`` target points, d = 2 or 3 (m).
    max_distance
        Search distance ``D`` (m): neighbours farther than this are never returned.
    box_size
        Box side (m, ≥ ``max_distance``); default ``max_distance``.
    max_boxes
        Most boxes per axis (the box side grows if needed).
    compiled
        Build and query with the numba kernels (:mod:`posekit.registration.compiled_search`;
        the same arrays and answers); needs the optional extra ``fast``.

    Attributes
    ----------
    B : ndarray of int64
        Point count per box, shape ``(M_x+4, M_y+4[, M_z+4])`` (two padding boxes each side).
    I : ndarray of int64
        Index in ``L2`` of the first point of each box, same shape.
    L2 : (M, d) ndarray
        The points rearranged box by box.
    order : (M,) ndarray of int64
        ``L2[k] == points[order[k]]``.
    """

    def __init__(self, points: np.ndarray, max_distance: float, box_size: float | None = None,
                 max_boxes: int = 1024, compiled: bool = False) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) == 0:
            raise ArgumentError(f"boxing needs a non-empty (M, 2) or (M, 3) array, got {pts.shape}")
        if not max_distance > 0:
            raise ArgumentError(f"boxing needs a positive search distance, got {max_distance}")
        self.dim = dim = pts.shape[1]
        self.max_distance = float(max_distance)
        self._max_d2 = self.max_distance**2
        lo = pts.min(axis=0)
        extent = pts.max(axis=0) - lo
        size = max(float(box_size or max_distance), float(max_distance), float(extent.max()) / max_boxes)
        size *= 1.0 + 1e-12
        self.box_size = size
        # Two empty padding boxes on each side: a query in the outer ring is farther than D from
        # every point, and a query in the inner ring has its whole 3x3 block inside the grid.
        self.origin = lo - 2 * size
        self.shape = tuple(int(c) + 5 for c in np.floor(extent / size).tolist())  # cells + 4
        strides = [1] * dim
        for i in range(dim - 2, -1, -1):
            strides[i] = strides[i + 1] * self.shape[i + 1]
        self._strides = np.array(strides, dtype=np.int64)
        ncell = strides[0] * self.shape[0]
        if compiled:  # the two passes in compiled code (posekit.registration.compiled)
            counts, first, self.order, self.L2 = kernels(required=True).boxing_build(
                pts, self.origin, size, self._strides, ncell)
        else:
            # Pass 1: B (counts per box) and I (first index of each box in L2).
            flat = self._box_of(pts) @ self._strides
            counts = np.bincount(flat, minlength=ncell)
            first = np.zeros(ncell + 1, dtype=np.int64)
            np.cumsum(counts, out=first[1:])
            # Pass 2: L2, the points box by box, scan order kept inside a box.
            self.order = np.argsort(flat, kind="stable")
            self.L2 = np.ascontiguousarray(pts[self.order])
        self.B = counts.reshape(self.shape)
        self.I = first[:-1].reshape(self.shape)
        self._first = first  # I flattened with a sentinel: end of box k is first[k+1]
        # Row offsets of the 3 (2D) or 9 (3D) rows of three boxes around a box.
        if dim == 2:
            self._rows = np.array([-strides[0], 0, strides[0]], dtype=np.int64)
        else:
            self._rows = np.array([i * strides[0] + j * strides[1] for i in (-1, 0, 1) for j in (-1, 0, 1)],
                                  dtype=np.int64)
        self._hi = np.array(self.shape, dtype=np.int64) - 2  # last box with a full 3x3 block
        self.compiled = compiled

    def _box_of(self, pts: np.ndarray) -> np.ndarray:
        return np.floor((pts - self.origin) / self.box_size).astype(np.int64)

    def query(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest target point of each query within ``max_distance``.

        Parameters
        ----------
        queries
            ``(N, d)`` points in the target frame (m).

        Returns
        -------
        dist : (N,) ndarray
            Distance to the nearest target point (m); ``inf`` when none is within reach.
        index : (N,) ndarray of int64
            Index into the original target ``points``; ``-1`` when none.
        """
        if self.compiled:  # the same answers from the numba kernel
            return boxing_query(self, queries, -1)
        q = np.asarray(queries, dtype=np.float64)
        n = len(q)
        box = self._box_of(q)
        # A query in the outer padding ring (or beyond) is farther than D from every point.
        inside = ((box >= 1) & (box <= self._hi)).all(axis=1)
        flat = box @ self._strides
        flat[~inside] = 0
        centre = flat[:, None] + self._rows[None, :]  # (n, rows): centre box of each row
        lo_box = centre - 1
        start = self._first[lo_box]
        stop = self._first[lo_box + 3]  # end of the third box of the row
        if not inside.all():
            stop[~inside] = start[~inside]
        count = (stop - start).ravel()
        total = int(count.sum())
        dist = np.full(n, np.inf)
        index = np.full(n, -1, dtype=np.int64)
        if total == 0:
            return dist, index
        # Expand the slices into one candidate list, query-major.
        seg_end = np.cumsum(count)
        cand = np.arange(total, dtype=np.int64) + np.repeat(start.ravel() - (seg_end - count), count)
        per_query = count.reshape(n, -1).sum(axis=1)
        qid = np.repeat(np.arange(n), per_query)
        diff = self.L2[cand] - q[qid]
        d2 = np.einsum("ij,ij->i", diff, diff)
        has = per_query > 0
        q_start = np.cumsum(per_query) - per_query
        starts = q_start[has]
        best = np.minimum.reduceat(d2, starts)
        # First candidate of each query attaining its minimum.
        hit = np.flatnonzero(d2 == np.repeat(best, per_query[has]))
        hq = qid[hit]
        firsthit = hit[np.r_[True, hq[1:] != hq[:-1]]]
        rows = np.flatnonzero(has)
        ok = best <= self._max_d2
        rows, firsthit, best = rows[ok], firsthit[ok], best[ok]
        dist[rows] = np.sqrt(best)
        index[rows] = self.order[cand[firsthit]]
        return dist, index

    def query_ext(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`query`; "none" is ``-1``, which addresses the padding row of
        :attr:`~posekit.registration.target.Target.points_ext`."""
        return self.query(queries)
