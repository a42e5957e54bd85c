"""Object pose (issue 9): generated scenes with ground truth, distractors, real mOSD scenes.

Run: ``cd /work/main && OMP_NUM_THREADS=1 .venv/bin/python -m bench.objpose [--scenes 10] [--skip-mosd]``
(``--only-real-frames``: only section 5, written to ``bench/out/objpose_real_frames.json``)

Times are wall clock (``median_s``) and the process CPU time (``cpu_median_s``); the load
average of the machine at the start and end of the run is in the ``machine load`` row.

1. Generated scenes (640x480, box 0.19x0.26x0.075 m + open cup r 4 cm h 10 cm, rocks, every
   other scene with an occluding rock): colour models trained on 2 separate scenes, per-pixel
   Lab segmentation, Scaling Series + ICP + validation; position / heading errors (box: yaw
   modulo its 180° symmetry; cup: axis tilt, spin about the axis reported separately), time
   per pose, segmentation time and F1; the CRF weights learned by the structured SVM (default)
   and by the logistic fit, side by side (F1, training time).
2. Distractors: wrong shape (cup points with the box model, box points with the cup model,
   a blue bag with the box model, rock clutter with both), wrong colour (a blue box under the
   yellow colour model): false-positive rate of the validation.
3. mOSD (real Kinect): per-point colour segmentation scored on the labels (colour model
   trained on learn0 + learn33), and per labelled object a box, a closed cylinder and an open
   cup fitted (sizes from the labelled points and the table plane, pose by the Scaling Series +
   ICP; a cylinder's radius is then re-measured about the fitted axis and the pose re-run), the
   validated one with the highest on-surface fraction kept: fraction of the object's points
   within 1 cm of its surface.
4. Multi-view: each generated scene seen from three camera headings at known poses, colour
   segmentation per view plus a false detection injected into one view; the views fused into
   candidates on the ground map, a pose per candidate checked against the other views:
   candidates found / false, world position and heading errors, time per object.
5. Real frames at sensor rate (issue 19): every mOSD box of at least 5,000 points (640x480
   Kinect), the sized box analytic and as a mesh (distance field vs. a k-d tree per point, the
   lookup before): CPU per pose and per stage, points within 1 cm, the mesh pose's offset from
   the analytic box's.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench.harness import BenchTable, data_file
from posekit.objpose.crf_learning import UnaryWeights
from posekit.objpose.metrics import pose_errors
from posekit.objpose.models import BoxModel, CylinderModel, PointModel
from posekit.objpose.multiview import View, estimate_poses_multiview
from posekit.objpose.pipeline import PoseConfig, estimate_pose, estimate_pose_from_points
from posekit.objpose.scene_gen import Ellipsoid, generate_scene
from posekit.objpose.segmentation import ColourModel, segment, segmentation_scores
from posekit.objpose.sizing import plane_frame, size_models_on_plane
from posekit.objpose.validation import surface_fraction

BOX = BoxModel((0.19, 0.26, 0.075))
CUP = CylinderModel(0.04, 0.1, closed_top=False)
YELLOW, RED, BLUE = (0.95, 0.85, 0.1), (0.9, 0.2, 0.1), (0.1, 0.2, 0.8)


def _objects(rng, extra=()):
    return [("battery", BOX, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.05), rng.uniform(-3, 3), YELLOW),
            ("cup", CUP, rng.uniform(0.12, 0.2), rng.uniform(0.1, 0.18), rng.uniform(-3, 3), RED), *extra]


def _scene(rng, occluder, extra=()):
    return generate_scene(_objects(rng, extra), occluder=occluder, rng=rng)


def _timed(fn, *args, **kwargs):
    """``(result, wall s, cpu s)`` of ``fn(*args, **kwargs)``."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0, time.process_time() - c0


def _times(wall, cpu) -> dict:
    return {"median_s": float(np.median(wall)), "mean_s": float(np.mean(wall)),
            "cpu_median_s": float(np.median(cpu)), "cpu_mean_s": float(np.mean(cpu))}


