"""The design's experiment (chapter 5) on synthetic ground truth: objects on a table, seen at
several camera tilts, recognised, and scored by a confusion matrix and pose errors.

A ground-truth object counts as recognised by the detection whose translation lies within
``match_distance`` (m) of it; ``"missed"`` otherwise. Pose errors: ADD (mean distance of the
model vertices under the two poses, m), correct below ``add_fraction`` × diameter (BOP's
ADD-0.1d), ADI/ADD-S for symmetric objects (same threshold), and the detection's MSE (m²).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from posekit.recognition.database import ViewDatabase
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.recognize import recognize
from posekit.recognition.scene_gen import SceneObject, render_scene, tilted_camera
from posekit.types.cloud import TriangleMesh
from posekit.util.progress import Progress, report

__all__ = ["EvaluationResult", "add_error", "adi_error", "evaluate_tilts", "merge_scene_scores", "score_detections", "score_scene",
           "table_layout"]


def add_error(vertices: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADD (m): mean distance of ``(N, 3)`` model vertices (m) under the two poses."""
    a = vertices @ T_est[:3, :3].T + T_est[:3, 3]
    b = vertices @ T_true[:3, :3].T + T_true[:3, 3]
    return float(np.linalg.norm(a - b, axis=1).mean())


def adi_error(vertices: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """ADI / ADD-S (m): mean distance from each true-posed vertex to the nearest estimated-posed
    vertex — the metric for symmetric objects (a box turned by 180° has ADD ≈ its size but
    ADI ≈ 0)."""
    from scipy.spatial import cKDTree

    a = vertices @ T_est[:3, :3].T + T_est[:3, 3]
    b = vertices @ T_true[:3, :3].T + T_true[:3, 3]
    return float(cKDTree(a).query(b)[0].mean())


def table_layout(meshes: dict[str, TriangleMesh], spacing: float = 0.3, per_row: int = 4) -> list[SceneObject]:
    """Objects (mesh vertices in m) on a grid on the table, each resting on its lowest point,
    yawed by 0.7 rad × its index."""
    out = []
    names = list(meshes)
    rows = (len(names) + per_row - 1) // per_row
    for i, name in enumerate(names):
        m = meshes[name]
        T = np.eye(4)
        c, s = np.cos(0.7 * i), np.sin(0.7 * i)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        x = (i % per_row - (per_row - 1) / 2) * spacing
        y = ((rows - 1) / 2 - i // per_row) * spacing
        T[:3, 3] = [x, y, -np.asarray(m.vertices)[:, 2].min()]
        out.append(SceneObject(name, m, T))
    return out


@dataclass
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


def score_detections(detections, truth: dict[str, np.ndarray], vertices: dict[str, np.ndarray],
                     diameters: dict[str, float], *, match_distance: float = 0.05,
                     add_fraction: float = 0.1) -> dict[str, dict]:
    """Score recognised ``detections`` against ground truth ``truth`` (name → ``T_camera_object``):
    per object ``{"predicted", "add_m", "adi_m", "mse_m2", "add_ok", "adi_ok"}`` (errors only for
    correct detections; ``vertices``: name → (N, 3) model points in metres)."""
    out: dict[str, dict] = {}
    for name, Tg in truth.items():
        near = sorted((d for d in detections
                       if np.linalg.norm(d.T_camera_object[:3, 3] - Tg[:3, 3]) < match_distance),
                      key=lambda d: np.linalg.norm(d.T_camera_object[:3, 3] - Tg[:3, 3]))
        pred = near[0].object_name if near else "missed"
        entry: dict = {"predicted": pred}
        if pred == name:
            v = vertices[name]
            e, e_s = add_error(v, near[0].T_camera_object, Tg), adi_error(v, near[0].T_camera_object, Tg)
            entry.update({"add_m": e, "adi_m": e_s, "mse_m2": float(near[0].mse),
                          "add_ok": bool(e < add_fraction * diameters.get(name, np.inf)),
                          "adi_ok": bool(e_s < add_fraction * diameters.get(name, np.inf))})
        out[name] = entry
    return out


def score_scene(meshes: dict[str, TriangleMesh], db: ViewDatabase, config: RecognitionConfig | None, tilt: float,
                index: int, *, distance: float = 0.9, match_distance: float = 0.05, add_fraction: float = 0.1,
                seed: int = 0) -> dict:
    """Render scene number ``index`` (noise seeded by ``(seed, index)``) at camera ``tilt`` (deg),
    recognise it and score every object (:func:`score_detections`):
    ``{"tilt_deg", "index", "time_s", "objects": {name: {...}}}``."""
    import time

    sc = render_scene(table_layout(meshes), tilted_camera(tilt, distance=distance),
                      rng=np.random.default_rng([seed, index]))
    t0 = time.perf_counter()
    r = recognize(sc.points, db, config)
    seconds = time.perf_counter() - t0
    objects = score_detections(r.detections, sc.T_camera_object,
                               {n: np.asarray(m.vertices) for n, m in meshes.items()},
                               {o["name"]: o["diameter_m"] for o in db.objects},
                               match_distance=match_distance, add_fraction=add_fraction)
    return {"tilt_deg": float(tilt), "index": int(index), "time_s": seconds, "objects": objects}


def merge_scene_scores(names: list[str], scores: list[dict]) -> EvaluationResult:
    """Sum per-scene scores (in the given order) into one :class:`EvaluationResult`."""
    res = EvaluationResult(names, {n: {} for n in names}, {n: [] for n in names}, {n: [] for n in names},
                           {n: 0 for n in names}, {n: [] for n in names}, {n: 0 for n in names})
    for sc in scores:
        res.times.append(sc["time_s"])
        for name, e in sc["objects"].items():
            pred = e["predicted"]
            res.confusion[name][pred] = res.confusion[name].get(pred, 0) + 1
            if pred == name:
                res.add[name].append(e["add_m"])
                res.mse[name].append(e["mse_m2"])
                res.add_ok[name] += int(e["add_ok"])
                res.adi[name].append(e["adi_m"])
                res.adi_ok[name] += int(e["adi_ok"])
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
