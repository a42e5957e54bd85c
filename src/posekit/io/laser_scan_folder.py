"""A folder of planar (2D) laser scans as a laser log: ``.pcd``, ``.ply``, KITTI ``.bin``, ``.csv`` or ``.txt``.

The 2D counterpart of :mod:`posekit.io.scan_folder` (3D LiDAR), read by ``posekit odometry`` and
``posekit slam`` (format ``laser_scan_folder``).  The layout is the same: the scan files in the
folder itself or in one of its sub-folders ``Scans``, ``scans``, ``velodyne``, ``points``,
``pointclouds``, in natural name order (``2.pcd`` before ``10.pcd``), with an optional
``times.txt`` (one time in seconds per line, the first column, one line per scan) in the scans'
folder or in the folder given.  ``.csv``/``.txt`` files are taken as scans only in a folder with
no ``.pcd``/``.ply``/``.bin`` file, and then only the scan-like ones: side files (``times.txt``,
``README*``, ``poses.*``, ``calib.*``, ...) are skipped, and so are names without a number when
others have one (``000012.txt``).

Each file is one planar scan in the sensor frame (REP-103: x forward, y left; metres).  ``.csv``
and ``.txt`` files hold ``x y`` or ``x y z`` per line (commas or spaces; ``#`` comments; one header
line allowed).  ``z`` is ignored (a warning is logged above :data:`PLANAR_Z_TOLERANCE`).  The points
are turned back into a :class:`~posekit.types.scan.LaserScan`: the beam angle of each point is
``atan2(y, x)``, the angular step is the median gap between neighbouring angles (refined by a
least-squares fit of angle against beam index), and each beam takes the range of its point (the
nearest when two fall in one beam).  A beam without a point is ``nan`` (REP-117: no valid
reading), so maps drawn from a folder do not clear free space along "no return" beams the way a
log with ``+inf`` readings does; scan matching, which uses the returns only, sees the same points.

Odometry (optional): ``odometry.tum`` (TUM ``t x y z qx qy qz qw``) beside the scans or in the folder
given: the pose of the *laser* in the odometry frame, interpolated at each scan's time (yaw from
the rotation, ``z``, roll and pitch dropped).  Without ``times.txt`` an ``odometry.tum`` with one
pose per scan gives the scans their times.  Files named ``poses.*`` or ``groundtruth.*`` are not
taken as odometry: in KITTI and TUM datasets they hold the ground truth.  The laser is the robot's
base frame (no mount offset).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.io._numeric_text import read_numeric_table
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_cloud
from posekit.io.registry import FormatSpec
from posekit.io.scan_folder import _SUBFOLDERS, _scan_files, read_kitti_bin
from posekit.io.tum import read_tum
from posekit.types.laserlog import LaserLog, ScanRecord
from posekit.types.scan import LaserScan
from posekit.util.limits import require_regular_file
from posekit.util.progress import Progress, report

__all__ = ["LASER_SCAN_SUFFIXES", "PLANAR_Z_TOLERANCE", "LaserScanFolder", "laser_scan_from_points",
           "open_laser_scan_folder", "read_laser_scan_folder", "read_scan_points"]

log = logging.getLogger(__name__)

LASER_SCAN_SUFFIXES = (".pcd", ".ply", ".bin", ".csv", ".txt")
PLANAR_Z_TOLERANCE = 0.01
"""Largest ``|z|`` (m) of a planar scan's points; above it the scan is not planar (a warning)."""
_POINT_SUFFIXES = (".pcd", ".ply", ".bin")
_TEXT_SUFFIXES = (".csv", ".txt")
_NOT_SCAN_STEMS = ("times", "timestamps", "stamps", "odometry", "poses", "groundtruth", "calib", "calibration")
_NOT_SCAN_PREFIXES = ("readme", "license", "licence", "notes", "changelog")
_ODOMETRY_FILE = "odometry.tum"
_MAX_BEAMS_PER_POINT = 4  # more beams than this many per point: the points are not on a regular beam grid


def _text_scan_files(folder: Path) -> list[Path]:
    """The ``.csv``/``.txt`` files of ``folder`` that look like scans (natural name order).

    Known side files (``times.txt``, ``README*``, ``poses.*``, ...) are left out, and when some
    names hold a number (``000012.txt``) the names without one are left out too.
    """
    files = [p for p in _scan_files(folder, _TEXT_SUFFIXES)
             if p.stem.lower() not in _NOT_SCAN_STEMS and not p.name.lower().startswith(_NOT_SCAN_PREFIXES)]
    numbered = [p for p in files if re.search(r"\d", p.stem)]
    return numbered if numbered else files


