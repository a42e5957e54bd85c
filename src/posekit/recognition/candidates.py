"""Candidate views and their pose hypotheses for one scene cluster.

Two ways (``matching.sweep_objects``):

* the view sweep (default): every view of the descriptor's best objects, ranked per object
  by a prescore read from distance grids (:class:`SweepHypotheses`, the batched pieces in
  :mod:`.hypotheses`);
* the design's k-NN (``sweep_objects: 0``): the ``matching.k`` nearest views (plus the
  ``matching.per_object`` nearest of every object), each with its CRH roll peaks, ranked by
  a k-d tree prescore (:func:`knn_hypotheses`).

Both give :class:`Hypothesis` objects in refinement order.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ConfigError
from posekit.recognition.crh import roll_hypotheses
from posekit.recognition.database import ViewDatabase, derived
from posekit.recognition.describe import ObjectDescription, axis_rotation
from posekit.recognition.hypotheses import (
    DistanceGrid,
    ViewTable,
    align_batch,
    initial_poses,
    prescore,
    roll_peaks,
)
from posekit.recognition.matching import DescriptorIndex, histogram_distances
from posekit.recognition.pipeline_config import MatchingConfig, RecognitionConfig
from posekit.recognition.pose import initial_pose, transform

__all__ = ["ClusterQuery", "Hypothesis", "SweepHypotheses", "ViewCache", "ViewSource", "all_view_distances",
           "knn_hypotheses", "view_sources"]


@dataclass(frozen=True, kw_only=True)
class Hypothesis:
    """One pose hypothesis of a cluster: object ``object_index`` seen as training view
    ``view`` (descriptor distance ``descriptor_distance``), initial ``T_camera_object`` (4, 4)."""

    object_index: int
    view: int
    descriptor_distance: float
    T_camera_object: np.ndarray


@dataclass(frozen=True, kw_only=True)
class ClusterQuery:
    """What the hypotheses of one scene cluster are built from: its ``points`` (camera frame,
    m) and their k-d ``tree``, its ``centroid``, its descriptors ``description``, the CRH of
    the configured roll axis ``roll_histogram`` and ``R_axis``, the rotation taking that axis
    onto +z (:func:`~posekit.recognition.describe.axis_rotation`)."""

    points: np.ndarray
    tree: cKDTree
    centroid: np.ndarray
    description: ObjectDescription
    roll_histogram: np.ndarray
    R_axis: np.ndarray


@dataclass(frozen=True, kw_only=True)
class ViewSource:
    """A training view as ICP and the prescore use it: ``source`` (≤ ``icp.source_points``
    points, object frame) and its k-d ``tree``, ``probe`` (≤ ``icp.prescore_points`` points,
    object frame), the ``centroid`` and unit ``mean_normal`` of the view (view frame)."""

    source: np.ndarray
    probe: np.ndarray
    centroid: np.ndarray
    mean_normal: np.ndarray
    tree: cKDTree


def view_sources(db: ViewDatabase, v: int, cfg: RecognitionConfig) -> ViewSource:
    """View ``v``'s :class:`ViewSource`."""
    vp, vn = db.view_cloud(v)
    src = transform(np.linalg.inv(db.T_view_model[v]), vp)
    sub = src[:: max(1, int(np.ceil(len(src) / max(cfg.icp.source_points, 1))))]
    probe = src[:: max(1, int(np.ceil(len(src) / max(cfg.icp.prescore_points, 1))))]
    mnv = vn[np.isfinite(vn).all(axis=1)].mean(axis=0)
    return ViewSource(source=sub, probe=probe, centroid=vp.mean(axis=0), mean_normal=mnv / np.linalg.norm(mnv),
                      tree=cKDTree(sub))


class ViewCache:
    """The :class:`ViewSource` of each view of ``db``, built when first asked for (one scene)."""

    def __init__(self, db: ViewDatabase, cfg: RecognitionConfig) -> None:
        self._db, self._cfg = db, cfg
        self._views: dict[int, ViewSource] = {}

    def get(self, v: int) -> ViewSource:
        """View ``v``'s :class:`ViewSource`."""
        if v not in self._views:
            self._views[v] = view_sources(self._db, v, self._cfg)
        return self._views[v]


