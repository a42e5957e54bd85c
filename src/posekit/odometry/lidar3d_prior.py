"""The odometry prior of the 3D LiDAR odometry: per scan, an increment and a twist from wheel/gyro odometry.

The rover design (``designs/003`` §3.1–3.2) registers each scan from the gyro-corrected wheel
odometry.  Given that odometry as a trajectory of sensor poses (any fixed frame, any rate: only
its increments are used), :func:`odometry_prior` gives, per scan stamp,

- the **increment** ``T(t_{k-1})⁻¹ T(t_k)`` since the previous scan (the registration's initial
  guess, :meth:`~posekit.odometry.lidar3d_local_map.Lidar3dOdometry.step`'s ``increment``), and
- the **twist** over the scan's sweep, ``log(T(t_k − h)⁻¹ T(t_k + h)) / 2h`` with ``h`` half the
  sweep period (clipped to the odometry's span), for deskewing (``twist``).

A scan outside the odometry's span has no prior (``None``): the odometry falls back to its motion
model for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse, se3_log
from posekit.types.trajectory import Trajectory

__all__ = ["OdometryPrior", "check_odometry", "odometry_prior", "prior_step"]


@dataclass(frozen=True, kw_only=True)
class OdometryPrior:
    """Per scan: ``increments[k]`` (``(4, 4)`` motion since scan ``k − 1`` in its sensor frame, or
    ``None``) and ``twists[k]`` (``(6,)`` body velocity ``[v, ω]`` in m/s and rad/s, or ``None``)."""

    increments: list[np.ndarray | None]
    twists: list[np.ndarray | None]

    @property
    def covered(self) -> int:
        """Scans with an increment."""
        return sum(inc is not None for inc in self.increments)


def check_odometry(odometry: Trajectory) -> None:
    """Raise :class:`~posekit.errors.DataError` unless ``odometry`` holds at least two SE(3) poses."""
    if odometry.poses.ndim != 3 or odometry.poses.shape[1:] != (4, 4) or len(odometry) < 2:
        raise DataError(f"the odometry prior needs an SE(3) trajectory of at least 2 poses, got "
                        f"{len(odometry)} poses of shape {odometry.poses.shape[1:]}")


def prior_step(odometry: Trajectory, previous_time: float | None, time_s: float,
               sweep: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The increment since ``previous_time`` and the sweep twist at ``time_s`` (module notes).

    Parameters
    ----------
    odometry
        SE(3) trajectory of the sensor by wheel odometry / gyro (timestamps in s, increasing).
    previous_time, time_s
        The previous processed scan's stamp (``None``: none) and this scan's stamp (s).
    sweep
        Time of one sweep (s); the twist is the mean motion over ``[t − sweep/2, t + sweep/2]``
        (clipped to the odometry's span).

    Returns
    -------
    tuple
        ``(4, 4)`` increment ``T(t_prev)⁻¹ T(t)`` (``None`` when either time is outside the
        odometry's span) and ``(6,)`` twist ``[v, ω]`` (m/s, rad/s; ``None`` outside the span).
    """
    t0, t1 = float(odometry.timestamps[0]), float(odometry.timestamps[-1])
    if not t0 <= time_s <= t1:
        return None, None
    h = max(sweep / 2.0, 1e-3)
    lo, hi = max(time_s - h, t0), min(time_s + h, t1)
    twist = None
    if hi - lo > 1e-6:
        A, B = odometry.interpolate([lo, hi]).poses
        twist = se3_log(se3_inverse(A) @ B) / (hi - lo)
    increment = None
    if previous_time is not None and t0 <= previous_time < time_s:
        A, B = odometry.interpolate([previous_time, time_s]).poses
        increment = se3_inverse(A) @ B
    return increment, twist


def odometry_prior(odometry: Trajectory, scan_times: np.ndarray, sweep: float) -> OdometryPrior:
    """Increments and sweep twists of the scans at ``scan_times`` (s) from ``odometry``.

    Parameters
    ----------
    odometry
        SE(3) trajectory of the sensor by wheel odometry / gyro (timestamps in s, increasing).
    scan_times
        ``(S,)`` scan stamps (s), increasing: the instants the estimated poses refer to.
    sweep
        Time of one sweep (s).

    Raises
    ------
    DataError
        ``odometry`` is not an SE(3) trajectory with at least two poses.
    """
    check_odometry(odometry)
    increments: list[np.ndarray | None] = []
    twists: list[np.ndarray | None] = []
    previous = None
    for t in np.asarray(scan_times, dtype=np.float64).reshape(-1):
        inc, tw = prior_step(odometry, previous, float(t), sweep)
        increments.append(inc)
        twists.append(tw)
        previous = float(t)
    return OdometryPrior(increments=increments, twists=twists)
