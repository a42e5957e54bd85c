"""Multi-floor indoor worlds made of vertical wall pieces and horizontal surfaces.

A :class:`World` is two arrays, which is all the ray caster needs:

- ``walls`` ``(W, 6)``: ``x1 y1 x2 y2 z_lo z_hi`` — a vertical rectangle above the segment
  (x1, y1)–(x2, y2) between heights ``z_lo`` and ``z_hi``.  Room walls span floor to ceiling,
  windows are gaps between a lower and an upper piece, furniture sides are short walls.
- ``grid`` (optional, :class:`WallGrid`): walls as occupied cells of a floor plan, extruded
  over a height span (:mod:`posekit.sim.world_from_floor_plan`).
- ``surfaces`` ``(S, 5)``: ``x_min y_min x_max y_max z`` — horizontal rectangles: floors,
  ceilings (the underside of the slab above), furniture tops.  A stairwell or shaft is a
  hole: the slab is built from rectangles around it.

Two layouts are built in (:func:`world_by_name`): ``"office"`` (two floors joined by a shaft)
and ``"warehouse"`` (three floors, different rooms and furniture), so results can be shown not
to be tuned to one flight; ``"long_corridor"`` (one storey, a 60 m corridor with bare walls) is
the degenerate case of scan matching.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError

__all__ = ["CORRIDOR_LENGTH", "CORRIDOR_WIDTH", "WORLD_NAMES", "Level", "WallGrid", "World", "WorldBuilder", "world_by_name"]


@dataclass(frozen=True)
class Level:
    """One storey: floor height, ceiling height and the floor-plan features."""

    z_floor: float
    z_ceiling: float


@dataclass(frozen=True, kw_only=True, eq=False)
class WallGrid:
    """Walls as grid cells, extruded over ``z_lo..z_hi``.

    Attributes
    ----------
    occupied
        ``(ny, nx)`` bool, row ``i`` is y, column ``j`` is x.
    glass
        ``(ny, nx)`` bool: occupied cells that are glass.
    normal_angle
        ``(ny, nx)`` rad: direction of the wall normal in the world frame (from the smoothed
        occupancy gradient), for the incidence angle of a beam.
    origin_xy
        ``(2,)`` world coordinates (m) of the corner of cell ``(0, 0)``.
    resolution
        Cell side (m).
    z_lo, z_hi
        Height span of every wall cell (m).
    """

    occupied: NDArray[np.bool_]
    glass: NDArray[np.bool_]
    normal_angle: NDArray[np.float64]
    origin_xy: NDArray[np.float64]
    resolution: float
    z_lo: float
    z_hi: float

    def cells_of(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Row and column ``(K,)`` of world points ``xy`` ``(K, 2)`` (may fall outside the grid)."""
        ij = np.floor((np.asarray(xy, dtype=np.float64) - self.origin_xy) / self.resolution).astype(np.int64)
        return ij[:, 1], ij[:, 0]


@dataclass(frozen=True)
class World:
    """Geometry of a building (see module docstring for the array layouts)."""

    name: str
    walls: NDArray[np.float64]
    surfaces: NDArray[np.float64]
    levels: tuple[Level, ...]
    bounds: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    shaft: tuple[float, float, float, float]  # the opening joining the floors
    notes: dict = field(default_factory=dict)
    grid: WallGrid | None = None  # walls as grid cells (worlds from floor plans), besides ``walls``

    def floor_height_at(self, x: float, y: float, z: float) -> float:
        """Height of the first horizontal surface below (x, y, z) (floor, furniture top...)."""
        s = self.surfaces
        inside = (s[:, 0] <= x) & (x <= s[:, 2]) & (s[:, 1] <= y) & (y <= s[:, 3]) & (s[:, 4] <= z)
        return float(s[inside, 4].max()) if np.any(inside) else -np.inf

    def ceiling_height_at(self, x: float, y: float, z: float) -> float:
        """Height of the first horizontal surface above (x, y, z)."""
        s = self.surfaces
        inside = (s[:, 0] <= x) & (x <= s[:, 2]) & (s[:, 1] <= y) & (y <= s[:, 3]) & (s[:, 4] > z)
        return float(s[inside, 4].min()) if np.any(inside) else np.inf

    def level_index(self, z_floor: float) -> int:
        """Index of the storey whose floor is closest to ``z_floor``."""
        return int(np.argmin([abs(level.z_floor - z_floor) for level in self.levels]))


