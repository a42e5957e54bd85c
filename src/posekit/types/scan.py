"""One 2D laser range scan, with the REP-117 meaning of special range values.

REP-117 (ROS "Informational distance measurements") gives three non-finite values a meaning,
and posekit uses exactly these inside :class:`LaserScan` ``ranges``:

=========  ==================================================================================
value      meaning
=========  ==================================================================================
finite     a measured distance in metres (still only *valid* inside ``[range_min, range_max]``)
``+inf``   no return: nothing was detected within range (the beam went beyond ``range_max``)
``-inf``   too close: an object was detected closer than the sensor can measure
``nan``    no valid measurement (an error code, a dazzled or otherwise failed reading)
=========  ==================================================================================

File formats encode these with their own sentinel values; readers translate at the boundary
with :func:`rep117_from_raw` and writers translate back, so algorithms only ever see REP-117:

- CARMEN ``FLASER`` (SICK LMS in cm mode): the logs write "no return" as a SICK status code above the
  80 m scale (81.83 m in the Intel log, 81.91 m in the MIT and Freiburg logs; fr079 declares
  ``PARAM robot_front_laser_max 80.99``).  Readings ``>= 81.0`` m (reader option) become ``+inf``
  and ``range_max`` is set to that threshold.  ``ROBOTLASER1`` carries its own ``max_range``:
  readings ``>= max_range`` become ``+inf``.  Readings ``<= 0`` become ``nan``.  The CARMEN
  writer puts 81.91 m (the SICK "no return" code) for ``+inf`` and 0 for ``nan``/``-inf``,
  so ``-inf`` reads back as ``nan`` (CARMEN has no "too close" code).
- Mines Hokuyo URG-04LX ``.dat`` (millimetres): ``0`` means no return (``+inf``); the other
  values below the 20 mm minimum are Hokuyo error codes (``nan``).  ``range_min`` 0.02 m,
  ``range_max`` 5.6 m (the URG-04LX's largest reading; 4 m is its specified range and the
  logs hold readings up to 5.58 m).
- DP-SLAM ``loop5.log`` (SICK in mm mode): readings ``>= 8.18`` m (the status codes 8.183,
  8.187 and 8.191 m; real readings in the log reach 8.178 m) become ``+inf``; ``range_max`` 8.18 m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeGuard

import numpy as np
import numpy.typing as npt

from posekit.errors import DataError

__all__ = ["LaserScan", "raw_from_rep117", "rep117_from_raw"]


def _is_frozen(values: object) -> TypeGuard[npt.NDArray[np.float64]]:
    """A read-only float64 array whose memory owner is read-only too (safe to share)."""
    if not isinstance(values, np.ndarray) or values.dtype != np.float64 or values.flags.writeable:
        return False
    base = values.base
    return base is None or (isinstance(base, np.ndarray) and not base.flags.writeable)


def _frozen_array(values: object, name: str, ndim: int = 1) -> np.ndarray:
    if _is_frozen(values) and values.ndim == ndim:
        return values
    array = np.array(values, dtype=np.float64, copy=True)
    if array.ndim != ndim:
        raise DataError(f"{name} must have {ndim} dimension(s), got shape {array.shape}")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class LaserScan:
    """A planar range scan in the sensor frame (REP-103: x forward, y left, angles CCW).

    Parameters
    ----------
    ranges
        ``(N,)`` float64 distances in metres along beam ``i`` at angle
        ``angle_min + i * angle_increment``; NaN / +Inf / -Inf as in the module docstring.
    angle_min
        Angle of the first beam (rad).
    angle_increment
        Angle between consecutive beams (rad, may be negative for clockwise scanners).
    time
        Acquisition time (s); NaN when the format has no timestamps.
    range_min, range_max
        Limits of valid readings (m); finite readings outside are not valid.
    intensities
        Optional ``(N,)`` float64 remission / intensity values (sensor units).

    The arrays are copied and made read-only: a scan never changes after it is built (an
    array that is already read-only, together with the array owning its memory, is shared).
    """

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    time: float = float("nan")
    range_min: float = 0.0
    range_max: float = float("inf")
    intensities: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        ranges = _frozen_array(self.ranges, "ranges")
        object.__setattr__(self, "ranges", ranges)
        for name in ("angle_min", "angle_increment", "time", "range_min", "range_max"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (np.isfinite(self.angle_min) and np.isfinite(self.angle_increment)):
            raise DataError(f"scan angles must be finite, got angle_min={self.angle_min}, "
                            f"angle_increment={self.angle_increment}")
        if not (self.range_min <= self.range_max) or np.isnan(self.range_min):
            raise DataError(f"need range_min <= range_max, got {self.range_min} and {self.range_max}")
        if self.intensities is not None:
            intensities = _frozen_array(self.intensities, "intensities")
            if intensities.shape != ranges.shape:
                raise DataError(f"intensities have shape {intensities.shape}, ranges {ranges.shape}")
            object.__setattr__(self, "intensities", intensities)

    def __repr__(self) -> str:  # one line, not the ranges
        fov = np.degrees(self.angle_increment * max(self.beam_count - 1, 0))
        return (f"LaserScan(t={float(self.time)!r}, {self.beam_count} beams over {fov:.1f} deg from "
                f"{np.degrees(self.angle_min):.1f} deg, {int(self.valid_mask().sum())} valid, "
                f"range [{self.range_min:g}, {self.range_max:g}] m)")

    @property
    def beam_count(self) -> int:
        """Number of beams ``N``."""
        return int(self.ranges.shape[0])

    @property
    def angles(self) -> np.ndarray:
        """``(N,)`` beam angles in radians (sensor frame)."""
        return self.angle_min + self.angle_increment * np.arange(self.beam_count, dtype=np.float64)

    @property
    def angle_max(self) -> float:
        """Angle of the last beam (rad)."""
        return self.angle_min + self.angle_increment * max(self.beam_count - 1, 0)

    def valid_mask(self) -> np.ndarray:
        """``(N,)`` bool: finite readings within ``[range_min, range_max]``."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)

    def no_return_mask(self) -> np.ndarray:
        """``(N,)`` bool: beams that saw nothing within range (``+inf``)."""
        return np.isposinf(self.ranges)

    def points(self) -> np.ndarray:
        """``(M, 2)`` float64 end points of the valid beams in the sensor frame (m)."""
        mask = self.valid_mask()
        r = self.ranges[mask]
        a = self.angles[mask]
        return np.column_stack((r * np.cos(a), r * np.sin(a)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LaserScan):
            return NotImplemented
        same_intensities = (self.intensities is None and other.intensities is None) or (
            self.intensities is not None and other.intensities is not None
            and np.array_equal(self.intensities, other.intensities, equal_nan=True))
        return (np.array_equal(self.ranges, other.ranges, equal_nan=True) and same_intensities
                and self.angle_min == other.angle_min and self.angle_increment == other.angle_increment
                and (self.time == other.time or (np.isnan(self.time) and np.isnan(other.time)))
                and self.range_min == other.range_min and self.range_max == other.range_max)

    __hash__ = None  # type: ignore[assignment]


def rep117_from_raw(raw: np.ndarray, *, no_return_at_or_above: float | None = None,
                    no_return_values: tuple[float, ...] = (), invalid_below: float | None = None,
                    invalid_values: tuple[float, ...] = (),
                    too_close_below: float | None = None) -> np.ndarray:
    """Translate a format's raw ranges into REP-117 values (a new float64 array).

    Parameters
    ----------
    raw
        ``(..., N)`` raw readings already in metres.
    no_return_at_or_above
        Readings ``>=`` this become ``+inf`` (CARMEN/SICK max-range codes).
    no_return_values
        Exact readings that mean "no return" (``+inf``), e.g. ``(0.0,)`` for Hokuyo logs.
    invalid_below
        Readings ``<`` this (after the two rules above) become ``nan`` (error codes).
    invalid_values
        Exact readings that mean "no valid measurement" (``nan``), e.g. ``(0.0,)`` for CARMEN.
    too_close_below
        Readings ``<`` this become ``-inf``; applied before ``invalid_below``.

    Existing NaN/Inf values pass through unchanged.
    """
    out = np.array(raw, dtype=np.float64, copy=True)
    finite = np.isfinite(out)
    special = np.zeros(out.shape, dtype=bool)
    for value in no_return_values:
        special |= finite & (out == value)
    if no_return_at_or_above is not None:
        special |= finite & (out >= no_return_at_or_above)
    out[special] = np.inf
    rest = finite & ~special
    if too_close_below is not None:
        close = rest & (out < too_close_below)
        out[close] = -np.inf
        rest &= ~close
    invalid = np.zeros(out.shape, dtype=bool)
    for value in invalid_values:
        invalid |= rest & (out == value)
    if invalid_below is not None:
        invalid |= rest & (out < invalid_below)
    out[invalid] = np.nan
    return out


def raw_from_rep117(ranges: np.ndarray, *, no_return_value: float, invalid_value: float,
                    too_close_value: float | None = None) -> np.ndarray:
    """Inverse of :func:`rep117_from_raw` for writers: replace NaN / +Inf / -Inf by sentinels.

    Parameters
    ----------
    ranges
        ``(..., N)`` REP-117 ranges (m).
    no_return_value
        Written for ``+inf``.
    invalid_value
        Written for ``nan``.
    too_close_value
        Written for ``-inf``; ``None`` writes ``invalid_value`` (formats without a
        "too close" code lose that distinction).
    """
    out = np.array(ranges, dtype=np.float64, copy=True)
    out[np.isposinf(out)] = no_return_value
    out[np.isneginf(out)] = invalid_value if too_close_value is None else too_close_value
    out[np.isnan(out)] = invalid_value
    return out
