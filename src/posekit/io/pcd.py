"""PCL's PCD point-cloud format: read and write ``ascii``, ``binary`` and ``binary_compressed``.

A PCD file is a text header (``VERSION``, ``FIELDS``, ``SIZE``, ``TYPE``, ``COUNT``, ``WIDTH``,
``HEIGHT``, ``VIEWPOINT tx ty tz qw qx qy qz``, ``POINTS``, ``DATA``) followed by the points:

* ``ascii``: one line per point, ``sum(COUNT)`` numbers;
* ``binary``: the points back to back, each field packed without padding (little endian);
* ``binary_compressed``: uint32 compressed size, uint32 uncompressed size, then LZF data that
  expand to the fields laid out one after the other (all x, then all y, ...).

Any field set is read (TYPE F/I/U, SIZE 1/2/4/8, COUNT ≥ 1).  :func:`read_pcd_fields` gives the
raw arrays; :func:`read_pcd` maps them onto a :class:`~posekit.types.cloud.PointCloud`:
``x y z`` → ``xyz``, ``normal_x normal_y normal_z`` → ``normals``, packed ``rgb``/``rgba``
(4 bytes, ``0xAARRGGBB``) → ``colors`` (uint8), ``label`` → ``labels``, ``intensity`` →
``intensities``; fields named ``_`` are PCL padding and are skipped; every other field goes to
``PointCloud.fields`` with its type kept.

The header is parsed in :mod:`posekit.io.pcd_header`, writing lives in :mod:`posekit.io.pcd_write`
(``write_pcd`` is re-exported here).
"""

from __future__ import annotations

import logging
import struct
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.io.lzf import lzf_decompress
from posekit.io.pcd_header import PcdField, PcdHeader, parse_pcd_header, read_pcd_header
from posekit.io.pcd_write import write_pcd
from posekit.io.registry import FormatSpec
from posekit.types.cloud import PointCloud, Viewpoint
from posekit.util.progress import Progress, report

__all__ = [
    "FORMATS",
    "PcdField",
    "PcdHeader",
    "read_pcd",
    "read_pcd_fields",
    "read_pcd_header",
    "summarize_pcd",
    "write_pcd",
]

log = logging.getLogger(__name__)

def _read_bytes(path: str | PathLike[str]) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from exc


# ---------------------------------------------------------------------------------- data
def _decode_ascii(path: Any, header: PcdHeader, blob: bytes) -> list[np.ndarray]:
    body = blob[header.data_offset:]
    total = sum(f.count for f in header.fields)
    tokens = body.split()
    if len(tokens) != header.points * total:
        _locate_ascii_error(path, header, body, total)
        raise FormatError(path, f"expected {header.points} points x {total} values, found {len(tokens)} values",
                          line=header.data_line + 1)
    try:
        table = np.array(tokens, dtype=np.float64).reshape(header.points, total)
    except ValueError:
        _locate_ascii_error(path, header, body, total)
        raise
    columns = []
    col = 0
    strings = None
    for f in header.fields:
        block = table[:, col:col + f.count]
        col += f.count
        if f.type == "F":
            columns.append(block.astype(f.dtype))
        elif f.size == 8:  # 64-bit integers do not survive a float64 round trip: parse the text
            if strings is None:
                strings = np.array(tokens, dtype=bytes).reshape(header.points, total)
            try:
                columns.append(strings[:, col - f.count:col].astype(f.dtype))
            except (ValueError, OverflowError):
                for row in range(header.points):
                    try:
                        strings[row, col - f.count:col].astype(f.dtype)
                    except (ValueError, OverflowError):
                        raise FormatError(path, f"field {f.name!r} (TYPE {f.type} SIZE 8) expects integers, got "
                                                f"{[v.decode('ascii', 'replace') for v in strings[row, col - f.count:col]]}",
                                          line=_ascii_line_of_point(body, row, header.data_line)) from None
                raise
        else:
            info = np.iinfo(f.dtype)
            bad = ~np.isfinite(block) | (block != np.round(block)) | (block < info.min) | (block > info.max)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise FormatError(path, f"field {f.name!r} (TYPE {f.type} SIZE {f.size}) expects integers in "
                                        f"[{info.min}, {info.max}], got {block[row].tolist()}",
                                  line=_ascii_line_of_point(body, row, header.data_line))
            columns.append(block.astype(f.dtype))
    return columns


def _ascii_line_of_point(body: bytes, index: int, data_line: int) -> int:
    seen = -1
    for line_no, line in enumerate(body.split(b"\n"), start=data_line + 1):
        if line.strip():
            seen += 1
            if seen == index:
                return line_no
    return data_line + 1


