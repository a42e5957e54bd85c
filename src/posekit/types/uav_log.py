"""The UAV log: what the mirrored laser, the IMU and the barometer recorded.

On disk (see :mod:`posekit.io.uavlog`) a log is a folder; in memory it is a :class:`UavLog`.
The barometer stream holds static pressure; :func:`altitude_from_pressure` and
:func:`pressure_from_altitude` convert with the ISA standard atmosphere (troposphere).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import DataError
from posekit.types.laser_geometry import LaserGeometry
from posekit.types.trajectory import Trajectory

__all__ = ["ISA_SEA_LEVEL_PRESSURE", "UavLog", "altitude_from_pressure", "pressure_from_altitude"]

#: Pa, ISA static pressure at sea level.
ISA_SEA_LEVEL_PRESSURE = 101325.0
_ISA_LAPSE = 2.25577e-5  # 1/m: temperature lapse rate over the sea-level temperature
_ISA_EXPONENT = 5.25588  # g M / (R L)


def pressure_from_altitude(z: ArrayLike) -> NDArray[np.float64]:
    """ISA standard atmosphere: static pressure at an altitude.

    Parameters
    ----------
    z
        Altitude(s) above sea level (m), in the troposphere.

    Returns
    -------
    NDArray[np.float64]
        Pressure (Pa), the shape of ``z``.
    """
    return ISA_SEA_LEVEL_PRESSURE * (1.0 - _ISA_LAPSE * np.asarray(z, dtype=np.float64)) ** _ISA_EXPONENT


def altitude_from_pressure(p: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`pressure_from_altitude`.

    Parameters
    ----------
    p
        Static pressure(s) (Pa).

    Returns
    -------
    NDArray[np.float64]
        Altitude above sea level (m), the shape of ``p``.
    """
    return (1.0 - (np.asarray(p, dtype=np.float64) / ISA_SEA_LEVEL_PRESSURE) ** (1.0 / _ISA_EXPONENT)) / _ISA_LAPSE


@dataclass(frozen=True, eq=False)
class UavLog:
    """Sensor streams of one flight.

    Attributes
    ----------
    laser
        Beam layout, mirrors and mounting.
    scan_times, ranges
        ``(K,)`` s and ``(K, n_beams)`` m; REP-117: NaN = no valid reading, +inf = no return.
    imu
        ``(N, 7)``: t (s), angular velocity (3, rad/s, body), specific force (3, m/s², body).
    baro
        ``(M, 2)``: t (s), static pressure (Pa).
    ground_truth
        ``T_world_body`` at the IMU times when the log is simulated, else ``None``.
    meta
        Free metadata (world, seed, faults of a simulated log...).
    """

    laser: LaserGeometry
    scan_times: NDArray[np.float64]
    ranges: NDArray[np.float64]
    imu: NDArray[np.float64]
    baro: NDArray[np.float64]
    ground_truth: Trajectory | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raise :class:`DataError` on missing streams, wrong shapes or out-of-order times."""
        if self.ranges.ndim != 2 or self.ranges.shape[0] != len(self.scan_times):
            raise DataError(f"ranges must be (K, n_beams) with K = {len(self.scan_times)} scan times, "
                            f"got {self.ranges.shape}")
        if self.ranges.shape[1] != self.laser.n_beams:
            raise DataError(f"scans have {self.ranges.shape[1]} beams but the laser configuration says "
                            f"{self.laser.n_beams}")
        for name, arr, cols in (("imu", self.imu, 7), ("baro", self.baro, 2)):
            if arr.ndim != 2 or arr.shape[1] != cols:
                raise DataError(f"{name} stream must have shape (N, {cols}), got {arr.shape}")
        for name, times in (("laser", self.scan_times), ("imu", self.imu[:, 0]), ("baro", self.baro[:, 0])):
            if len(times) == 0 and name != "baro":
                raise DataError(f"the {name} stream is missing (no samples)")
            bad = np.flatnonzero(np.diff(times) <= 0)
            if bad.size:
                i = int(bad[0]) + 1
                raise DataError(f"{name} timestamps out of order at sample {i}: {times[i]!r} after {times[i - 1]!r}")

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample of the laser and IMU streams."""
        return float(max(self.imu[-1, 0], self.scan_times[-1]) - min(self.imu[0, 0], self.scan_times[0]))
