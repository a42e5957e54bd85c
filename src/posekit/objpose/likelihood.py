"""The inlier-fraction measurement model of design 003 §5.2.

For a pose ``T_camera_model`` and foreground points ``Z`` (camera frame), a point is an inlier
when its distance to the model surface is at most the surface width ``eps`` **and** the model
face it lies on faces the camera (its outward normal points towards the sensor). The visibility
condition is our addition: without it a box placed in front of the measured face, with that face
as its hidden back face, scores as well as the true pose.

``r_eps = |inliers| / N`` and ``p(Z | x) ∝ exp(-(r_eps - mu)^2 / (2 sigma^2))``.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation, minimum_filter

from posekit.objpose.models import ObjectModel, PointModel

__all__ = ["inlier_fractions", "log_likelihood"]


def inlier_fractions(model: ObjectModel, points_camera: np.ndarray, R_camera_model: np.ndarray,
                     t_camera_model: np.ndarray, eps: float, *, visibility: bool = True,
                     grazing: float = 0.25) -> np.ndarray:
    """Fraction of points within ``eps`` (m) of a visible model face, per pose.

    Parameters
    ----------
    model
        The object model (model frame).
    points_camera
        ``(N, 3)`` foreground points in the camera frame (m); the camera is at the origin.
    R_camera_model, t_camera_model
        ``(P, 3, 3)`` rotations and ``(P, 3)`` translations of ``P`` pose hypotheses.
    eps
        Surface width (m).
    grazing
        A face counts as facing the camera while ``n · ray / |ray| < grazing``: a little past
        perpendicular, so that noisy points at a silhouette (grazing view of a cylinder wall)
        are not lost.

    Returns
    -------
    ``(P,)`` fractions in [0, 1].
    """
    z = np.asarray(points_camera, dtype=np.float64)
    R = np.asarray(R_camera_model, dtype=np.float64)
    t = np.asarray(t_camera_model, dtype=np.float64)
    if isinstance(model, PointModel) and model.use_distance_field:  # a mesh: the precomputed field, compiled
        two_sided = getattr(model, "two_sided", False)
        fast = model.distance_field(reach=eps).inlier_fractions(z, R, t, eps, grazing=grazing,
                                                                visibility=visibility and not two_sided)
        if fast is not None:
            return fast
    # model-frame points R^T (z - t), component-first (P, 3, N), by one batched product with
    # the homogeneous points: [R^T | -R^T t] @ [z; 1]
    Rt = np.swapaxes(R, 1, 2)
    M = np.concatenate([Rt, -(Rt @ t[:, :, None])], axis=2)                # (P, 3, 4)
    zh = np.vstack([z.T, np.ones(len(z))])                                 # (4, N)
    p = M @ zh
    x, y, w = p[:, 0], p[:, 1], p[:, 2]
    if not visibility or getattr(model, "two_sided", False):
        return (model.surface_distance_xyz(x, y, w) <= eps).mean(axis=1)
    dist, nx, ny, nz = model.distance_and_normal_xyz(x, y, w)
    # the view ray from the camera to each point, in the model frame: R^T z = p + R^T t, so
    # n . ray = n . p + n . (R^T t)
    c = -M[:, :, 3]                                                        # (P, 3) = R^T t
    dot = nx * (x + c[:, 0:1]) + ny * (y + c[:, 1:2]) + nz * (w + c[:, 2:3])
    facing = dot < grazing * np.linalg.norm(z, axis=1)[None, :]
    return ((dist <= eps) & facing).mean(axis=1)


def log_likelihood(fraction: np.ndarray, mu: float, sigma: float) -> np.ndarray:
    """``-(r - mu)^2 / (2 sigma^2)`` for inlier fractions ``r``."""
    return -((np.asarray(fraction) - mu) ** 2) / (2.0 * sigma * sigma)


class FreeSpace:
    """Negative information from a depth image: the model must not hide what the camera sees.

    A model surface sample that faces the camera and projects to a pixel whose measured depth is
    more than ``margin`` (m) *behind* it is a violation: the sensor saw through the hypothesised
    object. Occlusion (measured depth in front of the model) is no violation. The measured depth
    is the minimum over a ``window`` x ``window`` neighbourhood, so samples that project just
    across the silhouette (pixel quantisation, calibration error) are not counted.

    Parameters
    ----------
    depth
        ``(H, W)`` depth along the optical axis (m); 0 or non-finite = no return.
    fx, fy, cx, cy
        Pinhole intrinsics (px).
    """

    def __init__(self, depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, *,
                 margin: float = 0.01, window: int = 3, mask: np.ndarray | None = None) -> None:
        d = np.asarray(depth, dtype=np.float64)
        d = np.where(np.isfinite(d) & (d > 0), d, np.inf)
        if window > 1:
            d = minimum_filter(d, size=window, mode="nearest")
        self.depth = np.where(np.isfinite(d), d, np.nan)
        self.mask = None
        if mask is not None:
            m = np.asarray(mask, dtype=bool)
            self.mask = binary_dilation(m, np.ones((window, window), bool)) if window > 1 else m
        self.fx, self.fy, self.cx, self.cy, self.margin = fx, fy, cx, cy, margin

    def _project(self, samples: np.ndarray, normals: np.ndarray, R: np.ndarray, t: np.ndarray):
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        s = np.asarray(samples, dtype=np.float64)
        n = np.asarray(normals, dtype=np.float64)
        # pixel-homogeneous samples component-first (P, 3, K): K [R | t] @ [s; 1] = (u z, v z, z)
        Kmat = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
        q = (Kmat @ np.concatenate([R, t[:, :, None]], axis=2)) @ np.vstack([s.T, np.ones(len(s))])
        # facing: (R n) . (R s + t) = n . s + n . (R^T t)
        facing = ((n * s).sum(1)[None, :] + (t[:, None, :] @ R)[:, 0, :] @ n.T) < 0
        z = q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = 1.0 / z
            u = q[:, 0] * iz + 0.5                      # +0.5: floor rounds to the nearest pixel
            v = q[:, 1] * iz + 0.5
        H, W = self.depth.shape
        inside = facing & (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        flat = np.where(inside, np.floor(v) * W + np.floor(u), 0.0).astype(np.int64)
        return z, inside, flat

    def coverage(self, samples: np.ndarray, normals: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``(P,)`` fraction of the visible, unoccluded model samples that land on the foreground
        mask: low when the segment is only a small patch of what the model would show (a flat
        patch of ground fitted by a box face). NaN without a mask or with no visible sample."""
        if self.mask is None:
            return np.full(len(R), np.nan)
        z, inside, flat = self._project(samples, normals, R, t)
        meas = self.depth.ravel()[flat]
        seen = inside & ~(meas < z - self.margin)        # not hidden behind something nearer
        on = seen & self.mask.ravel()[flat]
        with np.errstate(invalid="ignore"):
            return on.sum(1) / np.where(seen.sum(1) > 0, seen.sum(1), np.nan)

    def violations(self, samples: np.ndarray, normals: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``(P,)`` fraction of the facing, in-image model samples that the depth contradicts.

        ``samples``/``normals``: ``(K, 3)`` model-frame surface points and outward normals;
        ``R``/``t``: ``(P, 3, 3)``/``(P, 3)`` poses ``T_camera_model``.
        """
        z, inside, flat = self._project(samples, normals, R, t)
        meas = self.depth.ravel()[flat]
        known = inside & np.isfinite(meas)
        bad = known & (meas > z + self.margin)
        return bad.sum(1) / np.maximum(known.sum(1), 1)
