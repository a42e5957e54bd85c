"""Colour segmentation: Lab conversion, histogram back-projection, graph-cut CRF, learned weights."""

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.objpose.crf_features import gabor_bank
from posekit.objpose.crf_learning import UnaryWeights
from posekit.objpose.models import BoxModel
from posekit.objpose.scene_gen import default_camera, generate_scene
from posekit.objpose.segmentation import ColourModel, lab_from_rgb, segment, segmentation_scores


def test_lab_reference_values():
    # CIE Lab (D65) of sRGB white, red, mid grey: the standard colorimetry values
    lab = lab_from_rgb(np.array([[[255, 255, 255], [255, 0, 0], [128, 128, 128]]], np.uint8))[0]
    np.testing.assert_allclose(lab[0], [100, 0, 0], atol=0.01)
    np.testing.assert_allclose(lab[1], [53.24, 80.09, 67.20], atol=0.02)
    np.testing.assert_allclose(lab[2], [53.59, 0, 0], atol=0.02)


@pytest.fixture(scope="module")
def two_scenes():
    box = BoxModel((0.19, 0.26, 0.075))
    cam = default_camera(240, 180)
    return [generate_scene([("battery", box, 0.02 * k, -0.03, 0.5 + k, (0.95, 0.85, 0.1))], camera=cam,
                           occluder=bool(k), rng=np.random.default_rng(10 + k)) for k in range(2)]


def test_unseen_colour_is_background(two_scenes):
    train = two_scenes[0]
    yellow = ColourModel.fit([train.rgb], [train.labels == 1])
    blue = np.zeros((20, 20, 3), np.uint8)
    blue[..., 2] = 200
    assert not segment(blue, yellow).any()


@pytest.mark.parametrize("method", ["ssvm", "logistic"])
def test_learned_crf_segments_unseen_scene(two_scenes, tmp_path, method):
    pytest.importorskip("maxflow", reason="PyMaxflow (graph cuts) not installed")
    train, test = two_scenes
    colours = ColourModel.fit([train.rgb], [train.labels == 1])
    colours.save(tmp_path / "c.npz")
    again = ColourModel.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(again.log_fg, colours.log_fg)
    weights = UnaryWeights.fit([train.rgb], [train.labels == 1], colours, method=method)
    assert weights.w.shape == (6,) and np.isfinite(weights.w).all()
    plain = segmentation_scores(segment(test.rgb, colours), test.labels == 1)["f1"]
    learned = segmentation_scores(weights.segment(test.rgb, colours), test.labels == 1)["f1"]
    assert plain > 0.9 and learned > 0.9, (plain, learned)


def test_gabor_bank_is_zero_mean():
    for k in gabor_bank():
        assert abs(k.sum()) < 1e-12 and np.abs(k).sum() == pytest.approx(1.0)


def test_bad_input(tmp_path):
    with pytest.raises(DataError):
        ColourModel.fit([np.zeros((4, 4, 3), np.uint8)], [np.zeros((4, 4), bool)])
    with pytest.raises(DataError):
        ColourModel.fit([np.zeros((4, 4, 3), np.uint8)], [np.zeros((5, 4), bool)])
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError):
        ColourModel.load(tmp_path / "bad.npz")


def test_graph_cut_is_the_exact_map_on_a_small_grid(rng):
    # brute force over all 2^9 labellings of a 3x3 grid: the cut attains the maximum score
    pytest.importorskip("maxflow", reason="PyMaxflow (graph cuts) not installed")
    import itertools

    from posekit.objpose.segmentation import graph_cut

    for _ in range(5):
        u = rng.normal(0, 1.0, (3, 3))
        ex, ey = rng.uniform(0, 1, (3, 2)), rng.uniform(0, 1, (2, 3))
        w = rng.uniform(0.2, 1.5)

        def score(y, u=u, ex=ex, ey=ey, w=w):
            return (y * u).sum() - w * ((y[:, 1:] != y[:, :-1]) * ex).sum() - w * ((y[1:] != y[:-1]) * ey).sum()

        best = max(score(np.array(b, float).reshape(3, 3)) for b in itertools.product([0, 1], repeat=9))
        y = graph_cut(u, ex, ey, w)
        assert score(y.astype(float)) == pytest.approx(best, abs=1e-9)


def test_crf_weights_round_trip(two_scenes, tmp_path):
    train = two_scenes[0]
    colours = ColourModel.fit([train.rgb], [train.labels == 1])
    w = UnaryWeights.fit([train.rgb], [train.labels == 1], colours, method="logistic")
    w.save(tmp_path / "w.npz")
    again = UnaryWeights.load(tmp_path / "w.npz")
    np.testing.assert_array_equal(again.w, w.w)
    assert (again.bias, again.pairwise) == (w.bias, w.pairwise)
    np.savez(tmp_path / "short.npz", w=np.zeros(3), bias=0.0, pairwise=1.0)
    with pytest.raises(FormatError, match="6 finite unary weights"):
        UnaryWeights.load(tmp_path / "short.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(FormatError):
        UnaryWeights.load(tmp_path / "junk.npz")


def test_unary_image_matches_the_feature_product(two_scenes):
    from posekit.objpose.crf_features import unary_features
    from posekit.objpose.segmentation import lab_from_rgb

    s = two_scenes[1]
    colours = ColourModel.fit([two_scenes[0].rgb], [two_scenes[0].labels == 1])
    w = UnaryWeights(np.array([1.0, -1.2, -20.0, 8.0, 28.0, 45.0]), 2.2, 1.0)
    np.testing.assert_allclose(w.unary_image(lab_from_rgb(s.rgb), colours), w.unary(unary_features(s.rgb, colours)),
                               atol=1e-5)
