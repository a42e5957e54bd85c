"""Legacy VTK ``DATASET POLYDATA`` files (``.vtk``), ASCII and BINARY, read and write.

Read: ``POINTS``, the cell sections ``VERTICES``, ``LINES``, ``POLYGONS``, ``TRIANGLE_STRIPS``
(classic ``n size`` layout and the VTK 5.1 ``OFFSETS``/``CONNECTIVITY`` layout), and
``POINT_DATA`` arrays: ``NORMALS`` → vertex normals, ``COLOR_SCALARS`` → uint8 colours,
``SCALARS``/``FIELD`` arrays → named vertex fields.  Polygons are split into triangle fans,
strips into triangles and polylines into 2-point segments (``TriangleMesh.lines``).
``CELL_DATA`` is not kept (a warning says so).  BINARY data are big endian, as VTK writes them.

Write (:mod:`posekit.io.vtk_write`, ``write_vtk`` re-exported here): version 3.0 files; a point
cloud's organized size and viewpoint go into the title line so :func:`read_vtk_cloud` restores them.
"""

from __future__ import annotations

import logging
import re
from itertools import pairwise
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.io.registry import FormatSpec
from posekit.io.vtk_write import write_vtk
from posekit.types.cloud import PointCloud, TriangleMesh, Viewpoint
from posekit.util.progress import Progress, report

__all__ = ["FORMATS", "read_vtk", "read_vtk_cloud", "summarize_vtk", "write_vtk"]

log = logging.getLogger(__name__)

_TYPES = {"bit": "u1", "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2", "short": "i2",
          "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8", "long": "i8", "float": "f4", "double": "f8",
          "vtktypeint8": "i1", "vtktypeuint8": "u1", "vtktypeint16": "i2", "vtktypeuint16": "u2",
          "vtktypeint32": "i4", "vtktypeuint32": "u4", "vtktypeint64": "i8", "vtktypeuint64": "u8",
          "vtkidtype": "i8"}
_CELLS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")
_KEYWORDS = set(_CELLS) | {"POINTS", "POINT_DATA", "CELL_DATA", "NORMALS", "SCALARS", "COLOR_SCALARS", "FIELD",
                           "LOOKUP_TABLE", "METADATA", "TEXTURE_COORDINATES", "VECTORS", "TENSORS"}


class _Cursor:
    """Reads keyword lines and value blocks from the data part of a legacy VTK file."""

    def __init__(self, path: Any, blob: bytes, start: int, start_line: int, binary: bool) -> None:
        self.path, self.blob, self.binary = path, blob, binary
        self.pos = start
        self.start, self.start_line = start, start_line
        if not binary:
            self.tokens = blob[start:].split()
            self.index = 0

    # where are we (for messages)
    def line(self) -> int:
        if self.binary:
            return self.start_line + self.blob.count(b"\n", self.start, self.pos)
        # find the byte position of the current token
        for seen, match in enumerate(re.finditer(rb"\S+", self.blob[self.start:])):
            if seen == self.index:
                return self.start_line + self.blob.count(b"\n", self.start, self.start + match.start())
        return self.start_line + self.blob.count(b"\n", self.start)

    def error(self, message: str) -> FormatError:
        if self.binary:
            return FormatError(self.path, message, offset=self.pos)
        return FormatError(self.path, message, line=self.line())

    def at_end(self) -> bool:
        if self.binary:
            return not self.blob[self.pos:].strip()
        return self.index >= len(self.tokens)

    def words(self, count: int, extra: bool = False) -> list[str]:
        """The next ``count`` words: of the next keyword line (binary; all of it with ``extra``) or tokens."""
        if self.binary:
            while True:
                end = self.blob.find(b"\n", self.pos)
                end = len(self.blob) if end < 0 else end
                text = self.blob[self.pos:end].decode("ascii", "replace").split()
                if not text and end >= len(self.blob):
                    raise self.error("unexpected end of file")
                self.pos = end + 1
                if text:
                    if len(text) < count:
                        raise self.error(f"expected {count} words on the {text[0][:20]!r} line, got {len(text)}")
                    return text if extra else text[:count]
        if self.index + count > len(self.tokens):
            raise self.error("unexpected end of file")
        out = [t.decode("ascii", "replace") for t in self.tokens[self.index:self.index + count]]
        self.index += count
        return out

    def peek(self) -> str | None:
        if self.binary:
            rest = self.blob[self.pos:].lstrip()
            return rest.split(None, 1)[0].decode("ascii", "replace") if rest else None
        return self.tokens[self.index].decode("ascii", "replace") if self.index < len(self.tokens) else None

    def values(self, count: int, dtype: str, what: str) -> np.ndarray:
        if self.binary:
            size = count * np.dtype(dtype).itemsize
            if self.pos + size > len(self.blob):
                raise FormatError(self.path, f"binary {what} are truncated: {count} values of {size} bytes from byte "
                                             f"{self.pos}, file ends at byte {len(self.blob)}", offset=len(self.blob))
            out = np.frombuffer(self.blob, dtype=">" + dtype, count=count, offset=self.pos).astype(dtype)
            self.pos += size
            if self.blob[self.pos:self.pos + 1] == b"\n":
                self.pos += 1
            return out
        if self.index + count > len(self.tokens):
            raise self.error(f"file ends inside {what}: expected {count} values, "
                             f"{len(self.tokens) - self.index} left")
        chunk = self.tokens[self.index:self.index + count]
        try:
            arr = np.array(chunk, dtype=np.float64)
        except ValueError:
            for k, tok in enumerate(chunk):
                try:
                    float(tok)
                except ValueError:
                    self.index += k
                    raise self.error(f"expected a number in {what}, got {tok.decode('ascii', 'replace')!r}") from None
            raise
        self.index += count
        return arr.astype(dtype)


