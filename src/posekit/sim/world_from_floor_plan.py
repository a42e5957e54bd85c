"""Simulator worlds built from the occupancy grid of a real building.

A real floor plan (an occupancy grid rendered from the GMapping-corrected scans of a recorded
log) becomes a two-storey :class:`~posekit.sim.world.World`:

- **walls** are the occupied cells (probability above :attr:`FloorPlanConfig.occupied_above`),
  kept as a :class:`WallGrid` the ray caster traverses cell by cell and extruded from the ground
  floor to the roof; door openings are free cells of the map and so stay open;
- **the second storey** is a copy of the ground-floor plan (the same walls, other furniture),
  joined to it by a square shaft through the slab, placed where the free space is widest;
- **furniture** (tables, benches: tops 0.45–0.75 m, below the flight height) stands in free
  space, away from walls and the shaft; **glass panels** replace a few straight runs of wall
  cells (the laser sees through them or gets no return: :mod:`posekit.sim.laser_artefacts`).

Free space is the known-free cells of the map connected to where the robot drove, so rooms
the robot never entered and the space outside the building are not flown.  Randomness (where
furniture and glass go) comes from :attr:`FloorPlanConfig.seed`; the world of a plan is fixed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from posekit.errors import DataError
from posekit.sim.world import Level, WallGrid, World, WorldBuilder

__all__ = ["FloorPlan", "FloorPlanConfig", "PlanWorld", "floor_plan_from_probability", "world_from_floor_plan"]


@dataclass(frozen=True)
class FloorPlanConfig:
    """How an occupancy grid becomes a building (lengths in m).

    Attributes
    ----------
    occupied_above, free_below
        Occupancy probability above which a cell is wall, below which it is known free.
    max_speck_area
        Unknown patches (m²) smaller than this inside the free space count as free.
    storey_height, slab_thickness
        Floor-to-ceiling height of a storey and the slab between the two storeys.
    shaft_size
        Side of the square shaft joining the storeys.
    furniture_per_storey, furniture_clearance
        Tables placed on each storey, and the free distance they keep from walls.
    glass_panels, glass_length
        Straight wall runs turned into glass, and their length.
    seed
        Seed of the furniture and glass placement.
    """

    occupied_above: float = 0.65
    free_below: float = 0.35
    max_speck_area: float = 1.0  # m²: unknown patches this small inside the free space are free
    storey_height: float = 2.8
    slab_thickness: float = 0.2
    shaft_size: float = 1.5
    furniture_per_storey: int = 6
    furniture_clearance: float = 0.9
    glass_panels: int = 4
    glass_length: float = 1.6
    seed: int = 7


@dataclass(frozen=True, kw_only=True, eq=False)
class FloorPlan:
    """A building's plan: walls, the free space that may be flown and the robot's path.

    Attributes
    ----------
    occupied, free
        ``(ny, nx)`` bool: wall cells and the reachable known-free cells.
    origin_xy, resolution
        As in :class:`WallGrid`.
    path_xy
        ``(K, 2)`` where the recording robot was (m).
    name
        The building.
    """

    occupied: NDArray[np.bool_]
    free: NDArray[np.bool_]
    origin_xy: NDArray[np.float64]
    resolution: float
    path_xy: NDArray[np.float64]
    name: str

    def cell_centre(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> NDArray[np.float64]:
        """World coordinates ``(K, 2)`` of cell centres."""
        return self.origin_xy + (np.column_stack([cols, rows]) + 0.5) * self.resolution

    def clearance(self) -> NDArray[np.float64]:
        """``(ny, nx)`` distance (m) from each free cell to the nearest cell that is not free."""
        return ndimage.distance_transform_edt(self.free) * self.resolution


def floor_plan_from_probability(probability: NDArray[np.float64], origin_xy: NDArray[np.float64],
                                resolution: float, path_xy: NDArray[np.float64], *, name: str,
                                config: FloorPlanConfig | None = None) -> FloorPlan:
    """Threshold an occupancy grid into walls and the free space reachable from the robot's path.

    Parameters
    ----------
    probability
        ``(ny, nx)`` occupancy probability (0.5 = unknown), row = y.
    origin_xy, resolution
        World coordinates (m) of the corner of cell ``(0, 0)`` and the cell side (m).
    path_xy
        ``(K, 2)`` positions of the recording robot (m), inside the free space.
    name
        The building.

    Raises
    ------
    DataError
        No free cell under the robot's path (poses and map disagree).
    """
    cfg = config or FloorPlanConfig()
    p = np.asarray(probability, dtype=np.float64)
    occupied = p > cfg.occupied_above
    known_free = p < cfg.free_below
    labels, _ = ndimage.label(known_free)
    ij = np.floor((path_xy - origin_xy) / resolution).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < p.shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < p.shape[0])
    on_path = labels[ij[inside, 1], ij[inside, 0]]
    on_path = on_path[on_path > 0]
    if not len(on_path):
        raise DataError(f"floor plan '{name}': no known-free cell under the robot's path; expected the "
                        "corrected poses of the scans the map was built from")
    # unknown specks (< 1 m²) inside the rooms the robot drove through are free; walls and a cell
    # around them are not; of what is left, the largest connected part is the flyable building
    driven = np.isin(labels, np.unique(on_path))
    holes, _ = ndimage.label(ndimage.binary_fill_holes(driven) & ~driven)
    sizes = np.bincount(holes.ravel())
    small = sizes * resolution**2 < cfg.max_speck_area
    small[0] = False
    free = (driven | small[holes]) & ~ndimage.binary_dilation(occupied)
    parts, n_parts = ndimage.label(free)
    if n_parts > 1:
        free = parts == 1 + int(np.argmax(np.bincount(parts.ravel())[1:]))
    return FloorPlan(occupied=occupied, free=free, origin_xy=np.asarray(origin_xy, dtype=np.float64),
                     resolution=float(resolution), path_xy=np.asarray(path_xy, dtype=np.float64), name=name)


def _normal_angles(occupied: NDArray[np.bool_]) -> NDArray[np.float64]:
    smooth = ndimage.gaussian_filter(occupied.astype(np.float64), sigma=1.5)
    gy = ndimage.sobel(smooth, axis=0)
    gx = ndimage.sobel(smooth, axis=1)
    return np.arctan2(gy, gx)


def _glass_cells(plan: FloorPlan, rng: np.random.Generator, cfg: FloorPlanConfig) -> NDArray[np.bool_]:
    """A few straight wall runs next to the free space, as glass."""
    glass = np.zeros_like(plan.occupied)
    n = max(round(cfg.glass_length / plan.resolution), 2)
    near_free = ndimage.binary_dilation(plan.free, iterations=2)
    wall = plan.occupied & near_free
    # cells starting an axis-aligned run of n wall cells (rows or columns)
    runs = []
    for axis in (0, 1):
        count = ndimage.uniform_filter1d(wall.astype(np.float64), size=n, axis=1 - axis, mode="constant")
        rows, cols = np.nonzero(count > 0.999)
        runs += [(axis, r, c) for r, c in zip(rows, cols)]
    if not runs:
        return glass
    for k in rng.permutation(len(runs))[: cfg.glass_panels * 40]:
        axis, r, c = runs[k]
        half = n // 2
        rr = np.full(n, r) if axis == 0 else np.arange(r - half, r - half + n)
        cc = np.arange(c - half, c - half + n) if axis == 0 else np.full(n, c)
        ok = (rr >= 0) & (rr < glass.shape[0]) & (cc >= 0) & (cc < glass.shape[1])
        rr, cc = rr[ok], cc[ok]
        if glass[max(r - 3 * n, 0): r + 3 * n, max(c - 3 * n, 0): c + 3 * n].any():
            continue  # keep panels apart
        # thick walls: the whole thickness of the run becomes glass
        for d in range(-2, 3):
            r2, c2 = (rr + d, cc) if axis == 0 else (rr, cc + d)
            ok2 = (r2 >= 0) & (r2 < glass.shape[0]) & (c2 >= 0) & (c2 < glass.shape[1])
            glass[r2[ok2], c2[ok2]] |= plan.occupied[r2[ok2], c2[ok2]]
        if int(ndimage.label(glass)[1]) >= cfg.glass_panels:
            break
    return glass


def _shaft_site(plan: FloorPlan, clearance: NDArray[np.float64], cfg: FloorPlanConfig,
                rank: int) -> tuple[float, float]:
    """Centre (m) of the shaft: the ``rank``-th widest free place (clearance maxima 3 m apart)."""
    need = 0.5 * cfg.shaft_size * np.sqrt(2.0) + 0.15
    peaks = (clearance >= need) & (clearance == ndimage.maximum_filter(clearance, size=9))
    rows, cols = np.nonzero(peaks)
    order = np.argsort(-clearance[rows, cols], kind="stable")
    sites: list[NDArray[np.float64]] = []
    for k in order:
        xy = plan.cell_centre(rows[k: k + 1], cols[k: k + 1])[0]
        if all(np.hypot(*(xy - q)) >= 3.0 for q in sites):
            sites.append(xy)
        if len(sites) > rank:
            return float(xy[0]), float(xy[1])
    raise DataError(f"floor plan '{plan.name}': no free space {2 * need:.1f} m wide for the shaft "
                    f"(site {rank} asked, {len(sites)} found)")


@dataclass(frozen=True, kw_only=True, eq=False)
class PlanWorld:
    """A world built from a floor plan, the plan itself and the flyable mask per storey."""

    world: World
    plan: FloorPlan
    flyable: NDArray[np.bool_] = field(repr=False)  # free, away from the shaft


def _furniture(b: WorldBuilder, plan: FloorPlan, clearance: NDArray[np.float64], flyable: NDArray[np.bool_],
               rng: np.random.Generator, cfg: FloorPlanConfig, z_floor: float) -> None:
    rows, cols = np.nonzero(flyable & (clearance >= cfg.furniture_clearance))
    if not len(rows):
        return
    placed: list[NDArray[np.float64]] = []
    for k in rng.permutation(len(rows)):
        if len(placed) >= cfg.furniture_per_storey:
            break
        centre = plan.cell_centre(rows[k: k + 1], cols[k: k + 1])[0]
        if any(np.hypot(*(centre - q)) < 3.0 for q in placed) or np.hypot(*(centre - plan.path_xy[0])) < 2.5:
            continue  # apart, and off the take-off place (where the recording robot started)
        w, d = rng.uniform(0.8, 1.6), rng.uniform(0.5, 0.8)
        if rng.random() < 0.5:
            w, d = d, w
        height = float(rng.choice([0.45, 0.72, 0.75]))
        b.box(centre[0] - w / 2, centre[1] - d / 2, centre[0] + w / 2, centre[1] + d / 2, z_floor, height)
        placed.append(centre)


def world_from_floor_plan(plan: FloorPlan, config: FloorPlanConfig | None = None, *,
                          shaft_rank: int = 0) -> PlanWorld:
    """The two-storey world of a floor plan (see the module docstring).

    Parameters
    ----------
    plan
        The floor plan.
    config
        How it is built (defaults: :class:`FloorPlanConfig`).
    shaft_rank
        The shaft goes to the ``shaft_rank``-th widest free place (0: the widest).

    Returns
    -------
    PlanWorld
        The world (walls as the :class:`~posekit.sim.world.WallGrid` ``world.grid``, furniture
        as wall pieces, slabs as surfaces), the plan and the flyable cells.

    Raises
    ------
    DataError
        The plan has no room wide enough for the shaft.
    """
    cfg = config or FloorPlanConfig()
    rng = np.random.default_rng(cfg.seed)
    clearance = plan.clearance()
    sx, sy = _shaft_site(plan, clearance, cfg, shaft_rank)
    h = cfg.shaft_size / 2
    shaft = (sx - h, sy - h, sx + h, sy + h)
    ny, nx = plan.occupied.shape
    x0, y0 = plan.origin_xy
    bounds = (float(x0), float(y0), float(x0 + nx * plan.resolution), float(y0 + ny * plan.resolution))
    z1 = cfg.storey_height + cfg.slab_thickness
    levels = [Level(0.0, cfg.storey_height), Level(z1, z1 + cfg.storey_height)]
    centres = plan.cell_centre(*np.nonzero(np.ones_like(plan.free)))
    near_shaft = ((np.abs(centres[:, 0] - sx) < h + 0.6) & (np.abs(centres[:, 1] - sy) < h + 0.6)).reshape(ny, nx)
    flyable = plan.free & ~near_shaft
    b = WorldBuilder()
    for level in levels:
        _furniture(b, plan, clearance, flyable, rng, cfg, level.z_floor)
    b.slab(bounds, 0.0)
    b.slab(bounds, levels[0].z_ceiling, hole=shaft)
    b.slab(bounds, levels[1].z_floor, hole=shaft)
    b.slab(bounds, levels[1].z_ceiling)
    grid = WallGrid(occupied=plan.occupied, glass=_glass_cells(plan, rng, cfg),
                    normal_angle=_normal_angles(plan.occupied), origin_xy=plan.origin_xy,
                    resolution=plan.resolution, z_lo=0.0, z_hi=levels[1].z_ceiling)
    walls = np.array(b.walls, dtype=np.float64).reshape(-1, 6)
    world = World(name=plan.name, walls=walls, surfaces=np.array(b.surfaces, dtype=np.float64),
                  levels=tuple(levels), bounds=bounds, shaft=shaft, grid=grid,
                  notes={"source": "floor plan", "upper_storey": "copy of the ground-floor plan"})
    return PlanWorld(world=world, plan=plan, flyable=flyable)
