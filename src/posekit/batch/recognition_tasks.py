"""``posekit eval-recognition`` as a batch: one task per generated table scene (camera tilt ×
repeat), each loading the database and meshes by path, merged into one evaluation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from posekit.config import load_config
from posekit.errors import DataError
from posekit.recognition.database import ViewDatabase, load_database
from posekit.recognition.evaluate import score_scene
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.types.cloud import UNIT_SCALE_TO_M, TriangleMesh

__all__ = ["eval_scene_task", "load_eval_meshes"]


def load_eval_meshes(models: list[str], db: ViewDatabase, units: str | None = None) -> dict[str, TriangleMesh]:
    """The meshes a database was trained on, in metres, by the database's object names."""
    from posekit.recognition.model_files import read_model

    meshes = {}
    for p in models:
        if not Path(p).is_file():
            raise DataError(f"{p}: model file not found")
        m = read_model(p, units=units)
        if not isinstance(m.geometry, TriangleMesh):
            raise DataError(f"{p}: eval-recognition needs meshes (the scene generator renders surfaces)")
        if m.name not in db.object_names:
            raise DataError(f"{p}: object {m.name!r} is not in the database (has {db.object_names})")
        scale = UNIT_SCALE_TO_M[next(o["units"] for o in db.objects if o["name"] == m.name)]
        meshes[m.name] = TriangleMesh(np.asarray(m.geometry.vertices) * scale, m.geometry.faces)
    return meshes


def eval_scene_task(db: str, models: list[str], units: str | None, config: dict[str, Any], tilt: float,
                    index: int, seed: int = 0, distance: float = 0.9) -> dict[str, Any]:
    """Task: render, recognise and score scene ``index`` at ``tilt`` degrees."""
    if not Path(db).is_file():
        raise DataError(f"{db}: database file not found")
    database = load_database(db)
    cfg = load_config(RecognitionConfig, config)
    return score_scene(load_eval_meshes(models, database, units), database, cfg, tilt, index,
                       distance=distance, seed=seed)
