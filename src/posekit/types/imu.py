"""IMU samples: angular velocity, linear acceleration and (optionally) orientation.

Units and frames follow ``sensor_msgs/Imu`` and REP-145: angular velocity in rad/s and linear
acceleration in m/s² in the IMU body frame (REP-103: x forward, y left, z up), the acceleration
being the specific force (it reads about ``+9.81`` on z for an IMU at rest with z up).  The
optional orientation is ``R_world_imu`` as a quaternion whose component order is in the name.

Covariances are ``3 x 3`` (row-major in ROS).  REP-145's conventions map as follows: a
covariance whose first element is ``-1`` means "this field is not provided" — the field becomes
NaN (and, for orientation, is absent when no sample has one); an all-zero covariance means
"covariance unknown" and becomes a NaN matrix, so that nothing mistakes it for certainty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import DataError
from posekit.geometry.quaternion import quaternion_wxyz_from_xyzw

__all__ = ["ImuSample", "ImuSeries", "covariance_from_rep145"]


def covariance_from_rep145(values: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """Interpret a 9-element ROS covariance: ``(cov (3, 3), provided)``.

    ``cov[0] == -1`` gives ``(NaN matrix, False)`` (field not provided); all zeros give
    ``(NaN matrix, True)`` (provided, covariance unknown); anything else the matrix itself.
    """
    c = np.asarray(values, dtype=np.float64).reshape(-1)
    if c.size != 9:
        raise DataError(f"a covariance must hold 9 values (3x3 row-major), got {c.size}")
    if c[0] == -1.0:
        return np.full((3, 3), np.nan), False
    if not np.any(c):
        return np.full((3, 3), np.nan), True
    return c.reshape(3, 3).copy(), True


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading (see the module docstring for units and conventions).

    Attributes
    ----------
    time
        Seconds.
    angular_velocity
        ``(3,)`` rad/s in the IMU frame.
    linear_acceleration
        ``(3,)`` m/s² (specific force) in the IMU frame.
    orientation_quat_xyzw
        ``(4,)`` ``[x, y, z, w]`` of ``R_world_imu``, or ``None``.
    angular_velocity_covariance, linear_acceleration_covariance, orientation_covariance
        ``(3, 3)`` or ``None``; NaN entries mean "unknown".
    """

    time: float
    angular_velocity: NDArray[np.float64]
    linear_acceleration: NDArray[np.float64]
    orientation_quat_xyzw: NDArray[np.float64] | None = None
    angular_velocity_covariance: NDArray[np.float64] | None = None
    linear_acceleration_covariance: NDArray[np.float64] | None = None
    orientation_covariance: NDArray[np.float64] | None = None


