"""The design's experiment (chapter 5) on synthetic ground truth: objects on a table, seen at
several camera tilts, recognised, and scored by a confusion matrix and pose errors.

A ground-truth object counts as recognised by the detection whose translation lies within
``match_distance`` (m) of it; ``"missed"`` otherwise. Pose errors: ADD (mean distance of the
model vertices under the two poses, m), correct below ``add_fraction`` × diameter (BOP's
ADD-0.1d), ADI/ADD-S for symmetric objects (same threshold), and the detection's MSE (m²).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from posekit.recognition.database import ViewDatabase
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.recognize import Detection, recognize
from posekit.recognition.scene_gen import SceneObject, render_scene, tilted_camera
from posekit.types.cloud import TriangleMesh
from posekit.util.progress import Progress, report

__all__ = ["EvaluationResult", "ObjectScore", "PoseErrors", "SceneScore", "add_error", "adi_error", "evaluate_tilts",
           "merge_scene_scores", "score_detections", "score_scene", "table_layout"]


def add_error(vertices: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADD (m): mean distance of ``(N, 3)`` model vertices (m) under the two poses."""
    a = vertices @ T_est[:3, :3].T + T_est[:3, 3]
    b = vertices @ T_true[:3, :3].T + T_true[:3, 3]
    return float(np.linalg.norm(a - b, axis=1).mean())


