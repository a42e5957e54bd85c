"""The recognition orchestrator (design Fig. 4.6): filters → plane → clusters → descriptor →
k nearest views → CRH roll hypotheses → ICP → verification → one pose per cluster, refined
once more on the full-resolution scene points.

Per cluster:

1. candidates: the ``matching.k`` nearest views, plus the ``matching.per_object`` nearest
   views of every object (so each object is verified even when another object's views rank
   first);
2. hypotheses: each candidate's CRH roll peaks give initial poses, ranked by a cheap
   prescore (mean truncated distances between a few view and cluster points, both ways);
3. the best ``icp.max_hypotheses`` are refined coarse to fine (:mod:`.refine`; reach 20 →
   10 → 5 mm on the view's points, k-d tree of the cluster shared); a hypothesis whose probe
   stage leaves too few close points is dropped there (early rejection);
4. verification (:func:`~.pose.verify_visible`): the fused model's points visible at that
   pose, less those hidden behind scene objects (:mod:`.occlusion`), must lie on the
   cluster, and the cluster must be explained by the model; among those that pass the
   highest score is kept (``verification.select: mse`` keeps the design's minimum MSE), and
   a cluster stops early once a hypothesis reaches ``verification.accept_score``;
5. the winner is polished by point-to-plane :func:`posekit.registration.icp_3d` on the
   full-resolution scene points around the cluster.

A cluster can end without a detection; the reason is in :attr:`ClusterReport.reason`
("larger than any model", "no hypothesis passed verification", …) — never a silent guess.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from posekit.config import load_config
from posekit.errors import ConfigError, DataError, PosekitError
from posekit.recognition.crh import roll_hypotheses
from posekit.recognition.database import ViewDatabase
from posekit.recognition.describe import axis_rotation, describe
from posekit.recognition.filters import voxel_grid
from posekit.recognition.matching import DescriptorIndex, histogram_distances
from posekit.recognition.normals import estimate_normals
from posekit.recognition.occlusion import OccluderDepth
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.pose import (
    Verification,
    initial_pose,
    transform,
    verify,
    verify_visible,
    visible_model_points,
)
from posekit.recognition.refine import refine_point_to_point
from posekit.recognition.segment import Segmentation, apply_filters, segment_scene
from posekit.registration import IcpConfig, build_target, icp_3d
from posekit.util.progress import Progress, report

__all__ = ["ClusterReport", "Detection", "RecognitionResult", "recognize"]


@dataclass(frozen=True)
class Detection:
    """One recognised object: ``T_camera_object`` (4, 4) maps object (model) coordinates into
    the scene's camera frame (m)."""

    object_name: str
    object_index: int
    cluster: int
    T_camera_object: np.ndarray
    score: float
    mse: float
    inlier_fraction: float
    explained_fraction: float
    view: int
    descriptor_distance: float


@dataclass(frozen=True)
class ClusterReport:
    """What happened to one cluster: size, extent, the detection or why there is none."""

    index: int
    n_points: int
    centroid: np.ndarray
    extent: float
    n_hypotheses: int
    detected: bool
    reason: str


@dataclass(frozen=True)
class RecognitionResult:
    detections: list[Detection]
    clusters: list[ClusterReport]
    segmentation: Segmentation
    timings: dict[str, float]
    notes: list[str] = field(default_factory=list)


class _Timer:
    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, name: str, t0: float) -> float:
        now = time.perf_counter()
        self.t[name] = self.t.get(name, 0.0) + now - t0
        return now


def _icp_config(max_distance: float, iterations: int, inlier: float, metric: str = "point_to_plane",
                tol: float = 1e-7) -> IcpConfig:
    return load_config(IcpConfig, {
        "metric": metric,
        "search": {"backend": "kdtree", "max_distance": max_distance},
        "minimizer": {"kernel": "none"},
        "preprocess": {"min_points": 6, "normal_neighbors": 10},
        "convergence": {"max_iterations": iterations, "inlier_distance": inlier, "min_fitness": 0.0,
                        "translation_tol": tol, "rotation_tol": tol},
        "covariance": {"enabled": False},
    })


