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

In the code: :func:`recognize` checks the scene's points, filters and segments them and builds
what every cluster shares once (``_Scene``: descriptor index, :class:`~.icp_stages.HypothesisRefiner`,
:class:`~.icp_stages.ModelPolisher`, the verification strategy); per cluster ``_recognize_cluster``
runs normals → descriptors → candidates (``_sweep_search`` or ``_knn_search``, each giving typed
:class:`~.candidates.Hypothesis` objects to ``_refine_and_verify``) → ``_fine_stage`` → a
:class:`Detection`.

A cluster can end without a detection; the reason is in :attr:`ClusterReport.reason`
("larger than any model", "no hypothesis passed verification", …) — never a silent guess.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.recognition.candidates import (
    ClusterQuery,
    Hypothesis,
    SweepHypotheses,
    ViewCache,
    all_view_distances,
    knn_hypotheses,
)
from posekit.recognition.database import ViewDatabase, derived
from posekit.recognition.describe import ObjectDescription, axis_rotation, describe
from posekit.recognition.filters import finite_rows, voxel_grid
from posekit.recognition.icp_stages import HypothesisRefiner, ModelPolisher
from posekit.recognition.matching import DescriptorIndex
from posekit.recognition.normals import estimate_normals
from posekit.recognition.occlusion import OccluderDepth
from posekit.recognition.pipeline_config import RecognitionConfig, VerificationConfig, VisibilityConfig
from posekit.recognition.pose import Verification, transform, verify, verify_visible
from posekit.recognition.segment import Segmentation, apply_filters, segment_scene
from posekit.recognition.sensor_frame import SensorFrame, resolve_sensor_frame
from posekit.registration import Target, build_target
from posekit.util.progress import Progress, report

__all__ = ["ClusterReport", "Detection", "RecognitionResult", "VerifiedHypothesis", "recognize"]


@dataclass(frozen=True, kw_only=True)
class Detection:
    """One recognised object: ``T_camera_object`` (4, 4) maps object (model) coordinates into
    the scene cloud's frame (m; the sensor's frame only when the cloud is stored in it); ``score``, ``mse`` (m²), ``inlier_fraction`` and
    ``explained_fraction`` are its verification's; ``view`` the training view that seeded it
    and ``descriptor_distance`` that view's distance to the cluster's descriptor."""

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

    def to_dict(self) -> dict[str, Any]:
        """The detection as ``detections.json`` writes it (JSON types, MSE as ``mse_m2``)."""
        return {"object": self.object_name, "T_camera_object": self.T_camera_object.tolist(), "score": self.score,
                "mse_m2": self.mse, "inlier_fraction": self.inlier_fraction,
                "explained_fraction": self.explained_fraction, "cluster": self.cluster, "view": self.view,
                "descriptor_distance": self.descriptor_distance}


@dataclass(frozen=True, kw_only=True)
class ClusterReport:
    """What happened to one cluster: size, extent (m), the hypotheses scored, the detection or
    why there is none."""

    index: int
    n_points: int
    centroid: np.ndarray
    extent: float
    n_hypotheses: int
    detected: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        """The report as ``detections.json`` writes it (JSON types, units in the keys)."""
        return {"index": self.index, "n_points": self.n_points, "centroid_m": self.centroid.tolist(),
                "extent_m": self.extent, "n_hypotheses": self.n_hypotheses, "detected": self.detected,
                "reason": self.reason}


@dataclass(frozen=True, kw_only=True)
class RecognitionResult:
    """Detections (at most one per cluster; ``T_camera_object`` in the scene cloud's frame), a
    report per cluster, the segmentation (in the sensor frame), wall time per stage (s), notes
    on the scene and ``T_scene_sensor`` (4, 4), the sensor frame recognition ran in
    (:mod:`.sensor_frame`)."""

    detections: list[Detection]
    clusters: list[ClusterReport]
    segmentation: Segmentation
    timings: dict[str, float]
    notes: list[str] = field(default_factory=list)
    T_scene_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True, kw_only=True)
class VerifiedHypothesis:
    """A hypothesis after refinement: its pose ``T_camera_object`` (4, 4) and verification."""

    hypothesis: Hypothesis
    T_camera_object: np.ndarray
    verification: Verification


