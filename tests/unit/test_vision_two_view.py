"""The two-view pipeline's bad-input behaviour and the detector comparison report."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.errors import DataError
from posekit.vision.distance_experiment import default_camera
from posekit.vision.feature_report import compare_detectors, format_table, radius_histogram_png
from posekit.vision.matching import MatchConfig
from posekit.vision.sim_camera import T_world_camera_from_position_yaw, design_experiment_scene
from posekit.vision.two_view import TwoViewConfig, two_view_obstacles

CAM = default_camera()
T1 = T_world_camera_from_position_yaw([2.5, 0, 0.5])
T2 = T_world_camera_from_position_yaw([3.0, 0, 0.5])


@pytest.fixture(scope="module")
def images():
    scene = design_experiment_scene(np.random.default_rng(0))
    return scene.render(CAM, T1), scene.render(CAM, T2)


def test_pipeline_bad_inputs(images):
    im1, im2 = images
    with pytest.raises(DataError, match="differ in size: 640x480 vs 320x240"):
        two_view_obstacles(im1, cv2.resize(im2, (320, 240)), CAM.K, CAM.dist, T1, T2)
    with pytest.raises(DataError, match="zero baseline"):
        two_view_obstacles(im1, im2, CAM.K, CAM.dist, T1, T1)
    blank = np.full_like(im1, 100)
    res = two_view_obstacles(blank, im2, CAM.K, CAM.dist, T1, T2)
    assert not res.ok and res.message == "no features detected in image 1" and len(res.distance) == 0
    res = two_view_obstacles(im1, im2, CAM.K, CAM.dist, T1, T2, TwoViewConfig(matching=MatchConfig(ratio=0.01)))
    assert not res.ok and res.message.startswith("all matches rejected")
    # wrong poses: the images were taken 0.5 m apart along x, the poses say sideways
    T2_wrong = T_world_camera_from_position_yaw([2.5, -0.5, 0.5])
    res = two_view_obstacles(im1, im2, CAM.K, CAM.dist, T1, T2_wrong, TwoViewConfig(
        matching=MatchConfig(epipolar_threshold_px=0.5)))
    ok_res = two_view_obstacles(im1, im2, CAM.K, CAM.dist, T1, T2)
    assert ok_res.ok and res.matches.stage_counts.get("epipolar", 0) < 0.2 * ok_res.matches.stage_counts["epipolar"]


def test_pipeline_reasons_and_covariance(images):
    res = two_view_obstacles(*images, CAM.K, CAM.dist, T1, T2, TwoViewConfig(min_parallax_deg=2.0))
    assert res.ok
    reasons = set(res.reason[~res.valid])
    assert reasons <= {"low parallax", "behind camera", "large reprojection error", "not finite"}
    assert "low parallax" in reasons  # straight-ahead motion: points near the centre of expansion
    cov = res.triangulation.covariance[res.valid]
    assert np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_detector_report_table_and_histogram(images):
    rows, unavailable = compare_detectors({"a": images[0], "b": images[1]}, ("sift", "orb", "surf"))
    assert [(r.image, r.detector) for r in rows] == [("a", "sift"), ("b", "sift"), ("a", "orb"), ("b", "orb")]
    assert rows[0].n_matches_to_next > 100 and rows[1].n_matches_to_next is None
    assert all(r.n_features == len(r.radius_px) > 100 and r.seconds > 0 for r in rows)
    assert "surf" in unavailable or any(r.detector == "surf" for r in rows)
    text = format_table(rows)
    assert text.splitlines()[2].startswith("SIFT") and f"{rows[0].n_features:>12d}" in text
    png = radius_histogram_png(rows)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).shape[1] == 800  # two panels


@pytest.mark.parametrize("pair", [("left03.jpg", "left04.jpg"), ("left01.jpg", "left03.jpg")])
def test_real_chessboard_pair_points_lie_on_the_board(shared_data, pair):
    # Real images, real poses (the per-view extrinsics of left_intrinsics.yml, world = board):
    # SIFT keypoints inside the board's outline must triangulate onto the board plane z = 0.
    from posekit.geometry.se3 import se3_inverse
    from posekit.io.opencv_calibration import read_camera_calibration
    from posekit.vision.calibration import find_chessboard_corners

    cal = read_camera_calibration(shared_data("images/opencv_stereo/left_intrinsics.yml"))
    names = [f"left{i:02d}.jpg" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]
    T = se3_inverse(cal.T_camera_board)
    i, j = names.index(pair[0]), names.index(pair[1])
    a, b = (cv2.imread(str(shared_data(f"images/opencv_chessboard_calib/{n}"))) for n in pair)
    K, dist = cal.intrinsics.K, np.asarray(cal.intrinsics.distortion_coeffs, dtype=np.float64)
    res = two_view_obstacles(a, b, K, dist, T[i], T[j])
    hull = cv2.convexHull(find_chessboard_corners(b, (9, 6)).astype(np.float32))
    pix = res.features2.pixels[res.matches.index2]
    inside = np.array([cv2.pointPolygonTest(hull, (float(p[0]), float(p[1])), True) > 3 for p in pix])
    on_board = inside & res.valid
    assert on_board.sum() >= 8
    # measured: median |z| 0.55-0.62 mm
    assert np.median(np.abs(res.points_world[on_board, 2])) < 0.002