def generated(table: BenchTable, n_scenes: int, rng) -> None:
    train = [_scene(rng, False) for _ in range(2)]
    colours = {n: ColourModel.fit([s.rgb for s in train], [s.labels == k + 1 for s in train], name=n)
               for k, n in enumerate(["battery", "cup"])}
    learned = {}
    for method in ("ssvm", "logistic"):
        w, wall, cpu = _timed(UnaryWeights.fit, [s.rgb for s in train], [s.labels == 1 for s in train],
                              colours["battery"], method=method)
        learned[method] = (w, wall, cpu)
    learned_f1: dict[str, list] = {m: [] for m in learned}
    learned_t: dict[str, list] = {m: [] for m in learned}
    errs: dict[str, list] = {"battery": [], "cup": []}
    seg_t, seg_c, seg_f1, seg_f1_crf, crf_t, crf_c = [], [], {"battery": [], "cup": []}, [], [], []
    for i in range(n_scenes):
        s = _scene(rng, occluder=(i % 2 == 1))
        up = np.linalg.inv(s.T_world_camera)[:3, :3] @ [0, 0, 1.0]
        for k, (name, model) in enumerate([("battery", BOX), ("cup", CUP)]):
            mask, wall, cpu = _timed(segment, s.rgb, colours[name])
            seg_t.append(wall)
            seg_c.append(cpu)
            seg_f1[name].append(segmentation_scores(mask, s.labels == k + 1)["f1"])
            if k == 0 and i < 4:
                crf, wall, cpu = _timed(segment, s.rgb, colours[name], crf_weight=2.0)
                crf_t.append(wall)
                crf_c.append(cpu)
                seg_f1_crf.append(segmentation_scores(crf, s.labels == k + 1)["f1"])
                for method, (w, _, _) in learned.items():
                    lm, wall, cpu = _timed(w.segment, s.rgb, colours[name])
                    learned_t[method].append((wall, cpu))
                    learned_f1[method].append(segmentation_scores(lm, s.labels == k + 1)["f1"])
            res, wall, cpu = _timed(estimate_pose, model, s.depth, mask, s.camera, rng=np.random.default_rng(i))
            if res.T_camera_model is None:
                errs[name].append((np.nan, np.nan, np.nan, wall, cpu, False))
                continue
            e = pose_errors(model, res.T_camera_model, s.T_camera_model(k), up_camera=up)
            errs[name].append((e["position_m"], e["heading_deg"], e.get("spin_deg", np.nan), wall, cpu, res.valid))
    for name, rows in errs.items():
        a = np.array(rows, dtype=float)
        ok = a[:, 5] > 0
        table.add(f"generated {name} ({len(a)} scenes)", "posekit", _times(a[:, 3], a[:, 4]), target_s=0.5,
                  valid=int(ok.sum()), mean_position_mm=float(np.nanmean(a[ok, 0]) * 1000),
                  max_position_mm=float(np.nanmax(a[ok, 0]) * 1000), mean_heading_deg=float(np.nanmean(a[ok, 1])),
                  max_heading_deg=float(np.nanmax(a[ok, 1])),
                  mean_abs_spin_deg=float(np.nanmean(np.abs(a[ok, 2]))) if name == "cup" else None,
                  seg_f1=float(np.mean(seg_f1[name])))
    table.add("segmentation 640x480 per-pixel", "posekit", _times(seg_t, seg_c), target_s=0.3)
    table.add("segmentation 640x480 graph-cut CRF (w_V 2)", "posekit", _times(crf_t, crf_c), target_s=0.3,
              seg_f1=float(np.mean(seg_f1_crf)))
    for method, (w, fit_wall, fit_cpu) in learned.items():
        t = np.array(learned_t[method])
        label = "structured SVM, default" if method == "ssvm" else "logistic w_D, w_V by F1"
        table.add(f"segmentation 640x480 learned CRF ({label})", method, _times(t[:, 0], t[:, 1]), target_s=0.3,
                  seg_f1=float(np.mean(learned_f1[method])), min_seg_f1=float(np.min(learned_f1[method])),
                  w_V=w.pairwise, train_wall_s=fit_wall, train_cpu_s=fit_cpu)


