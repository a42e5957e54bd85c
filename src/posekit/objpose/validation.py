"""Validation of a pose hypothesis by the fraction of foreground points on the model surface."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.objpose.likelihood import FreeSpace, inlier_fractions
from posekit.objpose.models import ObjectModel

__all__ = ["Validation", "ValidationConfig", "surface_fraction", "validate_pose"]


@dataclass(frozen=True)
class ValidationConfig:
    """Settings of the validation of an object pose against the depth data."""

    surface_width: float = 0.01        #: m; a point within this of a visible face is on the surface
    min_inlier_fraction: float = 0.85
    max_free_space_violation: float = 0.1   #: fraction of visible model surface the depth sees through
    min_mask_coverage: float = 0.6          #: fraction of visible, unoccluded model surface on the mask
    min_points: int = 30


@dataclass(frozen=True)
class Validation:
    valid: bool
    inlier_fraction: float
    reason: str

    def __bool__(self) -> bool:
        return self.valid


def surface_fraction(model: ObjectModel, points_camera: np.ndarray, T_camera_model: np.ndarray,
                     surface_width: float, *, visibility: bool = True) -> float:
    """Fraction of ``(N, 3)`` camera-frame points within ``surface_width`` (m) of the model."""
    return float(inlier_fractions(model, points_camera, T_camera_model[None, :3, :3],
                                  T_camera_model[None, :3, 3], surface_width, visibility=visibility)[0])


def validate_pose(model: ObjectModel, points_camera: np.ndarray, T_camera_model: np.ndarray,
                  config: ValidationConfig | None = None, *, free_space: FreeSpace | None = None,
                  rng: np.random.Generator | None = None) -> Validation:
    """Accept a pose when enough foreground points lie on visible model faces and, given a depth
    image, the camera does not see through the model (a wrong size or a wrong side)."""
    cfg = config or ValidationConfig()
    if len(points_camera) < cfg.min_points:
        return Validation(False, 0.0, f"only {len(points_camera)} foreground points (< {cfg.min_points})")
    r = surface_fraction(model, points_camera, T_camera_model, cfg.surface_width)
    if r < cfg.min_inlier_fraction:
        return Validation(False, r, f"only {100 * r:.0f}% of foreground points within "
                                    f"{100 * cfg.surface_width:.1f} cm of the model surface "
                                    f"(< {100 * cfg.min_inlier_fraction:.0f}%): wrong shape or pose")
    if free_space is not None:
        pts, nrm = model.sample_surface(500, np.random.default_rng(0) if rng is None else rng)
        f = float(free_space.violations(pts, nrm, T_camera_model[None, :3, :3], T_camera_model[None, :3, 3])[0])
        if f > cfg.max_free_space_violation:
            return Validation(False, r, f"the depth image sees through {100 * f:.0f}% of the visible model surface "
                                        f"(> {100 * cfg.max_free_space_violation:.0f}%): model too large or wrong pose")
        c = float(free_space.coverage(pts, nrm, T_camera_model[None, :3, :3], T_camera_model[None, :3, 3])[0])
        if np.isfinite(c) and c < cfg.min_mask_coverage:
            return Validation(False, r, f"only {100 * c:.0f}% of the visible model surface falls on the segment "
                                        f"(< {100 * cfg.min_mask_coverage:.0f}%): the segment is smaller than the object")
    return Validation(True, r, "")
