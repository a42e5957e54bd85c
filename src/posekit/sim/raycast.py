"""Vectorised ray casting against a :class:`~posekit.sim.world.World`.

Wall pieces and surfaces are tested ray against all (in height bands); the wall cells of a
floor-plan world (:class:`~posekit.sim.world.WallGrid`) are traversed cell by cell (Amanatides–Woo
stepping, all rays of a chunk advanced together).  :func:`cast_rays_detailed` also says what each
ray hit (:data:`HIT_SURFACE`, :data:`HIT_WALL`, :data:`HIT_GLASS`) and the cosine of the incidence
angle, which the laser artefacts need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.sim.world import WallGrid, World

__all__ = ["HIT_GLASS", "HIT_NONE", "HIT_PERSON", "HIT_SURFACE", "HIT_WALL", "RayHits", "cast_rays",
           "cast_rays_detailed", "grid_hits"]

#: What a ray hit (:attr:`RayHits.material`).
HIT_NONE, HIT_SURFACE, HIT_WALL, HIT_GLASS, HIT_PERSON = 0, 1, 2, 3, 4

_EPS = 1e-9


def cast_rays(world: World, origins: NDArray[np.float64], directions: NDArray[np.float64],
              max_range: float = np.inf, chunk: int = 20000) -> NDArray[np.float64]:
    """Distance along each ray to the first wall or horizontal surface.

    Parameters
    ----------
    origins, directions
        ``(R, 3)`` world-frame ray origins (m) and unit directions.
    max_range
        Rays hitting nothing closer return ``+inf``.

    Returns
    -------
    ranges ``(R,)`` in metres.
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    out = np.empty(len(origins))
    for start in range(0, len(origins), chunk):
        sl = slice(start, start + chunk)
        out[sl] = _cast_chunk(world, origins[sl], directions[sl])
    out[out > max_range] = np.inf
    return out


@dataclass(frozen=True, kw_only=True)
class RayHits:
    """Per ray: ``ranges`` (m, ``+inf`` = nothing within range), ``material`` (``HIT_*``) and
    ``cos_incidence`` (|cos| of the angle between the ray and the surface normal; 1 = head-on)."""

    ranges: NDArray[np.float64]
    material: NDArray[np.int8]
    cos_incidence: NDArray[np.float64]


