"""OpenCV FileStorage XML (``<opencv_storage>``): parsing and emitting, for :mod:`posekit.io.opencv_yaml`.

Matrices are ``<name type_id="opencv-matrix">`` elements with ``rows cols dt data`` children;
sequences are space-separated text (quoted strings) or ``<_>`` children; mappings are children.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.io._opencv_common import check_key, format_scalar, matrix_array, matrix_parts, parse_number
from posekit.util.limits import MAX_NESTING_DEPTH


def _xml_value(elem: ET.Element, path: str, depth: int = 0) -> Any:
    if depth > MAX_NESTING_DEPTH:
        raise FormatError(path, f"<{elem.tag[:40]}> is nested more than {MAX_NESTING_DEPTH} levels deep "
                                "(OpenCV files nest a few levels)")
    type_id = elem.get("type_id")
    children = list(elem)
    if type_id in ("opencv-matrix", "opencv-nd-matrix"):
        fields = {child.tag: (child.text or "").strip() for child in children}
        need = ("rows", "cols", "dt", "data") if type_id == "opencv-matrix" else ("sizes", "dt", "data")
        missing = [k for k in need if k not in fields]
        if missing:
            raise FormatError(path, f"<{elem.tag}> {type_id} lacks {', '.join(missing)}")
        try:
            if type_id == "opencv-matrix":
                shape: tuple[int, ...] = (int(fields["rows"]), int(fields["cols"]))
            else:
                shape = tuple(int(s) for s in fields["sizes"].split())
        except ValueError:
            raise FormatError(path, f"<{elem.tag}> matrix sizes are not integers") from None
        return matrix_array(path, None, shape, fields["dt"], fields["data"].split())
    if children:
        if all(child.tag == "_" for child in children):
            return [_xml_value(child, path, depth + 1) for child in children]
        return {child.tag: _xml_value(child, path, depth + 1) for child in children}
    tokens = _xml_tokens(elem.text or "")
    values = [_xml_scalar(tok) for tok in tokens]
    if len(values) == 1:
        return values[0]
    return values


def _xml_tokens(text: str) -> list[str]:
    return re.findall(r'"(?:[^"\\]|\\.)*"|\S+', text)


def _xml_scalar(token: str) -> Any:
    if token.startswith('"') and token.endswith('"') and len(token) >= 2:
        return token[1:-1].replace('\\"', '"').replace("\\\\", "\\")
    if re.fullmatch(r"[-+]?\d+", token):
        return int(token)
    try:
        return parse_number(token)
    except ValueError:
        return token


def parse_xml_text(text: str, path: str) -> dict[str, Any]:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line = exc.position[0] if getattr(exc, "position", None) else None
        raise FormatError(path, f"not valid XML: {exc}", line=line) from None
    if root.tag != "opencv_storage":
        raise FormatError(path, f"root element must be <opencv_storage>, got <{root.tag}>")
    return {child.tag: _xml_value(child, path) for child in root}


def xml_lines(key: str, value: Any, indent: int) -> list[str]:
    pad = "  " * indent
    if isinstance(value, np.ndarray):
        rows, cols, dt, data = matrix_parts(value, key)
        chunks = [" ".join(data[i:i + 4]) for i in range(0, len(data), 4)]
        body = ("\n" + pad + "    ").join(chunks)
        return [f'{pad}<{key} type_id="opencv-matrix">', f"{pad}  <rows>{rows}</rows>",
                f"{pad}  <cols>{cols}</cols>", f"{pad}  <dt>{dt}</dt>",
                f"{pad}  <data>\n{pad}    {body}</data></{key}>"]
    if isinstance(value, Mapping):
        lines = [f"{pad}<{key}>"]
        for sub_key, sub_value in value.items():
            check_key(str(sub_key))
            lines.extend(xml_lines(str(sub_key), sub_value, indent + 1))
        return lines + [f"{pad}</{key}>"]
    if isinstance(value, (list, tuple)):
        if all(not isinstance(v, (Mapping, list, tuple, np.ndarray)) for v in value):
            text = " ".join(_xml_escape(format_scalar(v, key)) for v in value)
            return [f"{pad}<{key}>\n{pad}  {text}</{key}>"]
        lines = [f"{pad}<{key}>"]
        for item in value:
            lines.extend(xml_lines("_", item, indent + 1))
        return lines + [f"{pad}</{key}>"]
    return [f"{pad}<{key}>{_xml_escape(format_scalar(value, key))}</{key}>"]


def _xml_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
