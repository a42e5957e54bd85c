"""Whole-image place recognition: VPR scores, SeqSLAM, HOG, CoHOG, fusion, image sets, truth files."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.apps.places_truth import read_vpr_truth
from posekit.errors import ConfigError, DataError, FormatError
from posekit.places.cohog import CohogConfig, block_entropy, cohog_descriptors, cohog_similarity
from posekit.places.hog import HogConfig, hog_blocks, hog_descriptors
from posekit.places.image_set import read_image_set
from posekit.places.seqslam import SeqSlamConfig, contrast_normalise, seqslam_similarity
from posekit.places.similarity import cosine_similarity, fuse, zscore
from posekit.places.traverse import VprConfig, loop_candidates, match_traverses
from posekit.places.vpr_metrics import truth_from_pairs, vpr_scores


def test_vpr_scores_known_answer():
    # 4 queries, 4 references; query 3 has no true match
    S = np.array([[0.9, 0.1, 0.0, 0.0],   # right, confidence 0.9
                  [0.8, 0.2, 0.1, 0.0],   # wrong (truth: ref 1), ref 1 is second
                  [0.0, 0.1, 0.7, 0.0],   # right
                  [0.0, 0.0, 0.0, 0.6]])  # no true match: a false positive when accepted
    truth = np.zeros((4, 4), dtype=bool)
    truth[0, 0] = truth[1, 1] = truth[2, 2] = True
    sc = vpr_scores(S, truth, ks=(1, 2))
    assert sc.positives == 3
    assert sc.recall_at == {1: pytest.approx(2 / 3), 2: pytest.approx(1.0)}
    # sorted by confidence: 0.9 right, 0.8 wrong, 0.7 right, 0.6 wrong
    np.testing.assert_allclose(sc.precision, [1.0, 0.5, 2 / 3, 0.5])
    np.testing.assert_allclose(sc.recall, [1 / 3, 1 / 3, 2 / 3, 2 / 3])
    assert sc.recall_at_100p == pytest.approx(1 / 3)
    assert sc.auc_pr == pytest.approx(0.5 * (2 / 3 + 0.5) * (1 / 3))  # only one step has width
    assert list(sc.best) == [0, 0, 2, 3] and list(sc.correct) == [True, False, True, False]
    with pytest.raises(DataError):
        vpr_scores(S, np.zeros((4, 4), dtype=bool))
    with pytest.raises(DataError):
        vpr_scores(S, truth[:3])


def test_vpr_scores_ignore_nan_candidates():
    S = np.array([[np.nan, 0.2], [np.nan, np.nan]])
    truth = np.array([[True, False], [True, False]])
    sc = vpr_scores(S, truth)
    assert list(sc.best) == [1, -1] and sc.recall_at[1] == 0.0 and not sc.correct.any()


def test_truth_from_pairs_tolerance():
    t = truth_from_pairs(np.array([[0, 5], [1, 0]]), 2, 8, tolerance=2)
    assert list(np.flatnonzero(t[0])) == [3, 4, 5, 6, 7] and list(np.flatnonzero(t[1])) == [0, 1, 2]


def _diagonal_case(rng, n=120, signal=1.5):
    """Similarity = noise + a weak diagonal: single frames often fail, sequences should not."""
    S = rng.normal(size=(n, n)) + signal * np.eye(n)
    return S, truth_from_pairs(np.c_[np.arange(n), np.arange(n)], n, n, tolerance=0)


def test_seqslam_recovers_a_weak_diagonal(rng):
    S, truth = _diagonal_case(rng)
    single = vpr_scores(S, truth).recall_at[1]
    seq = vpr_scores(seqslam_similarity(S, SeqSlamConfig(length=10)), truth)
    assert single < 0.4 and seq.recall_at[1] > 0.9 and seq.recall_at_100p > 0.5
    np.testing.assert_array_equal(seqslam_similarity(S, SeqSlamConfig(length=0)), S)


def test_seqslam_finds_a_faster_route(rng):
    n_q, n_r = 60, 90  # the reference traverse was sampled 1.5x denser: reference = 1.5 query
    S = rng.normal(size=(n_q, n_r))
    match = np.round(1.5 * np.arange(n_q)).astype(int)
    S[np.arange(n_q), match] += 2.0
    truth = truth_from_pairs(np.c_[np.arange(n_q), match], n_q, n_r, tolerance=1)
    slow = vpr_scores(seqslam_similarity(S, SeqSlamConfig(length=10, v_min=0.8, v_max=1.0, n_velocities=2)), truth)
    fast = vpr_scores(seqslam_similarity(S, SeqSlamConfig(length=10, v_min=1.0, v_max=1.6, n_velocities=7)), truth)
    assert fast.recall_at[1] > 0.9 and slow.recall_at[1] < fast.recall_at[1] - 0.3


def test_seqslam_keeps_nan_and_normalises_constant_windows():
    S = np.ones((6, 6))
    S[:, :2] = np.nan
    D = contrast_normalise(-S, 2)
    assert np.isnan(D[:, :2]).all() and np.allclose(D[:, 2:], 0.0)
    out = seqslam_similarity(S, SeqSlamConfig(length=3))
    assert np.isnan(out[:, :2]).all() and np.isfinite(out[:, 2:]).all()
    with pytest.raises(ConfigError):
        SeqSlamConfig(length=3, v_min=2.0, v_max=1.0).check()


def _scene(rng, shift=0):
    """A textured 128x128 image; ``shift`` moves the content right by that many px."""
    base = (rng.random((16, 16)) * 255).astype(np.uint8)
    img = np.kron(base, np.ones((8, 8), dtype=np.uint8))
    return np.roll(img, shift, axis=1)


def test_hog_descriptor_shape_norm_and_identity(rng):
    cfg = HogConfig()
    a, b = _scene(rng), _scene(np.random.default_rng(1))
    d = hog_descriptors([a, b, a], cfg)
    assert d.shape == (3, 3 * 3 * 4 * 9)  # 32x32 px, 8 px cells, 2x2-cell blocks: 3x3 blocks of 36
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    S = cosine_similarity(d, d, center=False)
    assert S[0, 2] == pytest.approx(1.0, abs=1e-5) and S[0, 1] < 0.99
    with pytest.raises(ConfigError):
        HogConfig(width=30).check()


def test_hog_blocks_are_row_major():
    img = np.zeros((64, 64), dtype=np.uint8)
    img[36:44, 52:60] = 255  # a square inside cell (row 2, column 3) only
    blocks = hog_blocks(img, HogConfig(width=64, height=64, cell=16, block=1))
    energy = blocks.sum(axis=2)
    assert energy.shape == (4, 4) and np.unravel_index(np.argmax(energy), energy.shape) == (2, 3)
    assert energy[0, 0] == 0 and energy[0, 3] == 0 and energy[3, 0] == 0


def test_block_entropy_known_values():
    grey = np.zeros((32, 32), dtype=np.uint8)
    grey[:, 16:] = 255  # left cells one level, right cells another
    e = block_entropy(grey, 16, 1, 32)
    np.testing.assert_allclose(e, 0.0)
    e2 = block_entropy(grey, 16, 2, 32)
    assert e2.shape == (1, 1) and e2[0, 0] == pytest.approx(np.log(2))


def test_cohog_matches_shifted_views(rng):
    cfg = CohogConfig()
    bars = np.kron((rng.random((16, 4)) * 255).astype(np.uint8), np.ones((8, 32), dtype=np.uint8))
    place, other = bars, np.ascontiguousarray(bars.T)  # horizontal edges / vertical edges
    ref = cohog_descriptors([place, other], cfg)
    query = cohog_descriptors([np.roll(place, 16, axis=1), other], cfg)  # moved by one cell
    assert 0 < ref.selected.sum(axis=1).min() <= ref.selected.shape[1]
    S = cohog_similarity(query, ref, cfg)
    assert S[1, 1] == pytest.approx(1.0, abs=1e-5)  # the same image: every region finds itself
    assert S[0, 0] > S[0, 1] + 0.1 and S[1, 1] > S[1, 0] + 0.1


def test_zscore_and_fusion():
    a = np.array([[1.0, 2.0], [3.0, np.nan]])
    z = zscore(a)
    assert np.isnan(z[1, 1]) and np.nanmean(z) == pytest.approx(0) and np.nanstd(z) == pytest.approx(1)
    f = fuse({"x": a, "y": 10 * a})  # same ranking at another scale: fusion equals each z-score
    np.testing.assert_allclose(f, z)
    with pytest.raises(DataError):
        fuse({"x": a, "y": np.zeros((3, 3))})


def test_match_traverses_is_method_then_sequence(rng):
    refs = [_scene(np.random.default_rng(k)) for k in range(12)]
    queries = [np.clip(im.astype(int) + rng.integers(-20, 20, im.shape), 0, 255).astype(np.uint8) for im in refs]
    cfg = VprConfig(method="hog", seqslam=SeqSlamConfig(length=0))
    result = match_traverses(queries, refs, cfg)
    assert result.similarity.shape == (12, 12) and set(result.raw) == {"hog"}
    assert (np.argmax(result.similarity, axis=1) == np.arange(12)).all()
    seq = match_traverses(queries, refs, VprConfig(method="fusion", fusion=("hog", "cohog"),
                                                   seqslam=SeqSlamConfig(length=3)))
    np.testing.assert_allclose(seq.similarity, seqslam_similarity(fuse(seq.raw), SeqSlamConfig(length=3)))
    with pytest.raises(ConfigError):
        VprConfig(method="netvlad").check()
    assert loop_candidates(4, 1).sum() == 3  # (2, 0), (3, 0), (3, 1)


def _write(path, image):
    import cv2

    assert cv2.imwrite(str(path), image)


def test_image_set_bad_inputs(tmp_path, rng):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FormatError, match="no image files"):
        read_image_set(empty)
    folder = tmp_path / "mixed"
    folder.mkdir()
    _write(folder / "1.png", _scene(rng))
    with pytest.raises(FormatError, match="at least 2"):
        read_image_set(folder, minimum=2)
    _write(folder / "2.jpg", _scene(rng)[:64])  # another size
    (folder / "3.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")  # corrupt
    (folder / "4.jpg").write_bytes(b"")  # empty
    _write(folder / "10.png", _scene(rng))
    (folder / "notes.txt").write_text("not an image")
    s = read_image_set(folder, minimum=2)
    assert [p.name for p in s.paths] == ["1.png", "2.jpg", "10.png"] and list(s.numbers) == [1, 2, 5]
    assert s.counts() == {"images": 3, "skipped": 2, "ignored": 1, "sizes": 2}
    assert [r for _, r in s.skipped][1] == "empty file"


def test_read_vpr_truth_forms(tmp_path):
    aligned = read_vpr_truth("aligned", 3, 5, tolerance=1)
    assert aligned.shape == (3, 5) and list(np.flatnonzero(aligned[2])) == [1, 2, 3]
    csv = tmp_path / "pairs.csv"
    csv.write_text("# query,reference\nquery,reference\n1,4\n3,1,15\n")
    t = read_vpr_truth(csv, 3, 6, tolerance=0)
    assert list(zip(*np.nonzero(t))) == [(0, 3), (2, 0)]
    csv.write_text("1,4\n2,x\n")
    with pytest.raises(FormatError, match=":2:"):
        read_vpr_truth(csv, 3, 6)
    csv.write_text("query,reference\n1,4\nq3,r1\n")  # a later non-numeric line is an error, not a header
    with pytest.raises(FormatError, match=":3:"):
        read_vpr_truth(csv, 3, 6)
    np.save(tmp_path / "m.npy", np.eye(3))
    with pytest.raises(FormatError, match="3×3"):
        read_vpr_truth(tmp_path / "m.npy", 3, 4)
    with pytest.raises(FormatError):
        read_vpr_truth(tmp_path / "missing.csv", 3, 4)


def test_sparse_tfidf_equals_the_dbow2_score(rng):
    from posekit.places.bow_similarity import BowModel, tfidf_similarity
    from posekit.places.tfidf import TfIdf

    ref = rng.poisson(0.3, (30, 50)).astype(float)
    query = rng.poisson(0.3, (7, 50)).astype(float)
    query[0] = 0.0  # images without words: DBoW2 would score them 0.5 against everything
    ref[3] = 0.0
    tfidf = TfIdf(ref)
    vectors = np.stack([tfidf.vector(b) for b in ref])
    expected = np.stack([tfidf.score(tfidf.vector(b), vectors) for b in query])
    assert expected[0, 0] == pytest.approx(0.5) and expected[1, 3] == pytest.approx(0.5)  # (two empties: 1)
    got = tfidf_similarity(BowModel(query_bags=query, reference_bags=ref, words=50))
    expected[0] = 0.0
    expected[:, 3] = 0.0  # no words, no evidence
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_blank_images_give_no_bag_of_words_evidence():
    blank = [np.full((48, 64), 128, dtype=np.uint8) for _ in range(4)]
    for method in ("tfidf", "fabmap"):
        result = match_traverses(blank, blank, VprConfig(method=method, seqslam=SeqSlamConfig(length=0)))
        np.testing.assert_array_equal(result.similarity, 0.0)
    fused = match_traverses(blank, blank, VprConfig(seqslam=SeqSlamConfig(length=0)))
    assert np.isfinite(fused.similarity).all()


def test_seqslam_reverse_finds_a_backward_traverse(rng):
    n = 80
    S = rng.normal(size=(n, n))
    match = np.arange(n)[::-1]  # the query traverse runs the route backwards
    S[np.arange(n), match] += 1.5
    truth = truth_from_pairs(np.c_[np.arange(n), match], n, n, tolerance=0)
    forward = vpr_scores(seqslam_similarity(S, SeqSlamConfig(length=10)), truth)
    both = vpr_scores(seqslam_similarity(S, SeqSlamConfig(length=10, reverse=True)), truth)
    assert both.recall_at[1] > 0.9 and forward.recall_at[1] < 0.5


def test_loop_mode_rejects_aligned_truth(tmp_path):
    from posekit.apps.places_vpr import run_places_vpr

    with pytest.raises(ConfigError, match="loop mode"):
        run_places_vpr(tmp_path, truth="aligned", output=tmp_path / "results", plot=False)
