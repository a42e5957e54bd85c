"""FAB-MAP loop-closure rows of the place recognition benchmark (issue 10).

    python -m bench.places --fabmap-loop    (adds these rows to bench/out/places.json)

1. rtabmap corridor loop (84 images, train on 1–40): recall at precision 1.0 for FAB-MAP with
   the Chow–Liu tree, FAB-MAP naive Bayes and TF-IDF, with and without the geometric check.
2. The cross-season / day–night sets (Nordland 64×32, Gardens Point 10 pairs) as reference
   images followed by query images (query k ↔ reference k): how little local features find.
3. Speed: FAB-MAP inference per new image against 1,000 places (excluding features), and a
   10k-word vocabulary from 100 images' descriptors.
"""

from __future__ import annotations

import time

import numpy as np

from bench.harness import BenchTable, data_file, time_call
from posekit.places.chow_liu import learn_chow_liu
from posekit.places.evaluate import precision_recall
from posekit.places.fabmap import FabMap, FabMapConfig
from posekit.places.pipeline import PlacesConfig, read_ground_truth, run_places, sorted_images
from posekit.places.vocabulary import build_vocabulary


def _accepted(result, n):
    acc = np.zeros(n, dtype=bool)
    for c in result.closures:
        acc[c["query"] - 1] |= c["accepted"]
    return acc


def corridor(table: BenchTable) -> None:
    folder = data_file("places/rtabmap_corridor_loop")
    images = sorted_images(folder / "images")
    gt = read_ground_truth(folder / "samples_GT.bmp", len(images))
    t0 = time.perf_counter()
    result = run_places(images, images[:40], PlacesConfig(n_words=1000))
    elapsed = time.perf_counter() - t0
    acc = _accepted(result, len(images))
    wrong = [c for c in result.closures if c["accepted"] and not gt[c["query"] - 1, c["match"] - 1]]
    for name, P in result.probabilities.items():
        table.add("corridor (train 1-40)", name, None, recall_at_p1=round(precision_recall(P, gt).recall_at_precision(1.0), 3))
    curve = precision_recall(result.probabilities["fabmap_chow_liu"], gt, accepted=acc)
    table.add("corridor (train 1-40)", "fabmap_chow_liu + geometric check", {"median_s": elapsed, "runs": 1},
              recall_at_p1=round(curve.recall_at_precision(1.0), 3), wrong_accepted=len(wrong),
              pair_17_5_accepted=any(c["accepted"] and c["query"] == 17 and c["match"] == 5 for c in result.closures),
              feature=result.feature, words=result.vocabulary.size)


def cross_condition(table: BenchTable, name: str, ref: list, query: list) -> None:
    images = ref + query
    n, m = len(images), len(ref)
    gt = np.zeros((n, n), dtype=bool)
    gt[np.arange(m, n), np.arange(len(query))] = True
    cfg = PlacesConfig(n_words=min(1000, 20 * m), fabmap=FabMapConfig(exclude_recent=0))
    t0 = time.perf_counter()
    result = run_places(images, ref, cfg)
    elapsed = time.perf_counter() - t0
    to_ref = [c for c in result.closures if c["accepted"] and c["query"] > m and c["match"] <= m]
    right = sum(1 for c in to_ref if c["match"] == c["query"] - m)
    for method, P in result.probabilities.items():
        P = P.copy()
        P[:, m:] = 0.0  # queries are matched against the reference images only
        curve = precision_recall(P, gt)
        best = np.argmax(P[m:], axis=1)
        top1 = float(np.mean(best == np.arange(len(query))))
        table.add(name, method, {"median_s": elapsed, "runs": 1}, recall_at_p1=round(curve.recall_at_precision(1.0), 3),
                  top1_accuracy=round(top1, 3),
                  accepted_query_to_ref=f"{right} right / {len(to_ref) - right} wrong" if method == "fabmap_chow_liu" else None)


def speed(table: BenchTable) -> None:
    rng = np.random.default_rng(0)
    V = 1000
    training = rng.random((100, V)) < 0.05
    tree = learn_chow_liu(training)
    fab = FabMap(tree, training, FabMapConfig(exclude_recent=0))
    for z in rng.random((1000, V)) < 0.05:
        fab.add_place(z)
    z = rng.random(V) < 0.05
    timing = time_call(lambda: _one(fab, z), repeat=20)
    table.add("FAB-MAP update vs 1,000 places (1k words)", "posekit", timing, target_s=0.05)
    descriptors = rng.normal(size=(100 * 500, 128)).astype(np.float32)  # 100 images x 500 SIFT descriptors
    timing = time_call(lambda: build_vocabulary(descriptors, 10000, feature="sift", method="hkmeans"), repeat=1,
                       warmup=0)
    table.add("10k-word vocabulary from 100 images (50k descriptors)", "posekit", timing, target_s=60.0)


def _one(fab: FabMap, z):
    post, _ = fab.add(z)
    fab.forget_last()
    return post


def add_rows(table: BenchTable) -> None:
    """Issue 10's rows: FAB-MAP loop closure on the corridor, cross-condition sets, FAB-MAP speed."""
    corridor(table)
    nord = data_file("places/nordland_64x32")
    summer = sorted_images(nord / "summer")[:200]
    winter = sorted_images(nord / "winter")[:200]
    cross_condition(table, "nordland 64x32 (200 summer refs, 200 winter queries)", summer, winter)
    gp = data_file("places/gardenspoint_10pairs")
    cross_condition(table, "gardens point (10 day refs, 10 night queries)", sorted_images(gp / "ref"),
                    sorted_images(gp / "query"))
    speed(table)
