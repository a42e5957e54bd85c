"""Visual place recognition benchmark (issue 18; issue 10's FAB-MAP loop rows with ``--fabmap-loop``).

    OMP_NUM_THREADS=1 python -m bench.places

1. Every shared set, with the defaults of :class:`posekit.places.traverse.VprConfig` (one setting
   for all sets): recall@1, recall@5, recall@100 %P and AUC-PR of each method without sequence
   matching (``seq 0``), with the default SeqSLAM length, and of the default fusion with the
   precision gate (top 3 verified).  Sets: the RTAB-Map corridor as two traverses (images 1–40
   the reference, 41–84 the queries, ``samples_GT.bmp``), the same corridor as one loop sequence,
   Nordland 64×32 (1,000 summer references, 1,000 winter queries, frame-aligned ± 2), Gardens Point
   (10 day references, 10 night queries, pair i ↔ i, tolerance 0: the pairs are not a sequence).
2. Speed on one core: similarity per query against 1,000 places (features excluded), SeqSLAM
   per query, and feature extraction per 640×480 image, wall and CPU time.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

from bench.harness import BenchTable, data_file, time_call
from posekit.places.bow_similarity import BowModel, bow_model, local_features, tfidf_similarity
from posekit.places.cohog import cohog_descriptors, cohog_similarity
from posekit.places.hog import hog_descriptors
from posekit.places.image_set import read_image_set
from posekit.places.precision_gate import GateConfig, gate_matches
from posekit.places.seqslam import seqslam_similarity
from posekit.places.similarity import cosine_similarity, fuse, masked
from posekit.places.traverse import LocalFeatures, VprConfig, loop_candidates, similarity_matrix
from posekit.places.vpr_metrics import truth_from_pairs, vpr_scores

METHODS = ("hog", "cohog", "tfidf", "fabmap")


def _datasets():
    import cv2

    corridor = data_file("places/rtabmap_corridor_loop")
    images = read_image_set(corridor / "images").images
    gt = cv2.imread(str(corridor / "samples_GT.bmp"), cv2.IMREAD_GRAYSCALE) > 0
    yield "corridor traverses (40 ref, 44 query)", images[40:], images[:40], gt[40:, :40], None
    yield "corridor loop (84, one sequence)", images, images, gt, loop_candidates(84, VprConfig().exclude_recent)
    nord = data_file("places/nordland_64x32")
    summer, winter = read_image_set(nord / "summer").images, read_image_set(nord / "winter").images
    n = len(summer)
    yield ("nordland 64x32 (1000 summer ref, 1000 winter query)", winter, summer,
           truth_from_pairs(np.c_[np.arange(n), np.arange(n)], n, n, tolerance=2), None)
    gp = data_file("places/gardenspoint_10pairs")
    yield ("gardens point (10 day ref, 10 night query)", read_image_set(gp / "query").images,
           read_image_set(gp / "ref").images, np.eye(10, dtype=bool), None)


def _row(table: BenchTable, case: str, impl: str, S, truth, cpu: float | None = None, **extra) -> None:
    sc = vpr_scores(S, truth)
    table.add(case, impl, None, recall_at_1=round(sc.recall_at[1], 3), recall_at_5=round(sc.recall_at.get(5, 0), 3),
              recall_at_100p=round(sc.recall_at_100p, 3), auc_pr=round(sc.auc_pr, 3),
              cpu_s=None if cpu is None else round(cpu, 2), **extra)


def accuracy(table: BenchTable) -> None:
    cfg = VprConfig()
    length = cfg.seqslam.length
    for case, query, reference, truth, valid in _datasets():
        features = LocalFeatures(query, reference, cfg, query is reference)
        raw, cpu = {}, {}
        for method in METHODS:
            t0 = time.process_time()
            raw[method] = similarity_matrix(method, query, reference, cfg, valid, features=features)
            cpu[method] = time.process_time() - t0
        for method in METHODS:
            _row(table, case, f"{method} seq 0", raw[method], truth, cpu[method])
            _row(table, case, f"{method} seq {length}", masked(seqslam_similarity(raw[method], cfg.seqslam), valid),
                 truth)
        fused = masked(fuse({m: raw[m] for m in cfg.fusion}), valid)
        _row(table, case, f"fusion ({'+'.join(cfg.fusion)}) seq 0", fused, truth)
        for other in (5, 10, 20):  # the sequence lengths the default was chosen among
            sweep = masked(seqslam_similarity(fused, replace(cfg.seqslam, length=other)), valid)
            _row(table, case, f"fusion seq {other}", sweep, truth)
        final = masked(seqslam_similarity(fused, cfg.seqslam), valid)
        _row(table, case, f"fusion seq {length} (default)", final, truth)
        fq, fr = features.get()
        t0 = time.process_time()
        gate = gate_matches(final, fq, fr, GateConfig(top_k=3))
        _row(table, case, f"fusion seq {length} + gate top 3", gate.similarity, truth, time.process_time() - t0,
             verified=int((gate.match >= 0).sum()))


def _cpu_per(fn, n: int, repeat: int = 3) -> dict:
    timing = time_call(fn, repeat=repeat, warmup=1)
    t0 = time.process_time()
    fn()
    cpu = time.process_time() - t0
    return {"median_s": timing["median_s"] / n, "runs": timing["runs"], "cpu_s": cpu / n}


def speed(table: BenchTable) -> None:
    import cv2

    cfg = VprConfig()
    nord = data_file("places/nordland_64x32")
    reference = read_image_set(nord / "summer").images[:1000]
    queries = read_image_set(nord / "winter").images[:100]
    hr, hq = hog_descriptors(reference, cfg.hog), hog_descriptors(queries, cfg.hog)
    table.add("similarity per query vs 1,000 places", "hog (matrix product)",
              _cpu_per(lambda: cosine_similarity(hq, hr), len(hq)), target_s=0.05)
    cr, cq = cohog_descriptors(reference, cfg.cohog), cohog_descriptors(queries[:20], cfg.cohog)
    table.add("similarity per query vs 1,000 places", "cohog (region products)",
              _cpu_per(lambda: cohog_similarity(cq, cr, cfg.cohog), len(cq), repeat=2), target_s=0.05)
    fq, fr = LocalFeatures(queries, reference, cfg, False).get()
    model = bow_model(fq, fr, cfg.bow)
    assert model is not None, "Nordland's summer frames hold local features"
    table.add("similarity per query vs 1,000 places", "tfidf (sparse L1, vocabulary excluded)",
              _cpu_per(lambda: tfidf_similarity(model), len(queries)), target_s=0.05)
    S = np.random.default_rng(0).random((1000, 1000))
    table.add("SeqSLAM per query vs 1,000 places", f"length {cfg.seqslam.length}",
              _cpu_per(lambda: seqslam_similarity(S, cfg.seqslam), 1000, repeat=2), target_s=0.05)

    model20 = BowModel(query_bags=model.query_bags[:20], reference_bags=model.reference_bags, words=model.words)

    def default_fusion():
        raw = {"hog": cosine_similarity(hq[:20], hr), "cohog": cohog_similarity(cq, cr, cfg.cohog),
               "tfidf": tfidf_similarity(model20)}
        return seqslam_similarity(fuse(raw), cfg.seqslam)

    table.add("similarity per query vs 1,000 places", f"default: fusion + SeqSLAM {cfg.seqslam.length} "
                                                      "(features excluded)",
              _cpu_per(default_fusion, 20, repeat=2), target_s=0.05)
    corridor = read_image_set(data_file("places/rtabmap_corridor_loop") / "images").images[:10]
    images = [cv2.resize(im, (640, 480)) for im in corridor]
    table.add("features per 640x480 image", "hog", _cpu_per(lambda: hog_descriptors(images, cfg.hog), len(images)))
    table.add("features per 640x480 image", "cohog",
              _cpu_per(lambda: cohog_descriptors(images, cfg.cohog), len(images)))
    table.add("features per 640x480 image", "sift (tfidf, fabmap, gate)",
              _cpu_per(lambda: local_features(images, cfg.bow.features), len(images), repeat=1))


def main() -> None:
    table = BenchTable("places", description="visual place recognition, default settings on every shared set "
                                             "(issue 18)")
    accuracy(table)
    speed(table)
    if "--fabmap-loop" in sys.argv:
        from bench import places_fabmap

        places_fabmap.add_rows(table)
    table.finish()


if __name__ == "__main__":
    main()
