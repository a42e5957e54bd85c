"""PLY elements and properties: the generic part of reading a PLY file (ascii or binary).

:func:`read_ply` returns every element with its data: scalar properties as (n,) arrays, list
properties as (n, k) arrays when all lists have k items (e.g. triangles) or lists of arrays.
Malformed input raises :class:`~posekit.errors.FormatError` with the line (ascii) or byte
offset (binary): unknown types, counts that disagree with the data, truncated binary data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.util.progress import Progress, report

__all__ = ["PLY_ENCODINGS", "PlyData", "PlyElement", "PlyProperty", "read_ply"]

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
PLY_ENCODINGS = ("ascii", "binary_little_endian", "binary_big_endian")


@dataclass(frozen=True)
class PlyProperty:
    """A property: ``dtype`` code (e.g. ``"f4"``); list properties also have ``count_dtype``."""

    name: str
    dtype: str
    count_dtype: str | None = None

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


@dataclass
class PlyElement:
    """An element: its count, properties and (after reading) the data.

    ``data[name]`` is an (n,) array for scalar properties; for list properties an (n, k)
    array when every list has k items, else a list of n 1-D arrays.
    """

    name: str
    count: int
    properties: list[PlyProperty] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    line: int = 0


@dataclass
class PlyData:
    """A whole PLY file: encoding, comments and elements in file order."""

    encoding: str
    elements: list[PlyElement]
    comments: list[str]

    def element(self, name: str) -> PlyElement | None:
        return next((e for e in self.elements if e.name == name), None)

# ---------------------------------------------------------------------------------- reading
def _parse_header(path: Any, blob: bytes) -> tuple[PlyData, int, int]:
    if not blob:
        raise FormatError(path, "file is empty: expected 'ply' on the first line", line=1)
    pos = 0
    line_no = 0
    encoding = None
    elements: list[PlyElement] = []
    comments: list[str] = []
    while True:
        end = blob.find(b"\n", pos)
        if end < 0:
            raise FormatError(path, "header has no 'end_header' line", line=line_no + 1)
        raw = blob[pos:end]
        pos = end + 1
        line_no += 1
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise FormatError(path, "header line is not ASCII text", line=line_no) from None
        if line_no == 1:
            if text != "ply":
                raise FormatError(path, f"expected 'ply' on the first line, got {text[:20]!r}", line=1)
            continue
        words = text.split()
        if not words:
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in PLY_ENCODINGS:
                raise FormatError(path, f"unknown format {' '.join(words[1:])!r} (expected ascii, "
                                        "binary_little_endian or binary_big_endian)", line=line_no)
            encoding = words[1]
        elif key in ("comment", "obj_info"):
            comments.append(text[len(key):].strip())
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise FormatError(path, f"expected 'element NAME COUNT', got {text!r}", line=line_no)
            elements.append(PlyElement(words[1], int(words[2]), line=line_no))
        elif key == "property":
            if not elements:
                raise FormatError(path, "property before any element", line=line_no)
            if len(words) == 5 and words[1] == "list":
                if words[2] not in _TYPES or words[3] not in _TYPES:
                    raise FormatError(path, f"unknown list types {words[2]!r} {words[3]!r}", line=line_no)
                elements[-1].properties.append(PlyProperty(words[4], _TYPES[words[3]], _TYPES[words[2]]))
            elif len(words) == 3:
                if words[1] not in _TYPES:
                    raise FormatError(path, f"unknown property type {words[1]!r} (expected one of "
                                            f"{', '.join(sorted(_TYPES))})", line=line_no)
                elements[-1].properties.append(PlyProperty(words[2], _TYPES[words[1]]))
            else:
                raise FormatError(path, f"expected 'property TYPE NAME' or 'property list T1 T2 NAME', got {text!r}",
                                  line=line_no)
        elif key == "end_header":
            break
        else:
            raise FormatError(path, f"unknown header keyword {key!r}", line=line_no)
    if encoding is None:
        raise FormatError(path, "header has no 'format' line", line=line_no)
    return PlyData(encoding, elements, comments), pos, line_no


def _read_ascii(path: Any, ply: PlyData, blob: bytes, start: int, header_lines: int) -> None:
    lines = blob[start:].split(b"\n")
    index = 0
    line_no = header_lines

    def next_lines(count: int, element: PlyElement) -> list[bytes]:
        nonlocal index, line_no
        picked: list[bytes] = []
        while len(picked) < count:
            if index >= len(lines):
                raise FormatError(path, f"file ends after {len(picked)} of {count} '{element.name}' lines "
                                        f"(declared 'element {element.name} {count}')", line=line_no)
            line = lines[index]
            index += 1
            line_no += 1
            if line.strip():
                picked.append(line)
        return picked

    for element in ply.elements:
        first_line = line_no + 1
        rows = next_lines(element.count, element)
        scalar_only = not any(p.is_list for p in element.properties)
        if scalar_only:
            width = len(element.properties)
            tokens = b" ".join(rows).split()
            table = None
            if len(tokens) == width * element.count:
                try:
                    table = np.array(tokens, dtype=np.float64).reshape(element.count, width)
                except ValueError:
                    table = None
            if table is None:  # some row is short, long or not numeric: name it
                _locate_ascii_error(path, element, rows, first_line)
                raise FormatError(path, f"cannot read the '{element.name}' rows as numbers", line=first_line)
            for k, prop in enumerate(element.properties):
                element.data[prop.name] = table[:, k].astype(prop.dtype)
        else:
            _read_ascii_lists(path, element, rows, first_line)
    for rest in lines[index:]:
        line_no += 1
        if rest.strip():
            raise FormatError(path, "data continue after the last element: the element counts in the header "
                                    "are smaller than the data", line=line_no)


def _locate_ascii_error(path: Any, element: PlyElement, rows: list[bytes], first_line: int) -> None:
    width = len(element.properties)
    for k, row in enumerate(rows):
        items = row.split()
        if len(items) != width:
            raise FormatError(path, f"expected {width} values for '{element.name}' "
                                    f"({' '.join(p.name for p in element.properties)}), got {len(items)}",
                              line=first_line + k)
        for item in items:
            try:
                float(item)
            except ValueError:
                raise FormatError(path, f"expected a number, got {item.decode('ascii', 'replace')!r}",
                                  line=first_line + k) from None


def _read_ascii_lists(path: Any, element: PlyElement, rows: list[bytes], first_line: int) -> None:
    split = [row.split() for row in rows]
    lengths = {len(r) for r in split}
    props = element.properties
    if len(lengths) == 1 and element.count:
        # uniform rows (all triangles): vectorised
        try:
            table = np.array(split, dtype=np.float64)
        except ValueError:
            table = None
        if table is not None and _assign_uniform(element, table):
            return
    if len(props) == 1 and props[0].is_list and _read_single_list(element, split):
        return
    columns: dict[str, list[Any]] = {p.name: [] for p in props}
    for k, items in enumerate(split):
        pos = 0
        try:
            for p in props:
                if p.is_list:
                    n = int(items[pos])
                    values = items[pos + 1:pos + 1 + n]
                    if len(values) != n:
                        raise IndexError
                    columns[p.name].append(np.array(values, dtype=np.float64).astype(p.dtype))
                    pos += 1 + n
                else:
                    columns[p.name].append(float(items[pos]))
                    pos += 1
        except (IndexError, ValueError):
            raise FormatError(path, f"malformed '{element.name}' line: expected "
                                    f"{' '.join(p.name for p in props)}", line=first_line + k) from None
        if pos != len(items):
            raise FormatError(path, f"'{element.name}' line has {len(items) - pos} values too many",
                              line=first_line + k)
    for p in props:
        if p.is_list:
            element.data[p.name] = _maybe_uniform(columns[p.name], p.dtype)
        else:
            element.data[p.name] = np.array(columns[p.name], dtype=np.float64).astype(p.dtype)


def _read_single_list(element: PlyElement, split: list[list[bytes]]) -> bool:
    """Vectorised reading of an element with one list property (e.g. a range grid of 0/1-item lists)."""
    prop = element.properties[0]
    try:
        flat = np.array([tok for row in split for tok in row], dtype=np.float64)
    except ValueError:
        return False  # the item-by-item reader reports the bad line
    sizes = np.fromiter((len(row) for row in split), dtype=np.int64, count=len(split))
    firsts = np.cumsum(sizes) - sizes
    if np.any(sizes == 0) or not np.array_equal(flat[firsts], sizes - 1):
        return False
    keep = np.ones(flat.size, dtype=bool)
    keep[firsts] = False
    values = flat[keep].astype(prop.dtype)
    ends = np.cumsum(sizes - 1).tolist()
    starts = [0] + ends[:-1]
    element.data[prop.name] = _maybe_uniform([values[a:b] for a, b in zip(starts, ends)], prop.dtype)
    return True


def _assign_uniform(element: PlyElement, table: np.ndarray) -> bool:
    """Split a uniform table (one row per item) into properties; False when lists vary in length."""
    col = 0
    out: dict[str, Any] = {}
    for p in element.properties:
        if p.is_list:
            if col >= table.shape[1]:
                return False
            n = table[0, col]
            if not np.all(table[:, col] == n):
                return False
            n = int(n)
            out[p.name] = table[:, col + 1:col + 1 + n].astype(p.dtype)
            col += 1 + n
        else:
            out[p.name] = table[:, col].astype(p.dtype)
            col += 1
    if col != table.shape[1]:
        return False
    element.data.update(out)
    return True


def _maybe_uniform(lists: list[np.ndarray], dtype: str) -> Any:
    if lists and len({len(a) for a in lists}) == 1:
        return np.stack(lists).astype(dtype)
    if not lists:
        return np.zeros((0, 3), dtype=dtype)
    return lists


def _read_binary(path: Any, ply: PlyData, blob: bytes, start: int) -> None:
    order = "<" if ply.encoding == "binary_little_endian" else ">"
    pos = start
    for element in ply.elements:
        props = element.properties
        if not any(p.is_list for p in props):
            dtype = np.dtype([(f"p{i}", order + p.dtype) for i, p in enumerate(props)])
            need = dtype.itemsize * element.count
            if pos + need > len(blob):
                raise FormatError(path, f"binary data are truncated in element '{element.name}': "
                                        f"{element.count} x {dtype.itemsize} bytes needed from byte {pos}, "
                                        f"file ends at byte {len(blob)}", offset=len(blob))
            table = np.frombuffer(blob, dtype=dtype, count=element.count, offset=pos)
            for i, p in enumerate(props):
                element.data[p.name] = table[f"p{i}"].astype(p.dtype)
            pos += need
            continue
        pos = _read_binary_lists(path, element, blob, pos, order)
    rest = blob[pos:]
    if rest.strip(b"\r\n\t "):
        raise FormatError(path, f"{len(rest)} bytes follow the last element: the element counts in the header "
                                "are smaller than the data", offset=pos)


def _read_binary_lists(path: Any, element: PlyElement, blob: bytes, pos: int, order: str) -> int:
    props = element.properties
    # fast path: guess each list's length from the first item and check all items agree
    guess: list[tuple[str, Any]] = []
    probe = pos
    try:
        for i, p in enumerate(props):
            if p.count_dtype is not None:  # a list property
                n = int(np.frombuffer(blob, dtype=order + p.count_dtype, count=1, offset=probe)[0])
                guess.append((f"c{i}", order + p.count_dtype))
                guess.append((f"p{i}", (order + p.dtype, (n,)) if n != 1 else order + p.dtype))
                probe += np.dtype(p.count_dtype).itemsize + n * np.dtype(p.dtype).itemsize
            else:
                guess.append((f"p{i}", order + p.dtype))
                probe += np.dtype(p.dtype).itemsize
        dtype = np.dtype(guess)
        if element.count and pos + dtype.itemsize * element.count <= len(blob):
            table = np.frombuffer(blob, dtype=dtype, count=element.count, offset=pos)
            counts_ok = all(np.all(table[f"c{i}"] == table[f"c{i}"][0]) for i, p in enumerate(props) if p.is_list)
            if counts_ok:
                for i, p in enumerate(props):
                    values = table[f"p{i}"]
                    if p.is_list:
                        values = values.reshape(element.count, -1)
                    element.data[p.name] = values.astype(p.dtype)
                return pos + dtype.itemsize * element.count
    except (ValueError, IndexError):
        pass  # fall back to the item-by-item reader, which reports the exact offset
    columns: dict[str, list[Any]] = {p.name: [] for p in props}
    for k in range(element.count):
        for p in props:
            if p.count_dtype is not None:  # a list property
                size_c = np.dtype(p.count_dtype).itemsize
                if pos + size_c > len(blob):
                    raise FormatError(path, f"binary data are truncated in '{element.name}' item {k}",
                                      offset=pos)
                n = int(np.frombuffer(blob, dtype=order + p.count_dtype, count=1, offset=pos)[0])
                pos += size_c
                size = n * np.dtype(p.dtype).itemsize
                if n < 0 or pos + size > len(blob):
                    raise FormatError(path, f"binary data are truncated in '{element.name}' item {k}: list of {n} "
                                            f"values needs {size} bytes", offset=pos)
                columns[p.name].append(np.frombuffer(blob, dtype=order + p.dtype, count=n, offset=pos).astype(p.dtype))
                pos += size
            else:
                size = np.dtype(p.dtype).itemsize
                if pos + size > len(blob):
                    raise FormatError(path, f"binary data are truncated in '{element.name}' item {k}", offset=pos)
                columns[p.name].append(np.frombuffer(blob, dtype=order + p.dtype, count=1, offset=pos)[0])
                pos += size
    for p in props:
        element.data[p.name] = (_maybe_uniform(columns[p.name], p.dtype) if p.is_list
                                else np.array(columns[p.name], dtype=p.dtype))
    return pos


def read_ply(path: str | PathLike[str], progress: Progress | None = None) -> PlyData:
    """Read every element of a PLY file (ascii or binary) into arrays."""
    try:
        blob = Path(path).read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from exc
    report(progress, 0, len(blob))
    ply, start, header_lines = _parse_header(path, blob)
    if ply.encoding == "ascii":
        _read_ascii(path, ply, blob, start, header_lines)
    else:
        _read_binary(path, ply, blob, start)
    report(progress, len(blob), len(blob))
    return ply
