"""Writing PCD files: ascii, binary and binary_compressed (LZF), atomically.

Attribute → field mapping (the inverse of :func:`posekit.io.pcd.read_pcd`): ``xyz`` → ``x y z``,
normals → ``normal_x normal_y normal_z``, colours → packed ``rgb`` / ``rgba`` (TYPE U SIZE 4,
``0xAARRGGBB``), labels → ``label`` (U4 when they fit), intensities → ``intensity``, extra
fields keep their dtype (bool → U1); 2-D fields get COUNT = number of columns.
"""

from __future__ import annotations

import struct
from os import PathLike
from typing import Any, Literal

import numpy as np

from posekit.errors import ArgumentError
from posekit.io.lzf import lzf_compress
from posekit.io.pcd_header import ENCODINGS, RESERVED_FIELDS, Encoding, PcdField
from posekit.types.cloud import PointCloud
from posekit.util.atomic import atomic_write

__all__ = ["write_pcd"]


def _type_of(dtype: np.dtype) -> tuple[str, int]:
    if dtype == np.bool_:
        return "U", 1
    if dtype.kind == "f" and dtype.itemsize in (4, 8):
        return "F", dtype.itemsize
    if dtype.kind in "iu" and dtype.itemsize in (1, 2, 4, 8):
        return dtype.kind.upper(), dtype.itemsize
    raise ArgumentError(f"PCD cannot store dtype {dtype}")


def _columns_for_cloud(cloud: PointCloud, precision: str) -> list[tuple[PcdField, np.ndarray]]:
    ftype = np.dtype(np.float32 if precision == "float32" else np.float64)
    out: list[tuple[PcdField, np.ndarray]] = []

    def add(name: str, values: np.ndarray) -> None:
        values = np.asarray(values)
        count = int(np.prod(values.shape[1:])) if values.ndim > 1 else 1
        arr = values.reshape(len(cloud), count)
        if arr.dtype == np.bool_:
            arr = arr.astype(np.uint8)
        typ, size = _type_of(arr.dtype)
        out.append((PcdField(name, size, typ, count), arr.astype(arr.dtype.newbyteorder("<"), copy=False)))

    for i, c in enumerate("xyz"):
        add(c, cloud.xyz[:, i].astype(ftype))
    if cloud.normals is not None:
        for i, c in enumerate("xyz"):
            add(f"normal_{c}", cloud.normals[:, i].astype(ftype))
    if cloud.colors is not None:
        colors = cloud.colors
        if colors.dtype != np.uint8:
            colors = np.clip(np.round(colors * 255.0), 0, 255).astype(np.uint8)
        c32 = colors.astype(np.uint32)
        packed = (c32[:, 0] << 16) | (c32[:, 1] << 8) | c32[:, 2]
        if colors.shape[1] == 4:
            packed |= c32[:, 3] << 24
        add("rgba" if colors.shape[1] == 4 else "rgb", packed.astype(np.uint32))
    if cloud.labels is not None:
        labels = cloud.labels
        if labels.size == 0 or (labels.min() >= 0 and labels.max() <= np.iinfo(np.uint32).max):
            add("label", labels.astype(np.uint32))
        elif labels.min() >= np.iinfo(np.int32).min and labels.max() <= np.iinfo(np.int32).max:
            add("label", labels.astype(np.int32))
        else:
            add("label", labels.astype(np.int64))
    if cloud.intensities is not None:
        add("intensity", cloud.intensities.astype(ftype))
    for name, values in cloud.fields.items():
        if name in RESERVED_FIELDS or name == "_" or not name or any(ch.isspace() for ch in name):
            raise ArgumentError(f"cannot write extra field {name!r} to PCD: the name is reserved or not a single word")
        add(name, values)
    return out


def _format_ascii(columns: list[tuple[PcdField, np.ndarray]], n: int) -> str:
    formats: list[str] = []
    lists: list[list[Any]] = []
    for f, values in columns:
        fmt = "%.9g" if f.type == "F" and f.size == 4 else ("%.17g" if f.type == "F" else "%d")
        for k in range(f.count):
            formats.append(fmt)
            lists.append(values[:, k].tolist())
    line = " ".join(formats)
    if n == 0:
        return ""
    return "\n".join(line % row for row in zip(*lists)) + "\n"


def write_pcd(cloud: PointCloud, path: str | PathLike[str], *, encoding: Encoding = "binary_compressed",
              precision: Literal["float32", "float64"] = "float32") -> None:
    """Write a :class:`PointCloud` as PCD (written atomically: no partial file on error).

    Parameters
    ----------
    encoding
        ``"ascii"``, ``"binary"`` or ``"binary_compressed"`` (LZF, PCL's default for big clouds).
    precision
        Type of ``xyz``, ``normals`` and ``intensities`` in the file (``float32`` like PCL, or
        ``float64``).  Extra fields keep their dtype.  Float colours are rounded to uint8 and
        written packed (``rgb`` or ``rgba``, TYPE U SIZE 4).
    """
    if encoding not in ENCODINGS:
        raise ArgumentError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    if precision not in ("float32", "float64"):
        raise ArgumentError(f"precision must be 'float32' or 'float64', got {precision!r}")
    columns = _columns_for_cloud(cloud, precision)
    fields = [f for f, _ in columns]
    vp = np.concatenate([cloud.viewpoint.origin, cloud.viewpoint.quat_wxyz])
    header = ("# .PCD v0.7 - Point Cloud Data file format (written by posekit)\n"
              "VERSION 0.7\n"
              f"FIELDS {' '.join(f.name for f in fields)}\n"
              f"SIZE {' '.join(str(f.size) for f in fields)}\n"
              f"TYPE {' '.join(f.type for f in fields)}\n"
              f"COUNT {' '.join(str(f.count) for f in fields)}\n"
              f"WIDTH {cloud.width}\nHEIGHT {cloud.height}\n"
              f"VIEWPOINT {' '.join(repr(float(v)) for v in vp)}\n"
              f"POINTS {len(cloud)}\nDATA {encoding}\n")
    n = len(cloud)
    if encoding == "ascii":
        body = _format_ascii(columns, n).encode("ascii")
    elif encoding == "binary":
        dtype = np.dtype({"names": [f"f{i}" for i in range(len(fields))],
                          "formats": [(v.dtype, (f.count,)) if f.count > 1 else v.dtype for f, v in columns],
                          "offsets": np.cumsum([0] + [f.nbytes for f in fields])[:-1].tolist(),
                          "itemsize": sum(f.nbytes for f in fields)})
        table = np.zeros(n, dtype=dtype)
        for i, (f, values) in enumerate(columns):
            table[f"f{i}"] = values if f.count > 1 else values[:, 0]
        body = table.tobytes()
    else:
        raw = b"".join(np.ascontiguousarray(values).tobytes() for _, values in columns)
        packed = lzf_compress(raw) if raw else b""
        body = struct.pack("<II", len(packed), len(raw)) + packed
    with atomic_write(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(body)
