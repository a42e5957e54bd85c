"""Stereo ranging (design 002 eq. 12-13) on Middlebury Aloe and simulated signs, with CI/CU."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.errors import DataError
from posekit.vision.features import detect_features
from posekit.vision.sim_camera import (
    SimCamera,
    T_world_camera_from_position_yaw,
    corridor_sign_scene,
    sign_texture,
)
from posekit.vision.stereo_signs import (
    SignConstraints,
    camera_to_world,
    detect_signs,
    ellipse_2d,
    fuse_sign_estimates,
    stereo_feature_pairs,
    stereo_range,
    stereo_range_covariance,
)


def test_equation_12_13_reference_example():
    # reference/recognition.md §6: f 700, B 0.12, (u, v) = (400, 260), c = (320, 240), d = 20,
    # sigma_d 0.5 -> Z 4.2, X 0.48, Y 0.12, sigma_Z 0.105.
    X = stereo_range(400.0, 260.0, 20.0, 700.0, 0.12, 320.0, 240.0)
    np.testing.assert_allclose(X, [0.48, 0.12, 4.2], rtol=1e-12)
    C = stereo_range_covariance(400.0, 260.0, 20.0, 700.0, 0.12, 320.0, 240.0, 0.25, 0.25, 0.5)[0]
    assert np.sqrt(C[2, 2]) == pytest.approx(0.105, rel=1e-12)
    assert np.all(np.isnan(stereo_range(10.0, 10.0, 0.0, 700.0, 0.12, 320.0, 240.0)))


@pytest.mark.parametrize("cov_cd", [0.0, 0.25**2])
def test_equation_13_matches_monte_carlo(rng, cov_cd):
    c, r, d, f, b = 450.0, 180.0, 25.0, 700.0, 0.12
    s = np.array([0.3, 0.3, 0.5])
    S = np.diag(s**2)
    S[0, 2] = S[2, 0] = cov_cd
    samples = rng.multivariate_normal([c, r, d], S, 200_000)
    pts = stereo_range(samples[:, 0], samples[:, 1], samples[:, 2], f, b, 320.0, 240.0)
    C_mc = np.cov(pts.T)
    C = stereo_range_covariance(c, r, d, f, b, 320.0, 240.0, *s, cov_cd=cov_cd)[0]
    # first order: exact up to O((sigma_d / d)^2) = 0.04 % here; sampling error ~0.3 %
    np.testing.assert_allclose(np.sqrt(np.diag(C_mc)), np.sqrt(np.diag(C)), rtol=0.02)
    corr_mc = C_mc[0, 2] / np.sqrt(C_mc[0, 0] * C_mc[2, 2])
    corr = C[0, 2] / np.sqrt(C[0, 0] * C[2, 2])
    assert corr_mc == pytest.approx(corr, abs=0.02)


def test_aloe_disparity_against_ground_truth(shared_data):
    # Middlebury Aloe (full size 1282x1110, GT disparity in px, 0 = unknown), halved for speed.
    folder = "images/opencv_stereo/"
    L, R = (cv2.imread(str(shared_data(folder + n)), cv2.IMREAD_GRAYSCALE) for n in ("aloeL.jpg", "aloeR.jpg"))
    gt = cv2.imread(str(shared_data(folder + "aloeGT.png")), cv2.IMREAD_UNCHANGED).astype(float)
    L, R = (cv2.resize(im, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) for im in (L, R))
    pl, pr = stereo_feature_pairs(detect_features(L), detect_features(R), SignConstraints(max_disparity=150))
    assert len(pl) > 1500
    d = pl[:, 0] - pr[:, 0]
    u = np.round(2 * pl + 0.5).astype(int)  # half-res pixel centre -> full-res pixel
    g = gt[u[:, 1], u[:, 0]] / 2
    known = g > 0
    err = d[known] - g[known]
    # measured: median |error| 0.15 px, 98.9 % within 1 px
    assert np.median(np.abs(err)) < 0.3
    assert np.mean(np.abs(err) < 1.0) > 0.97
    # range Z = f b / d: the relative range error is |g/d - 1| whatever f and b are
    rel = np.abs(g[known] / d[known] - 1)
    assert np.median(rel) < 0.01


K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
BASELINE = 0.1234
PLACES = {"exit": (np.array([6.0, 0.8, 1.6]), 0.6), "restroom": (np.array([8.0, -0.9, 1.5]), 0.6)}


@pytest.fixture(scope="module")
def corridor():
    rng = np.random.default_rng(3)
    templates = {"exit": sign_texture(rng, "EXIT"), "restroom": sign_texture(rng, "WC"),
                 "extinguisher": sign_texture(rng, "FIRE")}
    return templates, corridor_sign_scene(templates, PLACES, rng)


def _pair(scene, x):
    cam = SimCamera(K)
    TL = T_world_camera_from_position_yaw([x, 0.0, 1.2])
    TR = TL.copy()
    TR[:3, 3] += TL[:3, 0] * BASELINE  # rectified rig: right camera along the left camera's x
    return scene.render(cam, TL), scene.render(cam, TR), TL


def test_signs_found_ranged_and_absent_one_reported(corridor):
    templates, scene = corridor
    L, R, TL = _pair(scene, 4.0)
    found, missed = detect_signs(L, R, templates, 600.0, BASELINE, 320.0, 240.0)
    assert {d.name for d in found} == {"exit", "restroom"} and set(missed) == {"extinguisher"}
    for det in found:
        truth = (np.linalg.inv(TL) @ np.r_[PLACES[det.name][0], 1.0])[:3]
        err = det.position_camera - truth
        nees = err @ np.linalg.solve(det.covariance_camera, err)
        assert nees < 16.3  # chi2(3) 99.9 %
        assert abs(err[2]) < 3 * np.sqrt(det.covariance_camera[2, 2])
        if det.name == "exit":  # 2 m away, 37 px disparity: measured 0.3 % range error
            assert abs(err[2]) < 0.02 * truth[2]
        # every stereo pair obeys the rectified-row and disparity constraints
        assert np.all(np.abs(det.pixels_left[:, 1] - det.pixels_right[:, 1]) <= 2.0)
    with pytest.raises(DataError, match="differ in size"):
        detect_signs(L, R[:-2], templates, 600.0, BASELINE, 320.0, 240.0)
    with pytest.raises(DataError, match="baseline"):
        detect_signs(L, R, templates, 600.0, 0.0, 320.0, 240.0)


def test_repeated_sign_estimates_fused_by_ci_and_cu(corridor):
    templates, scene = corridor
    means, covs = [], []
    for x in (3.0, 3.5, 4.0):
        L, R, TL = _pair(scene, x)
        found, _ = detect_signs(L, R, {"exit": templates["exit"]}, 600.0, BASELINE, 320.0, 240.0)
        (det,) = found
        m, P = camera_to_world(det.position_camera, det.covariance_camera, TL,
                               pose_covariance=np.diag([0.01] * 3 + [0.002] * 3) ** 2)
        means.append(m)
        covs.append(P)
    means, covs = np.array(means), np.array(covs)
    x, P, how = fuse_sign_estimates(means, covs)
    assert how == "ci"
    truth = PLACES["exit"][0]
    assert np.linalg.norm(x - truth) < 0.05
    assert np.linalg.det(P) <= np.linalg.det(covs).min() * (1 + 1e-9)  # never worse than the best input
    # a wrong estimate (a look-alike sign 1 m further) makes the set inconsistent -> CU
    bad_means = np.vstack([means, means[0] + [1.0, 0.0, 0.0]])
    bad_covs = np.concatenate([covs, covs[:1]])
    u, U, how = fuse_sign_estimates(bad_means, bad_covs)
    assert how == "cu"
    for a, Pa in zip(bad_means, bad_covs):  # U contains every input ellipsoid
        assert np.linalg.eigvalsh(U - Pa - np.outer(u - a, u - a)).min() > -1e-9
    from posekit.fusion import cu_bound, loewner_max

    bounds = cu_bound(bad_means, bad_covs, bad_means.mean(axis=0))
    naive = bounds[0]
    for B in bounds[1:]:
        naive = loewner_max(naive, B)
    assert np.linalg.det(U) < np.linalg.det(naive)
    ell = ellipse_2d(u, U)
    assert ell["semi_axes"][0] >= ell["semi_axes"][1] > 0
    with pytest.raises(DataError):
        fuse_sign_estimates(np.zeros((0, 3)), np.zeros((0, 3, 3)))


def test_ci_stays_consistent_when_sightings_share_error(rng):
    # Two sightings of one sign from different stereo poses.  Their disparity errors share a
    # common part (a calibration offset; rho = 1: fully shared), unknown to the fusion.  Each input's
    # eq. 13 covariance is right on its own; CI's fused covariance must still cover the error.
    from posekit.fusion import covariance_intersection

    f, b, c0, r0 = 600.0, 0.12, 320.0, 240.0
    views = [(420.0, 200.0, 30.0), (470.0, 190.0, 36.0)]  # (c, r, d) of the same sign
    truth_cam = [stereo_range(c, r, d, f, b, c0, r0) for c, r, d in views]
    s = np.array([0.4, 0.4, 0.6])
    # both views' camera frames are aligned with the world, offset by their centres
    offsets = [np.zeros(3), truth_cam[0] - truth_cam[1]]
    P = [stereo_range_covariance(c, r, d, f, b, c0, r0, *s)[0] for c, r, d in views]
    for rho in (0.0, 1.0):
        nees_ci, nees_naive = [], []
        for _ in range(1000):
            shared = rng.standard_normal()
            est = []
            for k, (c, r, d) in enumerate(views):
                e = rng.standard_normal(3) * s
                e[2] = s[2] * (np.sqrt(rho) * shared + np.sqrt(1 - rho) * rng.standard_normal())
                est.append(stereo_range(c + e[0], r + e[1], d + e[2], f, b, c0, r0) + offsets[k])
            x_ci, P_ci, _ = covariance_intersection(est[0], P[0], est[1], P[1])
            I_sum = np.linalg.inv(P[0]) + np.linalg.inv(P[1])
            P_n = np.linalg.inv(I_sum)
            x_n = P_n @ (np.linalg.solve(P[0], est[0]) + np.linalg.solve(P[1], est[1]))
            e_ci, e_n = x_ci - truth_cam[0], x_n - truth_cam[0]
            nees_ci.append(e_ci @ np.linalg.solve(P_ci, e_ci))
            nees_naive.append(e_n @ np.linalg.solve(P_n, e_n))
        assert np.mean(nees_ci) <= 3.3  # consistent (<= 3 up to sampling and linearisation)
        # the independent-information fusion, for reference (measured: 2.9 at rho 0, 3.3 at rho 1;
        # the views see the sign from different directions, so a shared depth error partly cancels)
        assert np.mean(nees_naive) > np.mean(nees_ci)


def test_real_stereo_rig_rectified_chessboard_ranges(shared_data):
    # The real rig of opencv_chessboard_calib (left/right 640x480, 9x6 board, 25 mm squares):
    # each camera calibrated here, the extrinsics by stereoCalibrate, then rectified; eq. 12 on
    # the rectified corners must reproduce the 25 mm squares.
    from posekit.vision.calibration import calibrate_chessboard
    from posekit.vision.stereo_rectify import calibrate_stereo_extrinsics, rectify_stereo

    ids = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)
    folder = "images/opencv_chessboard_calib/"
    L = [cv2.imread(str(shared_data(f"{folder}left{i:02d}.jpg")), cv2.IMREAD_GRAYSCALE) for i in ids]
    R = [cv2.imread(str(shared_data(f"{folder}right{i:02d}.jpg")), cv2.IMREAD_GRAYSCALE) for i in ids]
    cl = calibrate_chessboard(L, (9, 6), 0.025, fix_aspect_ratio=True)
    cr = calibrate_chessboard(R, (9, 6), 0.025, fix_aspect_ratio=True)
    rig = calibrate_stereo_extrinsics(L, R, (9, 6), 0.025, cl.K, cl.dist, cr.K, cr.dist)
    assert rig.n_pairs == 13 and rig.rms_px < 0.5  # measured 0.43 px
    assert 0.08 < np.linalg.norm(rig.T_right_left[:3, 3]) < 0.09  # measured 83.6 mm
    rect = rectify_stereo(rig)
    from posekit.vision.calibration import find_chessboard_corners

    errors = []
    for a, b in zip(L, R):
        ra, rb = rect.rectify(a, b)
        ca, cb = find_chessboard_corners(ra, (9, 6)), find_chessboard_corners(rb, (9, 6))
        assert ca is not None and cb is not None
        assert np.median(np.abs(ca[:, 1] - cb[:, 1])) < 0.25  # rows agree after rectification
        X = stereo_range(ca[:, 0], ca[:, 1], ca[:, 0] - cb[:, 0], rect.f, rect.baseline, rect.c0, rect.r0)
        g = X.reshape(6, 9, 3)
        edges = np.r_[np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(), np.linalg.norm(np.diff(g, axis=0), axis=2).ravel()]
        errors.append(edges.mean() / 0.025 - 1)
    # measured: |mean edge error| <= 0.8 % per view, 0.13 % on average
    assert np.max(np.abs(errors)) < 0.01 and abs(np.mean(errors)) < 0.003
    with pytest.raises(DataError, match="as many left as right"):
        calibrate_stereo_extrinsics(L, R[:-1], (9, 6), 0.025, cl.K, cl.dist, cr.K, cr.dist)