class _Timer:
    """Wall time per stage (s): :meth:`lap` adds the time since the last mark to a stage."""

    def __init__(self) -> None:
        self.t: dict[str, float] = {}
        self._mark = time.perf_counter()

    def restart(self) -> None:
        self._mark = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.t[name] = self.t.get(name, 0.0) + now - self._mark
        self._mark = now


# --- verification strategies (``verification.occlusion_aware``) ---------------------------

@dataclass(frozen=True, kw_only=True)
class _VisibleModelVerifier:
    """:func:`~.pose.verify_visible`: the fused model (voxelised ``model_points``) visible at
    the pose, less what ``occluders`` hide and what lies on ``unclustered`` object points."""

    model_points: list[np.ndarray]
    model_trees: list[cKDTree]
    inlier_distance: float
    pixel: float
    occluders: OccluderDepth | None
    unclustered: cKDTree | None
    min_visible: float
    visibility: VisibilityConfig

    def check(self, obj: int, T: np.ndarray, source: np.ndarray, cluster: ClusterQuery) -> Verification:
        return verify_visible(self.model_points[obj], T, cluster.points, self.inlier_distance, cluster.tree,
                              self.model_trees[obj], pixel=self.pixel, occluders=self.occluders,
                              occlusion_margin=self.inlier_distance, unclustered_tree=self.unclustered,
                              visibility=self.visibility)


@dataclass(frozen=True, kw_only=True)
class _ViewVerifier:
    """:func:`~.pose.verify`: the matched view's ``source`` points as they are."""

    model_trees: list[cKDTree]
    inlier_distance: float
    min_visible: float = 0.0

    def check(self, obj: int, T: np.ndarray, source: np.ndarray, cluster: ClusterQuery) -> Verification:
        return verify(transform(T, source), cluster.points, self.inlier_distance, cluster.tree,
                      self.model_trees[obj], T)


_Verifier = _VisibleModelVerifier | _ViewVerifier


def _better(a: Verification, b: Verification, select: str) -> bool:
    if select == "mse":
        return a.mse < b.mse
    return (a.score, -a.mse) > (b.score, -b.mse)


# --- the scene: what every cluster shares ------------------------------------------------

def _model_structures(db: ViewDatabase, leaf: float) -> tuple[list, list, list]:
    """Per object: the fused model points, their k-d tree and the model voxelised to ``leaf``
    (verification), built once per database (:func:`~.database.derived`)."""

    def build() -> tuple[list, list, list]:
        clouds = [db.model_cloud(j)[0] for j in range(len(db.objects))]
        return clouds, [cKDTree(m) for m in clouds], [voxel_grid(m, leaf)[0] for m in clouds]

    return derived(db, "model_structures", (float(leaf),), build)


def _scene_leaf(cfg: RecognitionConfig) -> float:
    """The scene's voxel leaf (m): the last voxel filter's, else ``default_leaf``."""
    leaves = [f.leaf for f in cfg.filters if f.kind == "voxel_grid"]
    return float(leaves[-1]) if leaves else cfg.default_leaf


def _fine_pool(raw: np.ndarray, seg: Segmentation, cfg: RecognitionConfig) -> np.ndarray:
    """The full-resolution points off the plane: the fine stage's targets and the occluders."""
    if seg.plane is not None and seg.plane:
        sc = cfg.segmentation
        return np.compress(seg.plane.distances(raw) > max(sc.plane_threshold, sc.plane_margin), raw, axis=0)
    return raw


def _occluders(raw: np.ndarray, seg: Segmentation, fine_pool: np.ndarray, leaf: float) -> OccluderDepth | None:
    """The depth of the off-plane scene points, in cells of about ``leaf`` at the objects."""
    if not len(seg.object_points):
        return None
    z_med = float(np.median(seg.object_points[:, 2]))
    cell = leaf / max(z_med, 1e-3)  # guard: objects at the sensor
    return OccluderDepth(fine_pool, cell=cell, field_of_view=OccluderDepth.field_of_view_of(raw, inset=cell))


def _unclustered_tree(seg: Segmentation) -> cKDTree | None:
    """A k-d tree of the object points no cluster kept (``None`` when every one is kept)."""
    if seg.clusters and len(seg.object_points):
        in_cluster = np.zeros(len(seg.object_points), dtype=bool)
        in_cluster[np.concatenate(seg.clusters)] = True
        if not in_cluster.all():
            return cKDTree(seg.object_points[~in_cluster])
    return None


