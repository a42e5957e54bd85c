"""Structured-SVM CRF learning: loss-augmented graph cuts, the cutting-plane QP, learned segmentation."""

import itertools

import numpy as np
import pytest

from posekit.errors import ConfigError, DataError
from posekit.objpose.crf_learning import UnaryWeights
from posekit.objpose.crf_ssvm import _Example, _solve_qp, fit_ssvm
from posekit.objpose.models import BoxModel
from posekit.objpose.scene_gen import default_camera, generate_scene
from posekit.objpose.segmentation import ColourModel, segmentation_scores

pytest.importorskip("maxflow", reason="PyMaxflow (graph cuts) not installed")


@pytest.mark.parametrize("loss", ["balanced", "foreground"])
def test_loss_augmented_cut_is_the_most_violated_labelling(rng, loss):
    # brute force over all 2^9 labellings of a 3x3 image: theta . Psi(y) + D(y_true, y) is
    # maximised by the graph cut with the loss folded into the unary
    H, W, F = 3, 3, 2
    y_true = np.array([1, 1, 0, 1, 0, 0, 0, 0, 0], bool)
    n, n_fg = y_true.size, int(y_true.sum())
    c_fn = 1 / (2 * n_fg)
    c_fp = c_fn if loss == "foreground" else 1 / (2 * (n - n_fg))
    for _ in range(4):
        g = rng.normal(size=(n, F))
        ex, ey = rng.uniform(0, 1, (H, W - 1)), rng.uniform(0, 1, (H - 1, W))
        e = _Example(g, y_true, ex, ey, (H, W), n * np.where(y_true, -c_fn, c_fp), c_fn, c_fp)
        theta = np.r_[rng.normal(size=F), rng.normal(), rng.uniform(0.1, 2.0)]
        best = max(theta @ e.psi(np.array(b, bool)) + e.loss(np.array(b, bool))
                   for b in itertools.product([0, 1], repeat=n))
        yhat = e.infer(theta, loss_augmented=True)
        assert theta @ e.psi(yhat) + e.loss(yhat) == pytest.approx(best, abs=1e-9)
        assert e.loss(y_true) == 0.0


def test_qp_known_answer():
    # one constraint a . theta >= L - xi: theta = lambda a with lambda = min(C, L / |a|^2)
    a = np.array([[0.5, -1.0, 2.0]])
    for C, L in [(100.0, 1.0), (0.05, 1.0)]:
        theta, xi = _solve_qp(a, np.array([L]), C, np.zeros(3))
        lam = min(C, L / float(a[0] @ a[0]))
        np.testing.assert_allclose(theta, lam * a[0], atol=1e-6)
        assert xi == pytest.approx(max(0.0, L - lam * float(a[0] @ a[0])), abs=1e-6)
    # the pairwise weight (last component) is kept >= 0 so that every cut stays submodular
    theta, _ = _solve_qp(np.array([[1.0, -1.0]]), np.array([1.0]), 100.0, np.zeros(2))
    np.testing.assert_allclose(theta, [1.0, 0.0], atol=1e-6)


@pytest.fixture(scope="module")
def scenes():
    box = BoxModel((0.19, 0.26, 0.075))
    cam = default_camera(160, 120)
    return [generate_scene([("battery", box, 0.02 * k, -0.03, 0.5 + k, (0.95, 0.85, 0.1))], camera=cam,
                           occluder=bool(k), rng=np.random.default_rng(20 + k)) for k in range(2)]


def test_ssvm_learns_a_crf_that_segments_an_unseen_scene(scenes):
    train, test = scenes
    colours = ColourModel.fit([train.rgb], [train.labels == 1])
    r = fit_ssvm([train.rgb], [train.labels == 1], colours)
    assert r.converged and r.pairwise >= 0.0 and np.isfinite(r.w).all()
    assert r.training_loss < 0.01
    w = UnaryWeights(r.w, r.bias, r.pairwise)
    assert segmentation_scores(w.segment(test.rgb, colours), test.labels == 1)["f1"] > 0.97
    # the default of UnaryWeights.fit is this structured SVM
    d = UnaryWeights.fit([train.rgb], [train.labels == 1], colours)
    np.testing.assert_allclose(d.w, r.w)


def test_ssvm_bad_input(scenes):
    s = scenes[0]
    colours = ColourModel.fit([s.rgb], [s.labels == 1])
    with pytest.raises(DataError, match="foreground and background"):
        fit_ssvm([s.rgb], [np.zeros(s.labels.shape, bool)], colours)
    with pytest.raises(DataError, match="matching images and masks"):
        fit_ssvm([s.rgb], [], colours)
    with pytest.raises(ConfigError):
        fit_ssvm([s.rgb], [s.labels == 1], colours, loss="hinge")
    with pytest.raises(ConfigError):
        UnaryWeights.fit([s.rgb], [s.labels == 1], colours, method="magic")
