"""Recognition benchmarks (issue 7): the PCL milk scene (accuracy, time per stage), mOSD
segmentation precision/recall, processing speed side by side with Open3D (voxel grid,
normals, DBSCAN vs Euclidean clustering), training time on the LM-O meshes and recognition
of synthetic LM-O table scenes at the design's tilts.

Run: ``cd /work/main && .venv/bin/python -m bench.recognition [milk] [mosd] [peers] [lmo]``
(all parts by default; ``lmo`` is the slow one: it trains 8 objects × 80 views).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys
import time

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer, time_call
from posekit.config import load_config
from posekit.io.pcd import read_pcd
from posekit.recognition.clustering import euclidean_clusters
from posekit.recognition.filters import voxel_grid
from posekit.recognition.normals import estimate_normals
from posekit.recognition.pipeline_config import RecognitionConfig, SegmentationConfig, TrainingConfig
from posekit.recognition.recognize import recognize
from posekit.recognition.segment import segment_scene
from posekit.recognition.train import ModelSource, train_database


def _rot_err(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def bench_milk(table: BenchTable) -> None:
    model = read_pcd(data_file("clouds/pcl_test/milk.pcd"))
    scene = read_pcd(data_file("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"))
    t0 = time.perf_counter()
    db = train_database([ModelSource("milk", model)], TrainingConfig(level=1))
    train_s = time.perf_counter() - t0
    table.add("milk train (80 views)", "posekit", {"median_s": train_s, "runs": 1})
    for desc in ("esf", "vfh"):
        cfg = load_config(RecognitionConfig, {"matching": {"descriptor": desc}})
        res = {}

        def run(res=res, cfg=cfg):
            res["r"] = recognize(scene.xyz, db, cfg)

        timing = time_call(run, repeat=3, warmup=1)
        c0 = time.process_time()
        run()
        cpu_s = time.process_time() - c0
        r = res["r"]
        milk = [d for d in r.detections if d.object_name == "milk"]
        T = milk[0].T_camera_object if milk else np.full((4, 4), np.nan)
        table.add(f"milk recognize 640x480 ({desc})", "posekit", timing, target_s=0.5, cpu_s=round(cpu_s, 3),
                  load_avg=round(os.getloadavg()[0], 2),
                  found=bool(milk), n_detections=len(r.detections), t_err_mm=float(np.linalg.norm(T[:3, 3]) * 1e3),
                  r_err_deg=_rot_err(T[:3, :3]) if milk else float("nan"),
                  stages={k: round(v, 4) for k, v in r.timings.items()})


def _mosd_eval(path, cfg):
    from scipy.spatial import cKDTree

    cloud = read_pcd(path)
    ok = cloud.finite_mask()
    xyz, lab = cloud.xyz[ok], cloud.labels[ok].astype(int)
    t0 = time.perf_counter()
    seg = segment_scene(xyz, cfg, np.random.default_rng(0))
    dt = time.perf_counter() - t0
    _, rows = cKDTree(xyz).query(seg.object_points)
    table_left = float((lab[rows] < 20).sum() / max((lab < 20).sum() - (lab == 0).sum(), 1))
    out = []
    for part in sorted(set(lab[lab >= 20])):  # per labelled part (mOSD: disjoint parts differ)
        gt = lab == part
        best = max(seg.clusters, key=lambda c: (lab[rows[c]] == part).sum()) if seg.clusters else None
        tp = int((lab[rows[best]] == part).sum()) if best is not None else 0
        out.append((int(part), tp / len(best) if best is not None else 0.0, tp / gt.sum()))
    return dt, len(seg.clusters), table_left, out


def bench_mosd(table: BenchTable) -> None:
    cfg = SegmentationConfig(plane_threshold=0.01, cluster_tolerance=0.01, min_cluster_size=300, max_cluster_size=None)
    for name in ("test/test0", "test/test16", "test/test24", "learn/learn0", "learn/learn33"):
        dt, n, left, parts = _mosd_eval(data_file(f"clouds/mosd/{name}.pcd"), cfg)
        table.add(f"mOSD {name} segmentation", "posekit", {"median_s": dt, "runs": 1}, clusters=n,
                  n_parts=len(parts), table_points_left=round(left, 4),
                  precision=[round(p, 3) for _, p, _ in parts], recall=[round(r, 3) for _, _, r in parts])


def bench_peers(table: BenchTable) -> None:
    scene = read_pcd(data_file("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"))
    xyz = scene.xyz[scene.finite_mask()]
    o3d = optional_peer("open3d")
    vox, _ = voxel_grid(xyz, 0.005)
    table.add("voxel grid 5 mm (307k pts)", "posekit", time_call(lambda: voxel_grid(xyz, 0.005)), n_out=len(vox))
    table.add("normals k=15 (voxelised)", "posekit", time_call(lambda: estimate_normals(vox, k=15)), n=len(vox))
    seg = segment_scene(vox, SegmentationConfig(), np.random.default_rng(0))
    obj = seg.object_points
    cl, _ = euclidean_clusters(obj, 0.02, min_size=100)
    table.add("euclidean clusters 2 cm", "posekit", time_call(lambda: euclidean_clusters(obj, 0.02, min_size=100)),
              n_clusters=len(cl))
    if o3d is not None:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        table.add("voxel grid 5 mm (307k pts)", "open3d", time_call(lambda: pc.voxel_down_sample(0.005)),
                  n_out=len(pc.voxel_down_sample(0.005).points))
        pv = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vox))
        table.add("normals k=15 (voxelised)", "open3d",
                  time_call(lambda: pv.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(15))), n=len(vox))
        po = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obj))
        labels = np.asarray(po.cluster_dbscan(0.02, 1))
        sizes = np.bincount(labels[labels >= 0])
        table.add("euclidean clusters 2 cm", "open3d", time_call(lambda: po.cluster_dbscan(0.02, 1)),
                  n_clusters=int((sizes >= 100).sum()), note="DBSCAN min_points=1 == Euclidean clustering")


LMO_OBJECTS = ("obj_000001", "obj_000005", "obj_000006", "obj_000008", "obj_000009", "obj_000010",
               "obj_000011", "obj_000012")


def _bop_models_info() -> dict[str, dict]:
    import json

    info = json.loads(data_file("objects/lmo/models/models_info.json").read_text())
    return {f"obj_{int(k):06d}": v for k, v in info.items()}


def bench_lmo(table: BenchTable) -> None:
    """Train the 8 LM-O objects (80 views each), then recognise the 5 tilted table scenes with
    each descriptor. Scores: ``correct`` (the detection nearest each object, within 5 cm, names
    it), ADD / ADI below 0.1 × the database diameter (``evaluate_tilts``), and ``add_s_bop``:
    BOP's rule — ADI for the objects models_info.json marks symmetric (eggbox, glue), ADD for
    the others, below 0.1 × BOP's diameter (the largest vertex distance). Times per scene: wall
    and CPU (process time) of ``recognize`` alone -- the least of three runs, and the first --
    with the load average, and the median over the scenes of each stage's wall time. Then the same
    tilts on two held-out layouts (:func:`_other_layout`), a check that the settings were
    not fitted to the five scenes above."""
    import posekit.recognition.evaluate as ev_mod
    from posekit.apps.model_files import read_model

    models = [read_model(data_file(f"objects/lmo/models/{o}.ply"), units="mm") for o in LMO_OBJECTS]
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    db = train_database(models, TrainingConfig(level=1))
    table.add("train 8 LM-O objects x 80 views", "posekit", {"median_s": time.perf_counter() - t0, "runs": 1},
              target_s=60.0, n_views=db.n_views, cpu_s=round(time.process_time() - c0, 1),
              load_avg=f"{load0:.2f}/{os.getloadavg()[0]:.2f}")
    # what training left on the heap is frozen out of the garbage collector, so that the
    # recognition times below are those of a process that loaded the database (posekit
    # recognize), not of one whose every collection also walks the training's leftovers
    import gc

    gc.collect()
    gc.freeze()
    from posekit.types.cloud import TriangleMesh

    meshes = {m.name: TriangleMesh(m.geometry.vertices * 0.001, m.geometry.faces) for m in models}
    info = _bop_models_info()
    cpu: list[float] = []
    cpu_first: list[float] = []
    plain = ev_mod.recognize

    stages: list[dict[str, float]] = []

    def timed(*args, **kwargs):  # CPU time of recognize alone (the wall time is evaluate's)
        out, least, first = _least_of_three(plain, *args, **kwargs)
        cpu.append(least)
        cpu_first.append(first)
        stages.append(out.timings)  # wall time per stage of the last run
        return out

    held_out = _held_out_scenes(meshes)
    ev_mod.recognize = timed
    try:
        for desc in ("esf", "vfh", "cvfh"):
            cpu.clear()
            cpu_first.clear()
            stages.clear()
            load0 = os.getloadavg()[0]
            cfg = load_config(RecognitionConfig, {"matching": {"descriptor": desc, "k": 10},
                                                  "segmentation": {"plane_threshold": 0.005,
                                                                   "cluster_tolerance": 0.03},
                                                  "verification": {"min_inlier_fraction": 0.5,
                                                                   "min_explained_fraction": 0.5}})
            ev = ev_mod.evaluate_tilts(meshes, db, cfg)
            add_s = _bop_add_s(ev, info)
            table.add(f"LM-O synthetic 5 tilts ({desc})", "posekit",
                      {"median_s": float(np.median(ev.times)), "runs": len(ev.times)}, target_s=0.5,
                      cpu_s=round(float(np.median(cpu)), 3), cpu_per_scene_s=[round(c, 3) for c in cpu],
                      cpu_first_run_s=[round(c, 3) for c in cpu_first],
                      stage_median_s={k: round(float(np.median([st.get(k, 0.0) for st in stages])), 3)
                                      for k in dict.fromkeys(k for st in stages for k in st)},
                      load_avg=f"{load0:.2f}/{os.getloadavg()[0]:.2f}",
                      correct=f"{ev.n_correct}/{ev.n_scenes_objects}",
                      add_01d=f"{ev.n_add_ok}/{ev.n_scenes_objects}",
                      adi_01d=f"{ev.n_adi_ok}/{ev.n_scenes_objects}",
                      add_s_bop=f"{add_s}/{ev.n_scenes_objects}",
                      mean_add_mm={n: round(1e3 * float(np.mean(v)), 2) for n, v in ev.add.items() if v},
                      confusion=ev.confusion)
            _lmo_other_layouts(table, held_out, meshes, db, cfg, desc, info)
    finally:
        ev_mod.recognize = plain


def _other_layout(meshes: dict, variant: int) -> list:
    """A held-out arrangement of the same objects (not the one the pipeline was developed
    on): another order on a 0.28 m grid, other yaws (1.1 rad × index + 0.3 × variant)."""
    from posekit.recognition.scene_gen import SceneObject

    names = list(meshes)[::-1] if variant == 1 else list(meshes)[3:] + list(meshes)[:3]
    out = []
    for i, name in enumerate(names):
        a = 1.1 * i + 0.3 * variant
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = [(i % 4 - 1.5) * 0.28, (0.5 - i // 4) * 0.28, -np.asarray(meshes[name].vertices)[:, 2].min()]
        out.append(SceneObject(name, meshes[name], T))
    return out


def _held_out_scenes(meshes: dict) -> list:
    """The held-out scenes: both layouts at the five tilts (noise seeds ``(7 + variant, k)``)."""
    from posekit.recognition.scene_gen import render_scene, tilted_camera

    return [render_scene(_other_layout(meshes, variant), tilted_camera(tilt, distance=0.9),
                         rng=np.random.default_rng([7 + variant, k]))
            for variant in (1, 2) for k, tilt in enumerate((-45, -30, -15, 0, 15))]


def _lmo_other_layouts(table: BenchTable, scenes: list, meshes: dict, db, cfg, desc: str, info: dict) -> None:
    """Recognise the held-out scenes: correct / ADD / ADD(-S) as for the main scenes."""
    import posekit.recognition.evaluate as ev_mod

    verts = {n: np.asarray(m.vertices) for n, m in meshes.items()}
    diam = {o["name"]: o["diameter_m"] for o in db.objects}
    scores = []
    for sc in scenes:
        r, least, _ = _least_of_three(recognize, sc.points, db, cfg)
        scores.append({"time_s": least,
                       "objects": ev_mod.score_detections(r.detections, sc.T_camera_object, verts, diam)})
    ev = ev_mod.merge_scene_scores(list(meshes), scores)
    n = ev.n_scenes_objects
    table.add(f"LM-O held-out layouts, 10 scenes ({desc})", "posekit",
              {"median_s": float(np.median(ev.times)), "runs": len(ev.times)},
              cpu_s=round(float(np.median(ev.times)), 3), correct=f"{ev.n_correct}/{n}",
              add_01d=f"{ev.n_add_ok}/{n}", add_s_bop=f"{_bop_add_s(ev, info)}/{n}")


def _least_of_three(fn, *args, **kwargs):
    """``(result, least, first)``: ``fn``'s result and the least and the first CPU time (s) of
    three runs -- the least is the usual estimate of the cost itself on a machine whose other
    work only ever adds to it (the result is the same each time)."""
    runs = []
    for _ in range(3):
        c = time.process_time()
        out = fn(*args, **kwargs)
        runs.append(time.process_time() - c)
    return out, min(runs), runs[0]


def _bop_add_s(ev, info: dict) -> int:
    """Correct poses by BOP's rule: ADI for the objects ``models_info.json`` marks symmetric,
    ADD for the others, below 0.1 × BOP's diameter."""
    ok = 0
    for name in ev.names:
        sym = any(k.startswith("symmetries") for k in info[name])
        errs = ev.adi[name] if sym else ev.add[name]
        ok += sum(e < 0.1 * info[name]["diameter"] * 1e-3 for e in errs)
    return ok


def main(argv: list[str]) -> None:
    parts = argv or ["milk", "mosd", "peers", "lmo"]
    table = BenchTable("recognition", "issue 7: global-descriptor recognition")
    for p in parts:
        {"milk": bench_milk, "mosd": bench_mosd, "peers": bench_peers, "lmo": bench_lmo}[p](table)
    table.finish()


if __name__ == "__main__":
    main(sys.argv[1:])
