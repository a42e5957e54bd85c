"""ICP step 4: rejection of pairs — fixed distance, trimmed fraction, median × k, adaptive.

The adaptive threshold is KISS-ICP's (Vizzo et al. 2023): the deviation between the motion
predicted for a frame and the motion the registration found,
``δ = ‖Δt‖ + 2 r_max sin(|Δθ| / 2)``, is collected over frames (only when the motion exceeds
``min_motion``); σ = sqrt(mean δ²) and pairs farther than 3σ are rejected.
"""

from __future__ import annotations

import math

import numpy as np

from posekit.errors import ArgumentError
from posekit.registration.config import RejectionConfig

__all__ = ["AdaptiveThreshold", "rejection_threshold"]


def rejection_threshold(config: RejectionConfig, dist: np.ndarray, search_distance: float,
                        adaptive_sigma: float | None = None) -> float:
    """Largest accepted pair distance (m) for this iteration.

    Parameters
    ----------
    config
        The rejection settings.
    dist
        ``(K,)`` distances (m) of the pairs found by the search (all finite).
    search_distance
        The search reach (m); the threshold never exceeds it.
    adaptive_sigma
        σ (m) of an :class:`AdaptiveThreshold` for ``kind="adaptive"``; default
        ``config.initial_sigma``.
    """
    kind = config.kind
    if kind == "none" or len(dist) == 0:
        return search_distance
    if kind == "fixed":
        th = config.max_distance
    elif kind == "trimmed":
        keep = max(1, math.ceil(config.trim_fraction * len(dist)))
        th = float(np.partition(dist, keep - 1)[keep - 1]) if keep < len(dist) else float(dist.max())
    elif kind == "median":
        th = max(config.median_factor * float(np.median(dist)), config.min_distance)
    elif kind == "adaptive":
        sigma = config.initial_sigma if adaptive_sigma is None else adaptive_sigma
        th = 3.0 * sigma
    else:  # pragma: no cover - the config type forbids it
        raise ArgumentError(f"unknown rejection kind {kind!r}")
    return min(th, search_distance)


class AdaptiveThreshold:
    """KISS-ICP's adaptive correspondence threshold over a sequence of registrations.

    Parameters
    ----------
    initial_sigma
        σ (m) used until a motion larger than ``min_motion`` has been seen.
    min_motion
        Model deviations are collected only for frames whose motion exceeds this (m).
    max_range
        The sensor's maximum range ``r_max`` (m), which turns a rotation error into a distance.

    Example
    -------
    >>> th = AdaptiveThreshold(initial_sigma=0.3, min_motion=0.1, max_range=30.0)
    >>> th.sigma
    0.3
    """

    def __init__(self, initial_sigma: float = 0.3, min_motion: float = 0.1, max_range: float = 30.0) -> None:
        self.initial_sigma = float(initial_sigma)
        self.min_motion = float(min_motion)
        self.max_range = float(max_range)
        self._sum_sq = 0.0
        self._count = 0

    @classmethod
    def from_config(cls, config: RejectionConfig) -> AdaptiveThreshold:
        """An instance with the settings of ``config``."""
        return cls(config.initial_sigma, config.min_motion, config.max_sensor_range)

    @property
    def sigma(self) -> float:
        """Current σ (m): RMS of the collected model deviations, or the initial value."""
        if self._count == 0:
            return self.initial_sigma
        return math.sqrt(self._sum_sq / self._count)

    @property
    def threshold(self) -> float:
        """Rejection distance 3σ (m)."""
        return 3.0 * self.sigma

    def update(self, T_predicted_estimated: np.ndarray, motion: np.ndarray) -> None:
        """Record one frame.

        Parameters
        ----------
        T_predicted_estimated
            ``(3, 3)`` or ``(4, 4)`` deviation between the predicted pose and the registered one
            (``inv(T_pred) @ T_est``).
        motion
            ``(3, 3)`` or ``(4, 4)`` motion of the frame (previous pose to the new one); it is
            recorded only if its translation exceeds ``min_motion``.
        """
        d = T_predicted_estimated.shape[0] - 1
        if np.linalg.norm(motion[:d, d]) < self.min_motion:
            return
        dev = np.asarray(T_predicted_estimated)
        dt = float(np.linalg.norm(dev[:d, d]))
        cos = (np.trace(dev[:d, :d]) - (1.0 if d == 3 else 0.0)) / 2.0
        angle = math.acos(min(1.0, max(-1.0, cos)))
        delta = dt + 2.0 * self.max_range * math.sin(angle / 2.0)
        self._sum_sq += delta * delta
        self._count += 1