def _array(value: ArrayLike | None, shape: tuple[int, ...], name: str, n: int) -> NDArray[np.float64] | None:
    if value is None:
        return None
    a = np.array(value, dtype=np.float64, copy=True)
    if a.shape != (n,) + shape:
        raise DataError(f"{name} must have shape {(n,) + shape}, got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ImuSeries:
    """``N`` IMU samples in time order.

    Parameters
    ----------
    timestamps
        ``(N,)`` seconds, strictly increasing.
    angular_velocity
        ``(N, 3)`` rad/s; a row of NaN means "not provided" (REP-145 ``cov[0] = -1``).
    linear_acceleration
        ``(N, 3)`` m/s²; NaN rows as for ``angular_velocity``.
    orientation_quat_xyzw
        ``(N, 4)`` ``[x, y, z, w]`` or ``None``; rows of NaN where a sample has none.
    angular_velocity_covariance, linear_acceleration_covariance, orientation_covariance
        ``(N, 3, 3)`` or ``None``; NaN means unknown.
    """

    timestamps: NDArray[np.float64]
    angular_velocity: NDArray[np.float64]
    linear_acceleration: NDArray[np.float64]
    orientation_quat_xyzw: NDArray[np.float64] | None = None
    angular_velocity_covariance: NDArray[np.float64] | None = None
    linear_acceleration_covariance: NDArray[np.float64] | None = None
    orientation_covariance: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = np.array(self.timestamps, dtype=np.float64, copy=True)
        if t.ndim != 1:
            raise DataError(f"timestamps must have shape (N,), got {t.shape}")
        n = len(t)
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise DataError(f"IMU timestamp {bad[0]} is not finite")
        if n > 1 and np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise DataError(f"IMU timestamps must increase strictly: sample {i} ({t[i]!r}) "
                            f"follows {t[i - 1]!r}")
        t.setflags(write=False)
        object.__setattr__(self, "timestamps", t)
        for name, shape in (("angular_velocity", (3,)), ("linear_acceleration", (3,)),
                            ("orientation_quat_xyzw", (4,)), ("angular_velocity_covariance", (3, 3)),
                            ("linear_acceleration_covariance", (3, 3)), ("orientation_covariance", (3, 3))):
            object.__setattr__(self, name, _array(getattr(self, name), shape, name, n))
        for name in ("angular_velocity", "linear_acceleration"):
            values = getattr(self, name)
            finite = np.all(np.isfinite(values), axis=1)
            missing = np.all(np.isnan(values), axis=1)  # REP-145 "not provided"
            bad = np.flatnonzero(~(finite | missing))
            if bad.size:
                raise DataError(f"IMU sample {bad[0]} (t = {t[bad[0]]}) has a non-finite {name} "
                                f"{values[bad[0]].tolist()} (a row must be finite, or all NaN: not provided)")
        q = self.orientation_quat_xyzw
        if q is not None:
            present = np.all(np.isfinite(q), axis=1)
            norms = np.linalg.norm(q[present], axis=1)
            bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
            if bad.size:
                i = int(np.flatnonzero(present)[bad[0]])
                raise DataError(f"IMU sample {i} orientation is not a unit quaternion "
                                f"(norm {norms[bad[0]]:.6g})")

    @classmethod
    def from_samples(cls, samples: Sequence[ImuSample]) -> ImuSeries:
        """Stack samples (fields missing in some samples become NaN rows)."""
        if not samples:
            raise DataError("no IMU samples")

        def stack(name: str, shape: tuple[int, ...]) -> NDArray[np.float64] | None:
            values = [getattr(s, name) for s in samples]
            if all(v is None for v in values):
                return None
            return np.stack([np.full(shape, np.nan) if v is None else np.asarray(v, dtype=np.float64)
                             for v in values])

        return cls(
            timestamps=np.array([s.time for s in samples], dtype=np.float64),
            angular_velocity=np.stack([np.asarray(s.angular_velocity, dtype=np.float64) for s in samples]),
            linear_acceleration=np.stack([np.asarray(s.linear_acceleration, dtype=np.float64)
                                          for s in samples]),
            orientation_quat_xyzw=stack("orientation_quat_xyzw", (4,)),
            angular_velocity_covariance=stack("angular_velocity_covariance", (3, 3)),
            linear_acceleration_covariance=stack("linear_acceleration_covariance", (3, 3)),
            orientation_covariance=stack("orientation_covariance", (3, 3)),
        )

    def __repr__(self) -> str:  # one line, not the samples
        if len(self) == 0:
            return "ImuSeries(0 samples)"
        return f"ImuSeries({len(self)} samples, t=[{float(self.timestamps[0])!r}, {float(self.timestamps[-1])!r}] s)"

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, i: int) -> ImuSample:
        def pick(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            if a is None:
                return None
            v = a[i].copy()
            return None if np.all(np.isnan(v)) and a.ndim == 2 else v

        return ImuSample(time=float(self.timestamps[i]), angular_velocity=self.angular_velocity[i].copy(),
                         linear_acceleration=self.linear_acceleration[i].copy(),
                         orientation_quat_xyzw=pick(self.orientation_quat_xyzw),
                         angular_velocity_covariance=pick(self.angular_velocity_covariance),
                         linear_acceleration_covariance=pick(self.linear_acceleration_covariance),
                         orientation_covariance=pick(self.orientation_covariance))

    def orientation_quat_wxyz(self) -> NDArray[np.float64] | None:
        """``(N, 4)`` ``[w, x, y, z]`` orientations, or ``None``."""
        q = self.orientation_quat_xyzw
        return None if q is None else quaternion_wxyz_from_xyzw(q)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` in seconds."""
        return float(self.timestamps[-1] - self.timestamps[0]) if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """Mean sample rate (Hz); NaN for fewer than two samples."""
        return (len(self) - 1) / self.duration if len(self) > 1 else float("nan")
