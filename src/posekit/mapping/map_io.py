"""Write occupancy grids as PNG and as ROS ``map_server`` PGM + YAML.

ROS map_server convention (``map_server/src/image_loader.cpp``, ``map_saver``): image row 0 is
the *top* of the map (largest y), the YAML ``origin`` ``[x, y, yaw]`` is the world pose of the
*lower-left* pixel's lower-left corner, and with ``negate: 0`` a pixel value ``v`` means
occupancy ``p = (255 - v) / 255``: ``p > occupied_thresh`` is occupied, ``p < free_thresh``
free, anything else unknown.  :class:`~posekit.mapping.occupancy_grid.OccupancyGrid` stores
row 0 at the bottom, so writers flip rows.  ``map_saver`` writes 0 (occupied), 254 (free) and
205 (unknown); :func:`map_image` does the same.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.mapping.occupancy_grid import OccupancyGrid, probability_from_log_odds
from posekit.util.atomic import atomic_write_bytes, atomic_write_text

__all__ = [
    "ImageEncodingError",
    "MapServerMap",
    "MapThresholds",
    "encode_png",
    "map_image",
    "read_map_server",
    "write_map_png",
    "write_map_server",
]

class ImageEncodingError(DataError, ValueError):
    """An image cannot be encoded (not uint8, or the encoder failed); a :class:`ValueError` too, as
    :func:`encode_png` raised before."""


OCCUPIED_VALUE = 0
FREE_VALUE = 254
UNKNOWN_VALUE = 205


@dataclass(frozen=True)
class MapThresholds:
    """Occupancy thresholds of map_server (its defaults)."""

    occupied: float = 0.65
    free: float = 0.196


def map_image(grid: OccupancyGrid, thresholds: MapThresholds | None = None, *,
              trinary: bool = True) -> np.ndarray:
    """``(ny, nx)`` uint8 image, row 0 = top of the map (largest y).

    ``trinary=True`` gives map_saver's 0 / 254 / 205 values; otherwise a grey level
    ``255 * (1 - p)`` with unobserved cells at 205.
    """
    th = thresholds or MapThresholds()
    if 0 in grid.shape:
        raise DataError("the occupancy grid is empty (no scan was inserted): there is no map to write")
    ny, nx = grid.shape
    img = np.empty((ny, nx), dtype=np.uint8)
    rows = max(1, (1 << 20) // nx)  # a million cells at a time: no map-sized float copy
    for r0 in range(0, ny, rows):
        part = slice(r0, min(ny, r0 + rows))
        p = probability_from_log_odds(grid.log_odds[part].astype(np.float64))
        seen = grid.observed[part]
        if trinary:
            out = np.full(p.shape, UNKNOWN_VALUE, dtype=np.uint8)
            out[(p > th.occupied) & seen] = OCCUPIED_VALUE
            out[(p < th.free) & seen] = FREE_VALUE
        else:
            out = np.round(255.0 * (1.0 - p)).astype(np.uint8)
            out[~seen] = UNKNOWN_VALUE
        img[ny - part.stop:ny - part.start] = out[::-1]  # row 0 = top of the map
    return img


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a ``(H, W)`` grey or ``(H, W, 3)`` RGB uint8 image (OpenCV encoder).

    Raises
    ------
    ImageEncodingError
        The image is not uint8, or OpenCV could not encode it.
    """
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ImageEncodingError(f"PNG images must be uint8, got {img.dtype}")
    if img.ndim == 3:
        img = img[:, :, ::-1]  # OpenCV writes BGR
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise ImageEncodingError("OpenCV could not encode the image as PNG")
    return buf.tobytes()


def write_map_png(grid: OccupancyGrid, path: str | os.PathLike[str], *, trinary: bool = False,
                  thresholds: MapThresholds | None = None) -> None:
    """Write the grid as a grey PNG (north up; grey levels unless ``trinary``)."""
    atomic_write_bytes(path, encode_png(map_image(grid, thresholds, trinary=trinary)))


def _pgm_bytes(image: np.ndarray) -> bytes:
    h, w = image.shape
    return f"P5\n{w} {h}\n255\n".encode("ascii") + np.ascontiguousarray(image, dtype=np.uint8).tobytes()


