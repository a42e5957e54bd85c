"""Physical constants shared by the simulators and the estimators."""

from __future__ import annotations

__all__ = ["GRAVITY"]

#: Standard gravity (m/s²), the magnitude of the specific force an IMU at rest measures.
GRAVITY = 9.80665