def _verifier(raw: np.ndarray, seg: Segmentation, fine_pool: np.ndarray, leaf: float, models: tuple[list, list],
              vc: VerificationConfig) -> _Verifier:
    """The verification strategy of ``vc`` (``models``: the model trees and voxelised models)."""
    model_trees, model_vox = models
    if not vc.occlusion_aware:
        return _ViewVerifier(model_trees=model_trees, inlier_distance=vc.inlier_distance)
    return _VisibleModelVerifier(model_points=model_vox, model_trees=model_trees, inlier_distance=vc.inlier_distance,
                                 pixel=leaf, occluders=_occluders(raw, seg, fine_pool, leaf),
                                 unclustered=_unclustered_tree(seg), min_visible=vc.min_visible_fraction,
                                 visibility=vc.visibility)


@dataclass(frozen=True, kw_only=True)
class _Scene:
    """Everything the clusters of one scene share: the database and settings, the descriptor
    index, the view CRHs of the roll axis, the stages (refiner, polisher, verifier, the
    candidate search), the voxelised fused models and the fine stage's point pool."""

    db: ViewDatabase
    cfg: RecognitionConfig
    index: DescriptorIndex
    crh_db: np.ndarray
    max_diameter: float
    refiner: HypothesisRefiner
    polisher: ModelPolisher
    verifier: _Verifier
    search: Callable[[_Scene, _ClusterWork, _Timer], tuple[VerifiedHypothesis | None, int]]
    model_points: list[np.ndarray]
    fine_pool: np.ndarray
    views: ViewCache

    @classmethod
    def build(cls, raw: np.ndarray, seg: Segmentation, db: ViewDatabase, cfg: RecognitionConfig) -> _Scene:
        mcfg = cfg.matching
        index = DescriptorIndex(db.descriptors(mcfg.descriptor), mcfg.metric, mcfg.backend)
        crh_db = db.crh_view_ray if cfg.pose.roll_axis == "view_ray" else db.crh_mean_normal
        max_diameter = max(o["diameter_m"] for o in db.objects)
        refiner = HypothesisRefiner.from_config(cfg)
        leaf = _scene_leaf(cfg)
        _, model_trees, model_vox = _model_structures(db, leaf)
        polisher = ModelPolisher.from_config(db, cfg)
        fine_pool = _fine_pool(raw, seg, cfg)
        return cls(db=db, cfg=cfg, index=index, crh_db=crh_db, max_diameter=max_diameter, refiner=refiner,
                   polisher=polisher, verifier=_verifier(raw, seg, fine_pool, leaf, (model_trees, model_vox),
                                                         cfg.verification),
                   search=_sweep_search if mcfg.sweep_objects > 0 else _knn_search, model_points=model_vox,
                   fine_pool=fine_pool, views=ViewCache(db, cfg))


# --- one cluster: describe -> candidates -> ICP -> verification -> fine stage -------------

@dataclass(frozen=True, kw_only=True)
class _ClusterWork:
    """A described cluster: what the candidates need (``query``) and its registration target."""

    query: ClusterQuery
    target: Target


def _normals(points: np.ndarray, cfg: RecognitionConfig) -> tuple[np.ndarray, np.ndarray]:
    if cfg.normals.radius is not None:
        return estimate_normals(points, radius=cfg.normals.radius)
    return estimate_normals(points, k=cfg.normals.k)


def _cluster_work(scene: _Scene, cpts: np.ndarray, centroid: np.ndarray, desc: ObjectDescription) -> _ClusterWork:
    """The cluster's roll axis, its CRH about it and its registration target (probe stage)."""
    roll_axis = scene.cfg.pose.roll_axis
    target = build_target(cpts, "kdtree", dim=3, config=scene.refiner.stages[0])
    query = ClusterQuery(points=cpts, tree=target.tree, centroid=centroid, description=desc,
                         roll_histogram=desc.crh_view_ray if roll_axis == "view_ray" else desc.crh_mean_normal,
                         R_axis=axis_rotation(desc.centroid, desc.mean_normal, roll_axis))
    return _ClusterWork(query=query, target=target)


def _polish_on_cluster(scene: _Scene, work: _ClusterWork, obj: int, source: np.ndarray, T: np.ndarray,
                       ver: Verification, tm: _Timer) -> tuple[np.ndarray, Verification]:
    """A close but unaccepted fit (a partial cluster pulls the view's points astray): the
    cluster's own points onto the fused model, point-to-plane; the better of the two."""
    T_p = scene.polisher.polish(work.query.points, obj, T)
    tm.lap("icp")
    if T_p is not None:
        ver_p = scene.verifier.check(obj, T_p, source, work.query)
        tm.lap("verification")
        if ver_p.score > ver.score:
            return T_p, ver_p
    return T, ver


