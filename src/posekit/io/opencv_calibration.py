"""Camera calibrations in OpenCV FileStorage files (YAML or XML), as OpenCV's samples write them.

- :func:`read_camera_calibration` / :func:`write_camera_calibration`: ``camera_matrix``,
  ``distortion_coefficients``, ``image_width/height``, per-view ``extrinsic_parameters``
  (``rvec, tvec`` rows -> ``T_camera_board``) and reprojection errors (``calibration.cpp``).
- :func:`read_stereo_calibration` / :func:`write_stereo_calibration`: ``M1 D1 M2 D2`` and
  ``R T`` (``stereo_calib.cpp``; ``R, T`` map left-camera coordinates into the right camera).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.geometry.se3 import se3_from_rotation_translation
from posekit.geometry.so3 import so3_exp, so3_log
from posekit.io.opencv_yaml import read_opencv_storage, write_opencv_storage
from posekit.types.camera import CameraIntrinsics, StereoCalibration

__all__ = [
    "CameraCalibration",
    "read_camera_calibration",
    "read_stereo_calibration",
    "write_camera_calibration",
    "write_stereo_calibration",
]


@dataclass(frozen=True)
class CameraCalibration:
    """A single-camera calibration as written by OpenCV's calibration sample.

    Attributes
    ----------
    intrinsics
        Camera matrix, distortion and image size.
    T_camera_board
        ``(M, 4, 4)`` pose of the calibration board in each view's camera frame (from the
        per-view ``rvec``/``tvec``; metres if ``square_size`` was in metres). ``(0, 4, 4)`` when
        the file holds no extrinsics.
    per_view_errors
        ``(M,)`` RMS reprojection error per view in pixels, or ``None``.
    reprojection_error
        Overall RMS reprojection error in pixels, or ``None``.
    """

    intrinsics: CameraIntrinsics
    T_camera_board: np.ndarray
    per_view_errors: np.ndarray | None = None
    reprojection_error: float | None = None


def _get_matrix(storage: Mapping[str, Any], key: str, shape: tuple[int, ...] | None,
                path: Path) -> np.ndarray:
    if key not in storage:
        raise FormatError(path, f"calibration lacks '{key}' (found: {', '.join(sorted(storage))})")
    value = storage[key]
    if not isinstance(value, np.ndarray):
        raise FormatError(path, f"'{key}' must be an !!opencv-matrix, got {type(value).__name__}")
    value = value.astype(np.float64)
    if shape is not None and value.size != int(np.prod(shape)):
        raise FormatError(path, f"'{key}' must hold {int(np.prod(shape))} values {shape}, got {value.shape}")
    return value.reshape(shape) if shape is not None else value.ravel()


def _intrinsics(storage: Mapping[str, Any], k_key: str, d_key: str, path: Path,
                image_size: tuple[int, int] | None) -> CameraIntrinsics:
    K = _get_matrix(storage, k_key, (3, 3), path)
    dist = _get_matrix(storage, d_key, None, path) if d_key in storage else np.zeros(5)
    width = height = None
    if image_size is not None:
        width, height = image_size
    elif "image_width" in storage and "image_height" in storage:
        width, height = int(storage["image_width"]), int(storage["image_height"])
    try:
        return CameraIntrinsics.from_matrix(K, distortion=dist, width=width, height=height)
    except DataError as exc:
        raise FormatError(path, f"'{k_key}'/'{d_key}' do not form a valid camera: {exc}") from None


def read_camera_calibration(path: str | os.PathLike[str], *,
                            image_size: tuple[int, int] | None = None) -> CameraCalibration:
    """Read a single-camera calibration (``camera_matrix``, ``distortion_coefficients``).

    Parameters
    ----------
    path
        OpenCV YAML/XML file as written by ``samples/cpp/calibration.cpp``.
    image_size
        ``(width, height)`` in pixels when the file has no ``image_width``/``image_height``.
    """

    path = Path(path)
    storage = read_opencv_storage(path)
    intr = _intrinsics(storage, "camera_matrix", "distortion_coefficients", path, image_size)
    poses = np.zeros((0, 4, 4))
    if "extrinsic_parameters" in storage:
        ext = _get_matrix(storage, "extrinsic_parameters", None, path)
        if ext.size % 6:
            raise FormatError(path, f"'extrinsic_parameters' must hold 6 values (rvec, tvec) per view, "
                                    f"got {ext.size} values")
        ext = ext.reshape(-1, 6)
        poses = se3_from_rotation_translation(so3_exp(ext[:, :3]), ext[:, 3:])
    errors = None
    if "per_view_reprojection_errors" in storage:
        errors = _get_matrix(storage, "per_view_reprojection_errors", None, path)
    avg = storage.get("avg_reprojection_error")
    return CameraCalibration(intrinsics=intr, T_camera_board=poses, per_view_errors=errors,
                             reprojection_error=float(avg) if avg is not None else None)


def read_stereo_calibration(path: str | os.PathLike[str], *, extrinsics_path: str | os.PathLike[str] | None = None,
                            image_size: tuple[int, int] | None = None) -> StereoCalibration:
    """Read a stereo calibration (``M1 D1 M2 D2``; ``R T`` here or in ``extrinsics_path``).

    ``R``/``T`` of OpenCV's ``stereoCalibrate`` map left-camera coordinates into the right camera,
    i.e. they are ``T_right_left``.
    """
    path = Path(path)
    storage = read_opencv_storage(path)
    left = _intrinsics(storage, "M1", "D1", path, image_size)
    right = _intrinsics(storage, "M2", "D2", path, image_size)
    ext_storage, ext_path = storage, path
    if extrinsics_path is not None:
        ext_path = Path(extrinsics_path)
        ext_storage = read_opencv_storage(ext_path)
    T_right_left = None
    if "R" in ext_storage and "T" in ext_storage:
        T_right_left = np.eye(4)
        T_right_left[:3, :3] = _get_matrix(ext_storage, "R", (3, 3), ext_path)
        T_right_left[:3, 3] = _get_matrix(ext_storage, "T", (3,), ext_path)
    return StereoCalibration(left=left, right=right, T_right_left=T_right_left)


def write_camera_calibration(path: str | Path, calibration: CameraCalibration | CameraIntrinsics) -> None:
    """Write a camera calibration in the layout of OpenCV's calibration sample."""
    cal = calibration if isinstance(calibration, CameraCalibration) else CameraCalibration(
        intrinsics=calibration, T_camera_board=np.zeros((0, 4, 4)))
    intr = cal.intrinsics
    out: dict[str, Any] = {}
    if intr.width is not None and intr.height is not None:
        out["image_width"] = int(intr.width)
        out["image_height"] = int(intr.height)
    out["camera_matrix"] = intr.K
    out["distortion_coefficients"] = np.asarray(intr.distortion_coeffs, dtype=np.float64).reshape(5, 1)
    if cal.reprojection_error is not None:
        out["avg_reprojection_error"] = float(cal.reprojection_error)
    if cal.per_view_errors is not None:
        out["per_view_reprojection_errors"] = np.asarray(cal.per_view_errors, dtype=np.float64).reshape(-1, 1)
    if len(cal.T_camera_board):
        T = np.asarray(cal.T_camera_board, dtype=np.float64)
        out["extrinsic_parameters"] = np.concatenate([so3_log(T[:, :3, :3]), T[:, :3, 3]], axis=1)
    write_opencv_storage(path, out)


def write_stereo_calibration(path: str | Path, stereo: StereoCalibration) -> None:
    """Write ``M1 D1 M2 D2`` (and ``R T`` when known) as OpenCV's stereo sample does."""
    out: dict[str, Any] = {}
    for tag, intr in (("1", stereo.left), ("2", stereo.right)):
        out[f"M{tag}"] = intr.K
        out[f"D{tag}"] = np.asarray(intr.distortion_coeffs, dtype=np.float64).reshape(1, 5)
    if stereo.T_right_left is not None:
        out["R"] = np.asarray(stereo.T_right_left[:3, :3], dtype=np.float64)
        out["T"] = np.asarray(stereo.T_right_left[:3, 3], dtype=np.float64).reshape(3, 1)
    write_opencv_storage(path, out)