def _locate_ascii_error(path: Any, header: PcdHeader, body: bytes, total: int) -> None:
    """Raise a FormatError for the first ascii data line that is malformed."""
    seen = 0
    line_no = header.data_line
    for line_no, line in enumerate(body.split(b"\n"), start=header.data_line + 1):
        items = line.split()
        if not items:
            continue
        if seen >= header.points:
            raise FormatError(path, f"more data lines than POINTS {header.points}", line=line_no)
        if len(items) != total:
            raise FormatError(path, f"expected {total} values ({' '.join(header.field_names)}), got {len(items)}",
                              line=line_no)
        for item in items:
            try:
                float(item)
            except ValueError:
                raise FormatError(path, f"expected a number, got {item.decode('ascii', 'replace')!r}",
                                  line=line_no) from None
        seen += 1
    if seen < header.points:
        raise FormatError(path, f"file ends after {seen} of {header.points} points", line=line_no)


def _decode_binary(path: Any, header: PcdHeader, blob: bytes) -> list[np.ndarray]:
    need = header.points * header.point_size
    start = header.data_offset
    have = len(blob) - start
    if have < need:
        raise FormatError(path, f"binary data are truncated: {header.points} points x {header.point_size} bytes = "
                                f"{need} bytes expected from byte {start}, but the file ends at byte {len(blob)}",
                          offset=len(blob))
    if have > need:
        log.warning("%s: %d bytes after the last point are ignored", path, have - need)
    offsets = np.cumsum([0] + [f.nbytes for f in header.fields])[:-1]
    dtype = np.dtype({"names": [f"f{i}" for i in range(len(header.fields))],
                      "formats": [(f.dtype, (f.count,)) if f.count > 1 else f.dtype for f in header.fields],
                      "offsets": offsets.tolist(), "itemsize": header.point_size})
    table = np.frombuffer(blob, dtype=dtype, count=header.points, offset=start)
    return [np.ascontiguousarray(table[f"f{i}"]).reshape(header.points, f.count) for i, f in enumerate(header.fields)]


def _decode_compressed(path: Any, header: PcdHeader, blob: bytes) -> list[np.ndarray]:
    start = header.data_offset
    if len(blob) - start < 8:
        raise FormatError(path, "binary_compressed data need an 8-byte size header (compressed, uncompressed "
                                f"uint32), but the file ends at byte {len(blob)}", offset=len(blob))
    compressed, uncompressed = struct.unpack_from("<II", blob, start)
    need = header.points * header.point_size
    if uncompressed != need:
        raise FormatError(path, f"binary_compressed block declares {uncompressed} uncompressed bytes, but "
                                f"{header.points} points x {header.point_size} bytes = {need}", offset=start + 4)
    if compressed > len(blob) - start - 8:
        raise FormatError(path, f"binary_compressed block declares {compressed} compressed bytes from byte "
                                f"{start + 8}, but the file ends at byte {len(blob)} "
                                f"({len(blob) - start - 8} bytes available)", offset=start)
    if need == 0:
        raw = b""
    else:
        if compressed == 0:
            raise FormatError(path, "binary_compressed block declares 0 compressed bytes for non-empty data",
                              offset=start)
        raw = lzf_decompress(memoryview(blob)[start + 8:start + 8 + compressed], uncompressed, path=path,
                             base_offset=start + 8)
    columns = []
    pos = 0
    for f in header.fields:
        size = header.points * f.nbytes
        columns.append(np.frombuffer(raw, dtype=f.dtype, count=header.points * f.count, offset=pos)
                       .reshape(header.points, f.count))
        pos += size
    return columns


def read_pcd_fields(path: str | PathLike[str], progress: Progress | None = None
                    ) -> tuple[PcdHeader, list[np.ndarray]]:
    """The header and one (POINTS, COUNT) array per field, dtype as declared (little endian)."""
    blob = _read_bytes(path)
    report(progress, 0, len(blob))
    header = parse_pcd_header(path, blob)
    decoder = {"ascii": _decode_ascii, "binary": _decode_binary, "binary_compressed": _decode_compressed}[header.data]
    columns = decoder(path, header, blob)
    report(progress, len(blob), len(blob))
    return header, columns


