"""Even subsets of foreground points: one point per occupied voxel, the voxel sized to the budget.

A random subset of a real frame's foreground over-represents the near, densely sampled faces
and can miss a small part (a can's rim) altogether; a voxel-stratified one spreads the budget
evenly over the visible surface, which is what the likelihood and ICP should weigh.
"""

from __future__ import annotations

import numpy as np

__all__ = ["stratified_subset"]


def stratified_subset(points: np.ndarray, n: int, rng: np.random.Generator, *, tries: int = 6) -> np.ndarray:
    """Indices of about ``n`` (at most ``n``) of the ``(N, 3)`` points (m), one per voxel.

    The voxel edge starts at ``sqrt(area / n)`` for the area of the points' bounding box's two
    largest sides (a surface seen from one side) and is adjusted ``tries`` times towards ``n``
    occupied voxels; each voxel contributes one of its points drawn by ``rng``. All indices
    when ``N <= n``.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) <= n:
        return np.arange(len(p))
    span = np.sort(np.maximum(p.max(axis=0) - p.min(axis=0), 1e-9))
    cell = float(np.sqrt(span[1] * span[2] / n))
    order = rng.permutation(len(p))
    q = p[order] - p.min(axis=0)
    best = None
    for _ in range(tries):
        ijk = np.floor(q / cell).astype(np.int64)
        dims = ijk.max(axis=0) + 1
        _, first = np.unique((ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], return_index=True)
        if len(first) <= n and (best is None or len(first) > len(best)):
            best = first
        ratio = len(first) / n
        if 0.85 <= ratio <= 1.0:
            break
        cell *= float(np.sqrt(ratio)) if ratio > 0 else 0.5
    if best is None:  # every try had too many voxels: n points of the last, evenly
        best = first[np.linspace(0, len(first) - 1, n).round().astype(np.int64)]
    return np.sort(order[best])