def _laser_scan_files(folder: Path) -> list[Path]:
    """The scans of ``folder``: its ``.pcd``/``.ply``/``.bin`` files, else its scan-like ``.csv``/``.txt`` files."""
    return _scan_files(folder, _POINT_SUFFIXES) or _text_scan_files(folder)


def _text_points(path: Path) -> np.ndarray:
    """``(N, 2|3)`` points of a ``.csv``/``.txt`` scan (one header line allowed)."""
    require_regular_file(path)
    rows: list[list[float]] = []
    header_seen = False
    with path.open("r", encoding="utf-8", errors="strict") as handle:
        try:
            lines = handle.readlines()
        except UnicodeDecodeError:
            raise FormatError(path, "scan file is not UTF-8 text") from None
    for number, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        tokens = [tok for tok in re.split(r"[,;\s]+", text) if tok]
        try:
            values = [float(tok) for tok in tokens]
        except ValueError:
            if not rows and not header_seen:
                header_seen = True  # the one header line
                continue
            raise FormatError(path, f"expected numbers x y [z] per line, found {text[:40]!r}", line=number) from None
        if len(values) < 2:
            raise FormatError(path, f"expected x y [z] per line, got {len(values)} number(s)", line=number)
        if rows and len(values) != len(rows[0]):
            raise FormatError(path, f"expected {len(rows[0])} numbers per line, got {len(values)}", line=number)
        if not all(np.isfinite(values[:3])):
            raise FormatError(path, "non-finite x y z (a scan file holds returns only)", line=number)
        rows.append(values)
    if not rows:
        raise FormatError(path, "no points (expected x y [z] per line)")
    return np.asarray(rows, dtype=np.float64)[:, :3]


def read_scan_points(path: str | Path) -> np.ndarray:
    """``(N, 2)`` or ``(N, 3)`` float64 points (m, sensor frame) of one scan file, any suffix above.

    Raises
    ------
    FormatError
        The file does not follow its format (named with the line for text files).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".bin":
        return read_kitti_bin(path)
    if suffix in (".csv", ".txt"):
        return _text_points(path)
    require_regular_file(path)
    cloud = read_pcd(path) if suffix == ".pcd" else read_ply_cloud(path)
    return np.asarray(cloud.xyz, dtype=np.float64)


def _beam_grid(angles: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Beam index of each angle on a regular grid: ``(index, angle_min, angle_increment)``."""
    order = np.sort(angles)
    if order.size > 1:  # start after the widest gap, so a scan across ±pi stays in one piece
        gaps = np.diff(np.append(order, order[0] + 2.0 * np.pi))
        j = int(np.argmax(gaps))
        if j != order.size - 1:
            angles = np.where(angles < order[j + 1], angles + 2.0 * np.pi, angles)
    start = float(angles.min())
    span = float(angles.max()) - start
    if angles.size < 2 or span <= 0.0:
        return np.zeros(angles.size, dtype=np.int64), start, 0.0
    steps = np.diff(np.sort(angles))
    steps = steps[steps > 1e-9]
    step = float(np.median(steps)) if steps.size else span
    if span / step + 1 > _MAX_BEAMS_PER_POINT * angles.size:
        step = span / (angles.size - 1)  # scattered points: one beam per point on average
    index = np.rint((angles - start) / step).astype(np.int64)
    if np.unique(index).size > 1:  # least-squares angle = angle_min + index * increment
        slope, intercept = np.polyfit(index.astype(np.float64), angles, 1)
        if slope > 0.0 and np.all(np.abs(intercept + index * slope - angles) < 0.5 * slope):
            start, step = float(intercept), float(slope)
    return index, start, step