def _query(index: DescriptorIndex, desc: ObjectDescription, name: str, k: int, cvfh_view: np.ndarray,
           ) -> tuple[np.ndarray, np.ndarray]:
    if name != "cvfh":
        return index.query(desc.vfh if name == "vfh" else desc.esf, k)
    best: dict[int, float] = {}
    for row in desc.cvfh:  # each region votes for the views of its nearest region rows
        rows, dists = index.query(row, k)
        for r, d in zip(rows, dists):
            v = int(cvfh_view[r])
            best[v] = min(best.get(v, np.inf), float(d))
    order = sorted(best, key=lambda v: best[v])[:k]
    return np.array(order, dtype=np.int64), np.array([best[v] for v in order])


def all_view_distances(desc: ObjectDescription, mcfg: MatchingConfig, db: ViewDatabase) -> np.ndarray:
    """``(V,)`` descriptor distance of every view (CVFH: the nearest pair of region rows)."""
    if mcfg.descriptor != "cvfh":
        return histogram_distances(desc.vfh if mcfg.descriptor == "vfh" else desc.esf,
                                   db.descriptors(mcfg.descriptor), mcfg.metric)
    rows = np.min([histogram_distances(r, db.desc_cvfh, mcfg.metric) for r in desc.cvfh], axis=0)
    out = np.full(db.n_views, np.inf)
    np.minimum.at(out, db.cvfh_view, rows)
    return out