def _refine_one(scene: _Scene, work: _ClusterWork, h: Hypothesis, tm: _Timer) -> VerifiedHypothesis | None:
    """ICP and verification of one hypothesis; ``None`` when rejected after the probe stage."""
    icp, vc = scene.cfg.icp, scene.cfg.verification
    source = scene.views.get(h.view).source
    T = h.T_camera_object
    if icp.enabled:
        refined = scene.refiner.refine(source, work.target, work.query.tree, T)
        tm.lap("icp")
        if refined is None:
            return None
        T = refined
    ver = scene.verifier.check(h.object_index, T, source, work.query)
    tm.lap("verification")
    if icp.enabled and icp.polish_min_score <= ver.score < vc.accept_score:
        T, ver = _polish_on_cluster(scene, work, h.object_index, source, T, ver, tm)
    return VerifiedHypothesis(hypothesis=h, T_camera_object=T, verification=ver)


def _refine_and_verify(scene: _Scene, work: _ClusterWork, hyps: Iterable[Hypothesis],
                       tm: _Timer) -> VerifiedHypothesis | None:
    """Refine ``hyps`` in order; the best that passes verification (``None`` if none does),
    stopping at the first that reaches ``verification.accept_score``."""
    vc = scene.cfg.verification
    best = None
    for h in hyps:  # a lazy sweep computes an object's hypotheses here
        tm.lap("hypotheses")
        cand = _refine_one(scene, work, h, tm)
        if cand is None:
            continue
        ver = cand.verification
        if vc.enabled and not ver.passes(vc.min_inlier_fraction, vc.min_explained_fraction, scene.verifier.min_visible):
            continue
        if best is None or _better(ver, best.verification, vc.select):
            best = cand
        if ver.score >= vc.accept_score:  # good enough: leave the other hypotheses
            break
    return best


def _sweep_search(scene: _Scene, work: _ClusterWork, tm: _Timer) -> tuple[VerifiedHypothesis | None, int]:
    """The view sweep of the descriptor's first objects, then of the others when no fit
    reaches ``matching.sweep_fallback_score``; the best fit and the hypotheses scored."""
    db, cfg = scene.db, scene.cfg
    mcfg, n_obj = cfg.matching, len(db.objects)
    all_d = all_view_distances(work.query.description, mcfg, db)
    tm.lap("matching")
    first = SweepHypotheses(work.query, all_d, db, cfg, (0, mcfg.sweep_objects))
    tm.lap("hypotheses")
    best = _refine_and_verify(scene, work, first, tm)
    n_hyp = first.n_scored
    if mcfg.sweep_objects < n_obj and (best is None or best.verification.score < mcfg.sweep_fallback_score):
        # no convincing fit among the descriptor's first objects: sweep the others too
        more = SweepHypotheses(work.query, all_d, db, cfg, (mcfg.sweep_objects, n_obj))
        other = _refine_and_verify(scene, work, more, tm)
        n_hyp += more.n_scored
        if other is not None and (best is None or _better(other.verification, best.verification,
                                                          cfg.verification.select)):
            best = other
    return best, n_hyp


def _knn_search(scene: _Scene, work: _ClusterWork, tm: _Timer) -> tuple[VerifiedHypothesis | None, int]:
    """The design's k nearest views (``matching.sweep_objects: 0``); the best fit and the
    hypotheses scored."""
    hyps, n_hyp = knn_hypotheses(work.query, scene.index, scene.db, scene.cfg, scene.views, scene.crh_db)
    tm.lap("matching")
    tm.lap("hypotheses")
    return _refine_and_verify(scene, work, hyps, tm), n_hyp


