"""OpenCV ``FileStorage`` files: the ``%YAML:1.0`` dialect and the ``<opencv_storage>`` XML.

OpenCV's YAML starts with the directive ``%YAML:1.0`` (not valid YAML; OpenCV 5 writes
``%YAML 1.2``) and tags matrices with ``!!opencv-matrix`` (a mapping ``rows``, ``cols``, ``dt``,
``data``), so PyYAML rejects such a file as it is.  The reader blanks the directive line (keeping
line numbers) and parses the rest with a safe loader (libyaml's C parser when PyYAML has it) that
builds numpy arrays from the matrix tags and checks that ``rows x cols x channels`` equals the
number of data values.  Purely numeric flow sequences (the matrix data) are converted by numpy in
a pass before PyYAML, which makes large files (189,248 descriptor values) about 30x faster.
OpenCV has no booleans, so ``yes``/``no``/``on``/``off`` stay strings as OpenCV reads them.  The
writer emits the layout ``cv2.FileStorage`` writes, so files go both ways (tested against
``cv2.FileStorage``, on every OpenCV file in the shared data).

Element types (``dt``): ``u`` uint8, ``c`` int8, ``w`` uint16, ``s`` int16, ``i`` int32,
``f`` float32, ``d`` float64, ``h`` float16; an optional channel count prefix (``3d``) gives arrays
of shape ``(rows, cols, channels)``.  A 1-D array is written as an ``N x 1`` matrix (OpenCV's
convention for vectors) and so reads back with shape ``(N, 1)``.

The XML dialect lives in :mod:`posekit.io._opencv_xml` (read and written through the same two
functions, chosen by content / suffix); typed camera calibrations on top of these files are in
:mod:`posekit.io.opencv_calibration`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from posekit.errors import ArgumentError, ArgumentTypeError, FormatError
from posekit.io._opencv_common import Numbers, check_key, format_scalar, matrix_array, matrix_parts
from posekit.io._opencv_xml import parse_xml_text, xml_lines
from posekit.io.registry import FormatSpec
from posekit.util.atomic import atomic_write_text
from posekit.util.limits import check_plain_tree, require_regular_file
from posekit.util.progress import Progress

__all__ = ["FORMATS", "read_opencv_storage", "summarize", "write_opencv_storage"]

_MATRIX_TAG = "tag:yaml.org,2002:opencv-matrix"
_ND_MATRIX_TAG = "tag:yaml.org,2002:opencv-nd-matrix"


# ----------------------------------------------------------------------------------- reading


_NUMBERS_TAG = "!posekit-numbers"
# a flow sequence that is a mapping value or a block-sequence item, on a line of its own key; no
# nested brackets, quotes, comments, tags, anchors or aliases inside (those are left to PyYAML)
_FLOW_SEQUENCE = re.compile(r"(?m)^([ \t]*(?:-[ \t]+)?[A-Za-z_][\w\-]*:[ \t]+|[ \t]*-[ \t]+)"
                            r"\[([^\[\]\"'#{}!&*]*)\]")
_SPECIAL_REALS = {".inf": "inf", "+.inf": "inf", "-.inf": "-inf", ".nan": "nan"}
_NUMBER = r"(?:[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))"
_NUMBER_LIST = re.compile(rf"\s*{_NUMBER}(?:\s*,\s*{_NUMBER})*\s*")


def _extract_numeric_sequences(text: str) -> tuple[str, list[Numbers]]:
    """Replace numeric flow sequences by ``!posekit-numbers k`` placeholders, parsed with numpy.

    Matrix data dominate OpenCV files (a 5,914 x 32 descriptor matrix is 189,248 scalars) and
    PyYAML resolves each scalar in Python; numpy converts them about 100x faster.  The
    placeholder keeps the span's newlines, so line numbers in messages stay those of the file.
    A sequence that is not purely numeric is left untouched for PyYAML.
    """
    found: list[Numbers] = []

    def replace(match: re.Match[str]) -> str:
        body = match.group(2)
        if _NUMBER_LIST.fullmatch(body) is None:
            return match.group(0)
        tokens = [tok.strip() for tok in body.split(",")]
        text_tokens = tokens
        if "n" in body.lower():  # .inf / .nan spelled the YAML way
            text_tokens = [_SPECIAL_REALS.get(tok.lower(), tok) for tok in tokens]
        values = np.array(text_tokens, dtype=np.float64)
        found.append(Numbers(values, tokens))
        return f"{match.group(1)}{_NUMBERS_TAG} {len(found) - 1}" + "\n" * body.count("\n")

    return _FLOW_SEQUENCE.sub(replace, text), found


def _plain(value: Any) -> Any:
    """Turn leftover :class:`Numbers` (sequences outside matrices) into lists."""
    if isinstance(value, Numbers):
        return value.as_list()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


_BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's C parser when available


class _OpenCVLoader(_BaseLoader):  # type: ignore[misc, valid-type]
    """Safe loader with OpenCV's matrix tags and without YAML 1.1 booleans."""

    source_path = "<stream>"
    numbers: list[Numbers] = []  # noqa: RUF012 - replaced per instance


