"""Writing PLY files (ascii, binary little / big endian) from clouds and meshes, atomically.

Vertex properties: ``x y z``, ``nx ny nz``, ``red green blue [alpha]`` (uchar, or float for
float colours), ``intensity``, ``label``, extra fields under their own names (2-D fields as
``name_0``, ``name_1``...; 64-bit integers as double, PLY has none).  Faces are written as
``property list uchar int vertex_indices``, line segments as an ``edge`` element.
"""

from __future__ import annotations

from os import PathLike
from typing import Literal

import numpy as np

from posekit.errors import ArgumentError
from posekit.io.ply_elements import PLY_ENCODINGS
from posekit.types.cloud import PointCloud, TriangleMesh
from posekit.util.atomic import atomic_write

__all__ = ["PlyEncoding", "write_ply"]

_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
          "f4": "float", "f8": "double"}
PlyEncoding = Literal["ascii", "binary_little_endian", "binary_big_endian"]


def _vertex_columns(obj: PointCloud | TriangleMesh, precision: str) -> list[tuple[str, np.ndarray]]:
    ftype = np.float32 if precision == "float32" else np.float64
    if isinstance(obj, TriangleMesh):
        xyz, normals, colors, fields = obj.vertices, obj.vertex_normals, obj.vertex_colors, dict(obj.vertex_fields)
        intensities = labels = None
    else:
        xyz, normals, colors, fields = obj.xyz, obj.normals, obj.colors, dict(obj.fields)
        intensities, labels = obj.intensities, obj.labels
    cols: list[tuple[str, np.ndarray]] = [(c, xyz[:, i].astype(ftype)) for i, c in enumerate("xyz")]
    if normals is not None:
        cols += [(c, normals[:, i].astype(ftype)) for i, c in enumerate(("nx", "ny", "nz"))]
    if colors is not None:
        names = ("red", "green", "blue", "alpha")
        cols += [(names[i], colors[:, i] if colors.dtype == np.uint8 else colors[:, i].astype(np.float32))
                 for i in range(colors.shape[1])]
    if intensities is not None:
        cols.append(("intensity", intensities.astype(ftype)))
    if labels is not None:
        cols.append(("label", labels.astype(np.int32 if np.abs(labels).max(initial=0) < 2**31 else np.float64)))
    for name, values in fields.items():
        values = np.asarray(values)
        if values.dtype == np.bool_:
            values = values.astype(np.uint8)
        if values.dtype.kind == "i" and values.dtype.itemsize == 8 or values.dtype.kind == "u" and values.dtype.itemsize == 8:
            values = values.astype(np.float64)  # PLY has no 64-bit integers
        if values.ndim == 1:
            cols.append((name, values))
        else:
            flat = values.reshape(values.shape[0], -1)
            cols += [(f"{name}_{k}", flat[:, k]) for k in range(flat.shape[1])]
    taken = [n for n, _ in cols]
    if len(set(taken)) != len(taken):
        raise ArgumentError(f"duplicate PLY property names: {taken}")
    return cols


def write_ply(obj: PointCloud | TriangleMesh, path: str | PathLike[str], *,
              encoding: PlyEncoding = "binary_little_endian",
              precision: Literal["float32", "float64"] = "float32") -> None:
    """Write a cloud or mesh as PLY (atomically).

    A cloud's organized size and viewpoint go into ``comment posekit ...`` lines that
    :func:`read_ply_cloud` restores.  Faces are written as ``property list uchar int vertex_indices``,
    mesh line segments as an ``edge`` element.
    """
    if encoding not in PLY_ENCODINGS:
        raise ArgumentError(f"encoding must be one of {PLY_ENCODINGS}, got {encoding!r}")
    cols = _vertex_columns(obj, precision)
    n = cols[0][1].shape[0]
    header = ["ply", f"format {encoding} 1.0", "comment written by posekit"]
    if isinstance(obj, PointCloud):
        if obj.is_organized:
            header.append(f"comment posekit organized {obj.width} x {obj.height}")
        if not obj.viewpoint.is_identity:
            vp = np.concatenate([obj.viewpoint.origin, obj.viewpoint.quat_wxyz])
            header.append("comment posekit viewpoint " + " ".join(repr(float(v)) for v in vp))
    else:
        header.append(f"comment units {obj.units}")
    header.append(f"element vertex {n}")
    header += [f"property {_NAMES[v.dtype.str[1:]]} {name}" for name, v in cols]
    faces = obj.faces if isinstance(obj, TriangleMesh) and obj.num_faces else None
    lines = obj.lines if isinstance(obj, TriangleMesh) and obj.lines is not None else None
    if faces is not None:
        header += [f"element face {faces.shape[0]}", "property list uchar int vertex_indices"]
    if lines is not None:
        header += [f"element edge {lines.shape[0]}", "property int vertex1", "property int vertex2"]
    header.append("end_header")
    with atomic_write(path, "wb") as handle:
        handle.write(("\n".join(header) + "\n").encode("ascii"))
        if encoding == "ascii":
            formats = " ".join("%.9g" if v.dtype == np.float32 else "%.17g" if v.dtype.kind == "f" else "%d"
                               for _, v in cols)
            lists = [v.tolist() for _, v in cols]
            handle.write("".join(formats % row + "\n" for row in zip(*lists)).encode("ascii"))
            if faces is not None:
                handle.write("".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist()).encode("ascii"))
            if lines is not None:
                handle.write("".join(f"{a} {b}\n" for a, b in lines.tolist()).encode("ascii"))
        else:
            order = "<" if encoding == "binary_little_endian" else ">"
            dtype = np.dtype([(f"p{i}", order + v.dtype.str[1:]) for i, (_, v) in enumerate(cols)])
            table = np.empty(n, dtype=dtype)
            for i, (_, v) in enumerate(cols):
                table[f"p{i}"] = v
            handle.write(table.tobytes())
            if faces is not None:
                ftable = np.empty(faces.shape[0], dtype=[("n", "u1"), ("v", order + "i4", (3,))])
                ftable["n"] = 3
                ftable["v"] = faces
                handle.write(ftable.tobytes())
            if lines is not None:
                handle.write(lines.astype(order + "i4").tobytes())
