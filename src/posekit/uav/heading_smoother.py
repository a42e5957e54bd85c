"""A keyframe's heading from the scans around it: the filter's, refined by the matches after it.

A keyframe extends the map at the pose the filter had when its scan was taken, and that pose
is a filter's: it knows the scan matches up to the keyframe, not those after.  Each keyframe's
heading error is then baked into the map, and over a first pass through a building the map's
heading random-walks by it (issue 24).  Waiting ``lag`` scans before a keyframe enters the
map lets the matches that follow it refine its heading, as a fixed-lag smoother does.

The model is the filter's own, reduced to the heading: between scans the heading moves by the
filter's IMU prediction ``u_j`` with the variance ``q_j`` the filter added for it, and a used
scan match measures it with the variance ``r_j`` the filter was given.  A backward Kalman
filter over scans ``k+1 .. last`` (the matches after the keyframe and the IMU increments
between them) gives an estimate of scan ``k``'s heading independent of the forward filter's;
the two are combined by their variances (the two-filter smoother of Fraser and Potter, 1969).
Angles are taken relative to the forward heading of each scan, so they never wrap.
"""

from __future__ import annotations

import numpy as np

from posekit.geometry.so2 import wrap_angle

__all__ = ["HeadingRecord"]


class HeadingRecord:
    """Per scan: the filter's heading before and after the scan match, and the match used.

    Parameters
    ----------
    n
        Number of scans of the flight.
    """

    def __init__(self, n: int):
        self.prior = np.full(n, np.nan)  # rad: heading after the IMU prediction, before the match
        self.prior_var = np.full(n, np.nan)  # rad²
        self.post = np.full(n, np.nan)  # rad: heading after the match
        self.post_var = np.full(n, np.nan)
        self.match = np.full(n, np.nan)  # rad: the match's heading, where it reached the filter
        self.match_var = np.full(n, np.nan)

    def store(self, k: int, prior: tuple[float, float], post: tuple[float, float],
              match: tuple[float, float] | None) -> None:
        """Scan ``k``'s ``(heading, variance)`` before and after its update, and the match used."""
        self.prior[k], self.prior_var[k] = prior
        self.post[k], self.post_var[k] = post
        if match is not None:
            self.match[k], self.match_var[k] = match

    def backward(self, k: int, last: int) -> tuple[float, float]:
        """``(δ, var)``: scan ``k``'s heading from the matches of scans ``k+1 .. last`` alone, as
        an offset from its forward heading ``post[k]`` (``(0, inf)`` when no match follows)."""
        x, p = 0.0, np.inf  # offset from post[j] at scan j
        for j in range(last, k, -1):
            if np.isfinite(self.match[j]):
                z = float(wrap_angle(self.match[j] - self.post[j]))
                gain = 1.0 if not np.isfinite(p) else p / (p + self.match_var[j])
                x, p = x + gain * (z - x), (self.match_var[j] if not np.isfinite(p) else p * (1.0 - gain))
            if np.isfinite(p):
                # from scan j back to j-1: post[j-1] + u = prior[j], so an offset from post[j]
                # becomes one from post[j-1] by the update the filter made at j
                x += float(wrap_angle(self.post[j] - self.prior[j]))
                p += max(self.prior_var[j] - self.post_var[j - 1], 0.0)
        return x, p

    def smoothed(self, k: int, last: int) -> float:
        """Scan ``k``'s heading (rad) from the forward filter and the matches up to scan ``last``."""
        x, p = self.backward(k, last)
        if not np.isfinite(p) or not np.isfinite(self.post_var[k]):
            return float(self.post[k])
        return float(self.post[k] + x * self.post_var[k] / (self.post_var[k] + p))
