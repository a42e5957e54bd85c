"""The posekit UAV log: a folder ``NAME.uavlog/`` holding one flight's sensor streams.

Layout (version 1)::

    NAME.uavlog/
      meta.yaml          format: posekit-uavlog, version: 1, laser: {...}, plus free metadata
      imu.txt            t wx wy wz ax ay az          (s, rad/s body, m/s² specific force body)
      baro.txt           t pressure                   (s, Pa)
      laser_times.npy    (K,) float64 s
      laser_ranges.npy   (K, n_beams) float32 m       (NaN: no valid reading, +inf: no return)
      groundtruth.tum    optional T_world_body (TUM: t x y z qx qy qz qw)

``meta.yaml``'s ``laser`` block gives the beam layout, the mirrors (beam index ranges,
direction, distance) and ``t_body_laser``.  Text streams are whitespace-separated, ``#``
comments allowed; ``.npy`` files are read with ``allow_pickle=False``.  Any program that can
write these files can feed ``posekit fly``.
"""

from __future__ import annotations

from pathlib import Path
from tokenize import TokenError
from typing import Any, cast

import numpy as np
import yaml
from numpy.lib import format as npy_format

from posekit.errors import ConfigError, DataError, FormatError
from posekit.io._numeric_text import read_numeric_table
from posekit.io.registry import FormatSpec
from posekit.io.tum import read_tum, write_tum
from posekit.types.laser_geometry import LaserGeometry, MirrorConfig
from posekit.types.trajectory import Trajectory
from posekit.types.uav_log import UavLog
from posekit.util.atomic import atomic_write, atomic_write_text
from posekit.util.limits import check_plain_tree, require_inside, require_regular_file
from posekit.util.progress import Progress

__all__ = ["FORMATS", "read_uavlog", "write_uavlog"]

FORMAT_NAME = "posekit-uavlog"
VERSION = 1


def _mirror_to_dict(m: MirrorConfig | None) -> dict[str, Any] | None:
    return None if m is None else {"first": m.first, "last": m.last, "direction": m.direction,
                                   "distance": m.distance}


def _laser_to_dict(laser: LaserGeometry) -> dict[str, Any]:
    return {"n_beams": laser.n_beams, "angle_min": laser.angle_min, "angle_max": laser.angle_max,
            "max_range": laser.max_range, "mirror_up": _mirror_to_dict(laser.mirror_up),
            "mirror_down": _mirror_to_dict(laser.mirror_down), "t_body_laser": list(laser.t_body_laser)}


