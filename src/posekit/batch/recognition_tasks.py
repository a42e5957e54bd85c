"""``posekit eval-recognition`` as a batch: one task per generated table scene (camera tilt ×
repeat), each loading the database and meshes by path, merged into one evaluation."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.model_files import read_model
from posekit.config import load_config, read_yaml_mapping
from posekit.errors import DataError, FormatError
from posekit.io.registry import detect
from posekit.recognition.database import ViewDatabase, load_database
from posekit.recognition.evaluate import SceneScore, score_detections, score_scene
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.recognize import recognize
from posekit.recognition.sensor_frame import viewpoint_pose
from posekit.types.cloud import UNIT_SCALE_TO_M, TriangleMesh

__all__ = ["eval_recorded_scene_task", "eval_scene_task", "load_eval_meshes", "read_truth"]


def load_eval_meshes(models: list[str], db: ViewDatabase, units: str | None = None, *,
                     points_ok: bool = False) -> dict[str, TriangleMesh | np.ndarray]:
    """The models a database was trained on, in metres, by the database's object names: meshes
    (the scene generator renders surfaces), or with ``points_ok`` also point models as (N, 3)
    arrays (enough to score recorded scenes)."""
    meshes: dict[str, TriangleMesh | np.ndarray] = {}
    for p in models:
        if not Path(p).is_file():
            raise DataError(f"{p}: model file not found")
        m = read_model(p, units=units)
        if m.name not in db.object_names:
            raise DataError(f"{p}: object {m.name!r} is not in the database (has {db.object_names})")
        scale = UNIT_SCALE_TO_M[next(o["units"] for o in db.objects if o["name"] == m.name)]
        if isinstance(m.geometry, TriangleMesh):
            meshes[m.name] = TriangleMesh(np.asarray(m.geometry.vertices) * scale, m.geometry.faces)
        elif points_ok:
            meshes[m.name] = m.geometry.xyz[m.geometry.finite_mask()] * scale
        else:
            raise DataError(f"{p}: generated scenes need meshes (the scene generator renders surfaces)")
    return meshes


def read_truth(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Ground truth of a recorded scene: a YAML mapping object name → 4×4 ``T_camera_object`` (m)."""
    p = Path(path)
    data = read_yaml_mapping(p, "ground-truth file")
    if not data:
        raise FormatError(p, "expected a mapping of object name -> 4x4 T_camera_object (metres)")
    out = {}
    for name, T in data.items():
        a = np.asarray(T, dtype=np.float64) if isinstance(T, list) else np.zeros(0)
        if a.shape != (4, 4) or not np.allclose(a[3], [0, 0, 0, 1]):
            raise FormatError(p, f"object {name!r}: expected a 4x4 rigid transform (last row 0 0 0 1)")
        out[str(name)] = a
    return out


def eval_recorded_scene_task(db: str, models: list[str], units: str | None, config: dict[str, Any], scene: str,
                             truth: str) -> dict[str, Any]:
    """Task: recognise a recorded scene (any point-cloud file) and score it against ``truth``
    (:meth:`~posekit.recognition.evaluate.SceneScore.to_dict`)."""
    for f in (db, scene, truth):
        if not Path(f).is_file():
            raise DataError(f"{f}: file not found")
    database = load_database(db)
    models_m = load_eval_meshes(models, database, units, points_ok=True)
    gt = read_truth(truth)
    unknown = sorted(set(gt) - set(models_m))
    if unknown:
        raise DataError(f"{truth}: objects {unknown} have no model among the given ones ({sorted(models_m)})")
    cloud = detect(scene, kind="pointcloud").readers["pointcloud"](scene)
    t0 = time.perf_counter()
    r = recognize(cloud.xyz[cloud.finite_mask()], database, load_config(RecognitionConfig, config),
                  viewpoint=viewpoint_pose(cloud))  # as `posekit recognize` does
    seconds = time.perf_counter() - t0
    verts = {n: (np.asarray(m.vertices) if isinstance(m, TriangleMesh) else m) for n, m in models_m.items()}
    objects = score_detections(r.detections, gt, verts, {o["name"]: o["diameter_m"] for o in database.objects})
    return SceneScore(objects=objects, time_s=seconds, scene=scene).to_dict()


def eval_scene_task(db: str, models: list[str], units: str | None, config: dict[str, Any], tilt: float,
                    index: int, seed: int = 0, distance: float = 0.9) -> dict[str, Any]:
    """Task: render, recognise and score scene ``index`` at ``tilt`` degrees
    (:meth:`~posekit.recognition.evaluate.SceneScore.to_dict`)."""
    if not Path(db).is_file():
        raise DataError(f"{db}: database file not found")
    database = load_database(db)
    cfg = load_config(RecognitionConfig, config)
    return score_scene(load_eval_meshes(models, database, units), database, cfg, tilt, index,  # type: ignore[arg-type]
                       distance=distance, seed=seed).to_dict()
