"""Numba kernel of step 1 (optional extra ``fast``): voxel downsampling.

Imported through :mod:`.compiled` (re-exported by :mod:`.compiled_kernels`).
:func:`voxel_centroids` repeats :func:`.preprocess.voxel_downsample` operation for operation —
the same integer voxel keys, voxels in ascending key order, each centroid summed over its
points in input order and divided by their count — so both give the same array, bit for bit
(``tests/unit/test_registration_compiled_preprocess.py``). Compiled on first use, cached on
disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: the most voxel keys counted (a 32 MB rank table); wider clouds are sorted
MAX_COUNTED_KEYS = 1 << 23


@njit(cache=True, inline="always")
def _counted(span_total, n):
    """Whether ranking ``n`` keys in ``[0, span_total)`` by counting beats sorting them."""
    return 0 < span_total <= min(64 * n + 65536, MAX_COUNTED_KEYS)


@njit(cache=True)
def _ranks(key, span_total):
    """``(label, m)``: the rank of each key ``(N,)`` among the ``m`` distinct keys, all in
    ``[0, span_total)`` — by counting when the range is small against N (a map), else by sorting."""
    n = key.shape[0]
    label = np.empty(n, dtype=np.int64)
    if _counted(span_total, n):
        rank = np.zeros(span_total, dtype=np.int32)
        for i in range(n):
            rank[key[i]] = 1
        m = 0
        for v in range(span_total):
            if rank[v]:
                rank[v] = m
                m += 1
        for i in range(n):
            label[i] = rank[key[i]]
        return label, m
    order = np.argsort(key)
    m = -1
    for r in range(n):
        i = order[r]
        if r == 0 or key[i] != key[order[r - 1]]:
            m += 1
        label[i] = m
    return label, m + 1


@njit(cache=True)
def voxel_centroids(points, inv_size):
    """One point per occupied voxel (side ``1 / inv_size``) of ``points`` ``(N, d)``: the
    centroid of its points, voxels ordered by key (x-major). ``N >= 1``; an empty ``(0, d)``
    array declines a cloud of more than 4096 points whose voxel keys span more than 64 per
    point (numba's sort is slower than numpy's there), or whose keys would not fit in int64."""
    n, d = points.shape
    key = np.empty(n, dtype=np.int64)
    col = np.empty(n, dtype=np.int64)
    span_total = np.int64(1)
    span_float = 1.0  # the same product in floating point: int64 keys would overflow above 2**62
    for a in range(d):
        lo = np.int64(0)
        hi = np.int64(0)
        for i in range(n):
            c = np.int64(np.floor(points[i, a] * inv_size))
            col[i] = c
            if i == 0 or c < lo:
                lo = c
            if i == 0 or c > hi:
                hi = c
        span_total *= hi - lo + 1
        span_float *= float(hi - lo + 1)
        if a == 0:
            for i in range(n):
                key[i] = col[i] - lo
        else:
            span = hi - lo + 1
            for i in range(n):
                key[i] = key[i] * span + (col[i] - lo)
    if span_float > 4.0e18:
        return np.empty((0, d))  # keys past int64: the caller's numpy fallback
    if not _counted(span_total, n) and n > 4096:
        return np.empty((0, d))  # a large sparse cloud: numpy's sort is the faster (the caller's fallback)
    label, m = _ranks(key, span_total)
    sums = np.zeros((m, d))
    counts = np.zeros(m)
    for i in range(n):
        g = label[i]
        counts[g] += 1.0
        for a in range(d):
            sums[g, a] += points[i, a]
    for g in range(m):
        for a in range(d):
            sums[g, a] = sums[g, a] / counts[g]
    return sums