def _laser_from_dict(data: Any, path: Path) -> LaserGeometry:
    if not isinstance(data, dict):
        raise FormatError(path, f"the 'laser' block must be a mapping (n_beams, angle_min, ...), got "
                                f"{type(data).__name__}")
    for key in ("mirror_up", "mirror_down"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise FormatError(path, f"laser.{key} must be a mapping (first, last, direction, distance) or null")
    try:
        mirrors = {}
        for key in ("mirror_up", "mirror_down"):
            m = data.get(key)
            mirrors[key] = None if m is None else MirrorConfig(
                first=int(m["first"]), last=int(m["last"]), direction=str(m["direction"]),
                distance=float(m.get("distance", 0.06)))
        return LaserGeometry(n_beams=int(data["n_beams"]), angle_min=float(data["angle_min"]),
                             angle_max=float(data["angle_max"]), max_range=float(data.get("max_range", 30.0)),
                             t_body_laser=cast(tuple[float, float, float],
                                               tuple(float(v) for v in data.get("t_body_laser", (0, 0, 0)))),
                             **mirrors)
    except KeyError as exc:
        raise FormatError(path, f"laser block lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise FormatError(path, f"laser block is malformed: {exc}") from None
    except ConfigError as exc:
        raise FormatError(path, f"laser configuration does not fit: {exc}") from None


def write_uavlog(log: UavLog, path: str | Path) -> Path:
    """Write a :class:`~posekit.types.uav_log.UavLog` folder (each file atomically)."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT_NAME, "version": VERSION, "laser": _laser_to_dict(log.laser), **log.meta}
    atomic_write_text(folder / "meta.yaml", yaml.safe_dump(meta, sort_keys=False))
    with atomic_write(folder / "imu.txt", "w") as handle:
        handle.write("# t wx wy wz ax ay az  (s, rad/s, m/s^2; body frame)\n")
        np.savetxt(handle, log.imu, fmt="%.17g")
    with atomic_write(folder / "baro.txt", "w") as handle:
        handle.write("# t pressure  (s, Pa)\n")
        np.savetxt(handle, log.baro, fmt="%.17g")
    with atomic_write(folder / "laser_times.npy", "wb") as handle:
        np.save(handle, np.asarray(log.scan_times, dtype=np.float64), allow_pickle=False)
    with atomic_write(folder / "laser_ranges.npy", "wb") as handle:
        np.save(handle, np.asarray(log.ranges, dtype=np.float32), allow_pickle=False)
    if log.ground_truth is not None:
        write_tum(log.ground_truth, folder / "groundtruth.tum")
    return folder


def _stream_file(folder: Path, name: str) -> Path:
    """``folder/name`` checked: present, a regular file, and not a symbolic link out of the folder."""
    path = folder / name
    if not path.exists() and not path.is_symlink():
        raise FormatError(path, "missing stream: the UAV log folder has no such file")
    require_inside(folder, path)
    require_regular_file(path)
    return path


def _load_npy(path: Path, ndim: int) -> np.ndarray:
    """A numeric ``.npy`` array whose header is checked against the bytes present before reading."""
    size = path.stat().st_size
    try:
        with open(path, "rb") as handle:
            version = npy_format.read_magic(handle)
            if version not in ((1, 0), (2, 0)):
                raise FormatError(path, f".npy format version {version} is not supported (expected 1.0 or 2.0)")
            length_field = handle.read(2 if version == (1, 0) else 4)
            header_length = int.from_bytes(length_field, "little")
            if len(length_field) < 2 or header_length > size - handle.tell():
                raise FormatError(path, f".npy header declares {header_length} header bytes, but the file has "
                                        f"{size} bytes in all", offset=8)
            handle.seek(8)
            if version == (1, 0):
                shape, fortran, dtype = npy_format.read_array_header_1_0(handle)
            else:
                shape, fortran, dtype = npy_format.read_array_header_2_0(handle)
            if dtype.hasobject or dtype.kind not in "biuf":
                raise FormatError(path, f"expected a numeric array, the header says dtype {dtype}")
            if len(shape) != ndim:
                raise FormatError(path, f"expected a {ndim}-D array, got shape {shape}")
            count = int(np.prod(shape, dtype=object))
            present = size - handle.tell()
            if count * dtype.itemsize != present:
                raise FormatError(path, f"header declares shape {shape} ({count * dtype.itemsize} bytes of "
                                        f"{dtype}) but {present} bytes of data follow")
            data = np.frombuffer(handle.read(present), dtype=dtype, count=count)
    except (ValueError, OSError, SyntaxError, TokenError) as exc:  # numpy parses the header with ast/tokenize
        raise FormatError(path, f"not a readable .npy array ({exc})") from None
    return data.reshape(shape, order="F" if fortran else "C")


def _read_meta(folder: Path) -> dict[str, Any]:
    meta_path = folder / "meta.yaml"
    if not meta_path.exists() and not meta_path.is_symlink():
        raise FormatError(meta_path, "missing: a UAV log folder needs meta.yaml")
    require_inside(folder, meta_path)
    require_regular_file(meta_path)
    try:
        meta = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise FormatError(meta_path, f"not UTF-8 text ({exc.reason})", offset=exc.start) from None
    except OSError as exc:
        raise FormatError(meta_path, f"cannot read file ({exc.strerror or exc})") from None
    except RecursionError:
        raise FormatError(meta_path, "YAML nested too deeply") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise FormatError(meta_path, f"invalid YAML ({getattr(exc, 'problem', exc)})",
                          line=mark.line + 1 if mark else None) from None
    check_plain_tree(meta, meta_path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise FormatError(meta_path, f"expected 'format: {FORMAT_NAME}'")
    if meta.get("version") != VERSION:
        raise FormatError(meta_path, f"UAV log version {meta.get('version')!r} is not supported (expected {VERSION})")
    if "laser" not in meta:
        raise FormatError(meta_path, "missing the 'laser' block (beam layout and mirrors)")
    return meta


def read_uavlog(path: str | Path, *, progress: Progress | None = None) -> UavLog:
    """Read a UAV log folder into a :class:`~posekit.types.uav_log.UavLog` (checks every stream)."""
    folder = Path(path)
    if not folder.is_dir():
        raise FormatError(folder, "a UAV log is a folder (NAME.uavlog/) with meta.yaml and stream files")
    meta = _read_meta(folder)
    laser = _laser_from_dict(meta["laser"], folder / "meta.yaml")
    streams = {}
    for name, cols in (("imu", (7,)), ("baro", (2,))):
        file = _stream_file(folder, f"{name}.txt")
        values, lines = read_numeric_table(file, cols, f"{name} samples", progress=progress)
        bad = np.flatnonzero(np.diff(values[:, 0]) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise FormatError(file, f"timestamps out of order: {values[i, 0]!r} after {values[i - 1, 0]!r}",
                              line=int(lines[i]))
        streams[name] = values
    _check_gravity(folder / "imu.txt", streams["imu"])
    times = _load_npy(_stream_file(folder, "laser_times.npy"), 1).astype(np.float64)
    ranges = _load_npy(_stream_file(folder, "laser_ranges.npy"), 2).astype(np.float64)
    if not np.all(np.isfinite(times)):
        raise FormatError(folder / "laser_times.npy",
                          f"timestamp of scan {int(np.flatnonzero(~np.isfinite(times))[0]) + 1} is NaN or infinite")
    if ranges.shape[0] != len(times):
        raise FormatError(folder / "laser_ranges.npy", f"{ranges.shape[0]} scans but {len(times)} laser times")
    if ranges.shape[1] != laser.n_beams:
        raise FormatError(folder / "laser_ranges.npy",
                          f"scans have {ranges.shape[1]} beams but meta.yaml says n_beams = {laser.n_beams}")
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise FormatError(folder / "laser_times.npy", f"timestamps out of order at scan {int(bad[0]) + 1}")
    has_truth = (folder / "groundtruth.tum").exists() or (folder / "groundtruth.tum").is_symlink()
    truth = read_tum(_stream_file(folder, "groundtruth.tum")) if has_truth else None
    extra = {k: v for k, v in meta.items() if k not in ("format", "version", "laser")}
    try:
        return UavLog(laser=laser, scan_times=times, ranges=ranges, imu=streams["imu"], baro=streams["baro"],
                      ground_truth=truth, meta=extra)
    except DataError as exc:
        raise FormatError(folder, str(exc)) from None


#: Below this mean specific force (m/s²) an IMU log cannot be a vehicle under gravity (hovering: 9.81).
MIN_MEAN_SPECIFIC_FORCE = 1.0


def _check_gravity(path: Path, imu: np.ndarray) -> None:
    """Refuse an IMU stream whose accelerometer reads (almost) nothing: no gravity, so no tilt.

    A body at rest or in flight feels about 9.81 m/s² of specific force; a log whose mean is
    below :data:`MIN_MEAN_SPECIFIC_FORCE` has a dead or unconnected accelerometer (or wrong units).
    """
    if len(imu) == 0:
        return
    mean_force = float(np.linalg.norm(imu[:, 4:7], axis=1).mean())
    if mean_force < MIN_MEAN_SPECIFIC_FORCE:
        raise FormatError(path, f"the accelerometer reads {mean_force:.3g} m/s² on average: no gravity "
                                f"(expected about 9.81; a dead accelerometer, or not in m/s²?)")


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    log = read_uavlog(path, progress=progress)
    summary = {"scans": len(log.scan_times), "beams": log.laser.n_beams,
               "imu samples": len(log.imu), "baro samples": len(log.baro),
               "duration s": log.duration,
               "laser rate Hz": (len(log.scan_times) - 1) / max(log.scan_times[-1] - log.scan_times[0], 1e-9),
               "imu rate Hz": (len(log.imu) - 1) / max(log.imu[-1, 0] - log.imu[0, 0], 1e-9),
               "mirror up beams": None if log.laser.mirror_up is None else [log.laser.mirror_up.first, log.laser.mirror_up.last],
               "mirror down beams": None if log.laser.mirror_down is None else [log.laser.mirror_down.first, log.laser.mirror_down.last],
               "ground truth": log.ground_truth is not None}
    summary.update({k: v for k, v in log.meta.items() if k in ("world", "seed", "faults")})
    return summary


def _sniff(path: Path, head: bytes) -> bool:
    return path.is_dir() and (path / "meta.yaml").exists()


def _read_truth(path: Path, progress: Progress | None = None) -> Trajectory:
    log = read_uavlog(path, progress=progress)
    if log.ground_truth is None:
        raise FormatError(path, "this UAV log has no groundtruth.tum")
    return log.ground_truth


FORMATS = [FormatSpec(name="uavlog", description="posekit UAV log folder (mirrored laser, IMU, barometer)",
                      suffixes=(".uavlog",), summarize=summarize, sniff=_sniff,
                      readers={"uavlog": read_uavlog, "trajectory": _read_truth},
                      writers={"uavlog": write_uavlog}, priority=5, folder=True)]
