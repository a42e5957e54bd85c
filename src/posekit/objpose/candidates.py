"""Multi-view object candidates: segmentations fused on a discretised ground map.

A simpler stand-in for the design's probability hypothesis density filter: a Bayesian binary
occupancy ("an object of this class is in this cell") per ground cell, updated in log odds from
each view. A cell the view *sees* (it holds back-projected pixels) is a hit when at least
``min_fraction`` of its pixels are foreground, otherwise a miss; cells outside the view are left
alone. The sensor model ``p_detect`` / ``p_false_alarm`` makes a single false detection cost
one miss to undo, so isolated segmentation errors fade while objects seen again and again
accumulate. Candidates are the connected groups of cells above ``p_candidate``, with their
probability-weighted centres. Justification: the PHD filter additionally estimates the number
of targets and their motion; the candidates here are static, and counting comes from the
connected groups, so the occupancy filter carries the part of the PHD the pipeline uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import label

from posekit.errors import ConfigError, DataError

__all__ = ["Candidate", "CandidateMap"]


@dataclass(frozen=True)
class Candidate:
    """A candidate object position ``xy`` (m, map frame), its peak probability and cell count."""

    xy: np.ndarray
    probability: float
    cells: int


class CandidateMap:
    """Occupancy of object candidates on a ground grid ``[x0, x0 + nx·res) × [y0, y0 + ny·res)``."""

    def __init__(self, origin_xy: tuple[float, float], size_xy: tuple[float, float], resolution: float = 0.02, *,
                 p_detect: float = 0.8, p_false_alarm: float = 0.2, min_fraction: float = 0.3) -> None:
        if not resolution > 0 or min(size_xy) <= 0:
            raise ConfigError(f"candidate map needs resolution > 0 and a positive size, got {resolution}, {size_xy}")
        if not 0 < p_false_alarm < p_detect < 1:
            raise ConfigError(f"need 0 < p_false_alarm < p_detect < 1, got {p_false_alarm}, {p_detect}")
        self.origin = np.asarray(origin_xy, dtype=np.float64)
        self.resolution = float(resolution)
        self.shape = (int(np.ceil(size_xy[0] / resolution)), int(np.ceil(size_xy[1] / resolution)))
        self.log_odds = np.zeros(self.shape)
        self._hit = np.log(p_detect / p_false_alarm)
        self._miss = np.log((1 - p_detect) / (1 - p_false_alarm))
        self.min_fraction = min_fraction

    def update(self, points_map: np.ndarray, foreground: np.ndarray) -> None:
        """Fuse one view: ``(N, 3)`` back-projected pixels in the map frame (m) and their
        ``(N,)`` bool foreground labels."""
        pts = np.asarray(points_map, dtype=np.float64)
        fg = np.asarray(foreground, dtype=bool)
        if pts.ndim != 2 or pts.shape[1] < 2 or len(pts) != len(fg):
            raise DataError(f"update needs (N, 3) points and (N,) labels, got {pts.shape} and {fg.shape}")
        ij = np.floor((pts[:, :2] - self.origin) / self.resolution).astype(np.int64)
        ok = (ij >= 0).all(1) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1]) & np.isfinite(pts[:, :2]).all(1)
        flat = ij[ok, 0] * self.shape[1] + ij[ok, 1]
        n = np.bincount(flat, minlength=self.log_odds.size)
        k = np.bincount(flat, weights=fg[ok], minlength=self.log_odds.size)
        seen = n > 0
        hit = seen & (k >= self.min_fraction * np.maximum(n, 1))
        lo = self.log_odds.reshape(-1)
        lo[hit] += self._hit
        lo[seen & ~hit] += self._miss
        np.clip(lo, -10.0, 10.0, out=lo)

    @property
    def probability(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.log_odds))

    def candidates(self, p_candidate: float = 0.7, min_cells: int = 1) -> list[Candidate]:
        """Connected groups of cells above ``p_candidate``, most probable first."""
        p = self.probability
        lab, n = label(p > p_candidate, structure=np.ones((3, 3), bool))
        out = []
        for k in range(1, n + 1):
            i, j = np.nonzero(lab == k)
            if len(i) < min_cells:
                continue
            w = p[i, j]
            centre = self.origin + (np.c_[i, j] + 0.5).T @ w / w.sum() * self.resolution
            out.append(Candidate(centre, float(w.max()), len(i)))
        return sorted(out, key=lambda c: -c.probability)
