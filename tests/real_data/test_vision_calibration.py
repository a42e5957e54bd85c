"""Chessboard calibration against the published OpenCV result for the same images."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.errors import DataError
from posekit.vision.calibration import (
    board_object_points,
    calibrate_chessboard,
    find_chessboard_corners,
    undistort_image,
    undistort_pixels,
)

NAMES = [f"left{i:02d}.jpg" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]


def _published(shared_data):
    from posekit.io.opencv_calibration import read_camera_calibration

    cal = read_camera_calibration(shared_data("images/opencv_stereo/left_intrinsics.yml"))
    return {
        "K": cal.intrinsics.K,
        "dist": np.asarray(cal.intrinsics.distortion_coeffs, dtype=np.float64),
        "rms": cal.reprojection_error,
        "per_view": cal.per_view_errors,
        "T_camera_board": cal.T_camera_board,
    }


def test_calibration_matches_published_left_intrinsics(shared_data):
    # Reference: images/opencv_stereo/left_intrinsics.yml, written by OpenCV's calibration sample
    # (flags=2 = CALIB_FIX_ASPECT_RATIO, aspectRatio 1): fx = fy = 535.9157, cx 342.2832,
    # cy 235.5708, avg_reprojection_error 0.39259 px.
    images = [cv2.imread(str(shared_data(f"images/opencv_chessboard_calib/{n}")), cv2.IMREAD_GRAYSCALE) for n in NAMES]
    ref = _published(shared_data)
    res = calibrate_chessboard(images, (9, 6), 0.025, fix_aspect_ratio=True)
    assert res.used == tuple(range(13)) and not res.rejected
    assert res.K[0, 0] == pytest.approx(ref["K"][0, 0], rel=2e-4)
    assert res.K[0, 0] == res.K[1, 1]
    assert res.K[0, 2] == pytest.approx(ref["K"][0, 2], abs=0.2)
    assert res.K[1, 2] == pytest.approx(ref["K"][1, 2], abs=0.2)
    assert 0.39 <= res.rms_px <= 0.41
    np.testing.assert_allclose(res.per_view_rms_px, ref["per_view"], atol=0.01)
    np.testing.assert_allclose(res.dist, ref["dist"], atol=5e-3)
    # the board poses put every corner in front of the camera, 0.2-0.6 m away
    assert np.all(res.T_camera_board[:, 2, 3] > 0.2) and np.all(res.T_camera_board[:, 2, 3] < 0.6)


def test_calibration_rejects_bad_views_and_sizes(shared_data):
    img = cv2.imread(str(shared_data("images/opencv_chessboard_calib/left01.jpg")), cv2.IMREAD_GRAYSCALE)
    blank = np.full_like(img, 128)
    with pytest.raises(DataError, match="same size"):
        calibrate_chessboard([img, img[:-10]], (9, 6), 0.025)
    with pytest.raises(DataError, match=">= 3 views"):
        calibrate_chessboard([img, blank, blank], (9, 6), 0.025)
    assert find_chessboard_corners(blank, (9, 6)) is None


def test_undistort_pixels_inverts_projection(rng):
    K = np.array([[535.9, 0, 342.3], [0, 535.9, 235.6], [0, 0, 1.0]])
    dist = np.array([-0.266, -0.0386, 0.00178, -0.00028, 0.238])
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (200, 2)), np.ones(200)])
    distorted, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    ideal = pts[:, :2] * [K[0, 0], K[1, 1]] + K[:2, 2]
    np.testing.assert_allclose(undistort_pixels(distorted.reshape(-1, 2), K, dist), ideal, atol=1e-3)
    np.testing.assert_allclose(undistort_pixels(distorted.reshape(-1, 2), K, dist, normalised=True), pts[:, :2], atol=2e-6)
    assert undistort_pixels(np.zeros((0, 2)), K, dist).shape == (0, 2)


def test_undistort_image_straightens_board_rows(shared_data):
    fs = _published(shared_data)
    img = cv2.imread(str(shared_data("images/opencv_chessboard_calib/left12.jpg")), cv2.IMREAD_GRAYSCALE)
    def straightness(corners):
        rows = corners.reshape(6, 9, 2)
        worst = 0.0
        for row in rows:
            A = np.column_stack([row[:, 0], np.ones(9)])
            coef, *_ = np.linalg.lstsq(A, row[:, 1], rcond=None)
            worst = max(worst, np.abs(A @ coef - row[:, 1]).max())
        return worst
    raw = find_chessboard_corners(img, (9, 6))
    und = find_chessboard_corners(undistort_image(img, fs["K"], fs["dist"]), (9, 6))
    assert straightness(und) < 0.5 * straightness(raw)


def test_board_object_points_layout():
    pts = board_object_points((9, 6), 0.025)
    assert pts.shape == (54, 3)
    np.testing.assert_allclose(pts[1] - pts[0], [0.025, 0, 0])
    np.testing.assert_allclose(pts[9] - pts[0], [0, 0.025, 0])
    with pytest.raises(DataError):
        board_object_points((1, 6), 0.025)
