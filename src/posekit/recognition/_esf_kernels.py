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

__all__ = ["line_counts"]


@njit(cache=True, nogil=True)
def line_counts(occ_flat: np.ndarray, a: np.ndarray, b: np.ndarray, grid: int,
                hits: np.ndarray, total: np.ndarray) -> None:  # pragma: no cover - compiled
    """Occupied voxels ``hits[i]`` and voxels ``total[i]`` on line ``i`` (outputs filled)."""
    g1 = grid - 1
    for i in range(a.shape[0]):
        a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
        d0, d1, d2 = b[i, 0] - a0, b[i, 1] - a1, b[i, 2] - a2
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
        hits[i] = h
        total[i] = s + 1
