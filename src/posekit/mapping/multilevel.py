"""A multi-layered occupancy grid: one 2D grid per floor level.

The UAV design (a Penn/Freiburg multi-level SLAM variant) keeps one occupancy layer per floor
and "creates a new layer when a stable floor transition is detected by the pose estimator".
The pose estimator owns that detection; it tells the map through :meth:`MultiLevelGrid.start_level`
with the new floor height.  Returning to a floor seen before (within ``level_tolerance``)
reactivates its layer instead of creating a duplicate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.mapping.map_io import write_map_png, write_map_server
from posekit.mapping.occupancy_grid import OccupancyGrid, OccupancyGridConfig
from posekit.util.atomic import atomic_write_text
from posekit.util.progress import Progress

__all__ = ["MapLevel", "MultiLevelConfig", "MultiLevelGrid"]


@dataclass(frozen=True)
class MultiLevelConfig:
    """Settings of a multi-level grid.

    Attributes
    ----------
    grid
        Settings shared by every layer.
    level_tolerance
        Floors whose heights differ by less than this (m) are the same level.
    """

    grid: OccupancyGridConfig = field(default_factory=OccupancyGridConfig)
    level_tolerance: float = 0.5

    def __post_init__(self) -> None:
        if not self.level_tolerance > 0:
            raise ConfigError(f"level_tolerance must be > 0 m, got {self.level_tolerance}")


@dataclass
class MapLevel:
    """One layer: the floor height (m, world z) and its grid."""

    index: int
    z_floor: float
    grid: OccupancyGrid


class MultiLevelGrid:
    """Occupancy layers, one per floor; scans go into the current layer.

    Example
    -------
    >>> maps = MultiLevelGrid()
    >>> maps.start_level(0.0).index
    0
    >>> maps.start_level(3.1).index      # stairs climbed: new layer
    1
    >>> maps.start_level(0.2).index      # back on the ground floor: layer 0 again
    0
    """

    def __init__(self, config: MultiLevelConfig | None = None) -> None:
        self.config = config or MultiLevelConfig()
        self.levels: list[MapLevel] = []
        self._current: int | None = None

    @property
    def current_level(self) -> MapLevel:
        """The layer scans are inserted into; the first call starts a level at z = 0."""
        if self._current is None:
            self.start_level(0.0)
        assert self._current is not None
        return self.levels[self._current]

    def level_near(self, z_floor: float) -> MapLevel | None:
        """The existing layer whose floor is within ``level_tolerance`` of ``z_floor`` (nearest)."""
        if not self.levels:
            return None
        gaps = np.abs(np.array([lv.z_floor for lv in self.levels]) - z_floor)
        best = int(np.argmin(gaps))
        return self.levels[best] if gaps[best] < self.config.level_tolerance else None

    def start_level(self, z_floor: float) -> MapLevel:
        """Switch to the floor at height ``z_floor`` (m): reuse its layer or create a new one.

        Call this when the pose estimator reports a stable floor transition.
        """
        z = float(z_floor)
        if not np.isfinite(z):
            raise DataError(f"floor height must be finite, got {z_floor}")
        level = self.level_near(z)
        if level is None:
            level = MapLevel(index=len(self.levels), z_floor=z, grid=OccupancyGrid(self.config.grid))
            self.levels.append(level)
        self._current = level.index
        return level

    def insert_scan(self, pose_world_sensor: np.ndarray, ranges: np.ndarray, angles: np.ndarray, *,
                    range_min: float = 0.0, range_max: float = float("inf")) -> None:
        """Ray-cast one scan into the current layer (see :meth:`OccupancyGrid.insert_scan`)."""
        self.current_level.grid.insert_scan(pose_world_sensor, ranges, angles,
                                            range_min=range_min, range_max=range_max)

    def insert_scans(self, poses_world_sensor: np.ndarray, ranges: np.ndarray, angles: np.ndarray, *,
                     range_min: float = 0.0, range_max: float = float("inf"),
                     progress: Progress | None = None) -> None:
        """Ray-cast scans into the current layer (see :meth:`OccupancyGrid.insert_scans`)."""
        self.current_level.grid.insert_scans(poses_world_sensor, ranges, angles, range_min=range_min,
                                             range_max=range_max, progress=progress)

    def save(self, directory: str | os.PathLike[str], stem: str = "map") -> list[Path]:
        """Write every layer as ``<stem>_level<i>.yaml/.pgm`` plus a PNG; returns the YAML paths.

        A ``<stem>_levels.yaml`` index lists each layer's floor height and files; a layer that
        received no scan has no files (``map: null``).
        """
        out = Path(directory)
        paths = []
        lines = ["levels:"]
        for lv in self.levels:
            if 0 in lv.grid.shape:
                lines.append(f"  - {{index: {lv.index}, z_floor: {lv.z_floor!r}, map: null}}")
                continue
            yaml_path = out / f"{stem}_level{lv.index}.yaml"
            write_map_server(lv.grid, yaml_path)
            write_map_png(lv.grid, yaml_path.with_suffix(".png"))
            paths.append(yaml_path)
            lines.append(f"  - {{index: {lv.index}, z_floor: {lv.z_floor!r}, map: {yaml_path.name}}}")
        atomic_write_text(out / f"{stem}_levels.yaml", "\n".join(lines) + "\n")
        return paths
