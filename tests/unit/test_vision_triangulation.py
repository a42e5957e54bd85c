"""Triangulation: exact synthetic answers, OpenCV's optimal correction, covariance by Monte
Carlo, and real data (chessboard corners with published poses; the TUM pair against depth)."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.errors import DataError
from posekit.geometry.se3 import se3_exp, se3_inverse
from posekit.vision.calibration import board_object_points, find_chessboard_corners, undistort_pixels
from posekit.vision.sim_camera import T_world_camera_from_position_yaw
from posekit.vision.triangulation import (
    correct_matches_optimal,
    fundamental_from_poses,
    point_covariance,
    triangulate,
)

K = np.array([[535.9, 0.0, 320.0], [0.0, 535.9, 240.0], [0.0, 0.0, 1.0]])
NAMES = [f"left{i:02d}.jpg" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]


def _project(X, T_world_camera):
    T_cw = se3_inverse(T_world_camera)
    pc = X @ T_cw[:3, :3].T + T_cw[:3, 3]
    return (pc[:, :2] / pc[:, 2:3]) * [K[0, 0], K[1, 1]] + K[:2, 2]


def _views(rng, n_views=2):
    T = [T_world_camera_from_position_yaw([0, 0, 1.0], 0.0)]
    for v in range(1, n_views):  # sideways steps (camera x) with small random tilts
        T.append(T[0] @ se3_exp(np.r_[0.4 * v, rng.normal(0, 0.05, 2), rng.normal(0, 0.05, 3)]))
    return np.stack(T)


@pytest.mark.parametrize("method", ["dlt", "optimal", "midpoint"])
def test_exact_pixels_give_exact_points(rng, method):
    T = _views(rng)
    X = np.column_stack([rng.uniform(3, 8, 50), rng.uniform(-2, 2, 50), rng.uniform(0, 2, 50)])
    px = np.stack([_project(X, t) for t in T])
    res = triangulate(px, K, T, method=method)
    assert res.valid.all()
    np.testing.assert_allclose(res.points_world, X, atol=1e-7)
    assert np.all(res.reprojection_error_px < 1e-6)


def test_multiview_dlt_and_midpoint(rng):
    T = _views(rng, 4)
    X = np.column_stack([rng.uniform(3, 8, 30), rng.uniform(-2, 2, 30), rng.uniform(0, 2, 30)])
    px = np.stack([_project(X, t) for t in T]) + rng.normal(0, 0.3, (4, 30, 2))
    for method in ("dlt", "midpoint"):
        res = triangulate(px, K, T, method=method)
        assert np.median(np.linalg.norm(res.points_world - X, axis=1)) < 0.05
    with pytest.raises(DataError, match="exactly 2 views"):
        triangulate(px, K, T, method="optimal")


def test_optimal_correction_matches_opencv_hartley_sturm(rng):
    T = _views(rng)
    X = np.column_stack([rng.uniform(3, 8, 100), rng.uniform(-2, 2, 100), rng.uniform(0, 2, 100)])
    p1 = _project(X, T[0]) + rng.normal(0, 1.0, (100, 2))
    p2 = _project(X, T[1]) + rng.normal(0, 1.0, (100, 2))
    F = fundamental_from_poses(K, K, T[0], T[1])
    c1, c2 = correct_matches_optimal(F, p1, p2)
    o1, o2 = cv2.correctMatches(F, p1[None], p2[None])
    np.testing.assert_allclose(c1, o1[0], atol=1e-4)
    np.testing.assert_allclose(c2, o2[0], atol=1e-4)
    h1, h2 = np.column_stack([c1, np.ones(100)]), np.column_stack([c2, np.ones(100)])
    assert np.abs(np.einsum("ni,ij,nj->n", h2, F, h1)).max() < 1e-10


def test_covariance_matches_monte_carlo_pixel_and_pose_noise(rng):
    T = _views(rng)
    X = np.array([[5.0, 0.7, 1.4], [3.5, -1.0, 0.2]])
    sigma = 0.7
    pose_cov = np.diag([0.01, 0.01, 0.01, 0.002, 0.002, 0.002]) ** 2
    P = point_covariance(X, K, T, pixel_sigma=sigma, pose_covariance=pose_cov)
    px = np.stack([_project(X, t) for t in T])
    L = np.linalg.cholesky(pose_cov)
    samples = []
    for _ in range(1500):
        Tn = np.stack([t @ se3_exp(L @ rng.standard_normal(6)) for t in T])
        noisy = px + rng.normal(0, sigma, px.shape)
        samples.append(triangulate(noisy, K, Tn, method="optimal").points_world)
    C = np.array([np.cov(np.array(samples)[:, i].T) for i in range(2)])
    for i in range(2):
        # standard deviations along each axis within 10 % (1500 samples: ~2 % sampling error)
        np.testing.assert_allclose(np.sqrt(np.diag(C[i])), np.sqrt(np.diag(P[i])), rtol=0.1)
        # and the covariance is consistent: mean NEES ~ 3
        E = np.array(samples)[:, i] - X[i]
        nees = np.einsum("ni,ij,nj->n", E, np.linalg.inv(P[i]), E).mean()
        assert 2.7 < nees < 3.4


def test_rejections_behind_camera_low_parallax_zero_baseline(rng):
    T = _views(rng)
    X = np.array([[5.0, 0.0, 1.0], [-5.0, 0.3, 1.0], [500.0, 0.0, 1.0]])
    T_cw = np.stack([se3_inverse(t) for t in T])
    px = []
    for t in T_cw:  # project without cheirality: behind-camera points still give pixels
        pc = X @ t[:3, :3].T + t[:3, 3]
        px.append((pc[:, :2] / pc[:, 2:3]) * [K[0, 0], K[1, 1]] + K[:2, 2])
    res = triangulate(np.stack(px), K, T, min_parallax_deg=1.0)
    assert list(res.reason) == ["", "behind camera", "low parallax"]
    assert res.reason_counts() == {"behind camera": 1, "low parallax": 1}
    with pytest.raises(DataError, match="zero baseline"):
        triangulate(np.stack(px), K, np.stack([T[0], T[0]]))
    with pytest.raises(DataError, match=r"\(V, N, 2\)"):
        triangulate(np.zeros((2, 3)), K, T)
    with pytest.raises(DataError, match="unknown triangulation method"):
        triangulate(np.stack(px), K, T, method="magic")


def _chessboard_views(shared_data):
    from posekit.io.opencv_calibration import read_camera_calibration

    cal = read_camera_calibration(shared_data("images/opencv_stereo/left_intrinsics.yml"))
    Kc, dist = cal.intrinsics.K, np.asarray(cal.intrinsics.distortion_coeffs, dtype=np.float64)
    corners = []
    for name in NAMES:
        img = cv2.imread(str(shared_data(f"images/opencv_chessboard_calib/{name}")), cv2.IMREAD_GRAYSCALE)
        corners.append(undistort_pixels(find_chessboard_corners(img, (9, 6)), Kc, dist))
    T_world_camera = np.stack([se3_inverse(T) for T in cal.T_camera_board])  # world = board
    return Kc, corners, T_world_camera


@pytest.mark.parametrize("method", ["dlt", "optimal", "midpoint"])
def test_chessboard_corners_from_published_poses_within_one_percent(shared_data, method):
    # Poses: the per-view extrinsics of left_intrinsics.yml (OpenCV calibration sample output).
    # Truth: the 9x6 board with 25 mm squares.  left02 (view 1) has the largest published
    # per-view error (1.18 px), so pairs with it are the hardest.
    Kc, corners, Tw = _chessboard_views(shared_data)
    truth = board_object_points((9, 6), 0.025)
    true_diag = np.hypot(8 * 0.025, 5 * 0.025)
    for i, j in [(0, 1), (0, 2), (2, 3), (4, 5), (5, 6), (7, 8), (9, 10), (11, 12)]:
        res = triangulate(np.stack([corners[i], corners[j]]), Kc, Tw[[i, j]], method=method)
        assert res.valid.all()
        g = res.points_world.reshape(6, 9, 3)
        edges = np.r_[np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(), np.linalg.norm(np.diff(g, axis=0), axis=2).ravel()]
        assert abs(edges.mean() / 0.025 - 1) < 0.01, (i, j)
        assert abs(np.linalg.norm(g[0, 0] - g[-1, -1]) / true_diag - 1) < 0.01, (i, j)
        assert np.median(np.linalg.norm(res.points_world - truth, axis=1)) < 0.002


def test_tum_pair_ranges_against_depth(shared_data):
    # Two real TUM fr2 frames (slambook2): the relative pose comes from PnP on the depth of half
    # the matches; the other half is triangulated and compared with both depth images.
    from posekit.vision.features import detect_features
    from posekit.vision.matching import MatchConfig, match_features

    folder = "images/slambook2_tum_pair/"
    a, b = (cv2.imread(str(shared_data(folder + n))) for n in ("1.png", "2.png"))
    da, db = (cv2.imread(str(shared_data(folder + n)), cv2.IMREAD_UNCHANGED).astype(float) / 5000.0
              for n in ("1_depth.png", "2_depth.png"))
    Kt = np.array([[520.9, 0, 325.1], [0, 521.0, 249.7], [0, 0, 1.0]])
    m = match_features(detect_features(a, "sift"), detect_features(b, "sift"), MatchConfig(ratio=0.7))
    assert m.valid and len(m) > 200
    p1, p2 = m.pixels1, m.pixels2
    u1, u2 = np.round(p1).astype(int), np.round(p2).astype(int)
    z1, z2 = da[u1[:, 1], u1[:, 0]], db[u2[:, 1], u2[:, 0]]
    idx = np.arange(len(p1))
    train, test = (idx % 2 == 0) & (z1 > 0), idx % 2 == 1
    X1 = np.column_stack([(p1[:, 0] - Kt[0, 2]) / Kt[0, 0] * z1, (p1[:, 1] - Kt[1, 2]) / Kt[1, 1] * z1, z1])
    cv2.setRNGSeed(0)
    ok, rvec, tvec, _ = cv2.solvePnPRansac(X1[train], p2[train], Kt, None, reprojectionError=2.0, iterationsCount=200)
    assert ok
    T21 = np.eye(4)
    T21[:3, :3], T21[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
    res = triangulate(np.stack([p1[test], p2[test]]), Kt, np.stack([np.eye(4), se3_inverse(T21)]), method="optimal")
    v1 = res.valid & (z1[test] > 0)
    v2 = res.valid & (z2[test] > 0)
    rel1 = np.abs(res.depth[0][v1] / z1[test][v1] - 1)
    rel2 = np.abs(res.depth[1][v2] / z2[test][v2] - 1)
    assert v1.sum() > 100
    # measured: median 1.4 % / 1.7 %, 88 % of points within 5 %
    assert np.median(rel1) < 0.03 and np.median(rel2) < 0.03
    assert np.mean(rel1 < 0.05) > 0.8
