"""Pinhole camera intrinsics with OpenCV's radial-tangential distortion, and stereo pairs.

The camera frame is OpenCV's optical frame: x right, y down, z forward (REP-103's
``*_optical`` frame).  Pixel ``(u, v)`` has its origin at the centre of the top-left pixel.
Distortion follows OpenCV's 5-parameter Brown-Conrady model ``(k1, k2, p1, p2, k3)``::

    r2 = x^2 + y^2
    x' = x (1 + k1 r2 + k2 r2^2 + k3 r2^3) + 2 p1 x y + p2 (r2 + 2 x^2)
    y' = y (1 + k1 r2 + k2 r2^2 + k3 r2^3) + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x' + cx,  v = fy y' + cy

Projection with distortion goes through ``cv2.projectPoints``, and unprojection through
``cv2.undistortPoints`` with a convergence criterion (iterative inversion, tight
tolerance; OpenCV's default runs a fixed 5 iterations).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import DataError

__all__ = ["CameraIntrinsics", "StereoCalibration"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsic calibration of a pinhole camera.

    Attributes
    ----------
    fx, fy
        Focal lengths in pixels.
    cx, cy
        Principal point in pixels.
    width, height
        Image size in pixels; ``None`` when the calibration file does not say.
    k1, k2, p1, p2, k3
        OpenCV distortion coefficients (radial k, tangential p), zero for an ideal pinhole.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3)
        if not all(np.isfinite(v) for v in values):
            raise DataError(f"camera intrinsics must be finite, got {values}")
        if self.fx <= 0 or self.fy <= 0:
            raise DataError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value <= 0):
                raise DataError(f"image {name} must be a positive integer, got {value}")
        for name in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("width", "height"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, int(getattr(self, name)))

    @classmethod
    def from_matrix(cls, K: ArrayLike, *, distortion: ArrayLike | None = None,
                    width: int | None = None, height: int | None = None) -> CameraIntrinsics:
        """Build from a 3x3 camera matrix and an OpenCV distortion vector.

        Parameters
        ----------
        K
            ``(3, 3)`` camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; skew must be 0.
        distortion
            4 or 5 coefficients ``(k1, k2, p1, p2[, k3])``; longer vectors (rational / thin
            prism models) are accepted only when the extra terms are all zero.
        """
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise DataError(f"camera matrix must be 3x3, got shape {K.shape}")
        if abs(K[0, 1]) > 1e-12 or np.any(np.abs(K[2] - [0, 0, 1]) > 1e-12) or abs(K[1, 0]) > 1e-12:
            raise DataError(f"camera matrix must be [[fx,0,cx],[0,fy,cy],[0,0,1]], got {K.tolist()}")
        coeffs = np.zeros(5)
        if distortion is not None:
            d = np.asarray(distortion, dtype=np.float64).ravel()
            if d.size not in (0, 4, 5) and not (d.size in (8, 12, 14) and np.all(d[5:] == 0)):
                raise DataError(f"distortion must hold 4 or 5 coefficients (k1 k2 p1 p2 k3); got {d.size} "
                                "with non-zero higher-order terms, which this model does not support")
            coeffs[: min(5, d.size)] = d[:5]
        return cls(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], width=width, height=height,
                   k1=coeffs[0], k2=coeffs[1], p1=coeffs[2], p2=coeffs[3], k3=coeffs[4])

    @property
    def K(self) -> NDArray[np.float64]:
        """``(3, 3)`` camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion_coeffs(self) -> NDArray[np.float64]:
        """``(5,)`` OpenCV distortion vector ``(k1, k2, p1, p2, k3)``."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.distortion_coeffs != 0.0))

    def project(self, points_camera: ArrayLike, *, distort: bool = True) -> NDArray[np.float64]:
        """Project 3-D points in the camera frame to pixels.

        Parameters
        ----------
        points_camera
            ``(N, 3)`` or ``(3,)`` points in the optical camera frame, metres.
        distort
            Apply the lens distortion (via ``cv2.projectPoints``); ``False`` gives the ideal
            pinhole projection.

        Returns
        -------
        ndarray
            ``(N, 2)`` (or ``(2,)``) pixel coordinates; NaN for points with ``z <= 0``.
        """
        pts = np.asarray(points_camera, dtype=np.float64)
        single = pts.ndim == 1
        pts = np.atleast_2d(pts)
        if pts.shape[-1] != 3 or pts.ndim != 2:
            raise DataError(f"points_camera must have shape (N, 3), got {np.shape(points_camera)}")
        out = np.full((len(pts), 2), np.nan)
        front = pts[:, 2] > 0
        if np.any(front):
            if distort and self.has_distortion:
                import cv2

                uv, _ = cv2.projectPoints(pts[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                          self.K, self.distortion_coeffs)
                out[front] = uv.reshape(-1, 2)
            else:
                xy = pts[front, :2] / pts[front, 2:3]
                out[front, 0] = self.fx * xy[:, 0] + self.cx
                out[front, 1] = self.fy * xy[:, 1] + self.cy
        return out[0] if single else out

    def unproject(self, pixels: ArrayLike, depth: ArrayLike | None = None, *,
                  undistort: bool = True) -> NDArray[np.float64]:
        """Back-project pixels to rays (``z = 1``) or, with ``depth``, to 3-D points.

        Parameters
        ----------
        pixels
            ``(N, 2)`` or ``(2,)`` pixel coordinates.
        depth
            ``(N,)`` depth along the optical axis (z, metres), or ``None`` for unit-z rays.
        undistort
            Remove the lens distortion first (``cv2.undistortPoints``, iterated to convergence).

        Returns
        -------
        ndarray
            ``(N, 3)`` (or ``(3,)``) points in the camera frame.
        """
        uv = np.asarray(pixels, dtype=np.float64)
        single = uv.ndim == 1
        uv = np.atleast_2d(uv)
        if uv.shape[-1] != 2 or uv.ndim != 2:
            raise DataError(f"pixels must have shape (N, 2), got {np.shape(pixels)}")
        if undistort and self.has_distortion and len(uv):
            import cv2

            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.distortion_coeffs,
                                     R=None, P=None, criteria=criteria).reshape(-1, 2)
        else:
            xy = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        rays = cast(NDArray[np.float64], np.column_stack([xy, np.ones(len(xy))]))
        if depth is not None:
            d = np.asarray(depth, dtype=np.float64).reshape(-1)
            if d.size != len(rays):
                raise DataError(f"depth must hold one value per pixel ({len(rays)}), got {d.size}")
            rays = rays * d[:, None]
        return rays[0] if single else rays

    def scaled(self, factor: float) -> CameraIntrinsics:
        """Intrinsics of the image resized by ``factor`` (pixel-centre convention)."""
        if factor <= 0:
            raise DataError(f"scale factor must be positive, got {factor}")
        size = {}
        if self.width is not None and self.height is not None:
            size = {"width": round(self.width * factor), "height": round(self.height * factor)}
        return CameraIntrinsics(fx=self.fx * factor, fy=self.fy * factor,
                                cx=(self.cx + 0.5) * factor - 0.5, cy=(self.cy + 0.5) * factor - 0.5,
                                k1=self.k1, k2=self.k2, p1=self.p1, p2=self.p2, k3=self.k3, **size)


@dataclass(frozen=True)
class StereoCalibration:
    """A calibrated stereo pair.

    Attributes
    ----------
    left, right
        Intrinsics of each camera.
    T_right_left
        ``(4, 4)`` maps left-camera coordinates into the right camera frame (OpenCV
        ``stereoCalibrate``'s ``R``, ``T``); ``None`` when only intrinsics are known.
    """

    left: CameraIntrinsics
    right: CameraIntrinsics
    T_right_left: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.T_right_left is not None:
            T = np.array(self.T_right_left, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise DataError(f"T_right_left must be a finite 4x4 matrix, got shape {T.shape}")
            R = T[:3, :3]
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
                raise DataError("T_right_left's rotation part is not a rotation matrix")
            T.setflags(write=False)
            object.__setattr__(self, "T_right_left", T)

    @property
    def baseline(self) -> float:
        """Distance between the optical centres in metres (needs ``T_right_left``)."""
        if self.T_right_left is None:
            raise DataError("the stereo extrinsics (R, T) are unknown, so is the baseline")
        return float(np.linalg.norm(self.T_right_left[:3, 3]))
