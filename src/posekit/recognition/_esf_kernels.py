"""Numba kernel of the ESF line tracing (optional extra ``fast``); used through
:func:`posekit.recognition.esf.line_counts`.

It repeats, operation for operation and in the same float32 arithmetic, the numpy DDA of
:func:`posekit.recognition.esf._line_counts_numpy`: step ``t`` of a line from voxel ``a`` to
``b`` with ``s = max |b − a|`` steps visits ``rint(a + (t / max(s, 1)) · (b − a))`` per axis,
``t = 0 … s``. Both give identical counts (``tests/test_recognition_speed.py``). Compiled
on first use and cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["esf_histogram", "line_counts"]


@njit(cache=True, nogil=True)
def _line(occ_flat: np.ndarray, a0: int, a1: int, a2: int, b0: int, b1: int, b2: int,
          grid: int) -> tuple[int, int]:  # pragma: no cover - compiled
    """Occupied voxels and voxels on the line from voxel ``a`` to ``b``."""
    g1 = grid - 1
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    s = max(abs(d0), abs(d1), abs(d2))
    den = np.float32(max(s, 1))
    fa0, fa1, fa2 = np.float32(a0), np.float32(a1), np.float32(a2)
    fd0, fd1, fd2 = np.float32(d0), np.float32(d1), np.float32(d2)
    h = 0
    for t in range(s + 1):
        frac = np.float32(t) / den
        c0 = int(np.rint(np.float32(fa0 + np.float32(frac * fd0))))
        c1 = int(np.rint(np.float32(fa1 + np.float32(frac * fd1))))
        c2 = int(np.rint(np.float32(fa2 + np.float32(frac * fd2))))
        c0 = min(max(c0, 0), g1)
        c1 = min(max(c1, 0), g1)
        c2 = min(max(c2, 0), g1)
        if occ_flat[(c0 * grid + c1) * grid + c2]:
            h += 1
    return h, s + 1


@njit(cache=True, nogil=True)
def line_counts(occ_flat: np.ndarray, a: np.ndarray, b: np.ndarray, grid: int,
                hits: np.ndarray, total: np.ndarray) -> None:  # pragma: no cover - compiled
    """Occupied voxels ``hits[i]`` and voxels ``total[i]`` on line ``i`` (outputs filled)."""
    for i in range(a.shape[0]):
        hits[i], total[i] = _line(occ_flat, a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], grid)


@njit(cache=True, nogil=True)
def _bin64(v: float, vmax: float) -> int:  # pragma: no cover - compiled
    """``clip(rint(v / vmax * 63), 0, 63)`` (vmax > 0), as the numpy path's ``b64``."""
    return min(max(int(np.rint(v / vmax * 63)), 0), 63)


@njit(cache=True, nogil=True)
def esf_histogram(occ_flat: np.ndarray, vox: np.ndarray, tri: np.ndarray, length: np.ndarray,
                  heron: np.ndarray, grid: int, counts: np.ndarray) -> None:  # pragma: no cover - compiled
    """The unweighted ``(640,)`` ESF bin ``counts`` of the sampled triangles (zeroed by the
    caller): the same classes and bins, operation for operation, as the numpy path of
    :func:`posekit.recognition.esf.esf` (``tri`` (m, 3) point indices, ``length`` (m, 3) edge
    lengths e0 = (1, 2), e1 = (0, 2), e2 = (0, 1), ``heron`` (m,) Heron's product)."""
    m = tri.shape[0]
    lmax = 0.0
    hmax = 0.0
    for i in range(m):
        hmax = max(hmax, heron[i])
        for e in range(3):
            lmax = max(lmax, length[i, e])
    d3max = np.sqrt(np.sqrt(hmax))
    half_pi = np.pi / 2
    ends = ((1, 2), (0, 2), (0, 1))
    occ = np.empty(3, dtype=np.int64)
    tot = np.empty(3, dtype=np.int64)
    cls = np.empty(3, dtype=np.int64)
    for i in range(m):
        for e in range(3):
            p, q = ends[e]
            va, vb = tri[i, p], tri[i, q]
            occ[e], tot[e] = _line(occ_flat, vox[va, 0], vox[va, 1], vox[va, 2], vox[vb, 0], vox[vb, 1],
                                   vox[vb, 2], grid)
            if occ[e] >= tot[e] - 1:
                cls[e] = 0
            elif occ[e] <= 7:
                cls[e] = 1
            else:
                cls[e] = 2
        for k in range(3):
            o1 = 1 if k == 0 else 0
            o2 = 1 if k == 2 else 2
            l1, l2, lk = length[i, o1], length[i, o2], length[i, k]
            cosang = abs(l1 * l1 + l2 * l2 - lk * lk) / max(2 * l1 * l2, 1e-12)
            ang = np.arccos(min(max(cosang, 0.0), 1.0))
            counts[cls[k] * 64 + _bin64(ang, half_pi)] += 1
        occ3, tot3 = occ[0] + occ[1] + occ[2], tot[0] + tot[1] + tot[2]
        c3 = 1 if occ3 <= 21 else (0 if tot3 - occ3 < 4 else 2)
        counts[(3 + c3) * 64 + _bin64(np.sqrt(np.sqrt(heron[i])), d3max)] += 1
        for e in range(3):
            counts[(6 + cls[e]) * 64 + _bin64(length[i, e], lmax)] += 1
            if cls[e] == 2:
                counts[9 * 64 + _bin64(occ[e] / tot[e], 1.0)] += 1
