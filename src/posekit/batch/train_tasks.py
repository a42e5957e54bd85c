"""``posekit train`` as a batch: one task per (model, batch of views), then one per model to fuse
its cloud, merged into one database in the driver.

Every stage is the function that :func:`posekit.recognition.train.train_database` runs in
process, seeded by the model's position in the input list and the view's index, so the merged
database is identical to a single-process training whatever executor runs it.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.model_files import read_model
from posekit.batch.executor import BatchStatus, Executor, Task
from posekit.batch.runner import BatchReport, run_batch
from posekit.batch.store import TaskStore, file_identity, fingerprint
from posekit.config import config_to_dict, load_config
from posekit.errors import ConfigError, DataError
from posekit.recognition.database import ViewDatabase
from posekit.recognition.describe import ObjectDescription
from posekit.recognition.pipeline_config import TrainingConfig
from posekit.recognition.train import (
    assemble_database,
    fuse_model,
    model_surface,
    render_view_batch,
    view_directions,
)
from posekit.util.paths import listed_path

__all__ = ["MODEL_SUFFIXES", "TrainBatch", "collect_models", "fuse_task", "render_task", "train_batch"]

log = logging.getLogger(__name__)

MODEL_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".pcd")


def collect_models(paths: Sequence[str | os.PathLike[str]], *, allow_outside: bool = False) -> list[Path]:
    """Model files from files, folders (their model files, sorted by name) and ``.txt`` lists (one
    path per line, relative to the list; ``#`` comments).  Missing files are kept: their tasks
    fail and are reported, the others still run.  A listed path that leaves the list's folder
    (``../``, an absolute path elsewhere, a symlink out) is a :class:`DataError` naming the line
    unless ``allow_outside``."""
    out: list[Path] = []
    for p in (Path(q).absolute() for q in paths):  # absolute: workers may run elsewhere
        if p.suffix.lower() == ".txt":
            try:
                lines = p.read_text(encoding="utf-8").splitlines()
            except OSError as exc:
                raise DataError(f"{p}: cannot read the model list ({exc.strerror})") from exc
            listed = [(i, ln.split("#", 1)[0].strip()) for i, ln in enumerate(lines, 1)]
            listed = [(i, q) for i, q in listed if q]
            if not listed:
                raise DataError(f"{p}: the model list names no files")
            for i, q in listed:
                if Path(q).suffix.lower() not in MODEL_SUFFIXES:
                    raise DataError(f"{p}:{i}: {q!r} is not a model file ({', '.join(MODEL_SUFFIXES)})")
                out.append(listed_path(p.parent, q, source=p, line=i, allow_outside=allow_outside).absolute())
        elif p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in MODEL_SUFFIXES and q.is_file())
            if not found:
                raise DataError(f"{p}: folder holds no model files ({', '.join(MODEL_SUFFIXES)})")
            out += found
        else:
            out.append(p)
    if not out:
        raise DataError("no models to train")
    return out


def _read(path: str, units: str | None):
    """The model in file ``path``; DataError (the task's failure) when the file is missing."""
    if not Path(path).is_file():
        raise DataError(f"{path}: model file not found")
    return read_model(path, units=units)


def render_task(model: str, units: str | None, index: int, config: dict[str, Any], views: list[int]) -> dict:
    """Task: render and describe views ``views`` of model file ``model`` (number ``index``)."""
    cfg = load_config(TrainingConfig, config)
    src = _read(model, units)
    vr = render_view_batch(model_surface(src, index, cfg), cfg, views)
    k = len(vr.view_ids)
    d = vr.descriptors
    return {
        "name": src.name, "view_ids": np.asarray(vr.view_ids, dtype=np.int64),
        "T_view_model": np.stack(vr.T_view_model) if k else np.zeros((0, 4, 4)),
        "counts": np.array([len(p) for p in vr.points], dtype=np.int64),
        "points": np.concatenate(vr.points) if k else np.zeros((0, 3)),
        "normals": np.concatenate(vr.normals) if k else np.zeros((0, 3)),
        **{f: (np.stack([getattr(x, f) for x in d]) if k else np.zeros((0, 0)))
           for f in ("vfh", "esf", "crh_view_ray", "crh_mean_normal", "centroid", "mean_normal")},
        "cvfh_counts": np.array([len(x.cvfh) for x in d], dtype=np.int64),
        "cvfh": np.concatenate([x.cvfh for x in d]) if k else np.zeros((0, 0)),
        "seen": vr.seen.astype(np.int64),
    }


def fuse_task(model: str, units: str | None, index: int, config: dict[str, Any], seen: np.ndarray,
              n_views: int) -> dict:
    """Task: the fused model cloud and object record of model file ``model``."""
    cfg = load_config(TrainingConfig, config)
    src = _read(model, units)
    record, pts, nrm = fuse_model(src, model_surface(src, index, cfg), np.asarray(seen), n_views, cfg)
    return {"record": record, "points": pts, "normals": nrm}


def _rows(part: dict, j: int) -> list[tuple]:
    offs = np.concatenate([[0], np.cumsum(part["counts"])])
    coffs = np.concatenate([[0], np.cumsum(part["cvfh_counts"])])
    rows = []
    for i in range(len(part["view_ids"])):
        desc = ObjectDescription(
            vfh=part["vfh"][i], esf=part["esf"][i], crh_view_ray=part["crh_view_ray"][i],
            crh_mean_normal=part["crh_mean_normal"][i], centroid=part["centroid"][i],
            mean_normal=part["mean_normal"][i], cvfh=part["cvfh"][coffs[i]:coffs[i + 1]])
        rows.append((j, part["T_view_model"][i], part["points"][offs[i]:offs[i + 1]],
                     part["normals"][offs[i]:offs[i + 1]], desc))
    return rows


class TrainBatch:
    """What :func:`train_batch` returns: the database (``None`` when some model failed) and the
    reports of both stages."""

    def __init__(self, database: ViewDatabase | None, views: BatchReport, fuse: BatchReport,
                 failed_models: dict[str, str]) -> None:
        self.database = database
        self.views = views
        self.fuse = fuse
        self.failed_models = failed_models


def train_batch(models: Sequence[str | os.PathLike[str]], executor: Executor, config: TrainingConfig | None = None,
                *, units: str | None = None, views_per_task: int = 20, store_root: str | os.PathLike[str] | None = None,
                resume: bool = False, retries: int = 2,
                on_update: Callable[[str, BatchStatus], None] | None = None) -> TrainBatch:
    """Train ``models`` (files) through ``executor``; see the module notes.

    ``store_root``: folder keeping finished tasks (resume with ``resume=True``).  The database
    is assembled only when every model trained; otherwise ``database`` is ``None`` and
    ``failed_models`` says why each failed.
    """
    cfg = config or TrainingConfig()
    if views_per_task < 1:
        raise ConfigError(f"views_per_task (--views-per-task) must be >= 1, got {views_per_task}")
    paths = [Path(m) for m in models]
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        dup = sorted({s for s in stems if stems.count(s) > 1})
        raise DataError(f"model names (file stems) must be unique; repeated: {dup}")
    cdict = config_to_dict(cfg)
    n_dirs = len(view_directions(cfg))
    store = None
    if store_root is not None:
        # settings only: the inputs are in the task keys, so fixing or adding a model file and
        # resuming recomputes just the tasks of that file
        fp = fingerprint({"units": units, "config": cdict, "views_per_task": views_per_task})
        store = TaskStore(store_root, command="train", fingerprint=fp, resume=resume)
    ids = [fingerprint(file_identity(p))[:8] for p in paths]
    batches = [list(range(a, min(a + views_per_task, n_dirs))) for a in range(0, n_dirs, views_per_task)]
    tasks = [Task(f"views-{j:05d}-{ids[j]}-{b:03d}", "posekit.batch.train_tasks:render_task",
                  {"model": str(p), "units": units, "index": j, "config": cdict, "views": vb}, label=str(p))
             for j, p in enumerate(paths) for b, vb in enumerate(batches)]
    rep_views = run_batch(executor, tasks, store=store, retries=retries,
                          on_update=None if on_update is None else (lambda s: on_update("views", s)))
    failed = {str(f.task.label): (f.error or "").splitlines()[0] for f in rep_views.failures}
    fuse_tasks, parts = [], {}
    for j, p in enumerate(paths):
        if str(p) in failed:
            continue
        mine = [rep_views.values[f"views-{j:05d}-{ids[j]}-{b:03d}"] for b in range(len(batches))]
        parts[j] = mine
        seen = np.unique(np.concatenate([m["seen"] for m in mine])) if mine else np.zeros(0, np.int64)
        n_views = int(sum(len(m["view_ids"]) for m in mine))
        fuse_tasks.append(Task(f"model-{j:05d}-{ids[j]}", "posekit.batch.train_tasks:fuse_task",
                               {"model": str(p), "units": units, "index": j, "config": cdict,
                                "seen": seen, "n_views": n_views}, label=str(p)))
    rep_fuse = run_batch(executor, fuse_tasks, store=store, retries=retries,
                         on_update=None if on_update is None else (lambda s: on_update("models", s)))
    failed.update({str(f.task.label): (f.error or "").splitlines()[0] for f in rep_fuse.failures})
    if failed:
        return TrainBatch(None, rep_views, rep_fuse, failed)
    objects, rows, mp, mn = [], [], [], []
    for j in range(len(paths)):
        for part in parts[j]:
            rows += _rows(part, j)
        fused = rep_fuse.values[f"model-{j:05d}-{ids[j]}"]
        objects.append(fused["record"])
        mp.append(fused["points"])
        mn.append(fused["normals"])
    return TrainBatch(assemble_database(cfg, objects, rows, mp, mn), rep_views, rep_fuse, {})