def adi_error(vertices: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADI / ADD-S (m): mean distance from each true-posed vertex to the nearest estimated-posed
    vertex — the metric for symmetric objects (a box turned by 180° has ADD ≈ its size but
    ADI ≈ 0)."""
    a = vertices @ T_est[:3, :3].T + T_est[:3, 3]
    b = vertices @ T_true[:3, :3].T + T_true[:3, 3]
    return float(cKDTree(a).query(b)[0].mean())


def table_layout(meshes: dict[str, TriangleMesh], spacing: float = 0.3, per_row: int = 4,
                 yaw_step: float = 0.7) -> list[SceneObject]:
    """Objects (mesh vertices in m) on a grid of ``spacing`` (m), ``per_row`` to a row, on the
    table, each resting on its lowest point, yawed by ``yaw_step`` (rad) × its index."""
    out = []
    names = list(meshes)
    rows = (len(names) + per_row - 1) // per_row
    for i, name in enumerate(names):
        m = meshes[name]
        T = np.eye(4)
        c, s = np.cos(yaw_step * i), np.sin(yaw_step * i)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        x = (i % per_row - (per_row - 1) / 2) * spacing
        y = ((rows - 1) / 2 - i // per_row) * spacing
        T[:3, 3] = [x, y, -np.asarray(m.vertices)[:, 2].min()]
        out.append(SceneObject(name, m, T))
    return out


@dataclass(frozen=True, kw_only=True)
class PoseErrors:
    """Pose errors of a correct detection: ADD and ADI (m), the detection's MSE (m²) and
    whether ADD / ADI lie below the threshold (``add_fraction`` × diameter)."""

    add_m: float
    adi_m: float
    mse_m2: float
    add_ok: bool
    adi_ok: bool


@dataclass(frozen=True, kw_only=True)
class ObjectScore:
    """How one ground-truth object fared in one scene: ``predicted``, the name of the nearest
    detection within the match distance (``"missed"`` for none), and for a correct one its
    :class:`PoseErrors` (``None`` otherwise)."""

    predicted: str
    errors: PoseErrors | None = None

    def to_dict(self) -> dict[str, Any]:
        """``{"predicted"}``, plus ``add_m, adi_m, mse_m2, add_ok, adi_ok`` for a correct one."""
        out: dict[str, Any] = {"predicted": self.predicted}
        if self.errors is not None:
            e = self.errors
            out.update({"add_m": e.add_m, "adi_m": e.adi_m, "mse_m2": e.mse_m2, "add_ok": e.add_ok,
                        "adi_ok": e.adi_ok})
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObjectScore:
        """The inverse of :meth:`to_dict` (a batch task's stored result)."""
        errors = None
        if "add_m" in data:
            errors = PoseErrors(add_m=data["add_m"], adi_m=data["adi_m"], mse_m2=data["mse_m2"],
                                add_ok=data["add_ok"], adi_ok=data["adi_ok"])
        return cls(predicted=data["predicted"], errors=errors)


@dataclass(frozen=True, kw_only=True)
class SceneScore:
    """The scores of one scene's objects (name → :class:`ObjectScore`), the recognition time
    (s) and what the scene was: ``tilt_deg`` and ``index`` (generated) or ``scene`` (recorded)."""

    objects: dict[str, ObjectScore]
    time_s: float
    tilt_deg: float | None = None
    index: int | None = None
    scene: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON types, the scene's own keys first (a batch task's result)."""
        head = {k: v for k, v in (("scene", self.scene), ("tilt_deg", self.tilt_deg), ("index", self.index))
                if v is not None}
        return {**head, "time_s": self.time_s, "objects": {n: o.to_dict() for n, o in self.objects.items()}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SceneScore:
        """The inverse of :meth:`to_dict`; object scores may already be :class:`ObjectScore`."""
        objects = {n: o if isinstance(o, ObjectScore) else ObjectScore.from_dict(o) for n, o in data["objects"].items()}
        return cls(objects=objects, time_s=data["time_s"], tilt_deg=data.get("tilt_deg"), index=data.get("index"),
                   scene=data.get("scene"))


@dataclass(kw_only=True)
class EvaluationResult:
    """``confusion[truth][predicted]`` counts (``"missed"`` for no detection), per-object lists
    of ADD (m) and MSE (m²) of the correct detections, ``add_ok`` counts, times (s)."""

    names: list[str]
    confusion: dict[str, dict[str, int]] = field(default_factory=dict)
    add: dict[str, list[float]] = field(default_factory=dict)
    mse: dict[str, list[float]] = field(default_factory=dict)
    add_ok: dict[str, int] = field(default_factory=dict)
    adi: dict[str, list[float]] = field(default_factory=dict)
    adi_ok: dict[str, int] = field(default_factory=dict)
    times: list[float] = field(default_factory=list)

    @property
    def n_scenes_objects(self) -> int:
        return sum(sum(v.values()) for v in self.confusion.values())

    @property
    def n_correct(self) -> int:
        return sum(self.confusion[n].get(n, 0) for n in self.names)

    @property
    def n_add_ok(self) -> int:
        return sum(self.add_ok.values())

    @property
    def n_adi_ok(self) -> int:
        return sum(self.adi_ok.values())


def score_detections(detections: Iterable[Detection], truth: dict[str, np.ndarray], vertices: dict[str, np.ndarray],
                     diameters: dict[str, float], *, match_distance: float = 0.05,
                     add_fraction: float = 0.1) -> dict[str, ObjectScore]:
    """Score recognised ``detections`` against ground truth ``truth`` (name → ``T_camera_object``):
    an :class:`ObjectScore` per object (errors only for correct detections; ``vertices``:
    name → (N, 3) model points in metres)."""
    detections = list(detections)
    out: dict[str, ObjectScore] = {}
    for name, Tg in truth.items():
        near = sorted((d for d in detections
                       if np.linalg.norm(d.T_camera_object[:3, 3] - Tg[:3, 3]) < match_distance),
                      key=lambda d: np.linalg.norm(d.T_camera_object[:3, 3] - Tg[:3, 3]))
        pred = near[0].object_name if near else "missed"
        if pred != name:
            out[name] = ObjectScore(predicted=pred)
            continue
        v, limit = vertices[name], add_fraction * diameters.get(name, np.inf)
        e, e_s = add_error(v, near[0].T_camera_object, Tg), adi_error(v, near[0].T_camera_object, Tg)
        out[name] = ObjectScore(predicted=pred, errors=PoseErrors(add_m=e, adi_m=e_s, mse_m2=float(near[0].mse),
                                                                  add_ok=bool(e < limit), adi_ok=bool(e_s < limit)))
    return out


def score_scene(meshes: dict[str, TriangleMesh], db: ViewDatabase, config: RecognitionConfig | None, tilt: float,
                index: int, *, distance: float = 0.9, match_distance: float = 0.05, add_fraction: float = 0.1,
                seed: int = 0) -> SceneScore:
    """Render scene number ``index`` (noise seeded by ``(seed, index)``) at camera ``tilt`` (deg),
    recognise it and score every object (:func:`score_detections`)."""
    sc = render_scene(table_layout(meshes), tilted_camera(tilt, distance=distance),
                      rng=np.random.default_rng([seed, index]))
    t0 = time.perf_counter()
    r = recognize(sc.points, db, config)
    seconds = time.perf_counter() - t0
    objects = score_detections(r.detections, sc.T_camera_object,
                               {n: np.asarray(m.vertices) for n, m in meshes.items()},
                               {o["name"]: o["diameter_m"] for o in db.objects},
                               match_distance=match_distance, add_fraction=add_fraction)
    return SceneScore(objects=objects, time_s=seconds, tilt_deg=float(tilt), index=int(index))


def merge_scene_scores(names: list[str], scores: Iterable[SceneScore | Mapping[str, Any]]) -> EvaluationResult:
    """Sum per-scene scores (in the given order) into one :class:`EvaluationResult`; a score
    may be a :class:`SceneScore` or its :meth:`~SceneScore.to_dict` (a batch task's result)."""
    res = EvaluationResult(names=names, confusion={n: {} for n in names}, add={n: [] for n in names},
                           mse={n: [] for n in names}, add_ok={n: 0 for n in names}, adi={n: [] for n in names},
                           adi_ok={n: 0 for n in names})
    for sc in scores:
        sc = sc if isinstance(sc, SceneScore) else SceneScore.from_dict(sc)
        res.times.append(sc.time_s)
        for name, e in sc.objects.items():
            res.confusion[name][e.predicted] = res.confusion[name].get(e.predicted, 0) + 1
            if e.predicted == name and e.errors is not None:
                res.add[name].append(e.errors.add_m)
                res.mse[name].append(e.errors.mse_m2)
                res.add_ok[name] += int(e.errors.add_ok)
                res.adi[name].append(e.errors.adi_m)
                res.adi_ok[name] += int(e.errors.adi_ok)
    return res


def evaluate_tilts(meshes: dict[str, TriangleMesh], db: ViewDatabase, config: RecognitionConfig | None = None,
                   tilts: tuple[float, ...] = (-45, -30, -15, 0, 15), *, distance: float = 0.9,
                   match_distance: float = 0.05, add_fraction: float = 0.1, seed: int = 0,
                   progress: Progress | None = None) -> EvaluationResult:
    """Render one table scene per tilt, recognise it and score it (see the module notes and
    :func:`score_scene`; ``posekit eval-recognition`` runs the scenes as batch tasks).
    ``meshes``: name → mesh in metres (names as in the database)."""
    scores = []
    for k, tilt in enumerate(tilts):
        scores.append(score_scene(meshes, db, config, tilt, k, distance=distance, match_distance=match_distance,
                                  add_fraction=add_fraction, seed=seed))
        report(progress, k + 1, len(tilts))
    return merge_scene_scores(list(meshes), scores)
