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

__all__ = ["ProjectionConfig", "project_25d", "tilt_matrix", "veiling_mask"]


@dataclass(frozen=True)
class ProjectionConfig:
    """Settings of the 2.5D projection of the deflected laser beams."""

    margin: float = 0.15  # m above the floor / below the ceiling that counts as "hit it"
    min_range: float = 0.1
    beam_step: int = 2  # use every k-th beam (angular downsampling, ICP step 1)
    # veiling points (issue 24): two neighbouring returns whose connecting line is within this angle
    # of the beam (mixed pixels between a depth edge's surfaces, returns at grazing incidence) are
    # both left out, as ROS laser_filters' shadow filter does.  Off by default: 10° (ROS's default)
    # cleaned the maps (ghosts 0.6-1.7 % -> 0.1-0.8 %) but met every goal on 10 of 30 real-plan
    # flights against 15 of 30 without it (docs/uav_worlds.md)
    shadow_angle: float = 0.0  # rad; 0 keeps every return (veiling_mask)


def tilt_matrix(R_world_body: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Ry(pitch) · Rx(roll)`` of an attitude (the ``zyx`` convention without its yaw)."""
    roll, pitch, _ = euler_zyx_from_matrix(R_world_body)
    return matrix_from_euler_zyx(roll, pitch, 0.0)


def veiling_mask(ranges: NDArray[np.float64], angles: NDArray[np.float64], min_angle: float) -> NDArray[np.bool_]:
    """``(B,)`` which returns of a scan (``ranges``, ``angles`` ``(B,)``, in beam order) are veiling points.

    For neighbouring beams ``i, i+1`` the angle at return ``i`` between the ray back to the sensor
    and the line to return ``i+1`` is ``atan2(r₂ sin Δ, r₁ - r₂ cos Δ)``; a pair whose angle is
    below ``min_angle`` (rad) or above ``π - min_angle`` lies nearly along the beam -- a mixed pixel
    between two surfaces, or a surface seen at grazing incidence -- and both of its returns are
    marked.  Non-finite ranges never mark a neighbour.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    out = np.zeros(len(r), dtype=bool)
    if len(r) < 2:
        return out
    r1, r2 = r[:-1], r[1:]
    d = np.abs(np.diff(a))
    both = np.isfinite(r1) & np.isfinite(r2)
    with np.errstate(invalid="ignore"):
        theta = np.arctan2(r2 * np.sin(d), r1 - r2 * np.cos(d))
    veil = both & ((theta < min_angle) | (theta > np.pi - min_angle))
    out[:-1] |= veil
    out[1:] |= veil
    return out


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
    horizontal = geometry.horizontal_indices()
    ok_all = np.isfinite(ranges[horizontal]) & (ranges[horizontal] > cfg.min_range)
    if cfg.shadow_angle > 0:
        ok_all &= ~veiling_mask(ranges[horizontal], geometry.angles[horizontal], cfg.shadow_angle)
    step = max(cfg.beam_step, 1)
    idx = horizontal[::step]
    r = ranges[idx]
    ok = ok_all[::step]
    a = geometry.angles[idx[ok]]
    r = r[ok]
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)]) + np.asarray(geometry.t_body_laser)
    level = pts @ np.asarray(R_tilt).T
    z = z_body + level[:, 2]
    keep = z > floor_level + cfg.margin
    if np.isfinite(ceiling_level):
        keep &= z < ceiling_level - cfg.margin
    return level[keep, :2]
