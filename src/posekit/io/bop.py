"""BOP benchmark annotations: ``scene_gt.json``, ``scene_camera.json``, ``models_info.json``.

The BOP files are in **millimetres**; everything here is converted to **metres** on reading
(and back to millimetres on writing), so the names carry ``_m``:

* ``scene_gt.json``: per image a list of ``{"obj_id", "cam_R_m2c" (row-major 3×3),
  "cam_t_m2c" (mm)}`` → :class:`BopGtPose` with ``T_camera_model`` (4, 4), translation in m
  (maps model coordinates into the camera frame).
* ``scene_camera.json``: per image ``cam_K`` (row-major 3×3, pixels), ``depth_scale`` (depth
  image value × depth_scale = mm), optional ``cam_R_w2c``/``cam_t_w2c`` → :class:`BopCamera`.
* ``models_info.json``: per object ``diameter``, ``min_x/y/z``, ``size_x/y/z`` and optional
  ``symmetries_discrete`` (row-major 4×4, mm) / ``symmetries_continuous`` (``axis``,
  ``offset`` mm) → :class:`BopModelInfo`.

:func:`read_bop_model` reads ``models/obj_{id:06d}.ply`` (mm) and returns the mesh in metres.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import FormatError
from posekit.io.ply import read_ply_mesh
from posekit.io.registry import FormatSpec
from posekit.types.cloud import TriangleMesh
from posekit.util.atomic import atomic_write_text
from posekit.util.limits import require_regular_file
from posekit.util.progress import Progress, report

__all__ = [
    "FORMATS",
    "BopCamera",
    "BopGtPose",
    "BopModelInfo",
    "read_bop_model",
    "read_models_info",
    "read_scene_camera",
    "read_scene_gt",
    "write_models_info",
    "write_scene_camera",
    "write_scene_gt",
]

MM_TO_M = 1e-3
_ORTHO_TOL = 5e-2  # LM-O scene 2 ground truth deviates from orthonormal by up to 9.4e-3; kept as given


@dataclass(frozen=True, eq=False)
class BopGtPose:
    """One ground-truth object instance in one image.

    Attributes
    ----------
    obj_id
        BOP object id (``models/obj_{obj_id:06d}.ply``).
    T_camera_model
        (4, 4) SE(3): model coordinates → camera coordinates, translation in metres.
    """

    obj_id: int
    T_camera_model: np.ndarray


@dataclass(frozen=True, eq=False)
class BopCamera:
    """Camera of one image.

    Attributes
    ----------
    K
        (3, 3) intrinsic matrix in pixels.
    depth_scale_mm
        Depth image value × depth_scale_mm = depth in millimetres (BOP's ``depth_scale``).
    T_camera_world
        (4, 4) world → camera (BOP ``cam_R_w2c``, ``cam_t_w2c``), translation in metres, or None.
    """

    K: np.ndarray
    depth_scale_mm: float = 1.0
    T_camera_world: np.ndarray | None = None

    @property
    def depth_scale_m(self) -> float:
        """Depth image value × depth_scale_m = depth in metres."""
        return self.depth_scale_mm * MM_TO_M


@dataclass(frozen=True, eq=False)
class BopModelInfo:
    """Size and symmetries of one object model, in metres.

    Attributes
    ----------
    diameter_m
        Largest distance between two model vertices.
    bbox_min_m, bbox_size_m
        (3,) corner and extent of the axis-aligned bounding box in the model frame.
    symmetries_discrete
        (K, 4, 4) transforms that map the model onto itself (translation in metres).
    symmetries_continuous
        List of ``(axis (3,), offset_m (3,))`` rotation axes the model is symmetric about.
    """

    obj_id: int
    diameter_m: float
    bbox_min_m: np.ndarray
    bbox_size_m: np.ndarray
    symmetries_discrete: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    symmetries_continuous: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


# ---------------------------------------------------------------------------------- helpers
def _load_json(path: str | PathLike[str]) -> tuple[Any, str]:
    require_regular_file(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise FormatError(path, f"cannot read file ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"not UTF-8 text ({exc.reason})", offset=exc.start) from None
    if not text.strip():
        raise FormatError(path, "file is empty: expected a JSON object", line=1)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(path, f"invalid JSON: {exc.msg}", line=exc.lineno) from exc
    except RecursionError:
        raise FormatError(path, "JSON nested too deeply (BOP files nest 3 levels)") from None
    if not isinstance(data, dict):
        raise FormatError(path, f"expected a JSON object keyed by id, got {type(data).__name__}", line=1)
    return data, text


def _line_of_key(text: str, key: str) -> int | None:
    match = re.search(rf'"{re.escape(key)}"\s*:', text)
    return None if match is None else text.count("\n", 0, match.start()) + 1


def _int_key(path: Any, text: str, key: str, what: str) -> int:
    try:
        return int(key)
    except ValueError:
        raise FormatError(path, f"expected an integer {what} id as key, got {key!r}", line=_line_of_key(text, key)) \
            from None


def _int_value(path: Any, text: str, key: str, value: Any, name: str) -> int:
    """``value`` as an int when it is a JSON integer (``3`` or ``3.0``), else FormatError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) \
            or value != int(value) or abs(value) >= 1 << 63:
        raise FormatError(path, f"{name!r} of entry {key!r} must be an integer, got {str(value)[:40]!r}",
                          line=_line_of_key(text, key))
    return int(value)


