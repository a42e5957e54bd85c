"""The 2.5D projection of a scan (``designs/000`` §2.5D projection).

The world is taken to be vertical walls and piecewise-constant horizontal floors and ceilings.
Endpoints of the undeflected beams are levelled with the IMU's roll and pitch; beams whose
endpoint lies at the floor or the ceiling (within ``margin``) hit a horizontal surface and are
eliminated, as are the mirror beams; the rest are projected onto the horizontal plane.  The
result is a 2D scan in the *level frame* — the body frame rotated by roll and pitch to
horizontal, yaw left in — which scan matching aligns in (x, y, ψ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.geometry.euler import euler_zyx_from_matrix, matrix_from_euler_zyx
from posekit.types.laser_geometry import LaserGeometry

__all__ = ["ProjectionConfig", "project_25d", "tilt_matrix"]


@dataclass(frozen=True)
class ProjectionConfig:
    """Settings of the 2.5D projection of the deflected laser beams."""

    margin: float = 0.15  # m above the floor / below the ceiling that counts as "hit it"
    min_range: float = 0.1
    beam_step: int = 2  # use every k-th beam (angular downsampling, ICP step 1)


def tilt_matrix(R_world_body: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Ry(pitch) · Rx(roll)`` of an attitude (the ``zyx`` convention without its yaw)."""
    roll, pitch, _ = euler_zyx_from_matrix(R_world_body)
    return matrix_from_euler_zyx(roll, pitch, 0.0)


def project_25d(ranges: NDArray[np.float64], geometry: LaserGeometry, R_tilt: NDArray[np.float64],
                z_body: float, floor_level: float, ceiling_level: float,
                config: ProjectionConfig | None = None) -> NDArray[np.float64]:
    """Levelled wall points ``(M, 2)`` of one scan (level frame, m).

    Parameters
    ----------
    ranges
        ``(n_beams,)`` ranges; NaN/±inf are skipped (REP-117).
    R_tilt
        ``(3, 3)`` roll/pitch rotation of the body (see :func:`tilt_matrix`).
    z_body, floor_level, ceiling_level
        Altitude of the body origin and the current floor and ceiling heights (world z, m);
        a NaN ceiling means unknown (no ceiling test).
    """
    cfg = config or ProjectionConfig()
    idx = geometry.horizontal_indices()[:: max(cfg.beam_step, 1)]
    r = ranges[idx]
    ok = np.isfinite(r) & (r > cfg.min_range)
    a = geometry.angles[idx[ok]]
    r = r[ok]
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)]) + np.asarray(geometry.t_body_laser)
    level = pts @ np.asarray(R_tilt).T
    z = z_body + level[:, 2]
    keep = z > floor_level + cfg.margin
    if np.isfinite(ceiling_level):
        keep &= z < ceiling_level - cfg.margin
    return level[keep, :2]
