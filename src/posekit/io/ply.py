"""Stanford PLY: point clouds and meshes, ascii and binary (little / big endian).

The header declares elements (``element vertex 35947``) and their properties
(``property float x``, ``property list uchar int vertex_indices``).  :func:`read_ply` returns every
element as arrays; :func:`read_ply_cloud` and :func:`read_ply_mesh` map the ``vertex`` element onto
a :class:`~posekit.types.cloud.PointCloud` / :class:`~posekit.types.cloud.TriangleMesh`:
``x y z``; ``nx ny nz`` (or ``normal_x``...) → normals; ``red green blue [alpha]`` → colours;
``intensity`` (CloudCompare: ``scalar_intensity``) → intensities; ``label`` → labels; any other
property → extra fields.  The ``face`` element's ``vertex_indices`` (or ``vertex_index``) lists
become triangles; polygons with more corners are split into a fan.  PLY has no unit:
``read_ply_mesh(..., units="mm")`` records it (BOP models are in millimetres).

Generic element parsing lives in :mod:`posekit.io.ply_elements`, writing in
:mod:`posekit.io.ply_write` (``read_ply`` and ``write_ply`` are re-exported here).
"""
from __future__ import annotations

import logging
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.io.ply_elements import PlyData, PlyElement, PlyProperty, read_ply
from posekit.io.ply_write import write_ply
from posekit.io.registry import FormatSpec
from posekit.types.cloud import PointCloud, TriangleMesh, Viewpoint
from posekit.util.progress import Progress

__all__ = ["FORMATS", "PlyData", "PlyElement", "PlyProperty", "read_ply", "read_ply_cloud", "read_ply_mesh",
           "summarize_ply", "write_ply"]

log = logging.getLogger(__name__)

_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COLOR_NAMES = (("red", "green", "blue", "alpha"), ("r", "g", "b", "a"),
                ("diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha"))
_FACE_LISTS = ("vertex_indices", "vertex_index")


# ---------------------------------------------------------------------------------- mapping
def _vertex_attributes(path: Any, ply: PlyData) -> dict[str, Any]:
    vertex = ply.element("vertex")
    if vertex is None:
        raise FormatError(path, "no 'vertex' element in the header", line=1)
    data = dict(vertex.data)
    for c in "xyz":
        if c not in data:
            raise FormatError(path, f"'vertex' element has no '{c}' property", line=vertex.line)
        if isinstance(data[c], list) or np.ndim(data[c]) != 1:
            raise FormatError(path, f"'vertex' property '{c}' must be a scalar", line=vertex.line)
    out: dict[str, Any] = {"xyz": np.column_stack([data.pop(c).astype(np.float64) for c in "xyz"])}
    for names in _NORMAL_NAMES:
        if all(n in data for n in names):
            out["normals"] = np.column_stack([data.pop(n).astype(np.float64) for n in names])
            break
    for rgba in _COLOR_NAMES:
        if all(n in data for n in rgba[:3]):
            chans = [data.pop(n) for n in rgba[:3]]
            if rgba[3] in data:
                chans.append(data.pop(rgba[3]))
            stacked = np.column_stack(chans)
            if stacked.dtype != np.uint8:
                if np.issubdtype(stacked.dtype, np.integer):
                    stacked = np.clip(stacked, 0, 255).astype(np.uint8)
                else:
                    stacked = stacked.astype(np.float64)
            out["colors"] = stacked
            break
    for name in ("intensity", "scalar_intensity"):
        if name in data and not isinstance(data[name], list):
            out["intensities"] = data.pop(name).astype(np.float64)
            break
    if "label" in data and not isinstance(data["label"], list) and np.issubdtype(data["label"].dtype, np.integer):
        out["labels"] = data.pop("label").astype(np.int64)
    extra = {}
    for name, values in data.items():
        if isinstance(values, list):
            log.warning("%s: vertex list property %r has items of different lengths; not kept", path, name)
            continue
        extra[name] = values
    out["fields"] = extra
    return out


def _grid_and_viewpoint(ply: PlyData, n: int) -> dict[str, Any]:
    """Organized size and viewpoint that :func:`write_ply` records in comments."""
    out: dict[str, Any] = {}
    for comment in ply.comments:
        words = comment.split()
        if len(words) == 5 and words[:2] == ["posekit", "organized"]:
            width, height = int(words[2]), int(words[4])
            if width * height == n:
                out.update(width=width, height=height)
        if len(words) == 9 and words[:2] == ["posekit", "viewpoint"]:
            vp = [float(v) for v in words[2:]]
            out["viewpoint"] = Viewpoint(origin=np.array(vp[:3]), quat_wxyz=np.array(vp[3:]))
    return out


def read_ply_cloud(path: str | PathLike[str], progress: Progress | None = None) -> PointCloud:
    """The ``vertex`` element of a PLY file as a :class:`PointCloud` (faces, if any, are ignored)."""
    ply = read_ply(path, progress)
    attrs = _vertex_attributes(path, ply)
    attrs.update(_grid_and_viewpoint(ply, attrs["xyz"].shape[0]))
    return PointCloud(**attrs)


