"""Height maps as files: 16-bit PGM elevation + YAML (grid_map's image convention), confidence layer.

``<name>.pgm`` holds the ground level as 16-bit big-endian P5: ``0`` = unknown, ``1 … 65535``
linearly ``min_height … max_height`` (m), north up (row 0 = largest y), like ROS ``map_server``
images.  ``<name>_confidence.pgm`` (8-bit) holds the confidence layer (the ground weight sum of
Algorithm 2) scaled so that 255 = ``max_confidence``; ``<name>_classes.pgm`` (8-bit) the class
codes.  ``<name>.yaml`` says how to read them: ``image``, ``confidence_image``, ``classes_image``,
``resolution``, ``origin`` ``[x, y, 0]`` of the lower-left corner, ``min_height``, ``max_height``,
``max_confidence``, ``min_confidence`` and the class names.  :func:`read_height_map` reads it back.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from posekit.errors import DataError, FormatError
from posekit.mapping.height_map import CLASS_NAMES, HeightMapEstimate
from posekit.util.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["HeightMapFile", "read_height_map", "write_height_map"]


def _pgm(image: np.ndarray, maxval: int) -> bytes:
    h, w = image.shape
    head = f"P5\n{w} {h}\n{maxval}\n".encode("ascii")
    dtype = ">u2" if maxval > 255 else "u1"
    return head + np.ascontiguousarray(image.astype(dtype)).tobytes()


def write_height_map(estimate: HeightMapEstimate, yaml_path: str | os.PathLike[str], *,
                     min_confidence: float = 0.0) -> Path:
    """Write the PGM layers and the YAML of ``estimate``; returns the elevation PGM's path.

    Raises
    ------
    DataError
        The map has no known cell.
    """
    yaml_path = Path(yaml_path)
    known = np.isfinite(estimate.ground)
    if not known.any():
        raise DataError("the height map has no known cell to write")
    lo, hi = float(estimate.ground[known].min()), float(estimate.ground[known].max())
    span = max(hi - lo, 1e-6)
    levels = np.zeros(estimate.ground.shape, dtype=np.int64)
    levels[known] = 1 + np.round((estimate.ground[known] - lo) / span * 65534).astype(np.int64)
    conf = estimate.confidence
    cmax = float(conf.max()) if conf.size and conf.max() > 0 else 1.0
    conf8 = np.round(np.clip(conf / cmax, 0, 1) * 255).astype(np.int64)
    stem = yaml_path.with_suffix("")
    pgm = stem.with_suffix(".pgm")
    conf_pgm = stem.parent / f"{stem.name}_confidence.pgm"
    cls_pgm = stem.parent / f"{stem.name}_classes.pgm"
    atomic_write_bytes(pgm, _pgm(levels[::-1], 65535))
    atomic_write_bytes(conf_pgm, _pgm(conf8[::-1], 255))
    atomic_write_bytes(cls_pgm, _pgm(estimate.classes.astype(np.int64)[::-1], 255))
    meta = {
        "image": pgm.name, "confidence_image": conf_pgm.name, "classes_image": cls_pgm.name,
        "resolution": float(estimate.resolution),
        "origin": [float(estimate.origin_xy[0]), float(estimate.origin_xy[1]), 0.0],
        "min_height": lo, "max_height": hi, "max_confidence": cmax, "min_confidence": float(min_confidence),
        "encoding": "16-bit PGM: 0 unknown, 1..65535 linear min_height..max_height; row 0 = largest y",
        "classes": {int(k): v for k, v in CLASS_NAMES.items()},
    }
    atomic_write_text(yaml_path, yaml.safe_dump(meta, sort_keys=False))
    return pgm


@dataclass(frozen=True, kw_only=True)
class HeightMapFile:
    """A height map read back: ``ground`` and ``confidence`` ``(ny, nx)`` (row 0 = smallest y; NaN /
    0 where unknown), ``classes`` ``(ny, nx)`` uint8, ``origin_xy`` (m) and ``resolution`` (m)."""

    ground: np.ndarray
    confidence: np.ndarray
    classes: np.ndarray
    origin_xy: np.ndarray
    resolution: float


def _read_pgm(path: Path) -> np.ndarray:
    data = path.read_bytes()
    parts: list[bytes] = []
    pos = 0
    while len(parts) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        parts.append(data[pos:end])
        pos = end
    if parts[0] != b"P5":
        raise FormatError(path, f"expected a binary PGM (P5), got {parts[0]!r}", offset=0)
    w, h, maxval = (int(p) for p in parts[1:])
    pos += 1
    dtype = ">u2" if maxval > 255 else "u1"
    need = w * h * np.dtype(dtype).itemsize
    if len(data) - pos < need:
        raise FormatError(path, f"PGM pixels: expected {need} bytes, found {len(data) - pos}", offset=pos)
    return np.frombuffer(data, dtype=dtype, count=w * h, offset=pos).reshape(h, w).astype(np.int64)


def read_height_map(yaml_path: str | os.PathLike[str]) -> HeightMapFile:
    """Read what :func:`write_height_map` wrote (elevation quantised to ``span / 65534``)."""
    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
        image = meta["image"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise FormatError(yaml_path, f"not a height map YAML with an 'image' key: {exc}") from None
    levels = _read_pgm(yaml_path.parent / image)[::-1]
    lo, hi = float(meta["min_height"]), float(meta["max_height"])
    ground = np.where(levels > 0, lo + (levels - 1) / 65534.0 * max(hi - lo, 1e-6), np.nan)
    conf = _read_pgm(yaml_path.parent / meta["confidence_image"])[::-1] / 255.0 * float(meta["max_confidence"])
    classes = _read_pgm(yaml_path.parent / meta["classes_image"])[::-1].astype(np.uint8)
    return HeightMapFile(ground=ground, confidence=conf, classes=classes,
                         origin_xy=np.array(meta["origin"][:2], dtype=np.float64),
                         resolution=float(meta["resolution"]))
