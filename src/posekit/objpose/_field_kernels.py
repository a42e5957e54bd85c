"""Numba kernel of the likelihood on a :class:`~posekit.objpose.distance_field.DistanceField`.

One pass per pose and point: the point into the model frame, its voxel's sample, the distance
to that sample's disc and the facing test, with no temporary arrays. It repeats the numpy
:meth:`~posekit.objpose.distance_field.DistanceField.query_xyz` and the visibility test of
:func:`~posekit.objpose.likelihood.inlier_fractions` operation for operation
(``tests/unit/test_objpose_distance_field.py`` checks both). Compiled on first use, cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["field_inlier_fractions"]


@njit(cache=True, nogil=True)
def field_inlier_fractions(origin: np.ndarray, cell: float, nx: int, ny: int, nz: int, nearest: np.ndarray,
                           samples: np.ndarray, normals: np.ndarray, points: np.ndarray, R: np.ndarray,
                           t: np.ndarray, eps: float, grazing: float,
                           visibility: bool) -> np.ndarray:  # pragma: no cover - compiled
    """``(P,)`` fraction of the ``(N, 3)`` camera-frame points within ``eps`` of the field's
    surface (and, with ``visibility``, on a face turned to the camera) for ``(P, 3, 3)``
    rotations and ``(P, 3)`` translations ``T_camera_model``."""
    n_pose, n_pts = R.shape[0], points.shape[0]
    out = np.zeros(n_pose)
    eps2 = eps * eps
    for k in range(n_pose):
        hits = 0
        for i in range(n_pts):
            zx, zy, zz = points[i, 0], points[i, 1], points[i, 2]
            ax, ay, az = zx - t[k, 0], zy - t[k, 1], zz - t[k, 2]
            x = R[k, 0, 0] * ax + R[k, 1, 0] * ay + R[k, 2, 0] * az
            y = R[k, 0, 1] * ax + R[k, 1, 1] * ay + R[k, 2, 1] * az
            z = R[k, 0, 2] * ax + R[k, 1, 2] * ay + R[k, 2, 2] * az
            fx, fy, fz = (x - origin[0]) / cell, (y - origin[1]) / cell, (z - origin[2]) / cell
            if fx < 0 or fy < 0 or fz < 0 or fx >= nx or fy >= ny or fz >= nz:
                continue
            s = nearest[(int(fx) * ny + int(fy)) * nz + int(fz)]
            ux, uy, uz = normals[s, 0], normals[s, 1], normals[s, 2]
            dx, dy, dz = x - samples[s, 0], y - samples[s, 1], z - samples[s, 2]
            nrm = dx * ux + dy * uy + dz * uz
            tan2 = dx * dx + dy * dy + dz * dz - nrm * nrm
            slack = np.sqrt(tan2) - cell if tan2 > 0 else -cell
            d2 = nrm * nrm + (slack * slack if slack > 0 else 0.0)
            if d2 > eps2:
                continue
            if visibility:
                # the view ray R^T z in the model frame against the sample's normal
                rx = R[k, 0, 0] * zx + R[k, 1, 0] * zy + R[k, 2, 0] * zz
                ry = R[k, 0, 1] * zx + R[k, 1, 1] * zy + R[k, 2, 1] * zz
                rz = R[k, 0, 2] * zx + R[k, 1, 2] * zy + R[k, 2, 2] * zz
                if ux * rx + uy * ry + uz * rz >= grazing * np.sqrt(zx * zx + zy * zy + zz * zz):
                    continue
            hits += 1
        out[k] = hits / n_pts
    return out
