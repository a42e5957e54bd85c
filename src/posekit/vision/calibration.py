"""Chessboard calibration of a pinhole camera with radial/tangential distortion (OpenCV).

The distortion vector is OpenCV's ``(k1, k2, p1, p2, k3)``.  Per-view errors are the RMS of
the corner reprojection residuals in that view (pixels), the overall error the RMS over all
corners, the same definitions as OpenCV's ``calibration.cpp`` sample.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from posekit.errors import DataError
from posekit.util.progress import report

__all__ = [
    "CalibrationResult",
    "T_camera_board_from_rvec_tvec",
    "board_object_points",
    "calibrate_chessboard",
    "find_chessboard_corners",
    "reprojection_errors",
    "undistort_image",
    "undistort_pixels",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalibrationResult:
    """Intrinsics, distortion and per-view board poses from :func:`calibrate_chessboard`.

    Attributes
    ----------
    K : (3, 3) camera matrix, pixels.
    dist : (5,) distortion ``k1, k2, p1, p2, k3``.
    rms_px : RMS reprojection error over every corner of every used view (px).
    per_view_rms_px : (V,) RMS reprojection error of each used view (px).
    T_camera_board : (V, 4, 4) board pose in each used view (board frame -> camera frame), metres.
    used : indices (into the input sequence) of the views with a detected board.
    rejected : ``{index: reason}`` for the views that were not used.
    image_size : ``(width, height)`` in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    per_view_rms_px: np.ndarray
    T_camera_board: np.ndarray
    used: tuple[int, ...]
    rejected: dict[int, str] = field(default_factory=dict)
    image_size: tuple[int, int] = (0, 0)