def _positive_number(path: Any, text: str, key: str, value: Any, name: str) -> float:
    """``value`` as a float when it is a finite positive JSON number, else FormatError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < float("inf"):
        raise FormatError(path, f"{name!r} of entry {key!r} must be a positive number, got {str(value)[:40]!r}",
                          line=_line_of_key(text, key))
    return float(value)


def _matrices(path: Any, text: str, key: str, values: Any, name: str, shape: tuple[int, ...]) -> list[np.ndarray]:
    """A JSON list of number lists, each reshaped to ``shape``, else FormatError."""
    if not isinstance(values, list):
        raise FormatError(path, f"{name!r} of entry {key!r} must be a list", line=_line_of_key(text, key))
    out = []
    for item in values:
        try:
            arr = np.array(item, dtype=np.float64).reshape(shape)
        except (TypeError, ValueError):
            raise FormatError(path, f"{name!r} of entry {key!r} must hold {int(np.prod(shape))} numbers each",
                              line=_line_of_key(text, key)) from None
        if not np.all(np.isfinite(arr)):
            raise FormatError(path, f"{name!r} of entry {key!r} must be finite", line=_line_of_key(text, key))
        out.append(arr)
    return out


def _numbers(path: Any, text: str, key: str, entry: dict, name: str, count: int) -> np.ndarray:
    if name not in entry:
        raise FormatError(path, f"entry {key!r} has no {name!r}", line=_line_of_key(text, key))
    try:
        values = np.array(entry[name], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FormatError(path, f"{name!r} of entry {key!r} must be numbers", line=_line_of_key(text, key)) from None
    if values.size != count or not np.all(np.isfinite(values)):
        raise FormatError(path, f"{name!r} of entry {key!r} must be {count} finite numbers, got {values.size}",
                          line=_line_of_key(text, key))
    return values


def _rotation(path: Any, text: str, key: str, values: np.ndarray, name: str) -> np.ndarray:
    R = values.reshape(3, 3)
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > _ORTHO_TOL or np.linalg.det(R) < 0:
        raise FormatError(path, f"{name!r} of entry {key!r} is not a rotation (|R^T R - I| = {error:.2e}, "
                                f"det = {np.linalg.det(R):.3f})", line=_line_of_key(text, key))
    return R


def _pose(R: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t_mm * MM_TO_M
    return T


def _fmt(values: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


# ---------------------------------------------------------------------------------- readers
def read_scene_gt(path: str | PathLike[str]) -> dict[int, list[BopGtPose]]:
    """``scene_gt.json`` → ``{image_id: [BopGtPose, ...]}`` with translations in metres."""
    data, text = _load_json(path)
    out: dict[int, list[BopGtPose]] = {}
    for key, entries in data.items():
        image_id = _int_key(path, text, key, "image")
        if not isinstance(entries, list):
            raise FormatError(path, f"image {key!r} must map to a list of instances", line=_line_of_key(text, key))
        poses = []
        for entry in entries:
            if not isinstance(entry, dict) or "obj_id" not in entry:
                raise FormatError(path, f"an instance of image {key!r} has no 'obj_id'", line=_line_of_key(text, key))
            R = _rotation(path, text, key, _numbers(path, text, key, entry, "cam_R_m2c", 9), "cam_R_m2c")
            t = _numbers(path, text, key, entry, "cam_t_m2c", 3)
            obj_id = _int_value(path, text, key, entry["obj_id"], "obj_id")
            poses.append(BopGtPose(obj_id=obj_id, T_camera_model=_pose(R, t)))
        out[image_id] = poses
    return out


def read_scene_camera(path: str | PathLike[str]) -> dict[int, BopCamera]:
    """``scene_camera.json`` → ``{image_id: BopCamera}`` (world pose in metres when present)."""
    data, text = _load_json(path)
    out: dict[int, BopCamera] = {}
    for key, entry in data.items():
        image_id = _int_key(path, text, key, "image")
        if not isinstance(entry, dict):
            raise FormatError(path, f"image {key!r} must map to an object", line=_line_of_key(text, key))
        K = _numbers(path, text, key, entry, "cam_K", 9).reshape(3, 3)
        scale = _positive_number(path, text, key, entry["depth_scale"], "depth_scale") if "depth_scale" in entry else 1.0
        T = None
        if "cam_R_w2c" in entry or "cam_t_w2c" in entry:
            R = _rotation(path, text, key, _numbers(path, text, key, entry, "cam_R_w2c", 9), "cam_R_w2c")
            T = _pose(R, _numbers(path, text, key, entry, "cam_t_w2c", 3))
        out[image_id] = BopCamera(K=K, depth_scale_mm=scale, T_camera_world=T)
    return out


def read_models_info(path: str | PathLike[str]) -> dict[int, BopModelInfo]:
    """``models_info.json`` → ``{obj_id: BopModelInfo}`` with every length in metres."""
    data, text = _load_json(path)
    out: dict[int, BopModelInfo] = {}
    for key, entry in data.items():
        obj_id = _int_key(path, text, key, "object")
        if not isinstance(entry, dict):
            raise FormatError(path, f"object {key!r} must map to an object", line=_line_of_key(text, key))
        diameter = _numbers(path, text, key, entry, "diameter", 1)[0]
        lo = np.array([_numbers(path, text, key, entry, f"min_{c}", 1)[0] for c in "xyz"])
        size = np.array([_numbers(path, text, key, entry, f"size_{c}", 1)[0] for c in "xyz"])
        discrete = []
        for S in _matrices(path, text, key, entry.get("symmetries_discrete", []), "symmetries_discrete", (4, 4)):
            S[:3, 3] *= MM_TO_M
            discrete.append(S)
        continuous = []
        listed = entry.get("symmetries_continuous", [])
        for s in listed if isinstance(listed, list) else [listed]:
            if not isinstance(s, dict):
                raise FormatError(path, f"'symmetries_continuous' of entry {key!r} must be objects with axis and "
                                        "offset", line=_line_of_key(text, key))
            axis = _numbers(path, text, key, s, "axis", 3)
            offset = _numbers(path, text, key, s, "offset", 3)
            continuous.append((axis, offset * MM_TO_M))
        out[obj_id] = BopModelInfo(obj_id=obj_id, diameter_m=diameter * MM_TO_M, bbox_min_m=lo * MM_TO_M,
                                   bbox_size_m=size * MM_TO_M,
                                   symmetries_discrete=np.array(discrete).reshape(-1, 4, 4),
                                   symmetries_continuous=continuous)
    return out


def read_bop_model(models_dir: str | PathLike[str], obj_id: int) -> TriangleMesh:
    """``models_dir/obj_{obj_id:06d}.ply`` (mm, as BOP ships it) as a mesh in metres."""
    path = Path(models_dir) / f"obj_{obj_id:06d}.ply"
    return read_ply_mesh(path, units="mm").to_metres()


# ---------------------------------------------------------------------------------- writers
def _dump(path: str | PathLike[str], data: dict[str, Any]) -> None:
    lines = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in data.items())
    atomic_write_text(path, "{\n" + lines + "\n}\n")


def write_scene_gt(scene_gt: dict[int, list[BopGtPose]], path: str | PathLike[str]) -> None:
    """Write ``scene_gt.json`` (translations converted back to millimetres)."""
    _dump(path, {str(k): [{"cam_R_m2c": _fmt(p.T_camera_model[:3, :3]),
                           "cam_t_m2c": _fmt(p.T_camera_model[:3, 3] / MM_TO_M), "obj_id": int(p.obj_id)}
                          for p in v] for k, v in sorted(scene_gt.items())})


def write_scene_camera(cameras: dict[int, BopCamera], path: str | PathLike[str]) -> None:
    """Write ``scene_camera.json`` (world translation back in millimetres)."""
    data = {}
    for k, cam in sorted(cameras.items()):
        entry: dict[str, Any] = {"cam_K": _fmt(cam.K), "depth_scale": float(cam.depth_scale_mm)}
        if cam.T_camera_world is not None:
            entry["cam_R_w2c"] = _fmt(cam.T_camera_world[:3, :3])
            entry["cam_t_w2c"] = _fmt(cam.T_camera_world[:3, 3] / MM_TO_M)
        data[str(k)] = entry
    _dump(path, data)


def write_models_info(infos: dict[int, BopModelInfo], path: str | PathLike[str]) -> None:
    """Write ``models_info.json`` (lengths back in millimetres)."""
    data = {}
    for k, info in sorted(infos.items()):
        entry: dict[str, Any] = {"diameter": float(info.diameter_m / MM_TO_M)}
        for i, c in enumerate("xyz"):
            entry[f"min_{c}"] = float(info.bbox_min_m[i] / MM_TO_M)
        for i, c in enumerate("xyz"):
            entry[f"size_{c}"] = float(info.bbox_size_m[i] / MM_TO_M)
        if len(info.symmetries_discrete):
            mats = []
            for S in info.symmetries_discrete:
                S = np.array(S, dtype=np.float64)
                S[:3, 3] /= MM_TO_M
                mats.append(_fmt(S))
            entry["symmetries_discrete"] = mats
        if info.symmetries_continuous:
            entry["symmetries_continuous"] = [{"axis": _fmt(a), "offset": _fmt(o / MM_TO_M)}
                                              for a, o in info.symmetries_continuous]
        data[str(k)] = entry
    _dump(path, data)


# ---------------------------------------------------------------------------------- registry
_KNOWN = ("scene_gt.json", "scene_camera.json", "models_info.json")


def summarize_bop(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """Counts and ranges (in metres) of a BOP annotation file."""
    report(progress, 0, 1)
    name = path.name
    if name == "scene_gt.json":
        gt = read_scene_gt(path)
        poses = [p for v in gt.values() for p in v]
        dist = np.array([np.linalg.norm(p.T_camera_model[:3, 3]) for p in poses]) if poses else np.zeros(0)
        summary: dict[str, Any] = {"content": "ground-truth poses (converted mm -> m)", "images": len(gt),
                                   "instances": len(poses),
                                   "object ids": sorted({p.obj_id for p in poses})}
        if dist.size:
            summary["camera distance m (min, max)"] = [round(float(dist.min()), 4), round(float(dist.max()), 4)]
    elif name == "scene_camera.json":
        cams = read_scene_camera(path)
        Ks = {tuple(np.round(c.K[[0, 1, 0, 1], [0, 1, 2, 2]], 5)) for c in cams.values()}
        summary = {"content": "cameras", "images": len(cams),
                   "intrinsics (fx, fy, cx, cy)": [list(k) for k in sorted(Ks)][:3],
                   "with world pose": sum(c.T_camera_world is not None for c in cams.values())}
    elif name == "models_info.json":
        infos = read_models_info(path)
        summary = {"content": "object models (converted mm -> m)", "objects": len(infos),
                   "diameters m": {str(k): round(v.diameter_m, 6) for k, v in sorted(infos.items())}}
    else:
        raise FormatError(path, f"not a BOP annotation file name (expected one of {', '.join(_KNOWN)})")
    report(progress, 1, 1)
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    return path.name in _KNOWN and head.lstrip().startswith(b"{")


FORMATS = [
    FormatSpec(
        name="bop",
        description="BOP annotations (scene_gt / scene_camera / models_info .json, mm)",
        suffixes=_KNOWN,
        summarize=summarize_bop,
        sniff=_sniff,
    ),
]
