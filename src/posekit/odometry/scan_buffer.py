"""The circular buffer of recent scans behind local-map odometry (the rover's Algorithm 1), in 2D
and 3D: world-frame scans, and a search target rebuilt only when the buffer has changed.

A subclass says how a scan reaches the world frame (:meth:`ScanBuffer.to_world`), how the target
is built (:meth:`ScanBuffer.build_target`) and when a new scan is worth inserting
(``needs_insertion``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from posekit.registration import Target

__all__ = ["ScanBuffer"]


class ScanBuffer:
    """The last ``capacity`` inserted scans (world-frame points) with a lazily rebuilt target.

    Attributes
    ----------
    last_inserted_pose
        The pose the last inserted scan was seen from (``None`` when the buffer is empty).
    rebuilds
        Targets built so far (one per change of the buffer that was searched).
    """

    def __init__(self, capacity: int) -> None:
        self._scans: deque[np.ndarray] = deque(maxlen=capacity)
        self._target: Target | None = None
        self.last_inserted_pose: np.ndarray | None = None
        self.rebuilds = 0

    def __len__(self) -> int:
        return len(self._scans)

    @property
    def n_points(self) -> int:
        return len(self._target) if self._target is not None else sum(len(s) for s in self._scans)

    def clear(self) -> None:
        self._scans.clear()
        self._target = None
        self.last_inserted_pose = None

    def insert(self, points_sensor: np.ndarray, pose: np.ndarray) -> None:
        """Append a scan's sensor-frame points seen from ``pose`` (the subclass's pose type)."""
        self._scans.append(self.to_world(points_sensor, pose))
        self._target = None
        self.last_inserted_pose = np.array(pose, dtype=np.float64)

    def target(self) -> Target:
        """The search target of the buffer's points (built again only after a change)."""
        if self._target is None:
            self._target = self.build_target(np.concatenate(list(self._scans)))
            self.rebuilds += 1
        return self._target

    def to_world(self, points_sensor: np.ndarray, pose: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def build_target(self, points_world: np.ndarray) -> Target:
        raise NotImplementedError