def board_object_points(board: tuple[int, int], square: float) -> np.ndarray:
    """Inner-corner coordinates of a chessboard in its own frame (z = 0), row by row.

    Parameters
    ----------
    board : ``(columns, rows)`` of inner corners, e.g. ``(9, 6)``.
    square : side of one square in metres.

    Returns
    -------
    (columns*rows, 3) float64, metres, in the order OpenCV reports detected corners.
    """
    cols, rows = board
    if cols < 2 or rows < 2 or square <= 0:
        raise DataError(f"board must have >= 2x2 inner corners and a positive square, got {board}, {square}")
    jj, ii = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    pts = np.zeros((rows * cols, 3))
    pts[:, 0] = ii.ravel() * square
    pts[:, 1] = jj.ravel() * square
    return pts


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def find_chessboard_corners(
    image: np.ndarray, board: tuple[int, int], *, refine_window: int = 11, refine_eps: float = 0.1
) -> np.ndarray | None:
    """Detect the inner corners of a chessboard, refined to sub-pixel accuracy.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) BGR uint8 image.
    board : ``(columns, rows)`` of inner corners.
    refine_window : half size of the ``cornerSubPix`` search window (OpenCV sample: 11).
    refine_eps : ``cornerSubPix`` stopping step in pixels (OpenCV sample: 0.1; with these two
        defaults the published ``left_intrinsics.yml`` is reproduced to 0.01 %).

    Returns
    -------
    (columns*rows, 2) pixel coordinates, or ``None`` when the board is not found.
    """
    import cv2

    gray = _gray(image)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, tuple(board), flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, refine_eps)
    corners = cv2.cornerSubPix(gray, corners, (refine_window, refine_window), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(np.float64)


def T_camera_board_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(4, 4) pose from an OpenCV Rodrigues vector and translation (board -> camera)."""
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


def reprojection_errors(
    object_points: np.ndarray, pixels: np.ndarray, K: np.ndarray, dist: np.ndarray, T_camera_board: np.ndarray
) -> np.ndarray:
    """Per-corner reprojection error (px) of one view.

    Parameters
    ----------
    object_points : (N, 3) board points, metres.  pixels : (N, 2) detected corners.
    K : (3, 3).  dist : (5,).  T_camera_board : (4, 4).

    Returns
    -------
    (N,) Euclidean distance between detected and projected corners, pixels.
    """
    import cv2

    rvec = cv2.Rodrigues(T_camera_board[:3, :3])[0]
    proj, _ = cv2.projectPoints(object_points.reshape(-1, 1, 3), rvec, T_camera_board[:3, 3], K, dist)
    return np.linalg.norm(proj.reshape(-1, 2) - pixels, axis=1)


def _copied_view(corners: np.ndarray, kept: list[np.ndarray], used: list[int], tolerance_px: float) -> int | None:
    """Index (in the input) of an earlier kept view whose ``(M, 1, 2)`` corners lie within
    ``tolerance_px`` RMS of ``corners``, else ``None``."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    for index, other in zip(used, kept):
        if np.sqrt(np.mean(np.sum((other.reshape(-1, 2) - c) ** 2, axis=1))) <= tolerance_px:
            return index
    return None


def calibrate_chessboard(
    images: Sequence[np.ndarray],
    board: tuple[int, int],
    square: float,
    *,
    fix_aspect_ratio: bool = False,
    zero_tangential: bool = False,
    fix_k3: bool = False,
    min_view_change_px: float = 2.0,
    progress=None,
) -> CalibrationResult:
    """Calibrate intrinsics and distortion from chessboard images.

    Parameters
    ----------
    images : images of one camera, all the same size (grayscale or BGR).
    board : ``(columns, rows)`` of inner corners.
    square : square side in metres (sets the unit of the returned poses).
    fix_aspect_ratio : keep ``fx = fy`` (OpenCV ``CALIB_FIX_ASPECT_RATIO`` with ratio 1, as the
        published ``left_intrinsics.yml`` was made).
    zero_tangential, fix_k3 : reduce the distortion model.
    min_view_change_px : a view whose board corners lie within this RMS distance (px) of an
        earlier view's is a copy of it and is left out (copies add no constraint, and a
        calibration from copies of one view is degenerate however small its error).

    Raises
    ------
    DataError
        When images have different sizes or fewer than 3 distinct views show the board.
    """
    import cv2


    if len(images) == 0:
        raise DataError("calibration needs images, got none")
    sizes = {(im.shape[1], im.shape[0]) for im in images}
    if len(sizes) != 1:
        raise DataError(f"all calibration images must have the same size, got {sorted(sizes)}")
    (size,) = sizes
    obj = board_object_points(board, square).astype(np.float32)
    obj_list: list[np.ndarray] = []
    img_list: list[np.ndarray] = []
    used: list[int] = []
    rejected: dict[int, str] = {}
    for i, im in enumerate(images):
        corners = find_chessboard_corners(im, board)
        if corners is None:
            rejected[i] = f"no {board[0]}x{board[1]} chessboard found"
        elif (copy := _copied_view(corners, img_list, used, min_view_change_px)) is not None:
            rejected[i] = f"a copy of image {copy} (board corners within {min_view_change_px:g} px RMS)"
        else:
            obj_list.append(obj.reshape(-1, 1, 3))
            img_list.append(corners.astype(np.float32).reshape(-1, 1, 2))
            used.append(i)
        report(progress, i + 1, len(images))
    if len(used) < 3:
        raise DataError(f"calibration needs >= 3 views with a detected board, distinct ones (copies are left "
                        f"out), got {len(used)} ({rejected})")
    flags = 0
    K0 = None
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
        K0 = np.eye(3)
    if zero_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    if fix_k3:
        flags |= cv2.CALIB_FIX_K3
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_list, img_list, size, K0, None, flags=flags)
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)[:5]
    poses = np.stack([T_camera_board_from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs)])
    obj64 = obj.astype(np.float64)
    per_view = np.array(
        [np.sqrt(np.mean(reprojection_errors(obj64, p.reshape(-1, 2).astype(np.float64), K, dist, T) ** 2))
         for p, T in zip(img_list, poses)]
    )
    log.info("calibrated %d views, rms %.4f px", len(used), rms)
    return CalibrationResult(
        K=np.asarray(K, dtype=np.float64), dist=dist, rms_px=float(rms), per_view_rms_px=per_view,
        T_camera_board=poses, used=tuple(used), rejected=rejected, image_size=size,
    )


def undistort_image(image: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted copy of ``image`` with the same camera matrix (pixels outside are black)."""
    import cv2

    return cv2.undistort(image, K, np.asarray(dist, dtype=np.float64))


def undistort_pixels(pixels: np.ndarray, K: np.ndarray, dist: np.ndarray, *, normalised: bool = False) -> np.ndarray:
    """Remove lens distortion from pixel coordinates.

    Parameters
    ----------
    pixels : (N, 2) distorted pixel coordinates.
    normalised : return normalised image coordinates ``(x/z, y/z)`` instead of ideal pixels.

    Returns
    -------
    (N, 2) undistorted coordinates (ideal pixels with the same ``K`` unless ``normalised``).
    """
    import cv2

    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    P = None if normalised else K
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    out = cv2.undistortPoints(pts, K, np.asarray(dist, dtype=np.float64), None, None, P, crit)
    return out.reshape(-1, 2)