# ---------------------------------------------------------------------------------- mapping
def _unpack_rgb(column: np.ndarray, with_alpha: bool) -> np.ndarray:
    packed = np.ascontiguousarray(column[:, 0]).view(np.uint32)
    channels = [(packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF]
    if with_alpha:
        channels.append(packed >> 24)
    return np.stack(channels, axis=1).astype(np.uint8)


def _cloud_from_columns(path: Any, header: PcdHeader, columns: list[np.ndarray]) -> PointCloud:
    by_name: dict[str, tuple[PcdField, np.ndarray]] = {}
    for f, col in zip(header.fields, columns):
        if f.name == "_":
            continue  # PCL padding
        if f.name in by_name:
            raise FormatError(path, f"field {f.name!r} appears twice in FIELDS", line=header.data_line)
        by_name[f.name] = (f, col)
    missing = [c for c in "xyz" if c not in by_name]
    if missing:
        raise FormatError(path, f"no {' '.join(missing)} field(s): this PCD holds {' '.join(header.field_names)}, "
                                "not points; use read_pcd_fields", line=header.data_line)
    for name in ("x", "y", "z"):
        if by_name[name][0].count != 1:
            raise FormatError(path, f"field {name!r} must have COUNT 1", line=header.data_line)
    xyz = np.column_stack([by_name.pop(c)[1][:, 0].astype(np.float64) for c in "xyz"])
    normals = None
    if all(f"normal_{c}" in by_name for c in "xyz"):
        normals = np.column_stack([by_name.pop(f"normal_{c}")[1][:, 0].astype(np.float64) for c in "xyz"])
    colors = None
    for name in ("rgba", "rgb"):
        if name in by_name and colors is None and by_name[name][0].size == 4 and by_name[name][0].count == 1:
            colors = _unpack_rgb(by_name.pop(name)[1], with_alpha=(name == "rgba"))
    labels = None
    if "label" in by_name and by_name["label"][0].type in "IU" and by_name["label"][0].count == 1:
        labels = by_name.pop("label")[1][:, 0].astype(np.int64)
    intensities = None
    if "intensity" in by_name and by_name["intensity"][0].count == 1:
        intensities = by_name.pop("intensity")[1][:, 0].astype(np.float64)
    extra = {name: (col[:, 0] if f.count == 1 else col) for name, (f, col) in by_name.items()}
    vp = header.viewpoint
    return PointCloud(xyz=xyz, normals=normals, colors=colors, labels=labels, intensities=intensities,
                      fields=extra, width=header.width, height=header.height,
                      viewpoint=Viewpoint(origin=np.array(vp[:3]), quat_wxyz=np.array(vp[3:])))


def read_pcd(path: str | PathLike[str], progress: Progress | None = None) -> PointCloud:
    """Read a PCD file (any encoding, any field set) into a :class:`PointCloud`.

    Organized clouds keep their ``width × height`` grid and NaN points.

    Raises
    ------
    FormatError
        Malformed header (unknown TYPE, POINTS ≠ WIDTH×HEIGHT, SIZE/TYPE/COUNT lengths that
        differ from FIELDS, ...), truncated or corrupt data; the message names the line or
        byte offset.  Also when the file has no x, y, z fields.
    """
    header, columns = read_pcd_fields(path, progress)
    return _cloud_from_columns(path, header, columns)


# ---------------------------------------------------------------------------------- registry
def summarize_pcd(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """Counts, fields, organized size, finite count, bounds and viewpoint of a PCD file."""
    header, columns = read_pcd_fields(path, progress)
    summary: dict[str, Any] = {
        "points": header.points,
        "fields": " ".join(f"{f.name}({f.type}{f.size}{'x' + str(f.count) if f.count > 1 else ''})"
                           for f in header.fields),
        "encoding": header.data,
        "organized": f"{header.width} x {header.height}" if header.height > 1 else "no",
    }
    names = header.field_names
    if all(c in names for c in "xyz"):
        cloud = _cloud_from_columns(path, header, columns)
        mask = cloud.finite_mask()
        summary["finite points"] = int(mask.sum())
        if mask.any():
            lo, hi = cloud.bounds()
            summary["bounds min"] = [round(float(v), 6) for v in lo]
            summary["bounds max"] = [round(float(v), 6) for v in hi]
        if cloud.labels is not None:
            summary["labels"] = int(np.unique(cloud.labels).size)
    vp = header.viewpoint
    summary["viewpoint (t, q_wxyz)"] = list(vp)
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    for raw in head.split(b"\n")[:20]:
        word = raw.strip().split(b" ", 1)[0].upper()
        if word in (b"VERSION", b"FIELDS", b"COLUMNS"):
            return True
        if raw.strip() and not raw.startswith(b"#"):
            return False
    return False


def _write_for_registry(cloud: PointCloud, path: str | PathLike[str]) -> None:
    """``posekit convert ... OUT.pcd``: binary PCD (uncompressed), which every PCD reader takes and
    which is written at disk speed (``write_pcd(..., encoding="binary_compressed")`` for LZF)."""
    write_pcd(cloud, path, encoding="binary")


FORMATS = [
    FormatSpec(
        name="pcd",
        description="PCL point cloud (ascii / binary / binary_compressed)",
        suffixes=(".pcd",),
        summarize=summarize_pcd,
        sniff=_sniff,
        readers={"pointcloud": read_pcd},
        writers={"pointcloud": _write_for_registry},
    ),
]
