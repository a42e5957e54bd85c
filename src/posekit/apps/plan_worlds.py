"""Simulator worlds from the floor plans of real buildings: find the log, build, cache.

A plan world (``posekit demo --world intel``) is built from a GMapping-corrected Radish log in
the shared data folder (``$POSEKIT_DATA``, else ``../shared/data`` beside the checkout or the
working directory): its ``FLASER`` scans at their corrected poses are rendered into a 5 cm
occupancy grid (:func:`posekit.mapping.occupancy_grid.render_occupancy_grid`), which
:mod:`posekit.sim.world_from_floor_plan` turns into a two-storey building and
:mod:`posekit.sim.plan_mission` into a mission.  The rendered grid is cached as ``.npz`` (no
pickle) under the user cache directory (``$XDG_CACHE_HOME/posekit/floor_plans``, else
``~/.cache/posekit/floor_plans``), keyed by the log's name, size and modification time and the
grid's resolution and usable range (:class:`PlanGridConfig`).
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.io.carmen import read_carmen
from posekit.mapping.occupancy_grid import OccupancyGridConfig, render_occupancy_grid
from posekit.sim.flight import Waypoint
from posekit.sim.plan_mission import TourConfig, plan_tour
from posekit.sim.world_from_floor_plan import (
    FloorPlanConfig,
    PlanWorld,
    floor_plan_from_probability,
    world_from_floor_plan,
)
from posekit.util.atomic import atomic_write

__all__ = ["PLAN_LOGS", "PLAN_WORLD_NAMES", "PlanGridConfig", "PlanWorldSource", "data_root", "load_plan_world",
           "plan_log_path"]

log = logging.getLogger(__name__)

#: Floor-plan worlds and the corrected Radish log each is built from (under ``laser/radish_corrected``).
PLAN_LOGS: dict[str, str] = {
    "intel": "intel-corrected.log.gz",
    "fr079": "freiburg-079-corrected.log.gz",
    "csail": "csail-corrected.log.gz",
    "infinite_corridor": "infinite-corridor-corrected.log.gz",
}
PLAN_WORLD_NAMES = tuple(PLAN_LOGS)



@dataclass(frozen=True, kw_only=True)
class PlanGridConfig:
    """How a floor-plan world's grid is rendered from its log, and how many shaft sites are tried.

    Attributes
    ----------
    resolution
        Cell size (m) of the grid the walls are made of (part of the cache key).
    usable_range
        Metres of each logged beam rendered; farther returns clear free space only (part of the
        cache key).
    shaft_sites_tried
        The widest places tried, in order, for the shaft before the world is refused.
    """

    resolution: float = 0.05
    usable_range: float = 20.0
    shaft_sites_tried: int = 8


@dataclass(frozen=True, kw_only=True)
class PlanWorldSource:
    """A built floor-plan world, its mission and where it came from."""

    plan_world: PlanWorld
    mission: list[Waypoint]
    log_path: Path
    cached: bool


def data_root() -> Path:
    """The shared data folder: ``$POSEKIT_DATA``, else ``../shared/data`` of the checkout or the cwd."""
    env = os.environ.get("POSEKIT_DATA")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[3]
    for base in (checkout, Path.cwd()):
        candidate = base.parent / "shared" / "data"
        if candidate.is_dir():
            return candidate
    return checkout.parent / "shared" / "data"


def plan_log_path(name: str) -> Path:
    """The corrected log of floor-plan world ``name``.

    Raises
    ------
    ConfigError
        ``name`` is not a floor-plan world, or its log is not in the data folder.
    """
    if name not in PLAN_LOGS:
        raise ConfigError(f"unknown floor-plan world '{name}'; known: {', '.join(PLAN_WORLD_NAMES)}")
    path = data_root() / "laser" / "radish_corrected" / PLAN_LOGS[name]
    if not path.is_file():
        raise ConfigError(f"world '{name}' is built from {path}, which is absent (set POSEKIT_DATA to the "
                          "folder holding laser/radish_corrected/)")
    return path


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "posekit" / "floor_plans"


def _render(path: Path, grid_config: PlanGridConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Probability grid ``(ny, nx)``, its origin ``(2,)`` and the robot path ``(K, 2)`` of a log."""
    scans = [s for s in read_carmen(path).scans if s.laser_pose_xytheta is not None]
    if not scans:
        raise DataError(f"{path}: no laser message with a (corrected) laser pose; expected FLASER lines")
    width = max(len(s.scan.ranges) for s in scans)
    scans = [s for s in scans if len(s.scan.ranges) == width]
    poses = np.array([s.laser_pose_xytheta for s in scans])
    ranges = np.array([s.scan.ranges for s in scans])
    grid = render_occupancy_grid(poses, ranges, scans[0].scan.angles,
                                 config=OccupancyGridConfig(resolution=grid_config.resolution,
                                                            usable_range=grid_config.usable_range),
                                 range_max=float(scans[0].scan.range_max))
    x0, y0, _, _ = grid.extent
    return grid.probability().astype(np.float32), np.array([x0, y0]), poses[:, :2]


def _cached_grid(path: Path, grid_config: PlanGridConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    stat = path.stat()
    key = (f"{path.name}-{stat.st_size}-{int(stat.st_mtime)}-{grid_config.resolution}-"
           f"{grid_config.usable_range}.npz")
    cache = _cache_dir() / key
    if cache.is_file():
        try:
            with np.load(cache, allow_pickle=False) as z:
                return z["probability"], z["origin"], z["path"], True
        except (OSError, ValueError, KeyError) as exc:
            log.warning("ignoring the unreadable floor-plan cache %s: %s", cache, exc)
    prob, origin, robot_path = _render(path, grid_config)
    try:  # a temporary file of its own per writer: processes building the same plan do not collide
        with atomic_write(cache, "wb") as handle:
            np.savez_compressed(handle, probability=prob, origin=origin, path=robot_path)
    except OSError as exc:  # a read-only home: build every time
        log.warning("could not cache the floor plan in %s: %s", cache.parent, exc)
    return prob, origin, robot_path, False


@functools.lru_cache(maxsize=4)
def load_plan_world(name: str, config: FloorPlanConfig | None = None,
                    tour: TourConfig | None = None, grid: PlanGridConfig | None = None) -> PlanWorldSource:
    """The floor-plan world ``name`` (:data:`PLAN_WORLD_NAMES`) and its mission (kept for the process).

    ``grid`` (default :class:`PlanGridConfig`) sets how the log's grid is rendered and how many
    shaft sites are tried.

    Raises
    ------
    ConfigError
        Unknown world or its log absent.
    DataError
        The log holds no corrected scans, or its plan has no room for the shaft or the flight.
    """
    grid = grid or PlanGridConfig()
    path = plan_log_path(name)
    prob, origin, robot_path, cached = _cached_grid(path, grid)
    plan = floor_plan_from_probability(prob.astype(np.float64), origin, grid.resolution, robot_path, name=name,
                                       config=config)
    error: DataError | None = None
    for rank in range(grid.shaft_sites_tried):
        pw = world_from_floor_plan(plan, config, shaft_rank=rank)
        try:
            mission = plan_tour(pw, tour)
        except DataError as exc:  # the shaft's room is not on the roadmap the flight can reach: the next site
            error = exc
            continue
        return PlanWorldSource(plan_world=pw, mission=mission, log_path=path, cached=cached)
    raise DataError(f"world '{name}' ({path}): no shaft site the flight can reach among the "
                    f"{grid.shaft_sites_tried} widest places; last: {error}")