def _icp_stages(cfg: RecognitionConfig) -> list[IcpConfig]:
    """The ICP configs of the coarse-to-fine stages: stage 0 (the probe) with the full reach,
    every later stage rejecting pairs beyond its own reach on the same target."""
    ic, inlier = cfg.icp, cfg.verification.inlier_distance
    factors = ic.schedule or (1.0,)
    if any(not f > 0 for f in factors):
        raise ConfigError(f"icp.schedule factors must be > 0, got {factors}")
    reach = ic.max_distance * max(factors)
    n_later = max(len(factors) - 1, 1)
    out = []
    for i, f in enumerate(factors):
        iters = ic.probe_iterations if i == 0 else max(ic.iterations // n_later, 1)
        c = _icp_config(reach, iters, inlier, ic.probe_metric if i == 0 else ic.metric, tol=ic.tolerance)
        if f * ic.max_distance < reach:
            c = replace(c, rejection=replace(c.rejection, kind="fixed", max_distance=f * ic.max_distance))
        out.append(c)
    return out


def _refine(src: np.ndarray, target, T0: np.ndarray, stages: list[IcpConfig], tree: cKDTree,
            cfg: RecognitionConfig) -> np.ndarray | None:
    """Coarse-to-fine ICP of one hypothesis; ``None`` when the probe stage leaves fewer than
    half the required inliers within 2 × the inlier distance (early rejection)."""
    ic, vc = cfg.icp, cfg.verification
    factors = ic.schedule or (1.0,)
    n_later = max(len(factors) - 1, 1)
    T = T0
    for i, f in enumerate(factors):
        iters = ic.probe_iterations if i == 0 else max(ic.iterations // n_later, 1)
        if ic.metric == "point_to_point" and (i > 0 or ic.probe_metric == "point_to_point"):
            r = refine_point_to_point(src, tree, T, [(f * ic.max_distance, iters)], tolerance=ic.tolerance)
            if not r.ok:
                return None if i == 0 else T
            T = r.T_target_source
        else:
            try:
                T = icp_3d(src, target, T, stages[i]).T_target_source
            except PosekitError:
                return None if i == 0 else T
        if i == 0:
            d1, _ = tree.query(transform(T, src), k=1, distance_upper_bound=2 * vc.inlier_distance)
            if np.isfinite(d1).mean() < 0.5 * vc.min_inlier_fraction:
                return None
    return T


def _better(a: Verification, b: Verification, select: str) -> bool:
    if select == "mse":
        return a.mse < b.mse
    return (a.score, -a.mse) > (b.score, -b.mse)


_MODEL_CACHE: dict[tuple[int, float], tuple] = {}


def _model_structures(db: ViewDatabase, leaf: float) -> tuple[list, list, list]:
    """Per object: the fused model points, their k-d tree and the model voxelised to ``leaf``
    (verification), built once per database (cached while ``db`` lives)."""
    key = (id(db), float(leaf))
    if key not in _MODEL_CACHE:
        clouds = [db.model_cloud(j)[0] for j in range(len(db.objects))]
        _MODEL_CACHE[key] = (clouds, [cKDTree(m) for m in clouds], [voxel_grid(m, leaf)[0] for m in clouds])
        weakref.finalize(db, _MODEL_CACHE.pop, key, None)
    return _MODEL_CACHE[key]


def _scene_leaf(cfg: RecognitionConfig) -> float:
    """The scene's voxel leaf (m): the last voxel filter's, else the training default 5 mm."""
    leaves = [f.leaf for f in cfg.filters if f.kind == "voxel_grid"]
    return float(leaves[-1]) if leaves else 0.005


def _view_sources(db: ViewDatabase, v: int, cfg: RecognitionConfig) -> tuple:
    """View ``v``'s ICP source (≤ ``icp.source_points`` points, object frame), its prescore
    points (≤ ``icp.prescore_points``), its centroid and mean normal (view frame) and a k-d
    tree over the source."""
    vp, vn = db.view_cloud(v)
    src = transform(np.linalg.inv(db.T_view_model[v]), vp)
    sub = src[:: max(1, int(np.ceil(len(src) / max(cfg.icp.source_points, 1))))]
    probe = src[:: max(1, int(np.ceil(len(src) / max(cfg.icp.prescore_points, 1))))]
    mnv = vn[np.isfinite(vn).all(axis=1)].mean(axis=0)
    return sub, probe, vp.mean(axis=0), mnv / np.linalg.norm(mnv), cKDTree(sub)


def _normals(points: np.ndarray, cfg: RecognitionConfig) -> tuple[np.ndarray, np.ndarray]:
    if cfg.normals.radius is not None:
        return estimate_normals(points, radius=cfg.normals.radius)
    return estimate_normals(points, k=cfg.normals.k)


def _query(index: DescriptorIndex, desc, name: str, k: int, cvfh_view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if name != "cvfh":
        return index.query(desc.vfh if name == "vfh" else desc.esf, k)
    best: dict[int, float] = {}
    for row in desc.cvfh:  # each region votes for the views of its nearest region rows
        rows, dists = index.query(row, k)
        for r, d in zip(rows, dists):
            v = int(cvfh_view[r])
            best[v] = min(best.get(v, np.inf), float(d))
    order = sorted(best, key=best.get)[:k]
    return np.array(order, dtype=np.int64), np.array([best[v] for v in order])


def _all_view_distances(desc, mcfg, db: ViewDatabase) -> np.ndarray:
    """``(V,)`` descriptor distance of every view (CVFH: the nearest pair of region rows)."""
    if mcfg.descriptor != "cvfh":
        return histogram_distances(desc.vfh if mcfg.descriptor == "vfh" else desc.esf,
                                   db.descriptors(mcfg.descriptor), mcfg.metric)
    rows = np.min([histogram_distances(r, db.desc_cvfh, mcfg.metric) for r in desc.cvfh], axis=0)
    out = np.full(db.n_views, np.inf)
    np.minimum.at(out, db.cvfh_view, rows)
    return out


def _candidates(index: DescriptorIndex, desc, mcfg, db: ViewDatabase) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest views, then the ``per_object`` nearest views of every object not
    among them (so every object gets a hypothesis whatever the other objects' views score)."""
    if mcfg.per_object <= 0:
        return _query(index, desc, mcfg.descriptor, mcfg.k, db.cvfh_view)
    all_d = _all_view_distances(desc, mcfg, db)
    if mcfg.descriptor != "cvfh" and mcfg.backend == "brute":  # the same k nearest, from all_d
        views = np.argsort(all_d, kind="stable")[: min(mcfg.k, len(all_d))]
        dists = all_d[views]
    else:
        views, dists = _query(index, desc, mcfg.descriptor, mcfg.k, db.cvfh_view)
    chosen = {int(v) for v in views}
    extra = []
    for j in range(len(db.objects)):
        sel = np.flatnonzero(db.view_object == j)
        for v in sel[np.argsort(all_d[sel], kind="stable")][: mcfg.per_object]:
            if int(v) not in chosen:
                extra.append(int(v))
    if not extra:
        return views, dists
    ex = np.array(extra, dtype=np.int64)
    return np.concatenate([views, ex]), np.concatenate([dists, all_d[ex]])


def recognize(scene_points: np.ndarray, db: ViewDatabase, config: RecognitionConfig | None = None,
              progress: Progress | None = None) -> RecognitionResult:
    """Recognise the database's objects in one scene.

    Parameters
    ----------
    scene_points
        ``(N, 3)`` scene points in the camera frame (m); NaN rows (invalid pixels) allowed.
    db
        The trained view database.
    config
        Pipeline settings (default :class:`RecognitionConfig`).

    Returns
    -------
    RecognitionResult
        Detections (at most one per cluster), a report per cluster, timings per stage (s).
    """
    cfg = config or RecognitionConfig()
    raw = np.asarray(scene_points, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise DataError(f"scene points must have shape (N, 3), got {raw.shape}")
    raw = raw[np.isfinite(raw).all(axis=1)]
    if len(raw) == 0:
        raise DataError("scene has no finite points")
    median_range = float(np.median(np.linalg.norm(raw, axis=1)))
    if median_range > cfg.max_median_range:
        raise DataError(f"scene points have a median range of {median_range:.1f} m (> {cfg.max_median_range} m): "
                        "the scene looks like millimetres; convert it to metres (×0.001)")
    rng = np.random.default_rng(cfg.seed)
    tm = _Timer()
    t = time.perf_counter()
    pts = apply_filters(raw, cfg.filters)
    t = tm.add("filters", t)
    seg = segment_scene(pts, cfg.segmentation, rng)
    t = tm.add("segmentation", t)
    mcfg = cfg.matching
    index = DescriptorIndex(db.descriptors(mcfg.descriptor), mcfg.metric, mcfg.backend)
    crh_db = db.crh_view_ray if cfg.pose.roll_axis == "view_ray" else db.crh_mean_normal
    max_diam = max(o["diameter_m"] for o in db.objects)
    vc = cfg.verification
    stages = _icp_stages(cfg)
    icp_fine = _icp_config(cfg.icp.fine_max_distance, cfg.icp.fine_iterations, vc.inlier_distance)
    detections, reports = [], []
    leaf = _scene_leaf(cfg)
    model_clouds, model_trees, model_vox = _model_structures(db, leaf)
    # the full-resolution points off the plane: the fine stage's targets and the occluders
    fine_pool = raw
    if seg.plane is not None and seg.plane:
        fine_pool = raw[seg.plane.distances(raw) > max(cfg.segmentation.plane_threshold,
                                                        cfg.segmentation.plane_margin)]
    occluders = None
    if vc.occlusion_aware and len(seg.object_points):
        z_med = float(np.median(seg.object_points[:, 2]))
        cell = leaf / max(z_med, 1e-3)
        occluders = OccluderDepth(fine_pool, cell=cell,
                                  field_of_view=OccluderDepth.field_of_view_of(raw, inset=cell))
    view_cache: dict[int, tuple] = {}
    for ci, idx in enumerate(seg.clusters):
        report(progress, ci, len(seg.clusters))
        cpts = seg.object_points[idx]
        c = cpts.mean(axis=0)
        extent = float(np.linalg.norm(cpts.max(axis=0) - cpts.min(axis=0)))

        def done(n_hyp: int, ok: bool, why: str, ci=ci, cpts=cpts, c=c, extent=extent) -> None:
            reports.append(ClusterReport(ci, len(cpts), c, extent, n_hyp, ok, why))

        if extent > 1.5 * max_diam:
            done(0, False, f"cluster extent {extent:.3f} m is larger than any model (largest diameter "
                           f"{max_diam:.3f} m)")
            continue
        t = time.perf_counter()
        cn, ccurv = _normals(cpts, cfg)
        t = tm.add("normals", t)
        try:
            desc = describe(cpts, cn, esf_samples=mcfg.esf_samples, rng=np.random.default_rng([cfg.seed, ci]),
                            which=(mcfg.descriptor,), curvature=ccurv, cvfh_tolerance=mcfg.cvfh_tolerance)
        except DataError as exc:
            done(0, False, f"no descriptor: {exc}")
            continue
        t = tm.add("descriptors", t)
        views, dists = _candidates(index, desc, mcfg, db)
        R_s = axis_rotation(desc.centroid, desc.mean_normal, cfg.pose.roll_axis)
        h_s = desc.crh_view_ray if cfg.pose.roll_axis == "view_ray" else desc.crh_mean_normal
        t = tm.add("matching", t)
        target = build_target(cpts, "kdtree", dim=3, config=stages[0])
        tree = target.tree
        hyps = []  # (prescore (m, lower is better), obj, view, dist, T0)
        cluster_probe = cpts[:: max(1, int(np.ceil(len(cpts) / max(cfg.icp.prescore_points, 1))))]
        for v, dist in zip(views, dists):
            v = int(v)
            if v not in view_cache:
                view_cache[v] = _view_sources(db, v, cfg)
            src, probe_pts, cv, mnv = view_cache[v][:4]
            view_tree = view_cache[v][4]
            R_v = axis_rotation(cv, mnv, cfg.pose.roll_axis)
            rolls = roll_hypotheses(h_s, crh_db[v], max_peaks=cfg.pose.max_roll_peaks,
                                    peak_ratio=cfg.pose.roll_peak_ratio, phase_only=cfg.pose.phase_only)
            for roll in rolls:
                T0 = initial_pose(c, R_s, cv, R_v, float(roll), db.T_view_model[v])
                # prescore: mean distances view -> cluster and cluster -> view of a few probe
                # points, truncated at the ICP reach (lower is better)
                reach = cfg.icp.max_distance
                d0, _ = tree.query(transform(T0, probe_pts), k=1, distance_upper_bound=reach)
                d1, _ = view_tree.query(transform(np.linalg.inv(T0), cluster_probe), k=1, distance_upper_bound=reach)
                pre = 0.5 * float(np.minimum(d0, reach).mean() + np.minimum(d1, reach).mean())
                hyps.append((pre, int(db.view_object[v]), v, float(dist), T0))
        n_hyp = len(hyps)
        hyps.sort(key=lambda h: h[0])

        def check(obj: int, T: np.ndarray, src: np.ndarray, occluders=occluders, cpts=cpts, tree=tree
                  ) -> Verification:
            if vc.occlusion_aware:
                return verify_visible(model_vox[obj], T, cpts, vc.inlier_distance, tree, model_trees[obj],
                                      pixel=leaf, occluders=occluders, occlusion_margin=vc.inlier_distance)
            return verify(transform(T, src), cpts, vc.inlier_distance, tree, model_trees[obj], T)

        t = tm.add("hypotheses", t)
        best: tuple[float, int, int, np.ndarray, Verification, float] | None = None
        for _, obj, v, dist, T0 in hyps[: cfg.icp.max_hypotheses]:
            src = view_cache[v][0]
            T = T0
            if cfg.icp.enabled:
                T = _refine(src, target, T0, stages, tree, cfg)
                t = tm.add("icp", t)
                if T is None:  # rejected after the probe stage
                    continue
            ver = check(obj, T, src)
            t = tm.add("verification", t)
            if vc.enabled and not ver.passes(vc.min_inlier_fraction, vc.min_explained_fraction,
                                             vc.min_visible_fraction if vc.occlusion_aware else 0.0):
                continue
            if best is None or _better(ver, best[4], vc.select):
                best = (ver.mse, obj, v, T, ver, dist)
            if ver.score >= vc.accept_score:  # good enough: leave the other hypotheses
                break
        if best is None:
            done(n_hyp, False, f"no hypothesis of {n_hyp} passed verification "
                               f"(inlier >= {vc.min_inlier_fraction}, explained >= {vc.min_explained_fraction})")
            continue
        _, obj, v, T, ver, dist = best
        if cfg.icp.enabled and cfg.icp.fine_iterations > 0:
            t = time.perf_counter()
            vis = visible_model_points(model_clouds[obj], T, pixel=max(cfg.verification.inlier_distance / 2, 1e-3))
            # the scene points around the cluster and the posed model, within the fine reach
            both = np.vstack([cpts, transform(T, vis)]) if len(vis) else cpts
            lo = both.min(axis=0) - 2 * cfg.icp.fine_max_distance
            hi = both.max(axis=0) + 2 * cfg.icp.fine_max_distance
            crop = fine_pool[np.all((fine_pool >= lo) & (fine_pool <= hi), axis=1)]
            if len(vis) > cfg.icp.fine_max_points:
                vis = vis[:: int(np.ceil(len(vis) / cfg.icp.fine_max_points))]
            if len(crop) >= 10 and len(vis) >= 10:
                try:
                    T_f = icp_3d(vis, crop, T, icp_fine).T_target_source
                    ver_f = check(obj, T_f, view_cache[v][0])
                    if ver_f.inlier_fraction >= ver.inlier_fraction - 0.05:
                        T, ver = T_f, ver_f
                except PosekitError:
                    pass
            t = tm.add("fine_icp", t)
        detections.append(Detection(db.objects[obj]["name"], obj, ci, T, ver.score, ver.mse, ver.inlier_fraction,
                                    ver.explained_fraction, v, dist))
        done(n_hyp, True, "detected")
    report(progress, len(seg.clusters), len(seg.clusters))
    notes = list(seg.notes)
    if not seg.clusters:
        notes.append("no clusters in the scene (empty result)")
    return RecognitionResult(detections, reports, seg, tm.t, notes)