def cast_rays_detailed(world: World, origins: NDArray[np.float64], directions: NDArray[np.float64],
                       max_range: float = np.inf) -> RayHits:
    """As :func:`cast_rays`, and what each ray hit and at which incidence.

    Parameters
    ----------
    origins, directions
        ``(R, 3)`` world-frame ray origins (m) and unit directions.
    max_range
        Rays hitting nothing closer return ``+inf`` and :data:`HIT_NONE`.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ranges = _cast_chunk_unguarded(world, o, d, grid=False)
        material = np.where(np.isfinite(ranges), HIT_SURFACE, HIT_NONE).astype(np.int8)
        cos_inc = np.abs(d[:, 2]).copy()
        wall_r = _wall_hits(world.walls, o, d)
        is_wall = wall_r <= ranges
        material[is_wall & np.isfinite(wall_r)] = HIT_WALL
        cos_inc[is_wall] = np.hypot(d[is_wall, 0], d[is_wall, 1])  # pieces: no finer normal kept
        if world.grid is not None:
            g_r, g_cos, g_glass = grid_hits(world.grid, o, d, np.minimum(ranges, max_range))
            closer = g_r < ranges
            ranges = np.where(closer, g_r, ranges)
            material[closer] = np.where(g_glass[closer], HIT_GLASS, HIT_WALL)
            cos_inc[closer] = g_cos[closer]
    far = ranges > max_range
    ranges[far] = np.inf
    material[far] = HIT_NONE
    return RayHits(ranges=ranges, material=material, cos_incidence=cos_inc)


def grid_hits(grid: WallGrid, o: NDArray[np.float64], d: NDArray[np.float64],
              t_max: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """First wall cell of ``grid`` along each ray, up to ``t_max`` ``(R,)`` m along it.

    Returns
    -------
    ranges, cos_incidence, glass
        ``(R,)``: distance (m, ``+inf`` = none), |cos| of the incidence on the cell's wall normal,
        whether the cell is glass.  The cell a ray starts in is not tested.
    """
    n = len(o)
    out = np.full(n, np.inf)
    cos_out = np.ones(n)
    glass_out = np.zeros(n, dtype=bool)
    res = grid.resolution
    ny, nx = grid.occupied.shape
    gx = (o[:, 0] - grid.origin_xy[0]) / res
    gy = (o[:, 1] - grid.origin_xy[1]) / res
    dx, dy = d[:, 0], d[:, 1]
    ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    step_x = np.where(dx > 0, 1, -1)
    step_y = np.where(dy > 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tdx = np.where(np.abs(dx) > _EPS, res / np.abs(dx), np.inf)
        tdy = np.where(np.abs(dy) > _EPS, res / np.abs(dy), np.inf)
        tmx = np.where(dx > 0, (ix + 1 - gx) * tdx, (gx - ix) * tdx)
        tmy = np.where(dy > 0, (iy + 1 - gy) * tdy, (gy - iy) * tdy)
    tmx = np.where(np.isfinite(tdx), tmx, np.inf)
    tmy = np.where(np.isfinite(tdy), tmy, np.inf)
    idx = np.flatnonzero(np.hypot(dx, dy) > _EPS)  # every ray leaves the grid at last
    ix, iy, tmx, tmy, tdx, tdy = ix[idx], iy[idx], tmx[idx], tmy[idx], tdx[idx], tdy[idx]
    step_x, step_y, tlim = step_x[idx], step_y[idx], t_max[idx]
    while len(idx):
        along_x = tmx < tmy
        t = np.where(along_x, tmx, tmy)
        ix = ix + np.where(along_x, step_x, 0)
        iy = iy + np.where(along_x, 0, step_y)
        tmx = np.where(along_x, tmx + tdx, tmx)
        tmy = np.where(along_x, tmy, tmy + tdy)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        hit = np.zeros(len(idx), dtype=bool)
        hit[inside] = grid.occupied[iy[inside], ix[inside]]
        z = o[idx, 2] + t * d[idx, 2]
        hit &= (t <= tlim) & (z >= grid.z_lo) & (z <= grid.z_hi)
        if hit.any():
            rows, cols, sel = iy[hit], ix[hit], idx[hit]
            out[sel] = t[hit]
            normal = grid.normal_angle[rows, cols]
            cos_out[sel] = np.abs(np.cos(normal) * d[sel, 0] + np.sin(normal) * d[sel, 1])
            glass_out[sel] = grid.glass[rows, cols]
        keep = ~hit & inside & (t <= tlim)
        idx, ix, iy, tmx, tmy = idx[keep], ix[keep], iy[keep], tmx[keep], tmy[keep]
        tdx, tdy, step_x, step_y, tlim = tdx[keep], tdy[keep], step_x[keep], step_y[keep], tlim[keep]
    return out, cos_out, glass_out


def _cast_chunk(world: World, o: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    with np.errstate(divide="ignore", invalid="ignore"):
        return _cast_chunk_unguarded(world, o, d)


def _surface_hits(srf: NDArray[np.float64], o: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    if not len(srf):
        return np.full(len(o), np.inf)
    dz = d[:, 2:3]
    s = (srf[:, 4] - o[:, 2:3]) / dz
    x = o[:, 0:1] + s * d[:, 0:1]
    y = o[:, 1:2] + s * d[:, 1:2]
    ok = (np.abs(dz) > _EPS) & (s > 1e-6) & (x >= srf[:, 0]) & (x <= srf[:, 2]) & (y >= srf[:, 1]) & (y <= srf[:, 3])
    return np.where(ok, s, np.inf).min(axis=1)


def _wall_hits(w: NDArray[np.float64], o: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    if not len(w) or not len(o):
        return np.full(len(o), np.inf)
    ax, ay = w[:, 0], w[:, 1]
    ex, ey = w[:, 2] - ax, w[:, 3] - ay
    dx, dy = d[:, 0:1], d[:, 1:2]
    denom = dx * ey - dy * ex  # (R, W)
    rx, ry = ax - o[:, 0:1], ay - o[:, 1:2]
    s = (rx * ey - ry * ex) / denom
    u = (rx * dy - ry * dx) / denom
    z = o[:, 2:3] + s * d[:, 2:3]
    ok = (np.abs(denom) > _EPS) & (s > 1e-6) & (u >= 0.0) & (u <= 1.0) & (z >= w[:, 4]) & (z <= w[:, 5])
    return np.where(ok, s, np.inf).min(axis=1)


def _cast_chunk_unguarded(world: World, o: NDArray[np.float64], d: NDArray[np.float64],
                          max_range: float = 60.0, grid: bool = True) -> NDArray[np.float64]:
    # Surfaces first: the first floor/ceiling a ray meets bounds the heights it can reach,
    # so each ray is tested only against the wall pieces within that height band.
    best = _surface_hits(world.surfaces, o, d)
    reach = np.minimum(best, max_range)
    z_end = o[:, 2] + reach * d[:, 2]
    band_lo = np.floor(np.minimum(o[:, 2], z_end)).astype(np.int64)
    band_hi = np.floor(np.maximum(o[:, 2], z_end)).astype(np.int64)
    w = world.walls
    keys = band_lo * 100003 + band_hi
    for key in np.unique(keys):
        sel = np.flatnonzero(keys == key)
        lo, hi = band_lo[sel[0]], band_hi[sel[0]] + 1
        walls = w[(w[:, 5] >= lo) & (w[:, 4] <= hi)]
        best[sel] = np.minimum(best[sel], _wall_hits(walls, o[sel], d[sel]))
    if grid and world.grid is not None:
        best = np.minimum(best, grid_hits(world.grid, o, d, np.minimum(best, max_range))[0])
    return best