class WorldBuilder:
    """Collects a world's wall segments and horizontal surfaces (the built-in worlds and
    :mod:`posekit.sim.world_from_floor_plan` are made with it)."""

    def __init__(self) -> None:
        self.walls: list[tuple[float, ...]] = []
        self.surfaces: list[tuple[float, ...]] = []

    def wall(self, x1, y1, x2, y2, z_lo, z_hi, *, gaps: tuple[tuple[float, float], ...] = ()) -> None:
        """A wall from (x1,y1) to (x2,y2); ``gaps`` are (start, end) distances along it (doors)."""
        length = float(np.hypot(x2 - x1, y2 - y1))
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        cuts = [0.0]
        for a, b in sorted(gaps):
            cuts += [a, b]
        cuts.append(length)
        for a, b in zip(cuts[0::2], cuts[1::2]):
            if b - a > 1e-6:
                self.walls.append((x1 + ux * a, y1 + uy * a, x1 + ux * b, y1 + uy * b, z_lo, z_hi))

    def window_wall(self, x1, y1, x2, y2, z_floor, z_ceiling, window: tuple[float, float], sill=1.0, top=2.0):
        """A wall with a window between distances ``window`` along it, from ``sill`` to ``top`` m."""
        self.wall(x1, y1, x2, y2, z_floor, z_ceiling, gaps=(window,))
        length = float(np.hypot(x2 - x1, y2 - y1))
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        a, b = window
        p, q = (x1 + ux * a, y1 + uy * a), (x1 + ux * b, y1 + uy * b)
        self.walls.append((p[0], p[1], q[0], q[1], z_floor, z_floor + sill))
        self.walls.append((p[0], p[1], q[0], q[1], z_floor + top, z_ceiling))

    def box(self, x_min, y_min, x_max, y_max, z_base, height) -> None:
        """Furniture: four short side walls and a top surface."""
        z_top = z_base + height
        self.wall(x_min, y_min, x_max, y_min, z_base, z_top)
        self.wall(x_max, y_min, x_max, y_max, z_base, z_top)
        self.wall(x_max, y_max, x_min, y_max, z_base, z_top)
        self.wall(x_min, y_max, x_min, y_min, z_base, z_top)
        self.surfaces.append((x_min, y_min, x_max, y_max, z_top))

    def slab(self, bounds, z, hole=None) -> None:
        """A horizontal surface over ``bounds`` at height z, with an optional rectangular hole."""
        x0, y0, x1, y1 = bounds
        if hole is None:
            self.surfaces.append((x0, y0, x1, y1, z))
            return
        hx0, hy0, hx1, hy1 = hole
        pieces = [(x0, y0, hx0, y1), (hx1, y0, x1, y1), (hx0, y0, hx1, hy0), (hx0, hy1, hx1, y1)]
        for a, b, c, d in pieces:
            if c - a > 1e-6 and d - b > 1e-6:
                self.surfaces.append((a, b, c, d, z))

    def shaft_walls(self, shaft, z_lo, z_hi, open_side: str) -> None:
        """Walls around the shaft on a storey, leaving ``open_side`` (n/s/e/w) as the entrance."""
        x0, y0, x1, y1 = shaft
        sides = {"s": (x0, y0, x1, y0), "e": (x1, y0, x1, y1), "n": (x1, y1, x0, y1), "w": (x0, y1, x0, y0)}
        for name, seg in sides.items():
            if name != open_side:
                self.wall(*seg, z_lo, z_hi)

    def build(self, name, levels, bounds, shaft, **notes) -> World:
        return World(name=name, walls=np.array(self.walls, dtype=np.float64),
                     surfaces=np.array(self.surfaces, dtype=np.float64), levels=tuple(levels),
                     bounds=bounds, shaft=shaft, notes=notes)


