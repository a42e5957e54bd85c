"""One call to read any file posekit understands: :func:`read` detects the format and returns
what posekit's own reader of that format returns.

Detection goes through the format registry (:func:`posekit.io.registry.detect`: the file name,
then the first bytes where several formats share a suffix), and adds what the registry does not
list because ``posekit convert`` has no use for it: folders of LiDAR scans, KITTI ``.bin`` scans,
images, ROS ``map_server`` maps (YAML + PGM/PNG), OpenCV camera calibrations and BOP annotation
files.

| file | returns |
|---|---|
| CARMEN `.clf`/`.log`, Mines `.dat`, DP-SLAM `.log`, ROS bag with LaserScan | `posekit.types.laserlog.LaserLog` |
| ROS bag with odometry only, TUM, KITTI (`.txt`/`.tum`/`.kitti`) | `posekit.types.trajectory.Trajectory` |
| g2o, iSAM/TORO | `posekit.types.posegraph.PoseGraph` |
| Kümmerle `.relations` | `posekit.types.laserlog.PoseRelations` |
| PCD, PLY/VTK without faces, KITTI `.bin` | `posekit.types.cloud.PointCloud` |
| PLY/VTK with faces | `posekit.types.cloud.TriangleMesh` |
| folder of `.pcd`/`.ply`/`.bin` scans | `posekit.io.scan_folder.ScanFolder` |
| posekit `NAME.uavlog/` folder | `posekit.types.uav_log.UavLog` |
| map_server YAML (`image:`, `resolution:`, ...) | `MapServerFile` (the file's values; occupancy: `posekit.mapping.map_io.read_map_server`) |
| PNG/JPEG/PGM/PPM/BMP/TIFF image, `.npy` | `numpy.ndarray` (`posekit.io.image_files.read_image_array`) |
| OpenCV calibration YAML/XML | `posekit.io.opencv_calibration.CameraCalibration` or `StereoCalibration`; another FileStorage: its `dict` |
| BOP `scene_gt.json`, `scene_camera.json`, `models_info.json` | `dict` of `posekit.io.bop` records |
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.io import bop
from posekit.io.image_files import read_image_array
from posekit.io.opencv_calibration import read_camera_calibration, read_stereo_calibration
from posekit.io.opencv_yaml import read_opencv_storage
from posekit.io.registry import FormatSpec, all_formats, detect, get_format, read_head
from posekit.io.scan_folder import SCAN_SUFFIXES, open_scan_folder, read_kitti_bin
from posekit.types.cloud import PointCloud

__all__ = ["IMAGE_SUFFIXES", "MapServerFile", "known_formats", "read"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff", ".npy")
"""File endings :func:`read` reads as images (``.npy``: a saved array)."""

_KIND_ORDER = ("uavlog", "laserlog", "posegraph", "relations", "pointcloud", "trajectory", "mesh")
"""The kind :func:`read` returns when a format reads several and none is asked for."""

_EXTRA_FORMATS = ("scan-folder (folder of .pcd/.ply/.bin)", "kitti-bin (.bin)", "image (" +
                  "/".join(s.lstrip(".") for s in IMAGE_SUFFIXES) + ")", "map-server (.yaml + image)",
                  "opencv calibration (.yml/.yaml/.xml)")


@dataclass(frozen=True, kw_only=True)
class MapServerFile:
    """A ROS ``map_server`` map file as written: the image and the YAML's values, no thresholds
    applied (:func:`posekit.mapping.map_io.read_map_server` turns it into occupancy).

    Attributes
    ----------
    image
        ``(H, W)`` uint8 pixels, row 0 at the *top* of the map (the image's own order).
    image_path
        The image file the YAML names.
    resolution
        Cell size (m per pixel).
    origin
        ``(x, y, yaw)`` (m, m, rad): world pose of the lower-left pixel's lower-left corner.
    negate
        ``True``: white is occupied.
    occupied_thresh, free_thresh
        Occupancy probability above which a pixel is occupied / below which it is free.
    """

    image: np.ndarray
    image_path: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float

    def __repr__(self) -> str:
        h, w = self.image.shape[:2]
        return (f"MapServerFile({w}x{h} px, resolution={self.resolution:g} m, origin={self.origin}, "
                f"image={self.image_path.name!r})")


def known_formats() -> list[str]:
    """Names of everything :func:`read` reads: the registry's formats and the extra ones."""
    registered = sorted(s.name for s in all_formats())
    extra = [e for e in _EXTRA_FORMATS if e.split(" ")[0].replace("-", "_") not in registered]
    return registered + extra


def _unknown(path: Path, why: str) -> FormatError:
    return FormatError(path, f"{why}; posekit reads: {', '.join(known_formats())}")


def _yaml_mapping(path: Path) -> dict[str, Any] | None:
    import yaml

    head = read_head(path, 1 << 16)
    if head.lstrip().startswith(b"%YAML:1."):
        return None  # OpenCV FileStorage
    try:
        data = yaml.safe_load(head.decode("utf-8", errors="replace"))
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def _read_map_server(path: Path, meta: dict[str, Any]) -> MapServerFile:
    keys = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")
    missing = [k for k in keys if k not in meta]
    if missing:
        raise FormatError(path, f"map_server YAML needs the keys {missing}")
    image_path = path.parent / str(meta["image"])
    image = read_image_array(image_path)
    if image.ndim == 3:
        image = image[..., :3].mean(axis=2).round().astype(np.uint8)
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise FormatError(path, f"map_server YAML: origin must be [x, y, yaw], got {origin!r}")
    try:
        return MapServerFile(image=np.asarray(image, dtype=np.uint8), image_path=image_path,
                             resolution=float(meta["resolution"]),
                             origin=(float(origin[0]), float(origin[1]), float(origin[2])),
                             negate=bool(int(meta.get("negate", 0))),
                             occupied_thresh=float(meta["occupied_thresh"]),
                             free_thresh=float(meta["free_thresh"]))
    except (TypeError, ValueError) as exc:
        raise FormatError(path, f"map_server YAML: expected numbers for resolution, origin and thresholds: "
                                f"{exc}") from exc


def _read_calibration(path: Path) -> Any:
    storage = read_opencv_storage(path)
    if "M1" in storage and "M2" in storage:
        return read_stereo_calibration(path)
    if "camera_matrix" in storage:
        return read_camera_calibration(path)
    return storage  # another FileStorage: its values


def _read_bop(path: Path) -> Any:
    readers: dict[str, Callable[[Path], Any]] = {
        "scene_gt.json": bop.read_scene_gt, "scene_camera.json": bop.read_scene_camera,
        "models_info.json": bop.read_models_info}
    for ending, reader in readers.items():
        if path.name.lower().endswith(ending):
            return reader(path)
    raise _unknown(path, f"a BOP file is one of {sorted(readers)}")


def _ply_has_faces(path: Path) -> bool:
    head = read_head(path, 1 << 14)
    header = head.split(b"end_header", 1)[0].decode("ascii", errors="replace")
    for line in header.splitlines():
        words = line.split()
        if len(words) == 3 and words[:2] == ["element", "face"] and words[2].isdigit():
            return int(words[2]) > 0
    return False


def _choose_kind(spec: FormatSpec, path: Path) -> list[str]:
    kinds = [k for k in _KIND_ORDER if k in spec.readers] + [k for k in spec.readers if k not in _KIND_ORDER]
    if spec.name in ("ply", "vtk") and "mesh" in kinds:
        has_faces = _ply_has_faces(path) if spec.name == "ply" else b"POLYGONS" in read_head(path, 1 << 20)
        kinds.remove("mesh")
        kinds.insert(0 if has_faces else len(kinds), "mesh")
    return kinds


def _read_registered(spec: FormatSpec, path: Path, kind: str | None, options: dict[str, Any]) -> Any:
    if kind is not None:
        if kind not in spec.readers:
            raise FormatError(path, f"{spec.name} files hold {sorted(spec.readers)}, not a {kind}")
        return spec.readers[kind](path, **options)
    if spec.name == "opencv-yaml" or spec.name == "opencv-xml":
        return _read_calibration(path)
    if spec.name == "bop":
        return _read_bop(path)
    kinds = _choose_kind(spec, path)
    if not kinds:
        raise _unknown(path, f"format {spec.name} has no reader")
    if spec.name in ("rosbag", "rosbag2") and kinds[0] == "laserlog":
        try:
            return spec.readers["laserlog"](path, **options)
        except FormatError as exc:
            if "holds no laser scans" not in str(exc):
                raise
            return spec.readers["trajectory"](path)  # a bag of odometry only
    return spec.readers[kinds[0]](path, **options)


def read(path: str | os.PathLike[str], *, kind: str | None = None, fmt: str | None = None,
         **options: Any) -> Any:
    """Read any file (or folder) posekit understands, detecting its format.

    Parameters
    ----------
    path
        The file or folder (a ROS 2 bag, a ``.uavlog``, a folder of LiDAR scans).
    kind
        What to read when a format holds several: ``"laserlog"``, ``"trajectory"``,
        ``"posegraph"``, ``"pointcloud"``, ``"mesh"``, ``"relations"``, ``"uavlog"``,
        ``"lidar_scans"``.  ``None``:
        the richest (a laser log before its odometry, a mesh when the file has faces).
    fmt
        A format name (``posekit info --formats``) to skip detection.
    **options
        Passed to the format's reader (e.g. ``scan_topic="/scan"`` for a bag, ``progress``).

    Returns
    -------
    object
        What the format's own reader returns (table in :mod:`posekit.io.read_any`).

    Raises
    ------
    FormatError
        The file does not exist, its format is unknown (the message names the file and every
        format posekit reads) or the reader finds it malformed (file, line and what was expected).

    Examples
    --------
    >>> from posekit import io
    >>> log = io.read("../shared/data/laser/intel.clf.bz2")   # doctest: +SKIP
    >>> graph = io.read("M3500.g2o")                           # doctest: +SKIP
    """
    p = Path(path)
    if fmt is not None:
        return _read_registered(get_format(fmt), p, kind, options)
    if not p.exists():
        raise FormatError(p, "no such file or folder")
    name = p.name.lower()
    if p.is_dir():
        try:
            spec = detect(p, kind=kind)
        except FormatError:
            try:
                return open_scan_folder(p, **options)
            except DataError:
                raise _unknown(p, "a folder that no format reads (no ROS 2 bag, .uavlog or "
                                  f"{'/'.join(SCAN_SUFFIXES)} scans)") from None
        return _read_registered(spec, p, kind, options)
    if name.endswith(IMAGE_SUFFIXES) and kind is None:
        return read_image_array(p)
    if name.endswith(".bin") and kind in (None, "pointcloud"):
        return PointCloud(xyz=read_kitti_bin(p))
    if name.endswith((".yaml", ".yml")) and not name.endswith("metadata.yaml") and kind is None:
        meta = _yaml_mapping(p)
        if meta is not None and "image" in meta and "resolution" in meta:
            return _read_map_server(p, meta)
    try:
        spec = detect(p, kind=kind)
    except FormatError as exc:
        if "cannot tell" not in str(exc):
            raise
        raise _unknown(p, "cannot tell the format from the file's name or contents") from None
    return _read_registered(spec, p, kind, options)
