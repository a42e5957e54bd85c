"""Whole-image place recognition on the shared sets: error bounds and the command end to end.

Measured with the defaults (bench/places.py has the full table): corridor as two traverses
fusion + SeqSLAM 15 recall@1 0.98, recall@100 %P 0.80; Nordland's first 200 frames HOG seq 0
recall@1 0.405, seq 15 0.645 (recall@100 %P 0.51).
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from posekit.places.image_set import read_image_set
from posekit.places.seqslam import SeqSlamConfig
from posekit.places.traverse import VprConfig, match_traverses
from posekit.places.vpr_metrics import truth_from_pairs, vpr_scores


def _corridor(shared_data):
    import cv2

    folder = shared_data("places/rtabmap_corridor_loop")
    images = read_image_set(folder / "images")
    gt = cv2.imread(str(folder / "samples_GT.bmp"), cv2.IMREAD_GRAYSCALE) > 0
    return folder, images, gt


def test_nordland_hog_and_sequences(shared_data):
    folder = shared_data("places/nordland_64x32")
    summer = read_image_set(folder / "summer").images[:200]
    winter = read_image_set(folder / "winter").images[:200]
    truth = truth_from_pairs(np.c_[np.arange(200), np.arange(200)], 200, 200, tolerance=2)
    single = vpr_scores(match_traverses(winter, summer, VprConfig(method="hog", seqslam=SeqSlamConfig(length=0)))
                        .similarity, truth)
    seq = vpr_scores(match_traverses(winter, summer, VprConfig(method="hog")).similarity, truth)
    assert single.recall_at[1] == pytest.approx(0.405, abs=0.03)
    assert seq.recall_at[1] == pytest.approx(0.645, abs=0.03) and seq.recall_at_100p > 0.45
    assert seq.recall_at[1] > single.recall_at[1] + 0.1  # sequences carry a season change


@pytest.mark.slow
def test_corridor_traverses_default_fusion(shared_data):
    _, images, gt = _corridor(shared_data)
    result = match_traverses(images.images[40:], images.images[:40])  # the defaults
    sc = vpr_scores(result.similarity, gt[40:, :40])
    assert set(result.raw) == {"hog", "cohog", "tfidf"}
    assert sc.recall_at[1] >= 0.95 and sc.recall_at_100p >= 0.75


def _two_folders(tmp_path, folder):
    ref, query = tmp_path / "ref", tmp_path / "query"
    ref.mkdir()
    query.mkdir()
    for k in range(1, 41):
        shutil.copy(folder / "images" / f"{k}.jpg", ref / f"{k}.jpg")
    for k in range(41, 85):
        shutil.copy(folder / "images" / f"{k}.jpg", query / f"{k - 40}.jpg")
    return ref, query


def test_places_cli_two_traverses(shared_data, tmp_path):
    from posekit.cli.main import main

    folder, _, gt = _corridor(shared_data)
    ref, query = _two_folders(tmp_path, folder)
    (query / "README.txt").write_text("not an image")
    (query / "45.jpg").write_bytes(b"\xff\xd8\xff\xe0 corrupt")  # skipped and counted; the truth has its row
    np.save(tmp_path / "truth_45.npy", np.vstack([gt[40:, :40], np.zeros((1, 40), dtype=bool)]))
    rc = main(["-q", "places", "--reference", str(ref), "--query", str(query), "--method", "hog",
               "--truth", str(tmp_path / "truth_45.npy"), "-o", str(tmp_path / "out")])
    assert rc == 0
    run = tmp_path / "out" / "places" / "latest"
    metrics = json.loads((run / "metrics.json").read_text())
    S = np.load(run / "similarity.npy", allow_pickle=False)
    assert S.shape == (44, 40) and metrics["mode"] == "traverses" and metrics["sequence"] == 15
    assert metrics["query_images"] == {"images": 44, "skipped": 1, "ignored": 1, "sizes": 1}
    again = vpr_scores(S, gt[40:, :40])
    assert metrics["scores"]["recall_at_1"] == pytest.approx(again.recall_at[1]) and again.recall_at[1] > 0.8
    lines = (run / "matches.csv").read_text().splitlines()
    assert lines[0].startswith("query,query_file,reference,reference_file,score,correct") and len(lines) == 45
    for name in ("config.yml", "status.json", "pr_curve.csv", "pr_curve.png", "similarity.png"):
        assert (run / name).exists(), name


def test_places_cli_bad_folders(shared_data, tmp_path, capsys):
    from posekit.cli.main import main

    folder, _, _ = _corridor(shared_data)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["-q", "places", "--reference", str(empty), "--query", str(empty), "-o", str(tmp_path)]) == 1
    assert "holds no image files" in capsys.readouterr().err
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(folder / "images" / "1.jpg", one / "1.jpg")
    assert main(["-q", "places", "--reference", str(one), "--query", str(one), "-o", str(tmp_path)]) == 1
    assert "at least 2" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "places", "--reference", str(one), "--method", "hog", "--sequence", "-1"])
    assert exit_info.value.code == 2
    assert main(["-q", "places", "--query", str(one), "-o", str(tmp_path)]) == 2