def _fine_stage(scene: _Scene, work: _ClusterWork, best: VerifiedHypothesis, tm: _Timer) -> VerifiedHypothesis:
    """The winner polished point-to-plane: the full-resolution scene points around the cluster
    and the posed model, registered to the fused model (object frame; its k-d tree and normals
    are per database); kept unless its inlier fraction drops by more than
    ``icp.fine_max_inlier_drop``."""
    icp = scene.cfg.icp
    if not (icp.enabled and icp.fine_iterations > 0):
        return best
    tm.restart()
    obj, T = best.hypothesis.object_index, best.T_camera_object
    both = np.vstack([work.query.points, transform(T, scene.model_points[obj])])
    margin = icp.fine_crop_factor * icp.fine_max_distance
    lo, hi = both.min(axis=0) - margin, both.max(axis=0) + margin
    inside = np.ones(len(scene.fine_pool), dtype=bool)
    for a in range(3):
        inside &= (scene.fine_pool[:, a] >= lo[a]) & (scene.fine_pool[:, a] <= hi[a])
    T_f = scene.polisher.polish(np.compress(inside, scene.fine_pool, axis=0), obj, T)
    if T_f is not None:
        ver_f = scene.verifier.check(obj, T_f, scene.views.get(best.hypothesis.view).source, work.query)
        if ver_f.inlier_fraction >= best.verification.inlier_fraction - icp.fine_max_inlier_drop:
            best = replace(best, T_camera_object=T_f, verification=ver_f)
    tm.lap("fine_icp")
    return best


def _detection(scene: _Scene, ci: int, best: VerifiedHypothesis) -> Detection:
    h, ver = best.hypothesis, best.verification
    return Detection(object_name=scene.db.objects[h.object_index]["name"], object_index=h.object_index, cluster=ci,
                     T_camera_object=best.T_camera_object, score=ver.score, mse=ver.mse,
                     inlier_fraction=ver.inlier_fraction, explained_fraction=ver.explained_fraction, view=h.view,
                     descriptor_distance=h.descriptor_distance)


def _recognize_cluster(scene: _Scene, ci: int, cpts: np.ndarray, tm: _Timer) -> tuple[Detection | None, ClusterReport]:
    """Cluster ``ci`` (points ``cpts``): its detection (or ``None``) and its report."""
    cfg = scene.cfg
    c = cpts.mean(axis=0)
    extent = float(np.linalg.norm(cpts.max(axis=0) - cpts.min(axis=0)))
    cluster_report = partial(ClusterReport, index=ci, n_points=len(cpts), centroid=c, extent=extent)
    if extent > cfg.max_extent_factor * scene.max_diameter:
        return None, cluster_report(n_hypotheses=0, detected=False,
                                    reason=f"cluster extent {extent:.3f} m is larger than any model (largest "
                                           f"diameter {scene.max_diameter:.3f} m)")
    tm.restart()
    cn, ccurv = _normals(cpts, cfg)
    tm.lap("normals")
    mcfg = cfg.matching
    try:
        desc = describe(cpts, cn, esf_samples=mcfg.esf_samples, rng=np.random.default_rng([cfg.seed, ci]),
                        which=(mcfg.descriptor,), curvature=ccurv, cvfh_tolerance=mcfg.cvfh_tolerance)
    except DataError as exc:
        return None, cluster_report(n_hypotheses=0, detected=False, reason=f"no descriptor: {exc}")
    tm.lap("descriptors")
    work = _cluster_work(scene, cpts, c, desc)
    best, n_hyp = scene.search(scene, work, tm)
    if best is None:
        vc = cfg.verification
        return None, cluster_report(n_hypotheses=n_hyp, detected=False,
                                    reason=f"no hypothesis of {n_hyp} passed verification (inlier >= "
                                           f"{vc.min_inlier_fraction}, explained >= {vc.min_explained_fraction})")
    best = _fine_stage(scene, work, best, tm)
    return _detection(scene, ci, best), cluster_report(n_hypotheses=n_hyp, detected=True, reason="detected")


# --- the scene's points and the orchestrator ------------------------------------------------