def _office() -> World:
    """Two storeys, 24 m × 14 m, a corridor with rooms, a 3 m × 3 m shaft in the north-east."""
    b = WorldBuilder()
    bounds = (0.0, 0.0, 24.0, 14.0)
    shaft = (19.5, 9.5, 22.5, 12.5)
    levels = [Level(0.0, 2.8), Level(3.0, 5.8)]
    for k, level in enumerate(levels):
        zf, zc = level.z_floor, level.z_ceiling
        # outer walls with windows
        b.window_wall(0, 0, 24, 0, zf, zc, (3.0, 5.0))
        b.wall(24, 0, 24, 14, zf, zc)
        b.window_wall(24, 14, 0, 14, zf, zc, (16.0, 18.5))
        b.wall(0, 14, 0, 0, zf, zc)
        # corridor along y = 6..8, rooms south and north with doors
        if k == 0:
            b.wall(0, 6, 24, 6, zf, zc, gaps=((2.0, 3.2), (9.0, 10.2), (16.0, 17.2)))
            b.wall(0, 8, 19.0, 8, zf, zc, gaps=((4.0, 5.2), (12.0, 13.2)))
            b.wall(8, 0, 8, 6, zf, zc)
            b.wall(15, 0, 15, 6, zf, zc)
            b.wall(10, 8, 10, 14, zf, zc)
            # furniture the UAV flies over
            b.box(3.0, 1.5, 4.6, 2.3, zf, 0.75)
            b.box(11.0, 2.0, 12.8, 3.0, zf, 0.75)
            b.box(5.5, 6.5, 7.0, 7.2, zf, 0.45)  # a bench in the corridor
            b.box(13.0, 10.5, 14.0, 12.5, zf, 1.9)  # a shelf: an obstacle
            b.box(16.0, 10.0, 17.6, 10.8, zf, 0.75)
        else:
            b.wall(0, 6, 19.0, 6, zf, zc, gaps=((5.0, 6.2), (13.0, 14.2)))
            b.wall(12, 0, 12, 6, zf, zc)
            b.wall(6, 8, 6, 14, zf, zc)
            b.wall(0, 8, 19.0, 8, zf, zc, gaps=((2.0, 3.2), (8.5, 9.7)))
            b.box(14.0, 2.0, 15.6, 2.8, zf, 0.75)
            b.box(7.0, 12.0, 8.0, 13.4, zf, 1.2)
            b.box(2.0, 10.0, 3.6, 10.8, zf, 0.75)
        b.shaft_walls(shaft, zf, zc, open_side="s")
    # floors and ceilings: ground floor, slab between the storeys (with the shaft hole), roof
    b.slab(bounds, 0.0)
    b.slab(bounds, 2.8, hole=shaft)  # underside of the slab
    b.slab(bounds, 3.0, hole=shaft)  # top of the slab
    b.slab(bounds, 5.8)
    return b.build("office", levels, bounds, shaft)


