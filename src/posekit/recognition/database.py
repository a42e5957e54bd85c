"""The on-disk view database: one ``.npz`` file (numpy arrays only, loaded with
``allow_pickle=False``) holding a JSON manifest, so a database can never execute code.

Layout (``FORMAT = "posekit-recognition-db"``, ``VERSION = 2``; version 2: training views rendered
with the slope-aware occlusion test, the faster ESF):

* ``manifest``: uint8 JSON bytes — format, version, objects (name, source, units, scale,
  diameter), the training config, descriptor names and sizes;
* ``view_object`` (V,) int, ``T_view_model`` (V, 4, 4), ``view_offsets`` (V+1,) int,
  ``view_points`` / ``view_normals`` (ΣK, 3) — the voxelised view clouds in the view (camera)
  frame, metres;
* ``desc_vfh`` (V, 308), ``desc_esf`` (V, 640), ``crh_view_ray`` / ``crh_mean_normal`` (V, 90);
* ``desc_cvfh`` (R, 308) one row per smooth region, ``cvfh_view`` (R,) the view of each row;
* ``model_offsets`` (O+1,), ``model_points`` / ``model_normals`` (ΣM, 3): the fused full
  model of each object (model frame, m) for the fine ICP and verification.

A file of another format or version raises :class:`~posekit.errors.FormatError` naming the
found and the expected version (retrain with ``posekit train``).
"""

from __future__ import annotations

import io
import json
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from posekit.errors import ConfigError, FormatError
from posekit.recognition.crh import CRH_SIZE
from posekit.recognition.esf import ESF_SIZE
from posekit.recognition.vfh import VFH_SIZE
from posekit.util.atomic import atomic_write_bytes

__all__ = ["FORMAT", "VERSION", "ViewDatabase", "derived", "load_database", "save_database"]

FORMAT = "posekit-recognition-db"
VERSION = 2
_ARRAYS = ("view_object", "T_view_model", "view_offsets", "view_points", "view_normals",
           "desc_vfh", "desc_esf", "crh_view_ray", "crh_mean_normal", "model_offsets",
           "model_points", "model_normals", "desc_cvfh", "cvfh_view")


@dataclass(frozen=True)
class ViewDatabase:
    """Training views of several objects (see the module notes for the arrays)."""

    objects: list[dict[str, Any]]
    training_config: dict[str, Any]
    view_object: np.ndarray
    T_view_model: np.ndarray
    view_offsets: np.ndarray
    view_points: np.ndarray
    view_normals: np.ndarray
    desc_vfh: np.ndarray
    desc_esf: np.ndarray
    crh_view_ray: np.ndarray
    crh_mean_normal: np.ndarray
    model_offsets: np.ndarray
    model_points: np.ndarray
    model_normals: np.ndarray
    desc_cvfh: np.ndarray
    cvfh_view: np.ndarray

    @property
    def n_views(self) -> int:
        return len(self.view_object)

    @property
    def object_names(self) -> list[str]:
        return [o["name"] for o in self.objects]

    def view_cloud(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Points and normals ``(K, 3)`` of view ``i`` in its camera frame (m)."""
        a, b = self.view_offsets[i], self.view_offsets[i + 1]
        return self.view_points[a:b], self.view_normals[a:b]

    def model_cloud(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Fused model points and normals of object ``j`` (model frame, m)."""
        a, b = self.model_offsets[j], self.model_offsets[j + 1]
        return self.model_points[a:b], self.model_normals[a:b]

    def descriptors(self, name: str) -> np.ndarray:
        """The training views' descriptors ``name`` (vfh, esf or cvfh; CVFH: one row per region)."""
        arrays = {"vfh": self.desc_vfh, "esf": self.desc_esf, "cvfh": self.desc_cvfh}
        if name not in arrays:
            raise ConfigError(f"unknown descriptor {name!r}; use vfh, esf or cvfh")
        return arrays[name]


_T = TypeVar("_T")
_DERIVED: dict[tuple, Any] = {}


def derived(db: ViewDatabase, what: str, key: tuple, build: Callable[[], _T]) -> _T:
    """A structure derived from ``db`` (k-d trees, grids, registration targets), built by
    ``build()`` once per database, ``what`` and ``key`` (the settings it depends on) and kept
    while ``db`` lives."""
    full = (what, id(db), *key)
    if full not in _DERIVED:
        _DERIVED[full] = build()
        weakref.finalize(db, _DERIVED.pop, full, None)
    return _DERIVED[full]


def save_database(db: ViewDatabase, path: str | PathLike[str]) -> None:
    """Write ``db`` atomically to ``path`` (an ``.npz`` file)."""
    manifest = {"format": FORMAT, "version": VERSION, "objects": db.objects,
                "training_config": db.training_config,
                "descriptors": {"vfh": VFH_SIZE, "esf": ESF_SIZE, "crh": CRH_SIZE, "cvfh": VFH_SIZE}}
    # values typed Any: numpy's stubs check savez's **arrays against its bool allow_pickle too
    arrays: dict[str, Any] = {name: np.asarray(getattr(db, name)) for name in _ARRAYS}
    arrays["manifest"] = np.frombuffer(json.dumps(manifest).encode("utf-8"), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_database(path: str | PathLike[str]) -> ViewDatabase:
    """Read a database written by :func:`save_database`.

    Raises
    ------
    FormatError
        Not a database, another format version, or missing/inconsistent arrays.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:
        raise FormatError(p, f"not a posekit recognition database (.npz): {exc}") from exc
    if "manifest" not in data:
        raise FormatError(p, "no 'manifest' entry: not a posekit recognition database")
    try:
        manifest = json.loads(bytes(data["manifest"].astype(np.uint8)).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(p, f"manifest is not valid JSON: {exc}") from exc
    if manifest.get("format") != FORMAT:
        raise FormatError(p, f"expected format {FORMAT!r}, found {manifest.get('format')!r}")
    if manifest.get("version") != VERSION:
        raise FormatError(p, f"database version {manifest.get('version')!r}, this posekit reads version "
                             f"{VERSION}; retrain with 'posekit train'")
    missing = [k for k in _ARRAYS if k not in data]
    if missing:
        raise FormatError(p, f"missing arrays {missing}")
    n = len(data["view_object"])
    for k in ("T_view_model", "desc_vfh", "desc_esf", "crh_view_ray", "crh_mean_normal"):
        if len(data[k]) != n:
            raise FormatError(p, f"array {k} has {len(data[k])} rows, expected {n} (one per view)")
    if data["view_offsets"][-1] != len(data["view_points"]):
        raise FormatError(p, "view_offsets do not match view_points")
    return ViewDatabase(objects=manifest["objects"], training_config=manifest["training_config"],
                        **{k: data[k] for k in _ARRAYS})
