"""The PCD header: fields (name, SIZE, TYPE, COUNT), organized size, viewpoint, DATA encoding.

:func:`parse_pcd_header` checks the header as PCL does and reports the line of each problem:
unknown keywords, TYPE outside F/I/U, SIZE impossible for the TYPE, SIZE/TYPE/COUNT lists whose
length differs from FIELDS, POINTS that disagrees with WIDTH × HEIGHT, a missing DATA line.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from typing import Literal

import numpy as np

from posekit.errors import FormatError

__all__ = ["ENCODINGS", "RESERVED_FIELDS", "Encoding", "PcdField", "PcdHeader", "parse_pcd_header",
           "read_pcd_header"]

Encoding = Literal["ascii", "binary", "binary_compressed"]
ENCODINGS = ("ascii", "binary", "binary_compressed")
_VALID_SIZES = {"F": (4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}
_KINDS = {"F": "f", "I": "i", "U": "u"}
RESERVED_FIELDS = {"x", "y", "z", "normal_x", "normal_y", "normal_z", "rgb", "rgba", "label", "intensity"}


@dataclass(frozen=True)
class PcdField:
    """One PCD field: ``name``, ``size`` in bytes, ``type`` F/I/U, ``count`` elements."""

    name: str
    size: int
    type: str
    count: int = 1

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(f"<{_KINDS[self.type]}{self.size}")

    @property
    def nbytes(self) -> int:
        return self.size * self.count


@dataclass(frozen=True, kw_only=True)
class PcdHeader:
    """The parsed header; ``data_offset`` is the byte where the point data start."""

    version: str
    fields: tuple[PcdField, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    points: int
    data: str
    data_offset: int
    data_line: int  # 1-based line number of the DATA line

    @property
    def point_size(self) -> int:
        return sum(f.nbytes for f in self.fields)

    @property
    def field_names(self) -> list[str]:
        return [f.name for f in self.fields]


# ---------------------------------------------------------------------------------- header
_KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_DEFAULT_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)

#: Header values by keyword: the words after it and the line number.
_Values = dict[str, tuple[list[str], int]]


def parse_pcd_header(path: str | PathLike[str] | None, blob: bytes) -> PcdHeader:
    """Parse the header at the start of ``blob`` (the file's bytes, at least up to the DATA line).

    Parameters
    ----------
    path
        The file, for messages (``None``: ``"<stream>"``).
    blob
        The bytes; the point data start at :attr:`PcdHeader.data_offset`.

    Raises
    ------
    FormatError
        The header breaks a rule of the module text (naming the line).
    """
    values, data_offset = _header_values(path, blob)
    data_rest, data_line = values["DATA"]
    encoding = data_rest[0].lower() if data_rest else ""
    if encoding not in ENCODINGS:
        raise FormatError(path, f"unknown DATA encoding {' '.join(data_rest)!r} (expected ascii, binary or "
                                "binary_compressed)", line=data_line)
    fields = _fields(path, values, data_line)
    width, height, points = _dimensions(path, values, data_line)
    version = values.get("VERSION", (["?"], 0))[0]
    return PcdHeader(version=" ".join(version), fields=fields, width=width, height=height,
                     viewpoint=_viewpoint(path, values), points=points, data=encoding, data_offset=data_offset,
                     data_line=data_line)


def _header_values(path: str | PathLike[str] | None, blob: bytes) -> tuple[_Values, int]:
    """The header's keyword lines up to and including DATA (``COLUMNS`` read as ``FIELDS``), and the
    offset of the byte after the DATA line."""
    values: _Values = {}
    pos = 0
    line_no = 0
    while True:
        if pos >= len(blob):
            if line_no == 0:
                raise FormatError(path, "file is empty: expected a PCD header", line=1)
            raise FormatError(path, "header ends without a DATA line (expected 'DATA ascii|binary|binary_compressed')",
                              line=line_no)
        end = blob.find(b"\n", pos)
        end = len(blob) if end < 0 else end
        raw = blob[pos:end]
        pos = end + 1
        line_no += 1
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise FormatError(path, f"header line is not ASCII text ({exc.reason})", line=line_no) from exc
        if not text or text.startswith("#"):
            continue
        key, *rest = text.split()
        key = key.upper()
        if key == "COLUMNS":
            key = "FIELDS"
        if key not in _KEYWORDS:
            raise FormatError(path, f"unknown PCD header keyword {key!r} (expected VERSION, FIELDS, SIZE, TYPE, "
                                    "COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS or DATA)", line=line_no)
        values[key] = (rest, line_no)
        if key == "DATA":
            return values, pos


def _need(path: str | PathLike[str] | None, values: _Values, key: str, data_line: int) -> tuple[list[str], int]:
    """The line of a keyword that must be present (reported at the DATA line when missing)."""
    if key not in values:
        raise FormatError(path, f"header has no {key} line", line=data_line)
    return values[key]


def _ints(path: str | PathLike[str] | None, items: list[str], key: str, line: int, minimum: int) -> list[int]:
    """The integers of a keyword line, each at least ``minimum``."""
    out = []
    for item in items:
        try:
            value = int(item)
        except ValueError:
            raise FormatError(path, f"{key} expects integers, got {item!r}", line=line) from None
        if value < minimum:
            raise FormatError(path, f"{key} value {value} is below {minimum}", line=line)
        out.append(value)
    return out


def _fields(path: str | PathLike[str] | None, values: _Values, data_line: int) -> tuple[PcdField, ...]:
    """The fields from FIELDS, SIZE, TYPE and COUNT (default 1 each): equal lengths, sizes fit the types."""
    names, names_line = _need(path, values, "FIELDS", data_line)
    if not names:
        raise FormatError(path, "FIELDS lists no field", line=names_line)
    sizes, sizes_line = _need(path, values, "SIZE", data_line)
    types, types_line = _need(path, values, "TYPE", data_line)
    counts, counts_line = values.get("COUNT", (["1"] * len(names), names_line))
    for key, items, line in (("SIZE", sizes, sizes_line), ("TYPE", types, types_line), ("COUNT", counts, counts_line)):
        if len(items) != len(names):
            raise FormatError(path, f"{key} has {len(items)} entries but FIELDS names {len(names)} fields "
                                    f"({' '.join(names)})", line=line)
    size_values = _ints(path, sizes, "SIZE", sizes_line, 1)
    count_values = _ints(path, counts, "COUNT", counts_line, 1)
    fields = []
    for name, size, typ, count in zip(names, size_values, types, count_values):
        typ = typ.upper()
        if typ not in _VALID_SIZES:
            raise FormatError(path, f"field {name!r} has unknown TYPE {typ!r} (expected F, I or U)", line=types_line)
        if size not in _VALID_SIZES[typ]:
            raise FormatError(path, f"field {name!r}: TYPE {typ} cannot have SIZE {size} "
                                    f"(allowed: {', '.join(map(str, _VALID_SIZES[typ]))})", line=sizes_line)
        fields.append(PcdField(name, size, typ, count))
    return tuple(fields)


def _dimensions(path: str | PathLike[str] | None, values: _Values, data_line: int) -> tuple[int, int, int]:
    """``(width, height, points)``: HEIGHT defaults to 1, POINTS to ``width * height`` and must equal it."""
    width_items, width_line = _need(path, values, "WIDTH", data_line)
    width = _ints(path, width_items[:1], "WIDTH", width_line, 0)[0] if width_items else None
    if width is None:
        raise FormatError(path, "WIDTH needs a value", line=width_line)
    height_items, height_line = values.get("HEIGHT", (["1"], width_line))
    height = _ints(path, height_items[:1] or ["?"], "HEIGHT", height_line, 0)[0]
    if "POINTS" not in values:
        return width, height, width * height
    points_items, points_line = values["POINTS"]
    points = _ints(path, points_items[:1] or ["?"], "POINTS", points_line, 0)[0]
    if points != width * height:
        raise FormatError(path, f"POINTS {points} disagrees with WIDTH x HEIGHT = {width} x {height} = "
                                f"{width * height}", line=points_line)
    return width, height, points


def _viewpoint(path: str | PathLike[str] | None, values: _Values) -> tuple[float, ...]:
    """The 7 numbers of VIEWPOINT (``tx ty tz qw qx qy qz``; the identity when absent)."""
    if "VIEWPOINT" not in values:
        return _DEFAULT_VIEWPOINT
    vp_items, vp_line = values["VIEWPOINT"]
    try:
        viewpoint = tuple(float(v) for v in vp_items)
    except ValueError:
        raise FormatError(path, f"VIEWPOINT expects 7 numbers, got {' '.join(vp_items)!r}", line=vp_line) from None
    if len(viewpoint) != 7:
        raise FormatError(path, f"VIEWPOINT expects 7 numbers (tx ty tz qw qx qy qz), got {len(viewpoint)}",
                          line=vp_line)
    return viewpoint


def read_pcd_header(path: str | PathLike[str]) -> PcdHeader:
    """Parse only the header of a PCD file."""
    with open(path, "rb") as handle:
        blob = handle.read(65536)
    return parse_pcd_header(path, blob)