def _warehouse() -> World:
    """Three storeys of 30 m × 18 m with a 4 m × 4 m shaft in the middle; other rooms and racks."""
    b = WorldBuilder()
    bounds = (0.0, 0.0, 30.0, 18.0)
    shaft = (13.0, 7.0, 17.0, 11.0)
    levels = [Level(0.0, 3.2), Level(3.5, 6.5), Level(6.8, 9.8)]
    for k, level in enumerate(levels):
        zf, zc = level.z_floor, level.z_ceiling
        b.wall(0, 0, 30, 0, zf, zc)
        b.window_wall(30, 0, 30, 18, zf, zc, (6.0, 9.0))
        b.wall(30, 18, 0, 18, zf, zc)
        b.window_wall(0, 18, 0, 0, zf, zc, (4.0, 6.0))
        offset = 2.0 * k
        b.wall(6 + offset, 0, 6 + offset, 12, zf, zc, gaps=((3.0, 4.4),))
        b.wall(22 - offset, 6, 22 - offset, 18, zf, zc, gaps=((8.0, 9.4),))
        b.wall(6 + offset, 14, 18, 14, zf, zc, gaps=((2.0, 3.4),))
        for j in range(3):
            b.box(9.0 + offset + 1.0 * j, 1.5 + 1.2 * j, 10.2 + offset + 1.0 * j, 2.1 + 1.2 * j, zf, 0.6 + 0.2 * j)
        b.box(24.0, 2.0, 27.0, 2.8, zf, 2.2)  # a rack (obstacle)
        b.shaft_walls(shaft, zf, zc, open_side="s")
    b.slab(bounds, 0.0)
    for lower, upper in itertools.pairwise(levels):
        b.slab(bounds, lower.z_ceiling, hole=shaft)
        b.slab(bounds, upper.z_floor, hole=shaft)
    b.slab(bounds, levels[-1].z_ceiling)
    return b.build("warehouse", levels, bounds, shaft)


#: the long corridor: its length and width (m) and the door niches (x of each niche's start)
CORRIDOR_LENGTH, CORRIDOR_WIDTH = 60.0, 2.2
_NICHES = ((8.0, "n"), (23.0, "s"), (38.0, "n"), (52.0, "s"))


def _long_corridor() -> World:
    """One storey: a 4 m × 4 m start room, then a 60 m × 2.2 m corridor with bare walls (issue 24).

    The degenerate case of scan matching: from the middle of the corridor the laser (30 m)
    reaches neither end, so only four door niches (1 m wide, 0.4 m deep, 15 m apart) constrain
    the position along it; across it and in yaw the walls pin the scan.
    """
    b = WorldBuilder()
    L, W = CORRIDOR_LENGTH, CORRIDOR_WIDTH
    zf, zc = 0.0, 2.8
    bounds = (-4.0, -1.0, L, W + 1.0)
    # start room x in (-4, 0), y in (-1, 3.2), opening onto the corridor
    b.wall(-4.0, -1.0, 0.0, -1.0, zf, zc)
    b.wall(-4.0, W + 1.0, 0.0, W + 1.0, zf, zc)
    b.wall(-4.0, -1.0, -4.0, W + 1.0, zf, zc)
    b.wall(0.0, -1.0, 0.0, 0.0, zf, zc)
    b.wall(0.0, W, 0.0, W + 1.0, zf, zc)
    b.box(-3.2, -0.6, -2.2, 0.2, zf, 0.75)  # a table in the start room
    gaps: dict[str, list[tuple[float, float]]] = {"n": [], "s": []}
    for x0, side in _NICHES:
        gaps[side].append((x0, x0 + 1.0))
        y_wall, y_back = (W, W + 0.4) if side == "n" else (0.0, -0.4)
        b.wall(x0, y_wall, x0, y_back, zf, zc)
        b.wall(x0, y_back, x0 + 1.0, y_back, zf, zc)
        b.wall(x0 + 1.0, y_back, x0 + 1.0, y_wall, zf, zc)
    b.wall(0.0, 0.0, L, 0.0, zf, zc, gaps=tuple(gaps["s"]))
    b.wall(0.0, W, L, W, zf, zc, gaps=tuple(gaps["n"]))
    b.wall(L, 0.0, L, W, zf, zc)
    b.slab(bounds, zf)
    b.slab(bounds, zc)
    shaft = (-4.0, -1.0, -4.0, -1.0)  # one storey: no shaft
    return b.build("long_corridor", [Level(zf, zc)], bounds, shaft)


_WORLDS = {"office": _office, "warehouse": _warehouse, "long_corridor": _long_corridor}
WORLD_NAMES = tuple(_WORLDS)


def world_by_name(name: str) -> World:
    """One of the built-in worlds (:data:`WORLD_NAMES`)."""
    try:
        return _WORLDS[name]()
    except KeyError:
        raise ConfigError(f"unknown world '{name}'; built-in worlds: {', '.join(WORLD_NAMES)}") from None
