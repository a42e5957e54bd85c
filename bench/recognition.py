"""Recognition benchmarks (issue 7): the PCL milk scene (accuracy, time per stage), mOSD
segmentation precision/recall, processing speed side by side with Open3D (voxel grid,
normals, DBSCAN vs Euclidean clustering), training time on the LM-O meshes and recognition
of synthetic LM-O table scenes at the design's tilts.

Run: ``cd /work/main && .venv/bin/python -m bench.recognition [milk] [mosd] [peers] [frames] [lmo]``
(all parts by default; ``lmo`` is the slow one: it trains 8 objects × 80 views; ``frames`` alone
writes ``bench/out/recognition_frames.json``: issue 19, the milk scene in three sensor frames,
with Open3D's FPFH + RANSAC + ICP beside it when the peers extra is installed; ``lmo_bop``
alone writes ``bench/out/recognition_lmo_bop.json``: ADD(-S), MSSD and MSPD recall on the
rendered LM-O scenes).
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


def _frame_cases() -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]]:
    """(name, scene points, true T_scene_milk, sensor pose given) of the PCL milk scene in three
    frames: the camera's (+z), PCL's correspondence-grouping copy (turned 180° about x, every
    point at z < 0, axis auto-detected) and a world frame with the sensor pose given."""
    scene = read_pcd(data_file("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd")).xyz
    rotated = read_pcd(data_file("clouds/pcl_tutorials/correspondence_grouping/milk_cartoon_all_small_clorox.pcd")).xyz
    from posekit.geometry.so3 import so3_exp

    T_world_sensor = np.eye(4)
    T_world_sensor[:3, :3], T_world_sensor[:3, 3] = so3_exp(np.array([0.4, -1.9, 0.7])), [1.5, -0.3, 0.8]
    world = scene @ T_world_sensor[:3, :3].T + T_world_sensor[:3, 3]
    return [("camera frame, +z", scene, np.eye(4), None),
            ("turned 180° about x (PCL correspondence_grouping), -z auto", rotated, np.diag([1.0, -1, -1, 1]), None),
            ("world frame, --sensor-pose given", world, T_world_sensor, T_world_sensor)]


def _pose_errors(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1e3), _rot_err(T[:3, :3].T @ T_true[:3, :3])


def _open3d_fpfh_ransac_icp(o3d, model_xyz: np.ndarray, scene_xyz: np.ndarray, voxel: float = 0.005) -> np.ndarray:
    """Open3D's global registration (FPFH features + RANSAC on feature matches + point-to-plane
    ICP) of the model onto the whole scene: ``T_scene_model`` (4, 4)."""
    reg = o3d.pipelines.registration

    def prep(xyz):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[np.isfinite(xyz).all(1)]))
        pc = pc.voxel_down_sample(voxel)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        return pc, reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))

    (src, f_src), (dst, f_dst) = prep(model_xyz), prep(scene_xyz)
    ransac = reg.registration_ransac_based_on_feature_matching(
        src, dst, f_src, f_dst, True, 1.5 * voxel, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    icp = reg.registration_icp(src, dst, voxel, ransac.transformation, reg.TransformationEstimationPointToPlane())
    return np.asarray(icp.transformation)


def bench_frames(table: BenchTable) -> None:
    """Issue 19: the milk found in any sensor frame (posekit; Open3D FPFH + RANSAC + ICP beside it)."""
    model = read_pcd(data_file("clouds/pcl_test/milk.pcd"))
    db = train_database([ModelSource("milk", model)], TrainingConfig(level=1))
    try:
        o3d = optional_peer("open3d")
    except ImportError as exc:  # installed but unusable (a missing system library such as libusb)
        print(f"[peer 'open3d' cannot be imported: {exc}]", file=sys.stderr)
        o3d = None
    for name, xyz, T_true, sensor_pose in _frame_cases():
        c0, t0 = time.process_time(), time.perf_counter()
        r = recognize(xyz, db, RecognitionConfig(), sensor_pose=sensor_pose)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        milk = [d for d in r.detections if d.object_name == "milk"]
        te, re = _pose_errors(milk[0].T_camera_object, T_true) if milk else (float("nan"), float("nan"))
        table.add(f"milk in any frame: {name}", "posekit", {"median_s": wall, "runs": 1}, cpu_s=round(cpu, 3),
                  found=bool(milk), correct=bool(milk) and te <= 1.0 and re <= 0.5, t_err_mm=te, r_err_deg=re,
                  n_detections=len(r.detections), stages={k: round(v, 4) for k, v in r.timings.items()})
        if o3d is not None:
            c0, t0 = time.process_time(), time.perf_counter()
            T = _open3d_fpfh_ransac_icp(o3d, model.xyz, xyz)
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
            te, re = _pose_errors(T, T_true)
            table.add(f"milk in any frame: {name}", "open3d", {"median_s": wall, "runs": 1}, cpu_s=round(cpu, 3),
                      found=True, correct=te <= 1.0 and re <= 0.5, t_err_mm=te, r_err_deg=re,
                      method="FPFH + RANSAC + point-to-plane ICP, voxel 5 mm")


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


def bench_lmo_bop(table: BenchTable, tilts: tuple[float, ...] = (-45, -30, -15, 0, 15)) -> None:
    """Issue 19: BOP scores of the rendered LM-O table scenes (the 8 LM-O meshes, 80 views
    each; the 5 tilts of ``bench_lmo``, ESF with its settings): ADD(-S) recall at 0.1 d (BOP's
    rule), VSD, MSSD and MSPD average recall with the symmetries of ``models_info.json`` (an
    object with no correct detection within 5 cm scores an infinite error, VSD 1) and their
    mean, the BOP AR; the test depth is the rendered scene's, the model depth renders use
    300,000 surface samples per object; CPU per scene."""
    from posekit.apps.model_files import read_model
    from posekit.recognition.bop_metrics import (
        MSPD_THRESHOLDS_PX,
        MSSD_THRESHOLD_FRACTIONS,
        average_recall,
        mspd,
        mssd,
        render_model_depth,
        symmetry_transforms,
        vsd,
        vsd_average_recall,
    )
    from posekit.recognition.evaluate import add_error, adi_error, table_layout
    from posekit.recognition.scene_gen import render_scene, tilted_camera
    from posekit.recognition.views import sample_mesh_surface
    from posekit.types.cloud import TriangleMesh

    models = [read_model(data_file(f"objects/lmo/models/{o}.ply"), units="mm") for o in LMO_OBJECTS]
    db = train_database(models, TrainingConfig(level=1))
    meshes = {m.name: TriangleMesh(m.geometry.vertices * 0.001, m.geometry.faces) for m in models}
    info = _bop_models_info()
    syms = {n: symmetry_transforms(info[n]) for n in meshes}
    dense = {n: sample_mesh_surface(np.asarray(m.vertices), np.asarray(m.faces), 300_000, np.random.default_rng(0))[0]
             for n, m in meshes.items()}  # for the VSD depth renders (several samples per pixel)
    cfg = load_config(RecognitionConfig, {"matching": {"descriptor": "esf", "k": 10},
                                          "segmentation": {"plane_threshold": 0.005, "cluster_tolerance": 0.03},
                                          "verification": {"min_inlier_fraction": 0.5, "min_explained_fraction": 0.5}})
    K = np.array([[525.0, 0.0, 320.0], [0.0, 525.0, 240.0], [0.0, 0.0, 1.0]])  # render_scene's camera
    e_mssd, e_mspd, e_vsd, add_ok, cpus = [], [], [], 0, []
    for k, tilt in enumerate(tilts):
        sc = render_scene(table_layout(meshes), tilted_camera(tilt, distance=0.9), rng=np.random.default_rng([0, k]))
        c0 = time.process_time()
        r = recognize(sc.points, db, cfg)
        cpus.append(time.process_time() - c0)
        depth_test = sc.points[:, 2].reshape(sc.height, sc.width)
        for name, T_gt in sc.T_camera_object.items():
            v, d = np.asarray(meshes[name].vertices), info[name]["diameter"] * 1e-3
            near = [x for x in r.detections if x.object_name == name
                    and np.linalg.norm(x.T_camera_object[:3, 3] - T_gt[:3, 3]) < 0.05]
            if not near:
                e_mssd.append(np.inf)
                e_mspd.append(np.inf)
                e_vsd.append(np.ones(10))
                continue
            T = near[0].T_camera_object
            e_vsd.append(vsd(depth_test, render_model_depth(dense[name], T, K, sc.width, sc.height),
                             render_model_depth(dense[name], T_gt, K, sc.width, sc.height), K, d))
            e_mssd.append(mssd(v, T, T_gt, syms[name]) / d)
            e_mspd.append(mspd(v, K, T, T_gt, syms[name]) * 640 / sc.width)
            symmetric = any(key.startswith("symmetries") for key in info[name])
            add_ok += int((adi_error(v, T, T_gt) if symmetric else add_error(v, T, T_gt)) < 0.1 * d)
    n = len(e_mssd)
    ar_mssd, ar_mspd = average_recall(e_mssd, MSSD_THRESHOLD_FRACTIONS), average_recall(e_mspd, MSPD_THRESHOLDS_PX)
    ar_vsd = vsd_average_recall(e_vsd)
    table.add(f"LM-O rendered, {len(tilts)} tilts x 8 objects: BOP scores (esf)", "posekit",
              {"median_s": float("nan"), "runs": len(tilts)}, cpu_per_scene_median_s=round(float(np.median(cpus)), 3),
              add_s_01d_recall=round(add_ok / n, 3), ar_vsd=round(ar_vsd, 3), ar_mssd=round(ar_mssd, 3),
              ar_mspd=round(ar_mspd, 3), ar_bop=round((ar_vsd + ar_mssd + ar_mspd) / 3, 3), objects=n,
              anchor="PPF Vidal-Sensors18 on real LM-O (BOP'19): AR 0.582 -- real frames, not these renders")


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
    parts = argv or ["milk", "mosd", "peers", "frames", "lmo"]
    name = {("frames",): "recognition_frames", ("lmo_bop",): "recognition_lmo_bop"}.get(tuple(parts), "recognition")
    table = BenchTable(name, "issues 7, 19: global-descriptor recognition")
    for p in parts:
        {"milk": bench_milk, "mosd": bench_mosd, "peers": bench_peers, "frames": bench_frames, "lmo": bench_lmo,
         "lmo_bop": bench_lmo_bop}[p](table)
    table.finish()


if __name__ == "__main__":
    main(sys.argv[1:])