def _scene_points(scene_points: np.ndarray, cfg: RecognitionConfig) -> np.ndarray:
    """The finite ``(N, 3)`` scene points (m), refused when they look like millimetres (the
    median range of an even sample of about ``units_check_points`` points)."""
    raw = np.asarray(scene_points, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise DataError(f"scene points must have shape (N, 3), got {raw.shape}")
    raw = np.compress(finite_rows(raw), raw, axis=0)
    if len(raw) == 0:
        raise DataError("scene has no finite points")
    median_range = float(np.median(np.linalg.norm(raw[:: max(1, len(raw) // cfg.units_check_points)], axis=1)))
    if median_range > cfg.max_median_range:
        raise DataError(f"scene points have a median range of {median_range:.1f} m (> {cfg.max_median_range} m): "
                        "the scene looks like millimetres; convert it to metres (×0.001)")
    return raw


def _in_sensor_frame(raw: np.ndarray, cfg: RecognitionConfig, sensor_pose: np.ndarray | None,
                     viewpoint: np.ndarray | None) -> tuple[np.ndarray, SensorFrame, list[str]]:
    """The scene points in the sensor frame, the frame and notes. Points behind the sensor
    (z <= 0 in its frame) are dropped only when a sensor frame was given or derived (a sensor
    pose, a ``VIEWPOINT`` or a −z optical axis); an untouched identity frame keeps every point
    (e.g. a scene stored in a z-up world frame keeps its table)."""
    frame = resolve_sensor_frame(raw, sensor_pose=sensor_pose, viewpoint=viewpoint, optical_axis=cfg.optical_axis,
                                 min_axis_fraction=cfg.min_axis_fraction)
    notes = [frame.note] if frame.note else []
    pts = raw if frame.is_identity else frame.to_sensor(raw)
    front = pts[:, 2] > 0
    if frame.source != "identity" and not front.all():
        notes.append(f"{int((~front).sum())} of {len(pts)} scene points lie behind the sensor (z <= 0 in its "
                     "frame) and were dropped")
        pts = np.compress(front, pts, axis=0)
    return pts, frame, notes


def _filtered(raw: np.ndarray, cfg: RecognitionConfig) -> np.ndarray:
    """The scene after ``cfg.filters``; DataError when they leave no point."""
    pts = apply_filters(raw, cfg.filters)
    if len(pts) == 0:
        kinds = ", ".join(f.kind for f in cfg.filters)
        raise DataError(f"the scene's filters ({kinds}) left none of its {len(raw)} points in front of the sensor; "
                        "check the pass-through limits (sensor frame, m)")
    return pts


def recognize(scene_points: np.ndarray, db: ViewDatabase, config: RecognitionConfig | None = None,
              progress: Progress | None = None, *, sensor_pose: np.ndarray | None = None,
              viewpoint: np.ndarray | None = None) -> RecognitionResult:
    """Recognise the database's objects in one scene.

    Parameters
    ----------
    scene_points
        ``(N, 3)`` scene points in the scene cloud's frame (m); NaN rows (invalid pixels) allowed.
    db
        The trained view database.
    config
        Pipeline settings (default :class:`RecognitionConfig`).
    progress
        Told the clusters done so far.
    sensor_pose, viewpoint
        ``(4, 4)`` ``T_scene_sensor`` given by the user, and the cloud's own ``VIEWPOINT``
        (identity or ``None``: says nothing); see :func:`~.sensor_frame.resolve_sensor_frame`.

    Returns
    -------
    RecognitionResult
        Detections (at most one per cluster, poses in the scene cloud's frame), a report per
        cluster, timings per stage (s).

    Raises
    ------
    DataError
        No finite point, millimetres, no point in front of the sensor, or none left by the filters.
    """
    cfg = config or RecognitionConfig()
    raw = _scene_points(scene_points, cfg)
    raw, frame, frame_notes = _in_sensor_frame(raw, cfg, sensor_pose, viewpoint)
    rng = np.random.default_rng(cfg.seed)
    tm = _Timer()
    pts = _filtered(raw, cfg)
    tm.lap("filters")
    seg = segment_scene(pts, cfg.segmentation, rng)
    tm.lap("segmentation")
    scene = _Scene.build(raw, seg, db, cfg)
    detections, reports = [], []
    for ci, idx in enumerate(seg.clusters):
        report(progress, ci, len(seg.clusters))
        det, rep = _recognize_cluster(scene, ci, seg.object_points[idx], tm)
        if det is not None:
            detections.append(det)
        reports.append(rep)
    report(progress, len(seg.clusters), len(seg.clusters))
    notes = frame_notes + list(seg.notes)
    if not seg.clusters:
        notes.append("no clusters in the scene (empty result)")
    if not frame.is_identity:
        detections = [replace(d, T_camera_object=frame.to_scene_pose(d.T_camera_object)) for d in detections]
        R, t = frame.T_scene_sensor[:3, :3], frame.T_scene_sensor[:3, 3]
        reports = [replace(r, centroid=R @ r.centroid + t) for r in reports]
    return RecognitionResult(detections=detections, clusters=reports, segmentation=seg, timings=tm.t, notes=notes,
                             T_scene_sensor=frame.T_scene_sensor)
