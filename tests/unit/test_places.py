"""Place recognition: Chow-Liu tree, FAB-MAP inference, TF-IDF, PR evaluation, real corridor loop."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.places.chow_liu import learn_chow_liu, mutual_information
from posekit.places.evaluate import precision_recall
from posekit.places.fabmap import FabMap, FabMapConfig
from posekit.places.tfidf import TfIdf
from posekit.places.vocabulary import Vocabulary, build_vocabulary


def _correlated_words(rng, n=400):
    a = rng.random(n) < 0.4
    b = np.where(rng.random(n) < 0.9, a, ~a)  # b copies a 90 % of the time
    c = rng.random(n) < 0.3  # independent
    d = np.where(rng.random(n) < 0.95, c, ~c)
    return np.column_stack([a, b, c, d])


def test_mutual_information_known_values(rng):
    Z = _correlated_words(rng)
    mi = mutual_information(Z)
    # independent words: MI ~ 0; a perfect copy of a fair coin: ln 2
    assert mi[0, 2] < 0.01 and mi[1, 3] < 0.01
    coin = rng.random(2000) < 0.5
    assert mutual_information(np.column_stack([coin, coin]))[0, 1] == pytest.approx(np.log(2), abs=0.01)
    np.testing.assert_allclose(mi, mi.T)


def test_chow_liu_links_dependent_words(rng):
    tree = learn_chow_liu(_correlated_words(rng))
    parent = tree.parent
    edges = {frozenset((q, int(parent[q]))) for q in range(4) if parent[q] != q}
    assert frozenset((0, 1)) in edges and frozenset((2, 3)) in edges
    assert len(edges) == 3  # a spanning tree of 4 words
    # p(b = 1 | a = 1) is about 0.9 (smoothed 0.98 x + 0.01)
    q = 1 if parent[1] == 0 else 0
    assert tree.p_z_given_parent[q, 1] == pytest.approx(0.98 * 0.9 + 0.01, abs=0.05)
    with pytest.raises(DataError):
        learn_chow_liu(np.zeros((1, 4), dtype=bool))


def test_fabmap_recognises_a_revisited_place(rng):
    V = 200
    training = rng.random((40, V)) < 0.2
    tree = learn_chow_liu(training)
    places = rng.random((15, V)) < 0.2
    places[:, V // 2:] = False  # the places visited use the first half of the vocabulary
    for mode in ("chow_liu", "naive_bayes"):
        fab = FabMap(tree, training, FabMapConfig(mode=mode, exclude_recent=0))
        for z in places:
            fab.add(z)
        revisit = places[3].copy()
        flip = rng.choice(V, 3, replace=False)
        revisit[flip] = ~revisit[flip]  # a few detector errors
        post, p_new = fab.add(revisit)
        assert int(np.argmax(post)) == 3 and post[3] > 0.9
        elsewhere = rng.random(V) < 0.2
        elsewhere[: V // 2] = False  # somewhere never seen: words of the other half
        post, p_new = fab.add(elsewhere)
        assert p_new > 0.5 > post.max()


def test_fabmap_excludes_recent_places(rng):
    training = rng.random((10, 20)) < 0.3
    fab = FabMap(learn_chow_liu(training), training, FabMapConfig(exclude_recent=2))
    z = rng.random(20) < 0.3
    fab.add(z)
    post, p_new = fab.add(z)  # the same image right after: not a loop closure
    assert p_new == 1.0 and post.sum() == 0.0


def test_tfidf_scores():
    bags = np.array([[2.0, 0, 1, 0], [0, 1, 1, 0], [1, 1, 0, 3]])
    t = TfIdf(bags)
    v = t.vector(bags[0])
    assert np.abs(v).sum() == pytest.approx(1.0)
    assert t.score(v, v[None])[0] == pytest.approx(1.0)
    assert t.score(v, t.vector(np.array([0, 0, 0, 5.0]))[None])[0] == pytest.approx(0.0)


def test_precision_recall_known_answer():
    gt = np.zeros((4, 4), dtype=bool)
    gt[2, 0] = gt[3, 1] = True
    scores = np.zeros((4, 4))
    scores[2, 0] = 0.9  # correct
    scores[3, 0] = 0.8  # wrong (truth is 1)
    scores[1, 0] = 0.3  # wrong (no loop)
    curve = precision_recall(scores, gt)
    assert curve.recall_at_precision(1.0) == pytest.approx(0.5)
    np.testing.assert_allclose(curve.precision, [1.0, 0.5, 1 / 3])
    with pytest.raises(DataError):
        precision_recall(scores, np.zeros((3, 3), dtype=bool))


def test_vocabulary_round_trip_and_checks(tmp_path, rng):
    d = rng.normal(size=(300, 8)).astype(np.float32)
    vocab = build_vocabulary(d, 10, feature="sift", method="kmeans", seed=1)
    assert vocab.size == 10
    again = build_vocabulary(d, 10, feature="sift", method="kmeans", seed=1)
    np.testing.assert_array_equal(vocab.words, again.words)  # seeded: reproducible
    agg = build_vocabulary(d, 10, feature="sift", method="agglomerative")
    assert agg.size == 10
    tree = build_vocabulary(d, 37, feature="sift", method="hkmeans", seed=2)
    assert tree.size == 37
    # every descriptor is closer to its own word than the mean distance to the others
    words = tree.words[tree.quantize(d)]
    assert np.linalg.norm(d - words, axis=1).mean() < np.linalg.norm(d - d.mean(axis=0), axis=1).mean()
    vocab.save(tmp_path / "w.npz")
    back = Vocabulary.load(tmp_path / "w.npz", feature="sift")
    np.testing.assert_array_equal(back.quantize(d), vocab.quantize(d))
    with pytest.raises(FormatError, match="built from sift descriptors, but this run extracts surf"):
        Vocabulary.load(tmp_path / "w.npz", feature="surf")
    with pytest.raises(DataError, match="dimension 5"):
        vocab.quantize(np.zeros((3, 5)))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="bad.npz"):
        Vocabulary.load(tmp_path / "bad.npz")


def test_bad_images_and_ground_truth(tmp_path):
    from posekit.places.features import extract, read_gray
    from posekit.places.pipeline import read_ground_truth, sorted_images

    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(FormatError, match="empty.jpg: image file is empty"):
        read_gray(tmp_path / "empty.jpg")
    (tmp_path / "junk.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(FormatError, match="junk.png: not a readable image"):
        read_gray(tmp_path / "junk.png")
    flat = extract(np.full((48, 64), 128, np.uint8))  # no texture: no features, not a crash
    assert len(flat.descriptors) == 0
    tiny = extract(np.random.default_rng(0).integers(0, 255, (16, 32)).astype(np.uint8))  # upscaled, works
    assert tiny.keypoints_xy.shape[1] == 2
    np.save(tmp_path / "gt.npy", np.zeros((3, 3)))
    with pytest.raises(FormatError, match="3×3 but there are 5 images"):
        read_ground_truth(tmp_path / "gt.npy", 5)
    with pytest.raises(FormatError, match="holds no images"):
        sorted_images(_empty_dir(tmp_path))


def _empty_dir(tmp_path):
    d = tmp_path / "none"
    d.mkdir()
    return d


@pytest.mark.slow
def test_corridor_loop_real_images(shared_data):
    from posekit.places.pipeline import PlacesConfig, read_ground_truth, run_places, sorted_images

    folder = shared_data("places/rtabmap_corridor_loop")
    images = sorted_images(folder / "images")
    gt = read_ground_truth(folder / "samples_GT.bmp", len(images))
    assert len(images) == 84 and gt.sum() == 228
    result = run_places(images, images[:40], PlacesConfig(n_words=1000))
    accepted = np.zeros(len(images), dtype=bool)
    for c in result.closures:
        accepted[c["query"] - 1] |= c["accepted"]
        if c["accepted"]:
            assert gt[c["query"] - 1, c["match"] - 1], f"wrong closure accepted: {c}"
    assert not any(c["accepted"] and c["query"] == 17 and c["match"] == 5 for c in result.closures)
    curve = precision_recall(result.probabilities["fabmap_chow_liu"], gt, accepted=accepted)
    assert curve.recall_at_precision(1.0) >= 0.8
    # the Chow-Liu place model beats naive Bayes and TF-IDF here
    cl = precision_recall(result.probabilities["fabmap_chow_liu"], gt).recall_at_precision(1.0)
    nb = precision_recall(result.probabilities["fabmap_naive_bayes"], gt).recall_at_precision(1.0)
    tf = precision_recall(result.probabilities["tfidf"], gt).recall_at_precision(1.0)
    assert cl > nb and cl > tf


def test_keyframe_candidates_from_image_closures():
    from posekit.places.candidates import keyframe_candidates

    closures = [{"query": 5, "match": 1, "probability": 0.97, "accepted": True},
                {"query": 6, "match": 2, "probability": 0.6, "accepted": False},
                {"query": 7, "match": 3, "probability": 0.9, "accepted": True}]
    image_times = [0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0]
    keyframe_times = [0.1, 2.05, 9.9, 12.2]
    checked = []

    def verify(i, j):
        checked.append((i, j))
        return (i, j) == (2, 0), "icp"

    out = keyframe_candidates(closures, image_times, keyframe_times, max_time_difference=0.3, verify=verify)
    assert [(c.keyframe_query, c.keyframe_match) for c in out] == [(2, 0), (3, 1)]
    assert [c.verified for c in out] == [True, False] and checked == [(2, 0), (3, 1)]
    with pytest.raises(DataError):
        keyframe_candidates(closures, image_times, [1.0, 0.5])


@pytest.mark.slow
def test_places_cli(shared_data, tmp_path):
    import json

    from posekit.cli.main import main

    folder = shared_data("places/rtabmap_corridor_loop")
    rc = main(["-q", "places", str(folder / "images"), "--train-first", "20", "--words", "100", "--method",
               "naive_bayes", "--truth", str(folder / "samples_GT.bmp"), "--no-plot", "-o", str(tmp_path)])
    assert rc == 0
    run = tmp_path / "places" / "latest"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["words"] == 100 and "fabmap_naive_bayes + geometric check" in metrics["methods"]
    assert (run / "config.yml").exists() and (run / "closures.csv").exists() and not (run / "probabilities.png").exists()