def _faces(path: Any, ply: PlyData, num_vertices: int) -> np.ndarray:
    face = ply.element("face")
    if face is None:
        return np.zeros((0, 3), dtype=np.int64)
    key = next((k for k in _FACE_LISTS if k in face.data), None)
    if key is None:
        raise FormatError(path, "'face' element has no 'vertex_indices' list", line=face.line)
    ignored = [p.name for p in face.properties if p.name != key]
    if ignored:
        log.warning("%s: face properties %s are not kept", path, ignored)
    lists = face.data[key]
    if isinstance(lists, np.ndarray):
        polys = [lists.astype(np.int64)]
    else:
        by_len: dict[int, list[np.ndarray]] = {}
        for poly in lists:
            by_len.setdefault(len(poly), []).append(poly)
        polys = [np.stack(v).astype(np.int64) for _, v in sorted(by_len.items())]
    triangles = []
    for block in polys:
        if block.shape[1] < 3:
            raise FormatError(path, f"a face has {block.shape[1]} vertices; at least 3 are needed", line=face.line)
        for k in range(1, block.shape[1] - 1):  # fan triangulation
            triangles.append(np.stack([block[:, 0], block[:, k], block[:, k + 1]], axis=1))
    faces = np.concatenate(triangles) if triangles else np.zeros((0, 3), dtype=np.int64)
    if faces.size and (faces.min() < 0 or faces.max() >= num_vertices):
        raise FormatError(path, f"face indices range over [{faces.min()}, {faces.max()}] but there are only "
                                f"{num_vertices} vertices", line=face.line)
    return faces


def read_ply_mesh(path: str | PathLike[str], progress: Progress | None = None, *,
                  units: str | None = None) -> TriangleMesh:
    """A PLY file as a :class:`TriangleMesh` (zero faces for a vertex-only file).

    Parameters
    ----------
    units
        The length unit the file's coordinates are in (PLY does not say): ``"m"``, ``"mm"``
        or ``"cm"``.  Default: the ``comment units ...`` line that :func:`write_ply` writes, else
        ``"m"``.  Use :meth:`TriangleMesh.to_metres` to convert.
    """
    ply = read_ply(path, progress)
    if units is None:
        noted = [c.split()[1] for c in ply.comments if len(c.split()) == 2 and c.split()[0] == "units"]
        units = noted[0] if noted else "m"
    attrs = _vertex_attributes(path, ply)
    fields = dict(attrs["fields"])
    if "intensities" in attrs:
        fields["intensity"] = attrs["intensities"]
    if "labels" in attrs:
        fields["label"] = attrs["labels"]
    lines = None
    edge = ply.element("edge")
    if edge is not None and "vertex1" in edge.data and "vertex2" in edge.data:
        lines = np.column_stack([edge.data["vertex1"], edge.data["vertex2"]]).astype(np.int64)
    for element in ply.elements:
        if element.name not in ("vertex", "face", "edge"):
            log.warning("%s: element %r (%d items) is not kept", path, element.name, element.count)
    return TriangleMesh(vertices=attrs["xyz"], faces=_faces(path, ply, attrs["xyz"].shape[0]),
                        vertex_normals=attrs.get("normals"), vertex_colors=attrs.get("colors"),
                        vertex_fields=fields, lines=lines, units=units)

# ---------------------------------------------------------------------------------- registry
def summarize_ply(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """Elements, vertex properties, face count, finite count and bounds of a PLY file."""
    ply = read_ply(path, progress)
    attrs = _vertex_attributes(path, ply)
    vertex = ply.element("vertex")
    assert vertex is not None
    summary: dict[str, Any] = {
        "encoding": ply.encoding,
        "elements": ", ".join(f"{e.name} {e.count}" for e in ply.elements),
        "vertices": vertex.count,
        "vertex properties": " ".join(p.name for p in vertex.properties),
    }
    face = ply.element("face")
    if face is not None:
        summary["faces"] = face.count
    xyz = attrs["xyz"]
    mask = np.isfinite(xyz).all(axis=1)
    summary["finite points"] = int(mask.sum())
    if mask.any():
        summary["bounds min"] = [round(float(v), 6) for v in xyz[mask].min(axis=0)]
        summary["bounds max"] = [round(float(v), 6) for v in xyz[mask].max(axis=0)]
    if ply.comments:
        summary["comments"] = " | ".join(ply.comments)
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    return head.startswith((b"ply\n", b"ply\r\n"))


def _write_cloud(cloud: PointCloud, path: str | PathLike[str]) -> None:
    write_ply(cloud, path)


def _write_mesh(mesh: TriangleMesh, path: str | PathLike[str]) -> None:
    write_ply(mesh, path)


FORMATS = [
    FormatSpec(
        name="ply",
        description="Stanford PLY point cloud or mesh (ascii / binary)",
        suffixes=(".ply",),
        summarize=summarize_ply,
        sniff=_sniff,
        readers={"mesh": read_ply_mesh, "pointcloud": read_ply_cloud},
        writers={"mesh": _write_mesh, "pointcloud": _write_cloud},
    ),
]
