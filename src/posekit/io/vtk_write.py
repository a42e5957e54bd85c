"""Writing legacy VTK 3.0 ``POLYDATA`` files (ASCII or big-endian BINARY), atomically.

Clouds get one ``VERTICES`` cell per point so viewers draw them; meshes are written as
``POLYGONS`` (+ ``LINES``); normals as ``NORMALS``, colours as ``COLOR_SCALARS`` (uint8 in
BINARY, 0–1 floats in ASCII), labels, intensities and extra fields as ``SCALARS``.  A cloud's
organized size and viewpoint go into the title line, which :func:`posekit.io.vtk.read_vtk_cloud`
reads back.
"""

from __future__ import annotations

from os import PathLike
from typing import Literal

import numpy as np

from posekit.errors import ArgumentError
from posekit.types.cloud import PointCloud, TriangleMesh
from posekit.util.atomic import atomic_write

__all__ = ["write_vtk"]

_NAMES = {"u1": "unsigned_char", "i1": "char", "u2": "unsigned_short", "i2": "short", "u4": "unsigned_int",
          "i4": "int", "u8": "unsigned_long", "i8": "long", "f4": "float", "f8": "double"}


def _point_arrays(obj: PointCloud | TriangleMesh) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None,
                                                             dict[str, np.ndarray]]:
    if isinstance(obj, TriangleMesh):
        return obj.vertices, obj.vertex_normals, obj.vertex_colors, dict(obj.vertex_fields)
    fields = dict(obj.fields)
    if obj.intensities is not None:
        fields["intensity"] = obj.intensities
    if obj.labels is not None:
        fields["label"] = obj.labels.astype(np.int32) if np.abs(obj.labels).max(initial=0) < 2**31 else obj.labels
    return obj.xyz, obj.normals, obj.colors, fields


def write_vtk(obj: PointCloud | TriangleMesh, path: str | PathLike[str], *,
              encoding: Literal["ascii", "binary"] = "binary",
              precision: Literal["float32", "float64"] = "float32") -> None:
    """Write a cloud or mesh as a legacy VTK 3.0 polydata file (atomically).

    Clouds get one ``VERTICES`` cell per point so viewers draw them.  Colours are written as
    ``COLOR_SCALARS`` (uint8 in BINARY, 0–1 floats in ASCII); float colours are rounded to uint8.
    """
    if encoding not in ("ascii", "binary"):
        raise ArgumentError(f"encoding must be 'ascii' or 'binary', got {encoding!r}")
    xyz, normals, colors, fields = _point_arrays(obj)
    n = xyz.shape[0]
    ftype = "f4" if precision == "float32" else "f8"
    title = "written by posekit"
    if isinstance(obj, PointCloud):
        if obj.is_organized:
            title += f" organized {obj.width} x {obj.height}"
        if not obj.viewpoint.is_identity:
            vp = np.concatenate([obj.viewpoint.origin, obj.viewpoint.quat_wxyz])
            title += " viewpoint " + " ".join(repr(float(v)) for v in vp)
    parts: list[bytes] = []
    binary = encoding == "binary"

    def text(line: str) -> None:
        parts.append((line + "\n").encode("ascii"))

    def block(values: np.ndarray, per_line: int) -> None:
        values = np.asarray(values)
        if binary:
            parts.append(values.astype(">" + values.dtype.str[1:]).tobytes() + b"\n")
            return
        fmt = "%.9g" if values.dtype == np.float32 else "%.17g" if values.dtype.kind == "f" else "%d"
        rows = values.reshape(-1, per_line).tolist() if values.size else []
        line = " ".join([fmt] * per_line)
        parts.append("".join(line % tuple(r) + "\n" for r in rows).encode("ascii"))

    text("# vtk DataFile Version 3.0")
    text(title)
    text("BINARY" if binary else "ASCII")
    text("DATASET POLYDATA")
    text(f"POINTS {n} {_NAMES[ftype]}")
    block(xyz.astype(ftype), 3)
    if isinstance(obj, PointCloud) or (obj.num_faces == 0 and obj.lines is None):
        text(f"VERTICES {n} {2 * n}")
        block(np.column_stack([np.ones(n, dtype=np.int32), np.arange(n, dtype=np.int32)]), 2)
    if isinstance(obj, TriangleMesh):
        if obj.lines is not None:
            m = obj.lines.shape[0]
            text(f"LINES {m} {3 * m}")
            block(np.column_stack([np.full(m, 2, dtype=np.int32), obj.lines.astype(np.int32)]), 3)
        if obj.num_faces:
            m = obj.num_faces
            text(f"POLYGONS {m} {4 * m}")
            block(np.column_stack([np.full(m, 3, dtype=np.int32), obj.faces.astype(np.int32)]), 4)
    if normals is not None or colors is not None or fields:
        text(f"POINT_DATA {n}")
    if normals is not None:
        text(f"NORMALS normals {_NAMES[ftype]}")
        block(normals.astype(ftype), 3)
    if colors is not None:
        c8 = colors if colors.dtype == np.uint8 else np.clip(np.round(colors * 255.0), 0, 255).astype(np.uint8)
        text(f"COLOR_SCALARS colors {c8.shape[1]}")
        block(c8 if binary else (c8 / 255.0).astype(np.float32), c8.shape[1])
    for name, values in fields.items():
        values = np.asarray(values)
        if values.dtype == np.bool_:
            values = values.astype(np.uint8)
        if not name or any(ch.isspace() for ch in name):
            raise ArgumentError(f"VTK array names must be single words, got {name!r}")
        ncomp = int(np.prod(values.shape[1:])) if values.ndim > 1 else 1
        if not 1 <= ncomp <= 4:
            raise ArgumentError(f"VTK SCALARS need 1-4 components; field {name!r} has {ncomp}")
        text(f"SCALARS {name} {_NAMES[values.dtype.str[1:]]} {ncomp}")
        text("LOOKUP_TABLE default")
        block(values.reshape(n, ncomp), ncomp)
    with atomic_write(path, "wb") as handle:
        for part in parts:
            handle.write(part)