def _int(cursor: _Cursor, text: str, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise cursor.error(f"expected an integer {what}, got {text!r}") from None
    if value < 0:
        raise cursor.error(f"{what} must not be negative, got {value}")
    return value


def _cells_from_legacy(cursor: _Cursor, keyword: str, count: int, size: int) -> list[np.ndarray]:
    start = cursor.pos if cursor.binary else cursor.index

    def error_at(value: int, message: str) -> FormatError:  # the message points at the offending value
        if cursor.binary:
            cursor.pos = start + 4 * value
        else:
            cursor.index = start + value
        return cursor.error(message)

    flat = cursor.values(size, "i4" if cursor.binary else "i8", f"{keyword} cells").astype(np.int64)
    cells = []
    pos = 0
    # group cells by length; typical files have one length, handled in one step
    if count and size % count == 0 and size // count >= 1 and np.all(flat[:: size // count] == size // count - 1):
        width = size // count
        return [flat.reshape(count, width)[:, 1:]]
    for _ in range(count):
        if pos >= size:
            raise cursor.error(f"{keyword} declares {count} cells in {size} values, but they run out")
        n = int(flat[pos])
        if n < 0:
            raise error_at(pos, f"{keyword} cell has a negative point count {n}")
        if pos + 1 + n > size:
            raise error_at(pos, f"{keyword} cell of {n} points runs past the {size} declared values")
        cells.append(flat[pos + 1:pos + 1 + n])
        pos += 1 + n
    if pos != size:
        raise cursor.error(f"{keyword} declares {size} values but its {count} cells use {pos}")
    return cells


def _cells_from_offsets(cursor: _Cursor, keyword: str, n_offsets: int, n_conn: int) -> list[np.ndarray]:
    words = cursor.words(2)
    if words[0] != "OFFSETS":
        raise cursor.error(f"expected OFFSETS after {keyword} (VTK 5.1 layout), got {words[0]!r}")
    offsets = cursor.values(n_offsets, _TYPES.get(words[1], "i8"), f"{keyword} offsets")
    words = cursor.words(2)
    if words[0] != "CONNECTIVITY":
        raise cursor.error(f"expected CONNECTIVITY after OFFSETS, got {words[0]!r}")
    conn = cursor.values(n_conn, _TYPES.get(words[1], "i8"), f"{keyword} connectivity")
    if n_offsets == 0:
        return []
    if offsets[0] != 0 or offsets[-1] != n_conn or np.any(np.diff(offsets) < 0):
        raise cursor.error(f"{keyword} offsets must rise from 0 to {n_conn}")
    return [conn[a:b] for a, b in pairwise(offsets)]


def _triangles(cells: list[np.ndarray], strips: bool) -> np.ndarray:
    out = []
    for cell in cells:
        cell = np.asarray(cell, dtype=np.int64)
        if cell.ndim == 2:  # uniform block of cells with one length
            if strips:
                out.append(_triangles(list(cell), True))
                continue
            for k in range(1, cell.shape[1] - 1):
                out.append(np.stack([cell[:, 0], cell[:, k], cell[:, k + 1]], axis=1))
            continue
        if cell.size < 3:
            continue
        if strips:
            tri = np.stack([cell[:-2], cell[1:-1], cell[2:]], axis=1)
            tri[1::2] = tri[1::2][:, [1, 0, 2]]  # keep a consistent orientation
            out.append(tri)
        else:
            out.append(np.stack([np.full(cell.size - 2, cell[0]), cell[1:-1], cell[2:]], axis=1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 3), dtype=np.int64)


def _segments(cells: list[np.ndarray]) -> np.ndarray:
    out = []
    for cell in cells:
        cell = np.asarray(cell, dtype=np.int64)
        if cell.ndim == 2:
            for k in range(cell.shape[1] - 1):
                out.append(cell[:, k:k + 2])
        elif cell.size >= 2:
            out.append(np.stack([cell[:-1], cell[1:]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


def _read_point_data(cursor: _Cursor, n: int, attrs: dict[str, Any]) -> None:
    while not cursor.at_end():
        word = cursor.peek()
        if word in ("CELL_DATA", "POINT_DATA") or word in _CELLS or word == "POINTS":
            return
        if word == "NORMALS":
            _, name, typ = cursor.words(3)
            dtype = _TYPES.get(typ.lower())
            if dtype is None:
                raise cursor.error(f"unknown NORMALS type {typ!r}")
            attrs["normals"] = cursor.values(3 * n, dtype, f"NORMALS {name}").astype(np.float64).reshape(n, 3)
        elif word == "SCALARS":
            head = cursor.words(3, extra=True)
            if not cursor.binary and (cursor.peek() or "").isdigit():
                head.append(cursor.words(1)[0])
            if len(head) < 3:
                raise cursor.error("expected 'SCALARS name type [components]'")
            name, typ = head[1], head[2]
            ncomp = _int(cursor, head[3], "SCALARS components") if len(head) > 3 else 1
            if cursor.peek() == "LOOKUP_TABLE":
                cursor.words(2)
            dtype = _TYPES.get(typ.lower())
            if dtype is None:
                raise cursor.error(f"unknown SCALARS type {typ!r}")
            values = cursor.values(ncomp * n, dtype, f"SCALARS {name}")
            attrs["fields"][name] = values if ncomp == 1 else values.reshape(n, ncomp)
        elif word == "COLOR_SCALARS":
            _, name, ncomp_text = cursor.words(3)
            ncomp = _int(cursor, ncomp_text, "number of colour components")
            if cursor.binary:
                colors = cursor.values(ncomp * n, "u1", f"COLOR_SCALARS {name}").reshape(n, ncomp)
            else:
                colors = cursor.values(ncomp * n, "f8", f"COLOR_SCALARS {name}").reshape(n, ncomp)
                colors = np.clip(np.round(colors * 255.0), 0, 255).astype(np.uint8)
            if ncomp in (3, 4):
                attrs["colors"] = colors
            else:
                attrs["fields"][name] = colors
        elif word == "FIELD":
            _, _, num_text = cursor.words(3)
            for _ in range(_int(cursor, num_text, "number of FIELD arrays")):
                name, ncomp_text, ntup_text, typ = cursor.words(4)
                ncomp = _int(cursor, ncomp_text, "components")
                ntup = _int(cursor, ntup_text, "tuples")
                dtype = _TYPES.get(typ.lower())
                if dtype is None:
                    raise cursor.error(f"unknown FIELD array type {typ!r}")
                values = cursor.values(ncomp * ntup, dtype, f"FIELD array {name}")
                if ntup == n:
                    attrs["fields"][name] = values if ncomp == 1 else values.reshape(n, ncomp)
                else:
                    log.warning("%s: FIELD array %r has %d tuples for %d points; not kept", cursor.path, name, ntup, n)
        elif word == "METADATA":
            cursor.words(1)
            _skip_metadata(cursor)
        elif word in ("VECTORS", "TEXTURE_COORDINATES"):
            head = cursor.words(3 if word == "VECTORS" else 4)
            ncomp = 3 if word == "VECTORS" else _int(cursor, head[2], "texture coordinate dimension")
            dtype = _TYPES.get(head[-1].lower())
            if dtype is None:
                raise cursor.error(f"unknown {word} type {head[-1]!r}")
            attrs["fields"][head[1]] = cursor.values(ncomp * n, dtype, f"{word} {head[1]}").reshape(n, ncomp)
        else:
            raise cursor.error(f"unsupported POINT_DATA section {word!r} (expected NORMALS, SCALARS, "
                               "COLOR_SCALARS, VECTORS, TEXTURE_COORDINATES or FIELD)")


def _skip_metadata(cursor: _Cursor) -> None:
    """Skip a VTK 5 METADATA block (ends at the next known keyword)."""
    while not cursor.at_end() and cursor.peek() not in _KEYWORDS - {"METADATA"}:
        cursor.words(1)


def _skip_cell_data(cursor: _Cursor, count: int) -> None:
    log.warning("%s: CELL_DATA (%d cells) is not kept", cursor.path, count)
    dummy: dict[str, Any] = {"fields": {}}
    _read_point_data(cursor, count, dummy)


def read_vtk(path: str | PathLike[str], progress: Progress | None = None) -> TriangleMesh:
    """Read a legacy VTK polydata file into a :class:`TriangleMesh` (units: metres assumed)."""
    mesh, _ = _read(path, progress)
    return mesh


def _read(path: str | PathLike[str], progress: Progress | None) -> tuple[TriangleMesh, str]:
    try:
        blob = Path(path).read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from exc
    if not blob.strip():
        raise FormatError(path, "file is empty: expected '# vtk DataFile Version ...'", line=1)
    report(progress, 0, len(blob))
    lines = blob.split(b"\n", 4)
    if len(lines) < 5:
        raise FormatError(path, "a legacy VTK file needs 4 header lines (version, title, ASCII|BINARY, DATASET)",
                          line=len(lines))
    if not lines[0].lower().startswith(b"# vtk datafile version"):
        raise FormatError(path, f"expected '# vtk DataFile Version x.y', got {lines[0][:40]!r}", line=1)
    title = lines[1].decode("utf-8", "replace").strip()
    mode = lines[2].strip().upper()
    if mode not in (b"ASCII", b"BINARY"):
        raise FormatError(path, f"expected ASCII or BINARY, got {lines[2].strip()[:20]!r}", line=3)
    dataset = lines[3].split()
    if len(dataset) != 2 or dataset[0].upper() != b"DATASET" or dataset[1].upper() != b"POLYDATA":
        raise FormatError(path, f"only 'DATASET POLYDATA' is supported, got {lines[3].strip()[:40]!r}", line=4)
    start = sum(len(x) + 1 for x in lines[:4])
    cursor = _Cursor(path, blob, start, 5, binary=(mode == b"BINARY"))
    xyz = None
    polys: list[np.ndarray] = []
    strips: list[np.ndarray] = []
    lines_cells: list[np.ndarray] = []
    attrs: dict[str, Any] = {"fields": {}}
    while not cursor.at_end():
        word = cursor.peek()
        if word == "POINTS":
            _, n_text, typ = cursor.words(3)
            n = _int(cursor, n_text, "point count")
            dtype = _TYPES.get(typ.lower())
            if dtype is None:
                raise cursor.error(f"unknown POINTS type {typ!r}")
            xyz = cursor.values(3 * n, dtype, "POINTS").astype(np.float64).reshape(n, 3)
        elif word in _CELLS:
            keyword, a_text, b_text = cursor.words(3)
            a = _int(cursor, a_text, f"{keyword} count")
            b = _int(cursor, b_text, f"{keyword} size")
            nxt = cursor.peek()
            cells = (_cells_from_offsets(cursor, keyword, a, b) if nxt == "OFFSETS"
                     else _cells_from_legacy(cursor, keyword, a, b))
            {"POLYGONS": polys, "TRIANGLE_STRIPS": strips, "LINES": lines_cells}.get(keyword, []).extend(cells)
        elif word == "POINT_DATA":
            _, n_text = cursor.words(2)
            if xyz is None or _int(cursor, n_text, "POINT_DATA count") != xyz.shape[0]:
                raise cursor.error(f"POINT_DATA {n_text} does not match the "
                                   f"{0 if xyz is None else xyz.shape[0]} POINTS")
            _read_point_data(cursor, xyz.shape[0], attrs)
        elif word == "CELL_DATA":
            _, n_text = cursor.words(2)
            _skip_cell_data(cursor, _int(cursor, n_text, "CELL_DATA count"))
        elif word == "METADATA":
            cursor.words(1)
            _skip_metadata(cursor)
        else:
            raise cursor.error(f"unexpected {word!r} (expected POINTS, VERTICES, LINES, POLYGONS, "
                               "TRIANGLE_STRIPS, POINT_DATA or CELL_DATA)")
    if xyz is None:
        raise FormatError(path, "no POINTS section", line=5)
    n = xyz.shape[0]
    faces = np.concatenate([_triangles(polys, False), _triangles(strips, True)])
    segments = _segments(lines_cells) if lines_cells else None
    for name, idx in (("cell", faces), ("line", segments)):
        if idx is not None and idx.size and (idx.min() < 0 or idx.max() >= n):
            raise FormatError(path, f"{name} point indices range over [{idx.min()}, {idx.max()}] but there are "
                                    f"only {n} POINTS")
    report(progress, len(blob), len(blob))
    mesh = TriangleMesh(vertices=xyz, faces=faces, vertex_normals=attrs.get("normals"),
                        vertex_colors=attrs.get("colors"), vertex_fields=attrs["fields"], lines=segments)
    return mesh, title


def read_vtk_cloud(path: str | PathLike[str], progress: Progress | None = None) -> PointCloud:
    """The points of a legacy VTK polydata file (with their POINT_DATA) as a :class:`PointCloud`."""
    mesh, title = _read(path, progress)
    cloud = mesh.as_point_cloud()
    changes: dict[str, Any] = {}
    match = re.search(r"organized (\d+) x (\d+)", title)
    if match and int(match.group(1)) * int(match.group(2)) == len(cloud):
        changes.update(width=int(match.group(1)), height=int(match.group(2)))
    match = re.search(r"viewpoint ((?:\S+ ){6}\S+)", title)
    if match:
        vp = [float(v) for v in match.group(1).split()]
        changes["viewpoint"] = Viewpoint(origin=np.array(vp[:3]), quat_wxyz=np.array(vp[3:]))
    return cloud.with_fields(**changes) if changes else cloud


# ---------------------------------------------------------------------------------- registry
def summarize_vtk(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """Points, cells, point-data arrays and bounds of a legacy VTK polydata file."""
    mesh, title = _read(path, progress)
    summary: dict[str, Any] = {"title": title, "points": mesh.num_vertices, "triangles": mesh.num_faces}
    if mesh.lines is not None:
        summary["line segments"] = int(mesh.lines.shape[0])
    arrays = (["normals"] if mesh.vertex_normals is not None else []) + \
             (["colors"] if mesh.vertex_colors is not None else []) + list(mesh.vertex_fields)
    summary["point data"] = " ".join(arrays) or "none"
    mask = np.isfinite(mesh.vertices).all(axis=1)
    summary["finite points"] = int(mask.sum())
    if mask.any():
        summary["bounds min"] = [round(float(v), 6) for v in mesh.vertices[mask].min(axis=0)]
        summary["bounds max"] = [round(float(v), 6) for v in mesh.vertices[mask].max(axis=0)]
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    return head.lower().startswith(b"# vtk datafile version")


def _write_cloud(cloud: PointCloud, path: str | PathLike[str]) -> None:
    write_vtk(cloud, path)


def _write_mesh(mesh: TriangleMesh, path: str | PathLike[str]) -> None:
    write_vtk(mesh, path)


FORMATS = [
    FormatSpec(
        name="vtk",
        description="legacy VTK polydata (points, lines, polygons; ASCII / BINARY)",
        suffixes=(".vtk",),
        summarize=summarize_vtk,
        sniff=_sniff,
        readers={"mesh": read_vtk, "pointcloud": read_vtk_cloud},
        writers={"mesh": _write_mesh, "pointcloud": _write_cloud},
    ),
]