def distractors(table: BenchTable, n_scenes: int, rng) -> None:
    accepted, trials = 0, 0
    kinds: dict[str, list[bool]] = {}
    for i in range(n_scenes):
        bag = ("bag", Ellipsoid((rng.uniform(0.08, 0.13), rng.uniform(0.07, 0.1), rng.uniform(0.05, 0.08))),
               rng.uniform(-0.2, -0.1), rng.uniform(0.1, 0.2), rng.uniform(-3, 3), BLUE)
        s = _scene(rng, occluder=False, extra=[bag])
        cases = [("cup points, box model", BOX, s.labels == 2), ("box points, cup model", CUP, s.labels == 1),
                 ("blue bag, box model", BOX, s.labels == 3), ("blue bag, cup model", CUP, s.labels == 3)]
        for name, model, mask in cases:
            if mask.sum() < 50:
                continue
            res = estimate_pose(model, s.depth, mask, s.camera, rng=np.random.default_rng(i))
            kinds.setdefault(name, []).append(res.valid)
    # wrong colour: a blue box under a yellow colour model
    train = [_scene(rng, False) for _ in range(2)]
    yellow = ColourModel.fit([t.rgb for t in train], [t.labels == 1 for t in train])
    for i in range(max(2, n_scenes // 2)):
        s = generate_scene([("bluebox", BOX, 0.0, 0.0, rng.uniform(-3, 3), BLUE)], rng=rng)
        res = estimate_pose(BOX, s.depth, segment(s.rgb, yellow), s.camera, rng=np.random.default_rng(i))
        kinds.setdefault("blue box, yellow colour model", []).append(res.valid)
    for name, v in kinds.items():
        table.add(f"distractor: {name}", "posekit", trials=len(v), false_positive_rate=float(np.mean(v)))
        accepted += sum(v)
        trials += len(v)
    table.add("distractors: all", "posekit", trials=trials, false_positive_rate=accepted / max(1, trials))


def mosd(table: BenchTable) -> None:
    from posekit.io.pcd import read_pcd

    def load(rel):
        c = read_pcd(data_file(f"clouds/mosd/{rel}.pcd"))
        return c, c.labels.reshape(480, 640), c.colors[:, :3].reshape(480, 640, 3)

    learn = [load(f) for f in ["learn/learn0", "learn/learn33"]]
    colours = ColourModel.fit([l[2] for l in learn], [l[1] >= 20 for l in learn], name="objects")
    learned = {m: UnaryWeights.fit([l[2] for l in learn], [l[1] >= 20 for l in learn], colours, method=m)
               for m in ("ssvm", "logistic")}
    f1s: dict[str, list] = {"per-pixel": [], "ssvm": [], "logistic": []}
    fracs, names = [], []
    times, cpus = [], []
    for rel in ["test/test0", "test/test16", "test/test24", "learn/learn33"]:
        cloud, lab, rgb = load(rel)
        valid = lab > 0
        pred = segment(rgb, colours)
        s = segmentation_scores(pred[valid], (lab >= 20)[valid])
        sl = {m: segmentation_scores(w.segment(rgb, colours)[valid], (lab >= 20)[valid]) for m, w in learned.items()}
        if rel.startswith("test/"):                      # held out (learn33 is a training image)
            f1s["per-pixel"].append(s["f1"])
            for m in learned:
                f1s[m].append(sl[m]["f1"])
        table.add(f"mOSD {rel} segmentation", "posekit", precision=s["precision"], recall=s["recall"], f1=s["f1"],
                  ssvm_crf_f1=sl["ssvm"]["f1"], ssvm_crf_precision=sl["ssvm"]["precision"],
                  ssvm_crf_recall=sl["ssvm"]["recall"], logistic_crf_f1=sl["logistic"]["f1"],
                  logistic_crf_precision=sl["logistic"]["precision"], logistic_crf_recall=sl["logistic"]["recall"])
        xyz = cloud.xyz
        up, c0 = plane_frame(xyz[(cloud.labels > 0) & (cloud.labels < 10)])
        for obj in sorted(set((lab[lab >= 20] // 10).tolist())):
            pts = xyz[(cloud.labels // 10 == obj) & np.isfinite(xyz).all(1)]
            box, cyl, cup = size_models_on_plane(pts, up, c0)
            best = None
            # a circle fit that ran to the 0.2 m clamp is a flat face, not a cylinder
            shapes = (box,) if cyl.radius_m >= 0.2 else (box, cyl, cup)
            for model in shapes:
                res, wall, cpu = _timed(estimate_pose_from_points, model, pts, PoseConfig(),
                                        rng=np.random.default_rng(obj))
                times.append(wall)
                cpus.append(cpu)
                if res.T_camera_model is None:
                    continue
                tried = [(model, res)]
                if isinstance(model, CylinderModel):
                    # size refinement: the wall radius as the median distance of the wall points
                    # from the fitted axis (the circle fit sees only the front half of the wall)
                    T = res.T_camera_model
                    pm = (pts - T[:3, 3]) @ T[:3, :3]
                    on_wall = np.abs(pm[:, 2]) < 0.4 * model.height
                    if on_wall.sum() > 50:
                        r2 = float(np.median(np.hypot(pm[on_wall, 0], pm[on_wall, 1])))
                        m2 = CylinderModel(min(max(r2, 1e-3), 0.2), model.height, closed_top=model.closed_top)
                        res2, wall, cpu = _timed(estimate_pose_from_points, m2, pts, PoseConfig(),
                                                 t_initial=T[:3, 3], rng=np.random.default_rng(obj))
                        times.append(wall)
                        cpus.append(cpu)
                        if res2.T_camera_model is not None:
                            tried.append((m2, res2))
                for m, r in tried:
                    f = surface_fraction(m, pts, r.T_camera_model, 0.01, visibility=False)
                    # shape selection: the validated model with the most points on its surface
                    key = (r.valid, r.inlier_fraction)
                    if best is None or key > best[0]:
                        best = (key, m, r, f)
            _, model, res, f = best
            fracs.append(f)
            names.append(f"{rel}#{obj}")
            table.add(f"mOSD {rel} object {obj}", "posekit", n_points=len(pts),
                      model=("cup" if isinstance(model, CylinderModel) and not model.closed_top
                             else model.describe()["kind"]),
                      size_m=[round(v, 3) for v in (model.size if isinstance(model, BoxModel)
                                                    else (model.radius_m, model.height))],
                      within_1cm=f, valid=res.valid, reason=res.reason[:60])
    table.add("mOSD held-out segmentation F1 (test0, test16, test24)", "posekit",
              per_pixel_f1=float(np.mean(f1s["per-pixel"])), ssvm_crf_f1=float(np.mean(f1s["ssvm"])),
              logistic_crf_f1=float(np.mean(f1s["logistic"])))
    table.add("mOSD all objects", "posekit", _times(times, cpus), target_s=0.5,
              objects=len(fracs), mean_within_1cm=float(np.mean(fracs)), min_within_1cm=float(np.min(fracs)),
              objects_ge_90pct=int(np.sum(np.array(fracs) >= 0.9)))


class _KdTreePointModel(PointModel):
    """A point model whose likelihood queries a k-d tree per point (the lookup before issue 19)."""

    use_distance_field = False


def _turn_deg(R_a: np.ndarray, R_b: np.ndarray, model: BoxModel) -> float:
    """Angle (°) between two box orientations, modulo the box's four proper symmetries."""
    flips = (np.eye(3), np.diag([-1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([1.0, -1.0, -1.0]))
    return min(float(np.degrees(np.arccos(np.clip((np.trace((R_a @ F).T @ R_b) - 1) / 2, -1, 1)))) for F in flips)


def real_frames(table: BenchTable, min_points: int = 5000) -> None:
    """Issue 19: sensor-rate pose on real 640x480 Kinect frames (mOSD), every labelled box of at
    least ``min_points`` points; the sized box as an analytic model and as a triangle mesh (12
    faces, sampled to 20,000 points), the mesh's likelihood from the distance field (default)
    and from a k-d tree per point (before). No ground-truth pose exists for mOSD: accuracy is
    the share of the object's points within 1 cm of the fitted surface and the mesh pose's
    agreement with the analytic box's (mm, ° modulo the box symmetries)."""
    import trimesh

    from posekit.io.pcd import read_pcd

    rows: dict[str, list] = {"box": [], "mesh": [], "mesh_kdtree": []}
    for rel in ["test/test0", "test/test16", "test/test24", "learn/learn0", "learn/learn33"]:
        cloud = read_pcd(data_file(f"clouds/mosd/{rel}.pcd"))
        xyz, lab = cloud.xyz, cloud.labels
        up, c0 = plane_frame(xyz[(lab > 0) & (lab < 10)])
        for obj in sorted(set((lab[lab >= 20] // 10).tolist())):
            pts = xyz[(lab // 10 == obj) & np.isfinite(xyz).all(1)]
            if len(pts) < min_points:
                continue
            box = size_models_on_plane(pts, up, c0)[0]
            mesh = trimesh.creation.box(extents=box.size)
            models = {"box": box, "mesh": PointModel.from_mesh(mesh.vertices, mesh.faces),
                      "mesh_kdtree": _KdTreePointModel.from_mesh(mesh.vertices, mesh.faces)}
            field_cpu = _timed(models["mesh"].distance_field)[2]   # once per model
            poses = {}
            for name, model in models.items():
                res, wall, cpu = _timed(estimate_pose_from_points, model, pts, PoseConfig(),
                                        rng=np.random.default_rng(obj))
                poses[name] = res.T_camera_model
                f = surface_fraction(model, pts, res.T_camera_model, 0.01, visibility=False)
                t = res.timings
                rows[name].append((wall, cpu, f, res.valid, res.icp_converged, t.get("scaling_series", 0.0),
                                   t.get("icp", 0.0), len(pts), field_cpu if name == "mesh" else 0.0))
            for name in ("mesh", "mesh_kdtree"):
                T, T_box = poses[name], poses["box"]
                rows[name][-1] += (float(np.linalg.norm(T[:3, 3] - T_box[:3, 3]) * 1000),
                                   _turn_deg(T[:3, :3], T_box[:3, :3], box))
    labels = {"box": "analytic box", "mesh": "box mesh, distance field (default)",
              "mesh_kdtree": "box mesh, k-d tree per point (before)"}
    for name, r in rows.items():
        a = np.array([x[:9] for x in r], dtype=float)
        extra = {}
        if name != "box":
            d = np.array([x[9:] for x in r], dtype=float)
            extra = {"mean_offset_from_box_mm": float(d[:, 0].mean()), "max_offset_from_box_mm": float(d[:, 0].max()),
                     "mean_turn_from_box_deg": float(d[:, 1].mean()), "max_turn_from_box_deg": float(d[:, 1].max())}
        if name == "mesh":
            extra["field_build_cpu_s"] = float(a[:, 8].mean())
        table.add(f"real frames (mOSD, {len(a)} boxes, {int(a[:, 7].min())}-{int(a[:, 7].max())} points): {labels[name]}",
                  "posekit" if name != "mesh_kdtree" else "posekit-before", _times(a[:, 0], a[:, 1]), target_s=0.5,
                  cpu_max_s=float(a[:, 1].max()), cpu_target_passed=bool(np.median(a[:, 1]) <= 0.5),
                  valid=int(a[:, 3].sum()), icp_converged=int(a[:, 4].sum()),
                  mean_within_1cm=float(a[:, 2].mean()), min_within_1cm=float(a[:, 2].min()),
                  scaling_series_median_s=float(np.median(a[:, 5])), icp_median_s=float(np.median(a[:, 6])), **extra)


def multiview(table: BenchTable, n_scenes: int, rng) -> None:
    yaws = (-0.5, 0.0, 0.5)
    train = [_scene(rng, False) for _ in range(2)]
    colours = [ColourModel.fit([t.rgb for t in train], [t.labels == k + 1 for t in train]) for k in range(2)]
    rows: dict[str, list] = {"battery": [], "cup": []}
    false_cands = {"battery": 0, "cup": 0}
    stage: dict[str, list] = {"battery": [], "cup": []}
    for i in range(n_scenes):
        objs = _objects(rng)
        seed = int(rng.integers(1 << 31))
        scenes = [generate_scene(objs, camera_yaw=yaw, occluder=(i % 2 == 1 and v == 1),
                                 rng=np.random.default_rng(seed)) for v, yaw in enumerate(yaws)]
        for k, (name, model) in enumerate([("battery", BOX), ("cup", CUP)]):
            truth = scenes[0].objects[k].T_world_model
            views = []
            for v, sc in enumerate(scenes):
                mask = segment(sc.rgb, colours[k])
                if v == 0:                                # a false detection in one view only
                    r0, c0 = int(rng.integers(300, 440)), int(rng.integers(20, 560))
                    mask = mask.copy()
                    mask[r0:r0 + 30, c0:c0 + 50] = True
                views.append(View(sc.depth, mask, sc.camera, sc.T_world_camera))
            res, wall, cpu = _timed(estimate_poses_multiview, model, views, rng=np.random.default_rng(i))
            stage[name].append((res.timings["fusion"], res.timings["poses"] / max(1, len(res.poses))))
            near = [p for p in res.poses if np.linalg.norm(p.candidate.xy - truth[:2, 3]) < 0.05]
            false_cands[name] += len(res.poses) - len(near)
            hit = near[0] if near else None
            if hit is None or hit.T_world_model is None:
                rows[name].append((np.nan, np.nan, np.nan, wall, cpu, False, 0))
                continue
            e = pose_errors(model, hit.T_world_model, truth, up_camera=np.array([0.0, 0.0, 1.0]))
            cand_err = float(np.linalg.norm(hit.candidate.xy - truth[:2, 3]))
            rows[name].append((e["position_m"], e["heading_deg"], cand_err, wall, cpu, hit.valid, 1))
    for name, r in rows.items():
        a = np.array(r, dtype=float)
        ok = a[:, 5] > 0
        table.add(f"multi-view {name} ({len(a)} scenes x 3 views, 1 false detection each)", "posekit",
                  _times(a[:, 3], a[:, 4]), target_s=1.5, fusion_median_s=float(np.median([t[0] for t in stage[name]])),
                  pose_per_candidate_median_s=float(np.median([t[1] for t in stage[name]])),
                  found=int(a[:, 6].sum()), valid=int(ok.sum()),
                  false_candidates=false_cands[name],
                  mean_candidate_error_mm=float(np.nanmean(a[:, 2]) * 1000),
                  mean_position_mm=float(np.nanmean(a[ok, 0]) * 1000) if ok.any() else None,
                  max_position_mm=float(np.nanmax(a[ok, 0]) * 1000) if ok.any() else None,
                  mean_heading_deg=float(np.nanmean(a[ok, 1])) if ok.any() else None,
                  max_heading_deg=float(np.nanmax(a[ok, 1])) if ok.any() else None)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--skip-mosd", action="store_true")
    ap.add_argument("--skip-multiview", action="store_true")
    ap.add_argument("--only-real-frames", action="store_true", help="only the sensor-rate rows of issue 19")
    args = ap.parse_args()
    rng = np.random.default_rng(2026)
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    name = "objpose_real_frames" if args.only_real_frames else "objpose"
    table = BenchTable(name, description="Object pose: Scaling Series + ICP + validation (issues 9, 19)")
    if args.only_real_frames:
        real_frames(table)
        table.add("machine load", "posekit", load_avg_1min_start=load0[0], load_avg_1min_end=os.getloadavg()[0],
                  omp_num_threads=os.environ.get("OMP_NUM_THREADS"))
        table.finish()
        return
    else:
        generated(table, args.scenes, rng)
        distractors(table, args.scenes, rng)
        if not args.skip_mosd:
            mosd(table)
            real_frames(table)
        if not args.skip_multiview:
            multiview(table, args.scenes, np.random.default_rng(7))
    table.add("machine load", "posekit", load_avg_1min_start=load0[0], load_avg_1min_end=os.getloadavg()[0],
              omp_num_threads=os.environ.get("OMP_NUM_THREADS"), run_wall_s=time.perf_counter() - t0,
              run_cpu_s=time.process_time() - c0)
    table.finish()


if __name__ == "__main__":
    main()
