"""Sizes of box and cylinder models from an object's points resting on a plane (a table).

For real scenes with labelled objects but no model dimensions (the mOSD scenes): fit the
supporting plane, then size a box (minimum-area footprint, height above the plane) and a
cylinder / open cup (circle fit to the wall) to the object's points, so that the Scaling Series
can fit each and validation can pick the shape.
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError
from posekit.objpose.models import BoxModel, CylinderModel

__all__ = ["plane_frame", "size_models_on_plane"]


def plane_frame(table_pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane of ``(N, 3)`` camera-frame points (m): the unit normal pointing
    towards the camera (the origin) and the centroid, ``(3,)`` each."""
    table_pts = np.asarray(table_pts, dtype=np.float64)
    if table_pts.ndim != 2 or table_pts.shape[1] != 3 or len(table_pts) < 3:
        raise DataError(f"a plane needs (N >= 3, 3) points, got shape {table_pts.shape}")
    c = table_pts.mean(0)
    _, _, vt = np.linalg.svd(table_pts - c, full_matrices=False)
    n = vt[2] * (-1 if vt[2] @ c > 0 else 1)          # normal towards the camera
    return n, c


def size_models_on_plane(pts: np.ndarray, up: np.ndarray, c0: np.ndarray,
                         max_radius: float = 0.2) -> tuple[BoxModel, CylinderModel, CylinderModel]:
    """A box, a closed cylinder and an open cup sized to an object's points resting on a plane.

    Parameters
    ----------
    pts
        ``(N, 3)`` the object's points (camera frame, m).
    up, c0
        The plane's unit normal (towards the camera: "up") and a point on it (:func:`plane_frame`).
    max_radius
        Cap of the cylinder radius (m); a circle fit that runs to it is a flat face, not a wall.

    Returns
    -------
    The box (minimum-area footprint rectangle over 2° steps, 0.5/99.5 percentiles, height = 99th
    percentile above the plane), the cylinder and the cup (radius: algebraic circle fit to the
    wall below 80 % of the height, refined by Gauss-Newton on the geometric distance).
    """
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 10:
        raise DataError(f"sizing needs (N >= 10, 3) object points, got shape {pts.shape}")
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    h = (pts - c0) @ up
    height = float(np.percentile(h, 99))
    e1 = np.cross(up, [1.0, 0, 0] if abs(up[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    xy = np.stack([pts @ e1, pts @ e2], axis=1)
    best = None
    for a in np.radians(np.arange(0, 90, 2)):
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        q = xy @ R
        ext = np.percentile(q, 99.5, axis=0) - np.percentile(q, 0.5, axis=0)
        if best is None or ext.prod() < best[0]:
            best = (ext.prod(), ext)
    assert best is not None  # 45 footprint angles
    ext = best[1]
    # cylinder: algebraic circle fit to the side wall (points below the top cap), then a few
    # Gauss-Newton steps on the geometric distance | |p - c| - r | (the algebraic fit is biased
    # towards a small radius when only the camera-facing half of the wall is seen)
    wall = xy[h < 0.8 * height] if np.sum(h < 0.8 * height) > 20 else xy
    A = np.c_[2 * wall, np.ones(len(wall))]
    sol, *_ = np.linalg.lstsq(A, (wall ** 2).sum(1), rcond=None)
    centre = sol[:2].copy()
    r = float(np.sqrt(max(1e-6, sol[2] + sol[0] ** 2 + sol[1] ** 2)))
    for _ in range(10):
        if r >= max_radius:
            break
        d = wall - centre
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        J = np.c_[-d / rho[:, None], -np.ones(len(d))]           # d(rho - r)/d(cx, cy, r)
        step, *_ = np.linalg.lstsq(J, -(rho - r), rcond=None)
        centre += step[:2]
        r += float(step[2])
        if np.abs(step).max() < 1e-7:
            break
    r = float(min(max(r, 1e-3), max_radius))
    return (BoxModel((float(ext[0]), float(ext[1]), height)), CylinderModel(r, height),
            CylinderModel(r, height, closed_top=False))