# OpenCV has no boolean type: keep yes/no/on/off/true/false as strings.
_OpenCVLoader.yaml_implicit_resolvers = {
    key: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:bool"]
    for key, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def _construct_matrix(loader: _OpenCVLoader, node: yaml.Node) -> np.ndarray:
    line = node.start_mark.line + 1
    path = loader.source_path
    if not isinstance(node, yaml.MappingNode):
        raise FormatError(path, "!!opencv-matrix must be a mapping with rows, cols, dt, data", line=line)
    fields = loader.construct_mapping(node, deep=True)
    missing = [k for k in ("rows", "cols", "dt", "data") if k not in fields]
    if missing:
        raise FormatError(path, f"!!opencv-matrix lacks {', '.join(missing)}", line=line)
    rows, cols = fields["rows"], fields["cols"]
    if not (isinstance(rows, int) and isinstance(cols, int)) or rows < 0 or cols < 0:
        raise FormatError(path, f"matrix rows/cols must be non-negative integers, got {rows!r}, {cols!r}",
                          line=line)
    return matrix_array(path, line, (rows, cols), fields["dt"], fields["data"])


def _construct_nd_matrix(loader: _OpenCVLoader, node: yaml.Node) -> np.ndarray:
    line = node.start_mark.line + 1
    path = loader.source_path
    if not isinstance(node, yaml.MappingNode):
        raise FormatError(path, "!!opencv-nd-matrix must be a mapping with sizes, dt, data", line=line)
    fields = loader.construct_mapping(node, deep=True)
    missing = [k for k in ("sizes", "dt", "data") if k not in fields]
    if missing:
        raise FormatError(path, f"!!opencv-nd-matrix lacks {', '.join(missing)}", line=line)
    sizes = fields["sizes"] if isinstance(fields["sizes"], list) else [fields["sizes"]]
    if not all(isinstance(s, int) and s >= 0 for s in sizes):
        raise FormatError(path, f"nd-matrix sizes must be non-negative integers, got {sizes!r}", line=line)
    return matrix_array(path, line, tuple(sizes), fields["dt"], fields["data"])


def _construct_numbers(loader: _OpenCVLoader, node: yaml.Node) -> Numbers:
    return loader.numbers[int(loader.construct_scalar(node))]


_OpenCVLoader.add_constructor(_NUMBERS_TAG, _construct_numbers)
_OpenCVLoader.add_constructor(_MATRIX_TAG, _construct_matrix)
_OpenCVLoader.add_constructor(_ND_MATRIX_TAG, _construct_nd_matrix)


def _parse_yaml_text(text: str, path: str) -> dict[str, Any]:
    lines = text.split("\n")
    if lines and re.match(r"^%YAML[: ]1\.\d+\s*$", lines[0].strip()):
        lines[0] = ""  # blank, so that line numbers in messages stay those of the file
    text, numbers = _extract_numeric_sequences("\n".join(lines))
    loader = _OpenCVLoader(text)
    loader.source_path = path
    loader.numbers = numbers
    try:
        documents = []
        while loader.check_data():
            documents.append(loader.get_data())
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise FormatError(path, f"not valid OpenCV YAML: {exc.problem or exc}", line=line) from None
    except yaml.YAMLError as exc:
        raise FormatError(path, f"not valid OpenCV YAML: {exc}") from None
    finally:
        loader.dispose()
    documents = [d for d in documents if d is not None]
    check_plain_tree(documents, path)
    if not documents:
        raise FormatError(path, "file holds no OpenCV storage mapping (empty file?)")
    result: dict[str, Any] = {}
    for doc in documents:
        if not isinstance(doc, dict):
            raise FormatError(path, "top level must be a mapping of names to values, "
                                    f"got {type(doc).__name__}")
        result.update({str(k): _plain(v) for k, v in doc.items()})
    return result


def read_opencv_storage(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read an OpenCV ``FileStorage`` file (YAML or XML) into a dict.

    Parameters
    ----------
    path
        ``.yml``/``.yaml`` (``%YAML:1.0`` dialect, plain YAML accepted too) or ``.xml``.

    Returns
    -------
    dict
        Top-level names to values: ``int``, ``float``, ``str``, lists, nested dicts, and numpy
        arrays for ``!!opencv-matrix`` nodes (dtype from ``dt``; shape ``(rows, cols)``).

    Raises
    ------
    FormatError
        Invalid syntax, a matrix whose ``rows x cols`` disagrees with its data length, an
        unknown ``dt``; the message names file and line.
    """
    path = Path(path)
    require_regular_file(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason})", offset=exc.start) from None
    if not text.strip():
        raise FormatError(path, "file is empty")
    if text.lstrip().startswith("<"):
        return parse_xml_text(text, str(path))
    return _parse_yaml_text(text, str(path))


# ----------------------------------------------------------------------------------- writing


def _yaml_lines(key: str, value: Any, indent: int) -> list[str]:
    pad = " " * indent
    if isinstance(value, np.ndarray):
        rows, cols, dt, data = matrix_parts(value, key)
        body = pad + "   "
        lines = [f"{pad}{key}: !!opencv-matrix", f"{body}rows: {rows}", f"{body}cols: {cols}",
                 f"{body}dt: {dt}"]
        chunks = [", ".join(data[i:i + 4]) for i in range(0, len(data), 4)] or [""]
        text = f"{body}data: [ " + (",\n" + body + "    ").join(chunks) + " ]"
        lines.extend(text.split("\n"))
        return lines
    if isinstance(value, Mapping):
        lines = [f"{pad}{key}:"]
        for sub_key, sub_value in value.items():
            check_key(str(sub_key))
            lines.extend(_yaml_lines(str(sub_key), sub_value, indent + 3))
        return lines
    if isinstance(value, (list, tuple)):
        if all(not isinstance(v, (Mapping, list, tuple, np.ndarray)) for v in value):
            return [f"{pad}{key}: [ " + ", ".join(format_scalar(v, key) for v in value) + " ]"]
        lines = [f"{pad}{key}:"]
        for item in value:
            if isinstance(item, Mapping):
                inner: list[str] = []
                for sub_key, sub_value in item.items():
                    check_key(str(sub_key))
                    inner.extend(_yaml_lines(str(sub_key), sub_value, indent + 5))
                inner[0] = pad + "   - " + inner[0].lstrip()
                lines.extend(inner)
            elif isinstance(item, (list, tuple)):
                lines.append(f"{pad}   - [ " + ", ".join(format_scalar(v, key) for v in item) + " ]")
            elif isinstance(item, np.ndarray):
                raise ArgumentTypeError(f"'{key}': matrices inside sequences are not supported")
            else:
                lines.append(f"{pad}   - {format_scalar(item, key)}")
        return lines
    return [f"{pad}{key}: {format_scalar(value, key)}"]


def write_opencv_storage(path: str | Path, data: Mapping[str, Any], *, fmt: str | None = None) -> None:
    """Write a mapping as an OpenCV ``FileStorage`` file, atomically.

    Parameters
    ----------
    path
        Output file; ``.xml`` writes the XML dialect, anything else the ``%YAML:1.0`` dialect.
    data
        Names (letters, digits, ``_``, ``-``) to values: numbers, strings, lists, nested
        mappings, numpy arrays (1-D arrays become ``N x 1`` matrices).
    fmt
        ``"yaml"`` or ``"xml"`` to override the choice by suffix.
    """
    path = Path(path)
    fmt = fmt or ("xml" if path.suffix.lower() == ".xml" else "yaml")
    if fmt not in ("yaml", "xml"):
        raise ArgumentError(f"fmt must be 'yaml' or 'xml', got {fmt!r}")
    header = ["%YAML:1.0", "---"] if fmt == "yaml" else ['<?xml version="1.0"?>', "<opencv_storage>"]
    lines: list[str] = header
    for key, value in data.items():
        check_key(str(key))
        lines.extend(_yaml_lines(str(key), value, 0) if fmt == "yaml" else xml_lines(str(key), value, 0))
    if fmt == "xml":
        lines.append("</opencv_storage>")
    atomic_write_text(path, "\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ registry


def _sniff_yaml(path: Path, head: bytes) -> bool:
    # OpenCV < 5 writes "%YAML:1.0"; OpenCV 5 writes the standard "%YAML 1.2"
    start = head.lstrip()
    return start.startswith(b"%YAML:1.") or (start.startswith(b"%YAML 1.") and b"!!opencv-" in head)


def _sniff_xml(path: Path, head: bytes) -> bool:
    return b"<opencv_storage>" in head


def _describe(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return f"matrix {' x '.join(str(s) for s in value.shape)} {value.dtype}"
    if isinstance(value, dict):
        return f"mapping of {len(value)}"
    if isinstance(value, list):
        return f"sequence of {len(value)}"
    return value


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info`` summary: every top-level entry, and the camera if one is recognisable."""
    storage = read_opencv_storage(path)
    summary: dict[str, Any] = {"entries": len(storage)}
    for key, value in storage.items():
        summary[key] = _describe(value)
    for k_key, label in (("camera_matrix", "camera"), ("M1", "left camera"), ("M2", "right camera")):
        if isinstance(storage.get(k_key), np.ndarray) and storage[k_key].size == 9:
            K = storage[k_key].astype(np.float64).reshape(3, 3)
            summary[f"{label} fx fy cx cy"] = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    return summary


FORMATS = [
    FormatSpec(
        name="opencv-yaml",
        description="OpenCV FileStorage YAML (%YAML:1.0, !!opencv-matrix), e.g. camera calibration",
        suffixes=(".yml", ".yaml"),
        summarize=summarize,
        sniff=_sniff_yaml,
        priority=1,
    ),
    FormatSpec(
        name="opencv-xml",
        description="OpenCV FileStorage XML (<opencv_storage>), e.g. stereo calibration",
        suffixes=(".xml",),
        summarize=summarize,
        sniff=_sniff_xml,
    ),
]