def laser_scan_from_points(points: np.ndarray, *, time: float = float("nan"), source: str = "points") -> LaserScan:
    """A :class:`LaserScan` from the points of one planar scan (see the module notes).

    Parameters
    ----------
    points
        ``(N, 2)`` or ``(N, 3)`` points in the sensor frame (m); rows with NaN are dropped, ``z``
        ignored (a warning above :data:`PLANAR_Z_TOLERANCE`).
    time
        The scan's time (s).
    source
        Named in messages.

    Returns
    -------
    LaserScan
        CCW beams from the smallest angle; ranges in m, ``nan`` where no point fell.

    Raises
    ------
    DataError
        Not a ``(N, 2|3)`` array, or no finite point away from the sensor's origin.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise DataError(f"{source}: expected (N, 2) or (N, 3) points, got shape {pts.shape}")
    pts = pts[np.all(np.isfinite(pts[:, :min(pts.shape[1], 3)]), axis=1)]
    if pts.shape[1] >= 3 and pts.size and float(np.abs(pts[:, 2]).max()) > PLANAR_Z_TOLERANCE:
        log.warning("%s: points up to |z| = %.3f m from the scan plane; z is ignored (a planar scan "
                    "in the sensor frame expected)", source, float(np.abs(pts[:, 2]).max()))
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = r > 0.0
    if not keep.any():
        raise DataError(f"{source}: no point away from the sensor's origin: not a laser scan")
    r, xy = r[keep], pts[keep, :2]
    index, angle_min, increment = _beam_grid(np.arctan2(xy[:, 1], xy[:, 0]))
    ranges = np.full(int(index.max()) + 1, np.nan)
    order = np.argsort(-r, kind="stable")  # the nearest point of a beam is written last and wins
    ranges[index[order]] = r[order]
    return LaserScan(ranges=ranges, angle_min=angle_min, angle_increment=increment, time=time)


@dataclass(frozen=True, kw_only=True, repr=False)
class LaserScanFolder:
    """What a 2D scan folder holds (files found, times, odometry; nothing but the times read).

    Attributes
    ----------
    path, folder
        The folder given and the folder holding the scan files.
    files
        The scan files in natural name order.
    times
        ``(N,)`` scan times (s).
    times_source
        ``times.txt``'s path, ``odometry.tum`` (one pose per scan), or ``"k * period"``.
    odometry_path
        ``odometry.tum``'s path, or ``None``.
    """

    path: Path
    folder: Path
    files: tuple[Path, ...]
    times: np.ndarray
    times_source: str
    odometry_path: Path | None

    def __len__(self) -> int:
        return len(self.files)

    def __repr__(self) -> str:
        odometry = self.odometry_path.name if self.odometry_path is not None else "none"
        return (f"LaserScanFolder({str(self.folder)!r}, {len(self.files)} scans, times from "
                f"{Path(self.times_source).name if self.times_source.endswith('.txt') else self.times_source}, "
                f"odometry {odometry})")


def _find(root: Path, folder: Path, name: str) -> Path | None:
    return next((c / name for c in (folder, root) if (c / name).is_file()), None)


def _read_scan_times(path: Path, count: int, folder: Path) -> np.ndarray:
    values, _ = read_numeric_table(path, tuple(range(1, 17)), "a time in seconds first")
    if values.shape[0] != count:
        raise FormatError(path, f"{values.shape[0]} times for {count} scans in {folder}: expected one line per scan")
    return values[:, 0].copy()


def open_laser_scan_folder(path: str | Path, *, period: float = 0.1) -> LaserScanFolder:
    """Find the scan files, their times and the odometry file of a 2D scan folder.

    Parameters
    ----------
    path
        The folder.
    period
        Time between scans (s) when neither ``times.txt`` nor a one-pose-per-scan ``odometry.tum`` is there.

    Raises
    ------
    DataError
        Not a folder, or no scan files in it or in its known sub-folders.
    FormatError
        ``times.txt`` malformed or with another number of lines than scans.
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError(f"{root}: not a folder of scans")
    candidates = [root] + [root / name for name in _SUBFOLDERS if (root / name).is_dir()]
    found = [(c, _laser_scan_files(c)) for c in candidates]
    found = [(c, f) for c, f in found if f]
    if not found:
        raise DataError(f"{root}: no {'/'.join(LASER_SCAN_SUFFIXES)} scan files in the folder or in its "
                        f"sub-folders {', '.join(_SUBFOLDERS)}")
    folder, files = found[0]
    odometry_path = _find(root, folder, _ODOMETRY_FILE)
    times_path = _find(root, folder, "times.txt")
    if times_path is not None:
        times, source = _read_scan_times(times_path, len(files), folder), str(times_path)
    elif odometry_path is not None and len(read_tum(odometry_path)) == len(files):
        times, source = read_tum(odometry_path).timestamps.copy(), f"{odometry_path} (one pose per scan)"
    else:
        times, source = np.arange(len(files), dtype=np.float64) * period, f"k * {period:g} s"
    return LaserScanFolder(path=root, folder=folder, files=tuple(files), times=times, times_source=source,
                           odometry_path=odometry_path)


