"""Numba kernel of the rover LiDAR's ray casting; used through :func:`posekit.sim.rover_lidar.cast_rays`.

It repeats, ray by ray and in the same float64 arithmetic, the numpy march and bisection of
:func:`posekit.sim.rover_lidar._cast_numpy` (the reference): step by
``max(march_step, safe · height above the surface)`` until the ray is below the bilinear surface,
leaves the square, passes ``max_range`` or rises above the highest cell; then bisect the last
step.  ``tests/unit/test_lidar3d_sim.py`` checks both agree.  Compiled on first use, cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cast_rays_kernel"]


@njit(cache=True, nogil=True)
def _height(r: np.ndarray, x0: float, step: float, x: float, y: float) -> float:  # pragma: no cover - compiled
    n = r.shape[0]
    fx = min(max((x - x0) / step, 0.0), n - 1 - 1e-9)
    fy = min(max((y - x0) / step, 0.0), n - 1 - 1e-9)
    ix = int(fx)
    iy = int(fy)
    ax = fx - ix
    ay = fy - iy
    return (1 - ay) * ((1 - ax) * r[iy, ix] + ax * r[iy, ix + 1]) + ay * ((1 - ax) * r[iy + 1, ix] + ax * r[iy + 1, ix + 1])


@njit(cache=True, nogil=True)
def cast_rays_kernel(o: np.ndarray, d: np.ndarray, raster: np.ndarray, x0: float, step: float, half: float,
                     max_range: float, march: float, safe: float, bisect: int) -> np.ndarray:  # pragma: no cover
    """``(N,)`` range of the first crossing of each ray ``o + t d`` with the surface (NaN: none)."""
    n = o.shape[0]
    top = raster.max()
    out = np.full(n, np.nan)
    for i in range(n):
        t = 0.0
        prev = 0.0
        gap = march
        hit = False
        while True:
            prev = t
            t = min(t + max(march, safe * gap), max_range)
            px = o[i, 0] + t * d[i, 0]
            py = o[i, 1] + t * d[i, 1]
            pz = o[i, 2] + t * d[i, 2]
            h = _height(raster, x0, step, px, py)
            if pz <= h:
                hit = True
                break
            gap = pz - h
            if t >= max_range or abs(px) > half or abs(py) > half or (pz > top and d[i, 2] >= 0):
                break
        if not hit:
            continue
        lo = prev
        hi = t
        for _ in range(bisect):
            mid = 0.5 * (lo + hi)
            if o[i, 2] + mid * d[i, 2] <= _height(raster, x0, step, o[i, 0] + mid * d[i, 0], o[i, 1] + mid * d[i, 1]):
                hi = mid
            else:
                lo = mid
        out[i] = 0.5 * (lo + hi)
    return out