def write_map_server(grid: OccupancyGrid, yaml_path: str | os.PathLike[str], *,
                     thresholds: MapThresholds | None = None) -> Path:
    """Write ``<name>.pgm`` and ``<name>.yaml`` readable by ROS ``map_server``.

    Parameters
    ----------
    grid
        The occupancy grid.
    yaml_path
        Path of the YAML file; the PGM gets the same stem.

    Returns
    -------
    Path of the PGM image.
    """
    th = thresholds or MapThresholds()
    yaml_path = Path(yaml_path)
    pgm_path = yaml_path.with_suffix(".pgm")
    atomic_write_bytes(pgm_path, _pgm_bytes(map_image(grid, th, trinary=True)))
    x0, y0 = (float(v) for v in grid.origin_xy)
    text = (f"image: {pgm_path.name}\n"
            f"resolution: {grid.resolution!r}\n"
            f"origin: [{x0!r}, {y0!r}, 0.0]\n"
            f"negate: 0\n"
            f"occupied_thresh: {th.occupied!r}\n"
            f"free_thresh: {th.free!r}\n"
            f"mode: trinary\n")
    atomic_write_text(yaml_path, text)
    return pgm_path


@dataclass(frozen=True)
class MapServerMap:
    """A map read the way ROS map_server reads it.

    Attributes
    ----------
    data
        ``(ny, nx)`` int8 in ``nav_msgs/OccupancyGrid`` order: ``data[iy, ix]`` with row 0 at
        the bottom; 100 occupied, 0 free, -1 unknown.
    resolution
        m per cell.
    origin
        ``(x, y, yaw)`` of the lower-left corner.
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float]


def _read_pgm(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(raw) and raw[pos:pos + 1].isspace():
            pos += 1
        if raw[pos:pos + 1] == b"#":
            while pos < len(raw) and raw[pos:pos + 1] != b"\n":
                pos += 1
            continue
        start = pos
        while pos < len(raw) and not raw[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise FormatError(path, "PGM header ends early: expected magic, width, height, maxval", offset=pos)
        tokens.append(raw[start:pos])
    if tokens[0] != b"P5":
        raise FormatError(path, f"expected binary PGM magic 'P5', got {tokens[0]!r}", offset=0)
    try:
        w, h, maxval = (int(t) for t in tokens[1:])
    except ValueError as exc:
        raise FormatError(path, f"PGM width/height/maxval are not integers: {tokens[1:]}") from exc
    if maxval != 255:
        raise FormatError(path, f"expected 8-bit PGM (maxval 255), got maxval {maxval}")
    pos += 1
    body = raw[pos:pos + w * h]
    if len(body) != w * h:
        raise FormatError(path, f"PGM has {len(body)} pixel bytes, expected {w} x {h} = {w * h}", offset=pos)
    return np.frombuffer(body, dtype=np.uint8).reshape(h, w)


def read_map_server(yaml_path: str | os.PathLike[str]) -> MapServerMap:
    """Read a map_server YAML + image (PGM or PNG, trinary mode) into ``nav_msgs`` order."""
    import yaml

    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise FormatError(yaml_path, f"not valid YAML: {exc}") from exc
    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if not isinstance(meta, dict) or key not in meta:
            raise FormatError(yaml_path, f"map YAML needs the key '{key}'")
    image_path = yaml_path.parent / str(meta["image"])
    if image_path.suffix.lower() == ".pgm":
        img = _read_pgm(image_path)
    else:
        import cv2

        loaded = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
        if loaded is None:
            raise FormatError(image_path, "OpenCV could not read the map image")
        img = loaded
    negate = int(meta.get("negate", 0))
    value = img.astype(np.float64)
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    data = np.full(img.shape, -1, dtype=np.int8)
    data[p > float(meta["occupied_thresh"])] = 100
    data[p < float(meta["free_thresh"])] = 0
    # map_server: map cell (i, height - j - 1) takes image pixel (column i, row j)
    origin = tuple(float(v) for v in meta["origin"])
    if len(origin) != 3:
        raise FormatError(yaml_path, f"origin must be [x, y, yaw], got {meta['origin']}")
    return MapServerMap(data=data[::-1].copy(), resolution=float(meta["resolution"]),
                        origin=origin)
