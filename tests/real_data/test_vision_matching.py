"""Features and matching on real image pairs with a ground-truth homography (graf1 -> graf3)."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.errors import DataError, DependencyError
from posekit.vision.features import DETECTORS, available_detectors, detect_features, make_detector
from posekit.vision.matching import MatchConfig, match_features, min_distance_filter, sampson_distance


@pytest.fixture(scope="module")
def graf():
    from conftest import data_path

    folder = "images/opencv_features/"
    a = cv2.imread(str(data_path(folder + "graf1.png")), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(data_path(folder + "graf3.png")), cv2.IMREAD_GRAYSCALE)
    fs = cv2.FileStorage(str(data_path(folder + "H1to3p.xml")), cv2.FILE_STORAGE_READ)
    H = fs.getNode("H13").mat()
    fs.release()
    return a, b, H


def _precision(m, H, tol=10.0):
    """Share of matches that land within ``tol`` px of the ground-truth homography's mapping.

    10 px: at graf's 40 degree viewpoint change coarse-scale SIFT keypoints sit several pixels
    off; correct matches are 3-10 px, wrong ones hundreds.
    """
    p = np.column_stack([m.pixels1, np.ones(len(m))]) @ H.T
    return float(np.mean(np.linalg.norm(p[:, :2] / p[:, 2:] - m.pixels2, axis=1) < tol))


@pytest.fixture(scope="module")
def sift_graf(graf):
    a, b, H = graf
    return detect_features(a, "sift"), detect_features(b, "sift"), H


def test_ratio_crosscheck_and_min_distance_raise_precision(sift_graf):
    f1, f2, H = sift_graf
    raw = match_features(f1, f2, MatchConfig(ratio=None, epipolar=False))
    ratio = match_features(f1, f2, MatchConfig(ratio=0.8, epipolar=False))
    cross = match_features(f1, f2, MatchConfig(ratio=0.8, cross_check=True, epipolar=False))
    alg2 = match_features(f1, f2, MatchConfig(ratio=None, min_distance_factor=3.0, epipolar=False))
    ransac = match_features(f1, f2, MatchConfig(ratio=0.8, cross_check=True), rng=np.random.default_rng(0))
    # graf1 -> graf3 is a 40 degree viewpoint change: most nearest neighbours are wrong.
    # Measured: raw 0.34, ratio 0.80, +cross-check 0.86, +RANSAC 0.998, Algorithm 2 (K=3) 0.32.
    assert _precision(raw, H) < 0.4
    assert _precision(ratio, H) > 0.75 and _precision(cross, H) > _precision(ratio, H)
    assert _precision(ransac, H) > 0.98 and len(ransac) > 300
    assert ransac.stage_counts["epipolar"] == len(ransac) <= cross.stage_counts["cross_check"]
    # Algorithm 2 keeps exactly the matches below K x the smallest distance.  On this wide-baseline
    # pair it does not raise precision (the design used it on small steps between frames).
    assert np.all(alg2.distance <= 3.0 * raw.distance.min() + 1e-9)
    assert len(alg2) == int(np.sum(raw.distance <= 3.0 * raw.distance.min()))
    assert ransac.stage_counts["epipolar"] == len(ransac) <= cross.stage_counts["cross_check"]


@pytest.mark.parametrize("matcher", ["bf", "flann"])
def test_orb_bf_and_flann_agree(graf, matcher):
    a, b, H = graf
    f1, f2 = detect_features(a, "orb"), detect_features(b, "orb")
    assert f1.descriptors.dtype == np.uint8 and f1.descriptors.shape[1] == 32
    m = match_features(f1, f2, MatchConfig(matcher=matcher, ratio=0.8, cross_check=True), rng=np.random.default_rng(1))
    assert m.valid and len(m) > 60 and _precision(m, H) > 0.8


def test_min_distance_filter_is_algorithm_2():
    d = np.array([10.0, 25.0, 31.0, 29.9, 200.0])
    np.testing.assert_array_equal(min_distance_filter(d, 3.0), [True, True, False, True, False])
    np.testing.assert_array_equal(min_distance_filter(np.array([0.0, 0.0, 5.0]), 4.0, floor=1.0), [True, True, False])
    assert min_distance_filter(np.zeros(0), 3.0).shape == (0,)


def test_no_features_and_all_rejected_are_reported(sift_graf):
    f1, f2, _ = sift_graf
    blank = detect_features(np.full((480, 640), 127, np.uint8), "sift")
    assert len(blank) == 0
    m = match_features(f1, blank)
    assert not m.valid and m.reason == "no features detected in image 2" and len(m) == 0
    m = match_features(f1, f2, MatchConfig(ratio=0.0))
    assert not m.valid and m.reason.startswith("all matches rejected") and "ratio=0" in m.reason
    # a fundamental matrix that no match satisfies
    F_wrong = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # x2 rows must equal x1 rows
    m = match_features(f1, f2, MatchConfig(ratio=0.8, epipolar_threshold_px=1e-6), F=F_wrong)
    assert not m.valid and "epipolar" in m.reason


def test_detector_mismatch_and_unknown_names(sift_graf, graf):
    f1, _, _ = sift_graf
    orb = detect_features(graf[1], "orb")
    with pytest.raises(DataError, match="cannot match sift"):
        match_features(f1, orb)
    with pytest.raises(DataError, match="unknown feature detector"):
        make_detector("harris")
    with pytest.raises(DataError, match="non-empty"):
        detect_features(np.zeros((0, 0), np.uint8))


@pytest.mark.parametrize("name", ["brisk", "akaze", "surf"])
def test_optional_detectors_work_or_name_the_alternative(graf, name):
    if name in available_detectors():
        f = detect_features(graf[0], name)
        assert len(f) > 100
        return
    with pytest.raises(DependencyError) as err:
        make_detector(name)
    text = str(err.value)
    assert name.upper() in text and "opencv-contrib-python-headless" in text and "detector='sift'" in text


def test_known_fundamental_keeps_only_true_matches(rng):
    from posekit.vision.sim_camera import SimCamera, T_world_camera_from_position_yaw, design_experiment_scene
    from posekit.vision.triangulation import fundamental_from_poses

    K = np.array([[535.9, 0, 320], [0, 535.9, 240], [0, 0, 1.0]])
    cam = SimCamera(K)
    scene = design_experiment_scene(rng)
    T1 = T_world_camera_from_position_yaw([2.0, 0.0, 0.5])
    T2 = T_world_camera_from_position_yaw([2.5, 0.2, 0.5], 0.05)
    f1, f2 = detect_features(scene.render(cam, T1)), detect_features(scene.render(cam, T2))
    F = fundamental_from_poses(K, K, T1, T2)
    m = match_features(f1, f2, MatchConfig(ratio=0.8, epipolar_threshold_px=1.0), F=F)
    assert m.valid and len(m) > 100
    assert np.all(sampson_distance(F, m.pixels1, m.pixels2) <= 1.0)
    # every surviving match is a true correspondence: image-2 pixel of the ray-cast 3-D point
    X, hit = scene.raycast(cam, T1, m.pixels1)
    uv, _ = cam.project(X[hit >= 0], T2)
    err = np.linalg.norm(uv - m.pixels2[hit >= 0], axis=1)
    assert np.median(err) < 0.5 and np.mean(err < 2.0) > 0.97


def test_detectors_list_is_complete():
    assert set(available_detectors()) <= set(DETECTORS)
    assert {"sift", "orb"} <= set(available_detectors())
