"""Reading the object models that ``posekit train`` and ``posekit eval-recognition`` take.

``.ply`` (a mesh; a PLY without faces is refused, train its points from a ``.pcd``), ``.obj`` /
``.stl`` / ``.off`` (a mesh, via trimesh, the ``[recognition]`` extra) and ``.pcd`` (a point
model), each as the :class:`~posekit.recognition.train.ModelSource` the training takes.

The readers are posekit's own (:mod:`posekit.io`); what this module adds is the recognition
package's model type, which is why it sits in the application layer and not in ``io``.
"""

from __future__ import annotations

from collections.abc import Callable
from os import PathLike
from pathlib import Path

from posekit.errors import DataError, FormatError
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_mesh
from posekit.recognition.train import ModelSource
from posekit.types.cloud import TriangleMesh
from posekit.util.optional import require

__all__ = ["MODEL_READERS", "read_model"]

#: ``reader(path, name, units)`` of one model-file kind
ModelReader = Callable[[Path, str, str | None], ModelSource]


def _read_pcd_model(path: Path, name: str, units: str | None) -> ModelSource:
    """A point model (its points, as the file holds them)."""
    return ModelSource(name, read_pcd(path), units, str(path))


def _read_ply_model(path: Path, name: str, units: str | None) -> ModelSource:
    """A PLY mesh; one without faces is refused (its points would be trained from a ``.pcd``)."""
    mesh = read_ply_mesh(path, units=units)
    if len(mesh.faces) == 0:
        raise DataError(f"{path}: mesh has no faces ({len(mesh.vertices)} vertices); to train from its "
                        "points, convert it to .pcd or pass a point model")
    return ModelSource(name, TriangleMesh(mesh.vertices, mesh.faces, units=mesh.units), units, str(path))


def _read_trimesh_model(path: Path, name: str, units: str | None) -> ModelSource:
    """An OBJ / STL / OFF mesh read by trimesh (the ``[recognition]`` extra)."""
    trimesh = require("trimesh", extra="recognition", purpose="reading OBJ/STL meshes")
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for broken files
        raise FormatError(path, f"cannot read mesh: {exc}") from exc
    if len(m.faces) == 0:
        raise DataError(f"{path}: mesh has no faces")
    return ModelSource(name, TriangleMesh(m.vertices, m.faces), units, str(path))


#: file suffix (lower case) → its reader
MODEL_READERS: dict[str, ModelReader] = {
    ".pcd": _read_pcd_model,
    ".ply": _read_ply_model,
    ".obj": _read_trimesh_model,
    ".stl": _read_trimesh_model,
    ".off": _read_trimesh_model,
}


def read_model(path: str | PathLike[str], *, units: str | None = None, name: str | None = None) -> ModelSource:
    """The model in file ``path``.

    Parameters
    ----------
    path
        A ``.ply``, ``.obj``, ``.stl``, ``.off`` or ``.pcd`` file.
    units
        The model's units (``m``, ``cm``, ``mm``); ``None``: from the file, else the training's rule.
    name
        The object's name (default: the file's stem).

    Returns
    -------
    ModelSource
        The model as :func:`~posekit.recognition.train.train_database` takes it.

    Raises
    ------
    FormatError
        An unsupported suffix, or a mesh file trimesh cannot read.
    DataError
        A mesh without faces.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    reader = MODEL_READERS.get(suffix)
    if reader is None:
        what = "" if suffix == ".xyz" else f" {suffix!r}"
        raise FormatError(p, f"unsupported model format{what}; use .ply, .obj, .stl or .pcd")
    return reader(p, name or p.stem, units)