def _candidates(index: DescriptorIndex, desc: ObjectDescription, mcfg: MatchingConfig, db: ViewDatabase,
                ) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest views, then the ``per_object`` nearest views of every object not
    among them (so every object gets a hypothesis whatever the other objects' views score)."""
    if mcfg.per_object <= 0:
        return _query(index, desc, mcfg.descriptor, mcfg.k, db.cvfh_view)
    all_d = all_view_distances(desc, mcfg, db)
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


def knn_hypotheses(query: ClusterQuery, index: DescriptorIndex, db: ViewDatabase, cfg: RecognitionConfig,
                   views: ViewCache, crh_db: np.ndarray) -> tuple[list[Hypothesis], int]:
    """The design's hypotheses: the k nearest views (+ ``per_object``), each with its CRH roll
    peaks, ranked by the prescore (mean truncated distances between a few view and cluster
    points, both ways); the best ``icp.max_hypotheses`` and the number scored."""
    candidates, dists = _candidates(index, query.description, cfg.matching, db)
    scored: list[tuple[float, Hypothesis]] = []  # (prescore (m, lower is better), hypothesis)
    cpts = query.points
    cluster_probe = cpts[:: max(1, int(np.ceil(len(cpts) / max(cfg.icp.prescore_points, 1))))]
    for v, dist in zip(candidates, dists):
        v = int(v)
        view = views.get(v)
        R_v = axis_rotation(view.centroid, view.mean_normal, cfg.pose.roll_axis)
        rolls = roll_hypotheses(query.roll_histogram, crh_db[v], max_peaks=cfg.pose.max_roll_peaks,
                                peak_ratio=cfg.pose.roll_peak_ratio, phase_only=cfg.pose.phase_only)
        for roll in rolls:
            T0 = initial_pose(query.centroid, query.R_axis, view.centroid, R_v, float(roll), db.T_view_model[v])
            scored.append((_knn_prescore(T0, view, query.tree, cluster_probe, cfg.icp.max_distance),
                           Hypothesis(object_index=int(db.view_object[v]), view=v, descriptor_distance=float(dist),
                                      T_camera_object=T0)))
    scored.sort(key=lambda h: h[0])
    return [h for _, h in scored[: cfg.icp.max_hypotheses]], len(scored)


def _knn_prescore(T0: np.ndarray, view: ViewSource, tree: cKDTree, cluster_probe: np.ndarray, reach: float) -> float:
    """Mean distances view -> cluster and cluster -> view of a few probe points, truncated at
    the ICP reach (m, lower is better)."""
    d0, _ = tree.query(transform(T0, view.probe), k=1, distance_upper_bound=reach)
    d1, _ = view.tree.query(transform(np.linalg.inv(T0), cluster_probe), k=1, distance_upper_bound=reach)
    return 0.5 * float(np.minimum(d0, reach).mean() + np.minimum(d1, reach).mean())


def _sweep_structures(db: ViewDatabase, n_probe: int, cell: float, cap: float) -> tuple[ViewTable, list[DistanceGrid]]:
    """The per-view table of the batched hypotheses and a distance grid of every fused model
    (object frame), built once per database and settings (:func:`~.database.derived`)."""

    def build() -> tuple[ViewTable, list[DistanceGrid]]:
        table = ViewTable.build([db.view_cloud(v) for v in range(db.n_views)], db.T_view_model, n_probe)
        return table, [DistanceGrid(db.model_cloud(j)[0], cell, cap) for j in range(len(db.objects))]

    return derived(db, "sweep_structures", (int(n_probe), float(cell), float(cap)), build)


class SweepHypotheses:
    """The view sweep (:mod:`.hypotheses`) of one cluster, iterated lazily.

    Hypotheses from every view of the objects ranked ``ranks[0]`` to ``ranks[1] - 1`` by the
    descriptor (their nearest view), ranked per object by the prescore, come in refinement
    order — round ``r`` holds every candidate object's ``r``-th best, objects in descriptor
    order — as :class:`Hypothesis`. An object's sweep is computed when its first hypothesis
    is due, so a cluster whose first hypothesis is accepted never pays for the other objects;
    :attr:`n_scored` counts the hypotheses scored so far."""

    def __init__(self, query: ClusterQuery, all_d: np.ndarray, db: ViewDatabase, cfg: RecognitionConfig,
                 ranks: tuple[int, int]) -> None:
        ic, pc = cfg.icp, cfg.pose
        if not pc.prescore_cell > 0 or not ic.max_distance > 0:
            raise ConfigError(f"pose.prescore_cell and icp.max_distance must be > 0, got {pc.prescore_cell} "
                              f"and {ic.max_distance}")
        self._desc, self._tree, self._all_d, self._db, self._cfg = query.description, query.tree, all_d, db, cfg
        self._h_s, self._R_s = query.roll_histogram, query.R_axis
        self._table, self._model_grids = _sweep_structures(db, ic.prescore_points, pc.prescore_cell, ic.max_distance)
        n_obj = len(db.objects)
        best_d = np.full(n_obj, np.inf)
        np.minimum.at(best_d, db.view_object, all_d)
        self.objects = np.argsort(best_d, kind="stable")[ranks[0]: min(ranks[1], n_obj)]
        cpts = self._cpts = query.points
        self._cgrid: DistanceGrid | None = None
        self._cprobe = cpts[np.linspace(0, len(cpts) - 1, max(ic.prescore_points, 1)).round().astype(np.int64)]
        self.n_scored = 0

    def _ranked(self, j: int) -> list[Hypothesis]:
        """The ``icp.per_object_hypotheses`` best hypotheses of object ``j``."""
        db, cfg, table = self._db, self._cfg, self._table
        ic, pc = cfg.icp, cfg.pose
        if self._cgrid is None:
            self._cgrid = DistanceGrid(self._cpts, pc.prescore_cell, ic.max_distance)
        crh_db = db.crh_view_ray if pc.roll_axis == "view_ray" else db.crh_mean_normal
        views = np.flatnonzero(db.view_object == j)
        rolls, valid = roll_peaks(self._h_s, crh_db[views], max_peaks=pc.sweep_rolls, peak_ratio=pc.roll_peak_ratio,
                                  phase_only=pc.phase_only)
        vi, ri = np.nonzero(valid)
        hv = views[vi]
        T0 = initial_poses(self._desc.centroid, self._R_s, table.centroid[hv], table.axes[pc.roll_axis][hv],
                           rolls[vi, ri], db.T_view_model[hv])
        pre = prescore(T0, table.probes[hv], self._cprobe, self._cgrid, self._model_grids[j])
        self.n_scored += len(hv)
        if pc.align_hypotheses > 0 and pc.align_iterations > 0:
            # the best by the initial prescore get a short batched ICP, then are ranked again
            top = np.argsort(pre, kind="stable")[: pc.align_hypotheses]
            step = max(1, table.probes.shape[1] // max(pc.align_points, 1))
            T0 = align_batch(T0[top], table.probes[hv[top], ::step], self._tree, ic.max_distance, pc.align_iterations)
            pre, hv = prescore(T0, table.probes[hv[top]], self._cprobe, self._cgrid, self._model_grids[j]), hv[top]
        order = np.argsort(pre, kind="stable")[: ic.per_object_hypotheses]
        return [Hypothesis(object_index=int(j), view=int(hv[o]), descriptor_distance=float(self._all_d[hv[o]]),
                           T_camera_object=T0[o]) for o in order]

    def __iter__(self) -> Iterator[Hypothesis]:
        ranked: list[list[Hypothesis]] = []
        for r in range(max(self._cfg.icp.per_object_hypotheses, 0)):
            for k, j in enumerate(self.objects):
                if k == len(ranked):
                    ranked.append(self._ranked(int(j)))
                if r < len(ranked[k]):
                    yield ranked[k][r]
