"""The recognition orchestrator (design Fig. 4.6): filters → plane → clusters → descriptor →
candidate views → CRH roll hypotheses → ICP → verification → one pose per cluster, refined
once more on the full-resolution scene points.

Per cluster:

1. candidates — the view sweep (default, :mod:`.hypotheses`): the descriptor ranks the
   objects by their nearest view, and each of the ``matching.sweep_objects`` first objects
   gets hypotheses from **every** one of its views (``pose.sweep_rolls`` CRH roll peaks
   each), ranked within the object by a prescore read from distance grids; the descriptor
   picks the objects, the geometry the viewpoint (on the LM-O scenes the true object's
   nearest view by descriptor was often 60–100° off, while ICP converges from 30–40°).
   With ``sweep_objects: 0``, the design's candidates instead: the ``matching.k`` nearest
   views plus the ``matching.per_object`` nearest of every object, ranked by a k-d tree
   prescore, the best ``icp.max_hypotheses`` kept;
2. the hypotheses are refined in rounds (every candidate object's best, then its second
   best, …; ``icp.per_object_hypotheses`` each) coarse to fine (:mod:`.refine`; reach 20 →
   10 → 5 mm on the view's points, k-d tree of the cluster shared); a hypothesis whose probe
   stage leaves too few close points is dropped there (early rejection); one that verifies
   close but short of acceptance (``icp.polish_min_score``) gets the cluster's own points
   registered onto the fused model (point-to-plane), which a partial cluster — cut by the
   image border, occluded — does not pull astray, and the better of the two is kept;
3. verification (:func:`~.pose.verify_visible`): the fused model's points visible at that
   pose, less those hidden behind scene objects (:mod:`.occlusion`) and those lying on
   object points that no cluster kept (a fragment the segmentation cut off), must lie on the
   cluster, and the cluster must be explained by the model; among those that pass the
   highest score is kept (``verification.select: mse`` keeps the design's minimum MSE), and
   a cluster stops early once a hypothesis reaches ``verification.accept_score``;
4. when no hypothesis of the first objects reaches ``matching.sweep_fallback_score``, the
   remaining objects are swept the same way and the better fit kept (the descriptor can
   rank the true object last);
5. the winner is polished point-to-plane: the full-resolution scene points around it onto
   the fused model.

A cluster can end without a detection; the reason is in :attr:`ClusterReport.reason`
("larger than any model", "no hypothesis passed verification", …) — never a silent guess.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from posekit.config import load_config
from posekit.errors import ConfigError, DataError, PosekitError
from posekit.recognition.candidates import SweepHypotheses, all_view_distances, knn_hypotheses, view_sources
from posekit.recognition.database import ViewDatabase, derived
from posekit.recognition.describe import axis_rotation, describe
from posekit.recognition.filters import finite_rows, voxel_grid
from posekit.recognition.matching import DescriptorIndex
from posekit.recognition.normals import estimate_normals
from posekit.recognition.occlusion import OccluderDepth
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.pose import Verification, transform, verify, verify_visible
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


def _model_structures(db: ViewDatabase, leaf: float) -> tuple[list, list, list]:
    """Per object: the fused model points, their k-d tree and the model voxelised to ``leaf``
    (verification), built once per database (:func:`~.database.derived`)."""

    def build() -> tuple[list, list, list]:
        clouds = [db.model_cloud(j)[0] for j in range(len(db.objects))]
        return clouds, [cKDTree(m) for m in clouds], [voxel_grid(m, leaf)[0] for m in clouds]

    return derived(db, "model_structures", (float(leaf),), build)


def _polish_targets(db: ViewDatabase, config: IcpConfig) -> list:
    """Per object, the fused model as a registration target (object frame, with normals) for
    the point-to-plane polish, built once per database and settings (:func:`~.database.derived`):
    the scene is registered to the model, so no normals are estimated per cluster."""
    return derived(db, "polish_targets", (config.search.max_distance, config.preprocess.normal_neighbors),
                   lambda: [build_target(db.model_cloud(j)[0], "kdtree", dim=3, config=config)
                            for j in range(len(db.objects))])


def _scene_leaf(cfg: RecognitionConfig) -> float:
    """The scene's voxel leaf (m): the last voxel filter's, else the training default 5 mm."""
    leaves = [f.leaf for f in cfg.filters if f.kind == "voxel_grid"]
    return float(leaves[-1]) if leaves else 0.005


def _normals(points: np.ndarray, cfg: RecognitionConfig) -> tuple[np.ndarray, np.ndarray]:
    if cfg.normals.radius is not None:
        return estimate_normals(points, radius=cfg.normals.radius)
    return estimate_normals(points, k=cfg.normals.k)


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
    raw = np.compress(finite_rows(raw), raw, axis=0)
    if len(raw) == 0:
        raise DataError("scene has no finite points")
    # the units check: the median range of an even sample of about 20 000 points
    median_range = float(np.median(np.linalg.norm(raw[:: max(1, len(raw) // 20000)], axis=1)))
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
    detections, reports = [], []
    leaf = _scene_leaf(cfg)
    _, model_trees, model_vox = _model_structures(db, leaf)
    polish_cfg = _icp_config(cfg.icp.fine_max_distance, cfg.icp.fine_iterations, vc.inlier_distance,
                             tol=cfg.icp.tolerance)
    polish_targets = _polish_targets(db, polish_cfg)
    # the full-resolution points off the plane: the fine stage's targets and the occluders
    fine_pool = raw
    if seg.plane is not None and seg.plane:
        fine_pool = np.compress(seg.plane.distances(raw) > max(cfg.segmentation.plane_threshold,
                                                                cfg.segmentation.plane_margin), raw, axis=0)
    occluders = None
    if vc.occlusion_aware and len(seg.object_points):
        z_med = float(np.median(seg.object_points[:, 2]))
        cell = leaf / max(z_med, 1e-3)
        occluders = OccluderDepth(fine_pool, cell=cell,
                                  field_of_view=OccluderDepth.field_of_view_of(raw, inset=cell))
    unclustered = None  # object points no cluster kept (verification leaves model points on them out)
    if seg.clusters and len(seg.object_points):
        in_cluster = np.zeros(len(seg.object_points), dtype=bool)
        in_cluster[np.concatenate(seg.clusters)] = True
        if not in_cluster.all():
            unclustered = cKDTree(seg.object_points[~in_cluster])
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
        R_s = axis_rotation(desc.centroid, desc.mean_normal, cfg.pose.roll_axis)
        h_s = desc.crh_view_ray if cfg.pose.roll_axis == "view_ray" else desc.crh_mean_normal
        target = build_target(cpts, "kdtree", dim=3, config=stages[0])
        tree = target.tree
        sweep = mcfg.sweep_objects > 0
        if sweep:
            all_d = all_view_distances(desc, mcfg, db)
            t = tm.add("matching", t)
            to_refine = SweepHypotheses(desc, cpts, tree, all_d, db, cfg, h_s, R_s, (0, mcfg.sweep_objects))
        else:
            to_refine, n_hyp = knn_hypotheses(index, desc, mcfg, db, cfg, cpts, tree, view_cache, crh_db,
                                               h_s, R_s, c)
            t = tm.add("matching", t)

        def check(obj: int, T: np.ndarray, src: np.ndarray, occluders=occluders, cpts=cpts, tree=tree
                  ) -> Verification:
            if vc.occlusion_aware:
                return verify_visible(model_vox[obj], T, cpts, vc.inlier_distance, tree, model_trees[obj],
                                      pixel=leaf, occluders=occluders, occlusion_margin=vc.inlier_distance,
                                      unclustered_tree=unclustered)
            return verify(transform(T, src), cpts, vc.inlier_distance, tree, model_trees[obj], T)

        def _polish(points: np.ndarray, obj: int, T: np.ndarray) -> np.ndarray | None:
            """Point-to-plane :func:`~posekit.registration.icp_3d` of scene ``points`` (camera
            frame) onto the fused model of ``obj`` (object frame, its target built once per
            database) from ``T`` (within ``icp.fine_max_distance``); ``None`` if it failed."""
            if len(points) > cfg.icp.fine_max_points:
                points = points[:: int(np.ceil(len(points) / cfg.icp.fine_max_points))]
            if len(points) < 10:
                return None
            try:
                r = icp_3d(points, polish_targets[obj], np.linalg.inv(T), polish_cfg)
            except PosekitError:
                return None
            return np.linalg.inv(r.T_target_source) if r.n_pairs >= polish_cfg.preprocess.min_points else None

        def refine_and_verify(hyps: Iterable, t: float, target=target, tree=tree, check=check, cpts=cpts,
                              _polish=_polish) -> tuple:
            """Refine ``hyps`` ``(object, view, distance, T0)`` in order; the best that passes
            verification (or ``None``) and the timer mark."""
            best = None
            for obj, v, dist, T0 in hyps:  # a lazy sweep computes an object's hypotheses here
                t = tm.add("hypotheses", t)
                if v not in view_cache:
                    view_cache[v] = view_sources(db, v, cfg)
                src = view_cache[v][0]
                T = T0
                if cfg.icp.enabled:
                    T = _refine(src, target, T0, stages, tree, cfg)
                    t = tm.add("icp", t)
                    if T is None:  # rejected after the probe stage
                        continue
                ver = check(obj, T, src)
                t = tm.add("verification", t)
                if cfg.icp.enabled and cfg.icp.polish_min_score <= ver.score < vc.accept_score:
                    # close but not there (a partial cluster pulls the view's points astray):
                    # the cluster's own points onto the fused model, point-to-plane
                    T_p = _polish(cpts, obj, T)
                    t = tm.add("icp", t)
                    if T_p is not None:
                        ver_p = check(obj, T_p, src)
                        t = tm.add("verification", t)
                        if ver_p.score > ver.score:
                            T, ver = T_p, ver_p
                if vc.enabled and not ver.passes(vc.min_inlier_fraction, vc.min_explained_fraction,
                                                 vc.min_visible_fraction if vc.occlusion_aware else 0.0):
                    continue
                if best is None or _better(ver, best[4], vc.select):
                    best = (ver.mse, obj, v, T, ver, dist)
                if ver.score >= vc.accept_score:  # good enough: leave the other hypotheses
                    break
            return best, t

        t = tm.add("hypotheses", t)
        best, t = refine_and_verify(to_refine, t)
        if sweep:
            n_hyp = to_refine.n_scored
        if (sweep and mcfg.sweep_objects < len(db.objects)
                and (best is None or best[4].score < mcfg.sweep_fallback_score)):
            # no convincing fit among the descriptor's first objects: sweep the others too
            more = SweepHypotheses(desc, cpts, tree, all_d, db, cfg, h_s, R_s, (mcfg.sweep_objects, len(db.objects)))
            other, t = refine_and_verify(more, t)
            n_hyp += more.n_scored
            if other is not None and (best is None or _better(other[4], best[4], vc.select)):
                best = other
        if best is None:
            done(n_hyp, False, f"no hypothesis of {n_hyp} passed verification "
                               f"(inlier >= {vc.min_inlier_fraction}, explained >= {vc.min_explained_fraction})")
            continue
        _, obj, v, T, ver, dist = best
        if cfg.icp.enabled and cfg.icp.fine_iterations > 0:
            t = time.perf_counter()
            # the full-resolution scene points around the cluster and the posed model, registered
            # to the fused model (object frame; its k-d tree and normals are per database)
            both = np.vstack([cpts, transform(T, model_vox[obj])])
            lo = both.min(axis=0) - 2 * cfg.icp.fine_max_distance
            hi = both.max(axis=0) + 2 * cfg.icp.fine_max_distance
            inside = np.ones(len(fine_pool), dtype=bool)
            for a in range(3):
                inside &= (fine_pool[:, a] >= lo[a]) & (fine_pool[:, a] <= hi[a])
            crop = np.compress(inside, fine_pool, axis=0)
            T_f = _polish(crop, obj, T)
            if T_f is not None:
                ver_f = check(obj, T_f, view_cache[v][0])
                if ver_f.inlier_fraction >= ver.inlier_fraction - 0.05:
                    T, ver = T_f, ver_f
            t = tm.add("fine_icp", t)
        detections.append(Detection(db.objects[obj]["name"], obj, ci, T, ver.score, ver.mse, ver.inlier_fraction,
                                    ver.explained_fraction, v, dist))
        done(n_hyp, True, "detected")
    report(progress, len(seg.clusters), len(seg.clusters))
    notes = list(seg.notes)
    if not seg.clusters:
        notes.append("no clusters in the scene (empty result)")
    return RecognitionResult(detections, reports, seg, tm.t, notes)