def _odometry_at(path: Path, times: np.ndarray) -> np.ndarray:
    """``(N, 3)`` laser poses ``[x, y, yaw]`` of ``odometry.tum`` at ``times``."""
    trajectory = read_tum(path)
    t0, t1 = float(trajectory.timestamps[0]), float(trajectory.timestamps[-1])
    outside = np.flatnonzero((times < t0) | (times > t1))
    if outside.size:
        k = int(outside[0])
        raise FormatError(path, f"scan {k} at t={float(times[k])!r} s lies outside the odometry's span [{t0!r}, {t1!r}] s "
                                f"({outside.size} scan(s) outside): expected odometry covering every scan")
    order = np.argsort(times, kind="stable")
    at = trajectory.interpolate(times[order])
    poses = np.empty((times.size, 3))
    rot = at.poses[:, :3, :3]
    poses[order] = np.column_stack([at.poses[:, 0, 3], at.poses[:, 1, 3], np.arctan2(rot[:, 1, 0], rot[:, 0, 0])])
    return poses


def read_laser_scan_folder(path: str | Path, *, progress: Progress | None = None, period: float = 0.1) -> LaserLog:
    """Every scan of a 2D scan folder as a :class:`~posekit.types.laserlog.LaserLog`.

    Parameters
    ----------
    path
        The folder (see the module notes for its layout).
    progress
        Receives the number of scan files read.
    period
        Time between scans (s) without ``times.txt``.

    Returns
    -------
    LaserLog
        One :class:`~posekit.types.laserlog.ScanRecord` per file (``message="scan_folder"``), with the
        odometry laser pose from ``odometry.tum`` as ``laser_pose_xytheta`` (``None`` without it).

    Raises
    ------
    DataError, FormatError
        No scan files, a malformed file (named), or odometry that does not cover the scans.
    """
    folder = open_laser_scan_folder(path, period=period)
    poses = None if folder.odometry_path is None else _odometry_at(folder.odometry_path, folder.times)
    records = []
    for k, file in enumerate(folder.files):
        t = float(folder.times[k])
        scan = laser_scan_from_points(read_scan_points(file), time=t, source=str(file))
        records.append(ScanRecord(scan=scan, laser_pose_xytheta=None if poses is None else poses[k],
                                  odom_pose_xytheta=None, ipc_ts=t, message="scan_folder"))
        report(progress, k + 1, len(folder.files))
    return LaserLog.from_records(records, source=str(folder.path))


def _is_planar(points: np.ndarray) -> bool:
    return points.shape[1] < 3 or not points.size or float(np.nanmax(np.abs(points[:, 2]))) <= PLANAR_Z_TOLERANCE


def _sniff(path: Path, head: bytes) -> bool:
    """A folder (not a bag, not a UAV log) whose first scan file is planar."""
    if not path.is_dir() or (path / "metadata.yaml").exists() or (path / "meta.yaml").exists():
        return False
    try:
        folder = open_laser_scan_folder(path)
    except (DataError, FormatError):
        return False
    try:
        return _is_planar(read_scan_points(folder.files[0]))
    except FormatError:
        return folder.files[0].suffix.lower() in (".csv", ".txt")  # let the reader name the bad line


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info`` of a 2D scan folder: counts, times, odometry, the first scan's beams."""
    folder = open_laser_scan_folder(path)
    first = laser_scan_from_points(read_scan_points(folder.files[0]), source=str(folder.files[0]))
    t = folder.times
    summary: dict[str, Any] = {
        "scans": len(folder), "scan folder": str(folder.folder),
        "file types": sorted({f.suffix.lower() for f in folder.files}),
        "times from": folder.times_source,
        "time span s": [float(t.min()), float(t.max())],
        "scan rate Hz": (len(t) - 1) / max(float(t.max() - t.min()), 1e-9) if len(t) > 1 else None,
        "odometry": str(folder.odometry_path) if folder.odometry_path else "none (constant-velocity prediction)",
        "first scan beams": first.beam_count,
        "first scan field of view deg": float(np.degrees(first.angle_increment * max(first.beam_count - 1, 0))),
        "first scan angular step deg": float(np.degrees(first.angle_increment)),
    }
    report(progress, 1, 1)
    return summary


FORMATS = [FormatSpec(name="laser_scan_folder",
                      description="folder of planar 2D laser scans (.pcd/.ply/.bin, or .csv/.txt of x y or x y z; sensor frame) "
                                  "+ times.txt + optional odometry.tum",
                      suffixes=(), summarize=summarize, sniff=_sniff,
                      readers={"laserlog": read_laser_scan_folder}, priority=1, folder=True)]
