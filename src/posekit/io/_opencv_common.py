"""Shared pieces of the OpenCV FileStorage readers and writers (YAML and XML).

Element types, matrix construction with size checks, and number/matrix formatting in the form
``cv2.FileStorage`` writes.  Not a format module (the leading underscore keeps the registry away).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from posekit.errors import ArgumentError, ArgumentTypeError, FormatError

DT_TO_DTYPE = {"u": np.uint8, "c": np.int8, "w": np.uint16, "s": np.int16, "i": np.int32,
               "f": np.float32, "d": np.float64, "h": np.float16}
DTYPE_TO_DT = {np.dtype(v): k for k, v in DT_TO_DTYPE.items()}
KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
INT_TOKEN = re.compile(r"[-+]?\d+")


def dtype_from_dt(dt: Any, path: str, line: int | None) -> tuple[np.dtype, int]:
    match = re.fullmatch(r"(\d*)([ucwsifdh])", str(dt).strip().strip('"'))
    if match is None:
        raise FormatError(path, f"unknown matrix element type dt: {dt!r} (expected one of "
                                "u c w s i f d h, optionally with a channel count such as 3d)", line=line)
    channels = int(match.group(1)) if match.group(1) else 1
    if channels < 1:
        raise FormatError(path, f"matrix channel count must be >= 1, got {dt!r}", line=line)
    return np.dtype(DT_TO_DTYPE[match.group(2)]), channels


def matrix_array(path: str, line: int | None, shape: tuple[int, ...], dt: Any, data: Any) -> np.ndarray:
    dtype, channels = dtype_from_dt(dt, path, line)
    if isinstance(data, Numbers):
        values = data.array
    else:
        if not isinstance(data, list):
            data = [data]
        try:
            values = np.array([float(v) if isinstance(v, (int, float)) else parse_number(v) for v in data],
                              dtype=np.float64)
        except (ValueError, TypeError) as exc:
            raise FormatError(path, f"matrix data must be numbers ({exc})", line=line) from None
    full_shape = shape + ((channels,) if channels > 1 else ())
    expected = int(np.prod(full_shape)) if full_shape else 1
    if values.size != expected:
        what = " x ".join(str(s) for s in full_shape)
        raise FormatError(path, f"matrix is {what} = {expected} values but data holds {values.size}",
                          line=line)
    if dtype.kind in "iu":
        if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
            raise FormatError(path, f"integer matrix (dt {dt}) holds non-integer values", line=line)
        info = np.iinfo(dtype)
        if values.size and (values.min() < info.min or values.max() > info.max):
            raise FormatError(path, f"matrix values do not fit dt {dt} ({dtype})", line=line)
    return values.astype(dtype).reshape(full_shape)


def parse_number(text: Any) -> float:
    if not isinstance(text, str):
        raise ArgumentTypeError(f"{text!r} is not a number")
    low = text.strip().lower()
    if low in (".nan", "nan"):
        return math.nan
    if low in (".inf", "+.inf", "inf", "+inf"):
        return math.inf
    if low in ("-.inf", "-inf"):
        return -math.inf
    return float(text)


class Numbers:
    """A numeric flow sequence parsed ahead of PyYAML (see :func:`_extract_numeric_sequences`)."""

    __slots__ = ("array", "tokens")

    def __init__(self, array: np.ndarray, tokens: list[str]) -> None:
        self.array = array
        self.tokens = tokens

    def as_list(self) -> list[int | float]:
        """Python numbers as PyYAML would give them: ints for integer tokens, else floats."""
        values = self.array.tolist()
        return [int(tok) if INT_TOKEN.fullmatch(tok) else v for v, tok in zip(values, self.tokens)]


def format_real(value: float) -> str:
    if math.isnan(value):
        return ".Nan"
    if math.isinf(value):
        return ".Inf" if value > 0 else "-.Inf"
    text = repr(float(value))
    mantissa, _, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += "."
    if exponent:
        sign = "-" if exponent.startswith("-") else "+"
        return f"{mantissa}e{sign}{exponent.lstrip('+-').zfill(2)}"
    return mantissa


def format_scalar(value: Any, key: str) -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return format_real(float(value))
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    raise ArgumentTypeError(f"cannot write {type(value).__name__} value of '{key}' to an OpenCV storage")


def matrix_parts(array: np.ndarray, key: str) -> tuple[int, int, str, list[str]]:
    arr = np.asarray(array)
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8)
    if arr.dtype == np.int64:
        if arr.size and (arr.min() < np.iinfo(np.int32).min or arr.max() > np.iinfo(np.int32).max):
            raise ArgumentError(f"'{key}': int64 values do not fit OpenCV's int32 matrices")
        arr = arr.astype(np.int32)
    if arr.dtype not in DTYPE_TO_DT:
        raise ArgumentTypeError(f"'{key}': OpenCV matrices cannot hold dtype {arr.dtype}")
    dt = DTYPE_TO_DT[arr.dtype]
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim == 3:
        dt = f"{arr.shape[2]}{dt}"
    elif arr.ndim != 2:
        raise ArgumentError(f"'{key}': only 1-D, 2-D and (rows, cols, channels) arrays can be written, "
                         f"got shape {arr.shape}")
    if arr.dtype.kind == "f":
        data = [format_real(float(v)) for v in arr.ravel()]
    else:
        data = [str(int(v)) for v in arr.ravel()]
    return arr.shape[0], arr.shape[1], dt, data


def check_key(key: str) -> None:
    if not KEY_RE.match(key):
        raise ArgumentError(f"OpenCV storage names must be letters, digits, '_' or '-' (start with a "
                         f"letter or '_'), got {key!r}")
