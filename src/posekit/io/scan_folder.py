"""A folder of LiDAR scans: ``.pcd``, ``.ply`` or KITTI ``.bin`` files, with an optional ``times.txt``.

Layouts found (the first that has scan files wins): the folder itself, or one of its
sub-folders ``Scans``, ``scans``, ``velodyne``, ``points``, ``pointclouds`` (MulRan keyframes,
KITTI odometry ``sequences/NN/velodyne``).  Scans are taken in natural name order
(``2.pcd`` before ``10.pcd``).  ``times.txt`` (one time in seconds per line, the first column,
strictly increasing, one line per scan) is looked for in the scans' folder, then in the folder
given; without it scan ``k`` is at ``k · period``.

KITTI ``.bin``: float32 ``x y z intensity`` records.  Per-point times are read from a PCD/PLY
field named ``t`` (Ouster, integer nanoseconds), ``time``, ``timestamp`` or ``offset_time``
(seconds, or nanoseconds when integer), measured from the scan's stamp (``times.txt`` or the
message header: usually the start of the sweep).  They are returned relative to the middle of
the sweep (KISS-ICP's convention) and the frame's ``time`` is moved to that middle (stamp + the
field's mid-range), so the mid-sweep pose the odometry estimates carries the mid-sweep time.
Field values more than :data:`MAX_SWEEP_OFFSET` from the stamp are taken as an absolute clock
and leave the stamp as it is.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.io.kitti import read_times
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_cloud
from posekit.io.registry import FormatSpec
from posekit.util.limits import require_regular_file
from posekit.util.progress import Progress, report

__all__ = ["MAX_SWEEP_OFFSET", "SCAN_SUFFIXES", "LidarFrame", "ScanFolder", "open_scan_folder",
           "point_times_from_fields", "read_kitti_bin", "sweep_times_from_fields"]

SCAN_SUFFIXES = (".pcd", ".ply", ".bin")
_SUBFOLDERS = ("Scans", "scans", "velodyne", "points", "pointclouds")
_TIME_FIELDS = ("t", "time", "timestamp", "offset_time")
MAX_SWEEP_OFFSET = 10.0
"""Largest middle-of-sweep offset from the stamp (s) taken as relative per-point times."""


@dataclass(frozen=True, kw_only=True)
class LidarFrame:
    """One LiDAR scan as the odometry takes it.

    Attributes
    ----------
    index, time
        Position in the input and time (s): the middle of the sweep when the scan has per-point
        times measured from its stamp, else the stamp.
    points
        ``(N, 3)`` float64 points in the sensor frame (m); may hold NaN (the odometry drops them).
    point_times
        ``(N,)`` time of each point relative to ``time`` (the middle of the sweep, s), or ``None``.
    source
        Where it came from (file name, or ``topic#k``), for messages.
    """

    index: int
    time: float
    points: np.ndarray
    point_times: np.ndarray | None
    source: str


def sweep_times_from_fields(fields: Mapping[str, np.ndarray], n: int) -> tuple[np.ndarray | None, float]:
    """Per-point times relative to the sweep's middle, and that middle's offset from the stamp.

    Parameters
    ----------
    fields
        A cloud's extra fields (see the module notes for the names looked for).
    n
        The cloud's number of points (a field of another length is ignored).

    Returns
    -------
    times, offset
        ``(n,)`` times (s) relative to the middle of their range, or ``None``; and the middle
        (s) relative to the stamp, to add to the stamp (0 without times, or for an absolute
        clock: a middle farther than :data:`MAX_SWEEP_OFFSET` from 0).
    """
    for name in _TIME_FIELDS:
        if name in fields:
            raw = np.asarray(fields[name]).reshape(-1)
            if raw.shape[0] != n:
                continue
            values = raw.astype(np.float64)
            if np.issubdtype(raw.dtype, np.integer):
                values = values * 1e-9  # integer times are nanoseconds (Ouster t, Livox offset_time)
            finite = np.isfinite(values)
            if not finite.any():
                return None, 0.0
            lo, hi = float(values[finite].min()), float(values[finite].max())
            mid = 0.5 * (lo + hi)
            return values - mid, (mid if abs(mid) <= MAX_SWEEP_OFFSET else 0.0)
    return None, 0.0


def point_times_from_fields(fields: Mapping[str, np.ndarray], n: int) -> np.ndarray | None:
    """Per-point times (s, relative to the sweep's middle) from a cloud's extra fields, or ``None``.

    The times alone: :func:`sweep_times_from_fields` also gives the shift of the stamp.
    """
    return sweep_times_from_fields(fields, n)[0]


def read_kitti_bin(path: str | Path) -> np.ndarray:
    """``(N, 3)`` points of a KITTI velodyne ``.bin`` file (float32 ``x y z intensity`` records).

    Raises
    ------
    FormatError
        Not a regular file (a device such as ``/dev/zero`` would never end), or a size that is
        not a whole number of records.
    """
    path = Path(path)
    require_regular_file(path)
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise FormatError(path, f"KITTI .bin holds float32 x y z intensity records: {raw.size * 4} bytes "
                                "is not a multiple of 16", offset=(raw.size // 4) * 16)
    return raw.reshape(-1, 4)[:, :3].astype(np.float64)


def _natural_key(path: Path) -> list[object]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _scan_files(folder: Path, suffixes: tuple[str, ...] = SCAN_SUFFIXES) -> list[Path]:
    """The files of ``folder`` whose lower-case suffix is one of ``suffixes``, in natural name order."""
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes),
                  key=_natural_key)


class ScanFolder:
    """The scans of a folder, read lazily one by one (see the module notes).

    Parameters
    ----------
    path
        The folder.
    period
        Time between scans (s) when there is no ``times.txt``.

    Raises
    ------
    DataError
        Not a folder, or no scan files in it or its known sub-folders.
    FormatError
        ``times.txt`` malformed, not increasing, or with a different number of lines than scans.
    """

    def __init__(self, path: str | Path, *, period: float = 0.1) -> None:
        root = Path(path)
        if not root.is_dir():
            raise DataError(f"{root}: not a folder of scans")
        candidates = [root] + [root / name for name in _SUBFOLDERS if (root / name).is_dir()]
        found = [(c, _scan_files(c)) for c in candidates]
        found = [(c, f) for c, f in found if f]
        if not found:
            raise DataError(f"{root}: no {'/'.join(SCAN_SUFFIXES)} scan files in the folder or in its "
                            f"sub-folders {', '.join(_SUBFOLDERS)}")
        self.path = root
        self.folder, self.files = found[0]
        self.times_path: Path | None = None
        for c in (self.folder, root):
            if (c / "times.txt").is_file():
                self.times_path = c / "times.txt"
                break
        if self.times_path is not None:
            times = read_times(self.times_path)
            if times.shape[0] != len(self.files):
                raise FormatError(self.times_path, f"{times.shape[0]} times for {len(self.files)} scans in "
                                                   f"{self.folder}: expected one line per scan")
            self.times = times
        else:
            self.times = np.arange(len(self.files), dtype=np.float64) * period

    def __len__(self) -> int:
        return len(self.files)

    def __repr__(self) -> str:
        times = self.times_path.name if self.times_path is not None else "k * period"
        return f"ScanFolder({str(self.folder)!r}, {len(self.files)} scans, times from {times})"

    def frame(self, k: int) -> LidarFrame:
        """Scan ``k`` (read now)."""
        path = self.files[k]
        suffix = path.suffix.lower()
        shift = 0.0
        if suffix == ".bin":
            points, ptimes = read_kitti_bin(path), None
        else:
            require_regular_file(path)
            cloud = read_pcd(path) if suffix == ".pcd" else read_ply_cloud(path)
            points = np.asarray(cloud.xyz, dtype=np.float64)
            ptimes, shift = sweep_times_from_fields(cloud.fields, points.shape[0])
        return LidarFrame(index=k, time=float(self.times[k]) + shift, points=points, point_times=ptimes,
                          source=path.name)

    def __iter__(self) -> Iterator[LidarFrame]:
        return self.frames_from(0)

    def frames_from(self, start: int = 0) -> Iterator[LidarFrame]:
        """Scans ``start``, ``start + 1``, … read one by one (the files before ``start`` are not read)."""
        for k in range(max(start, 0), len(self.files)):
            yield self.frame(k)


def open_scan_folder(path: str | Path, *, period: float = 0.1) -> ScanFolder:
    """:class:`ScanFolder` of ``path``."""
    return ScanFolder(path, period=period)


def _sniff(path: Path, head: bytes) -> bool:
    """A folder (not a bag, not a UAV log) with scan files in it or in a known sub-folder."""
    if not path.is_dir() or (path / "metadata.yaml").exists() or (path / "meta.yaml").exists():
        return False
    candidates = [path] + [path / name for name in _SUBFOLDERS if (path / name).is_dir()]
    return any(_scan_files(c) for c in candidates)


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info`` of a 3D scan folder: counts, times, the first scan's points and extent."""
    folder = open_scan_folder(path)
    first = folder.frame(0)
    pts = first.points[np.all(np.isfinite(first.points), axis=1)]
    t = folder.times
    summary: dict[str, Any] = {
        "scans": len(folder), "scan folder": str(folder.folder),
        "file types": sorted({f.suffix.lower() for f in folder.files}),
        "times from": str(folder.times_path) if folder.times_path else "k * 0.1 s (no times.txt)",
        "time span s": [float(t.min()), float(t.max())],
        "scan rate Hz": (len(t) - 1) / max(float(t.max() - t.min()), 1e-9) if len(t) > 1 else None,
        "first scan points": int(first.points.shape[0]),
        "first scan per-point times": first.point_times is not None,
        "first scan bounds min m": pts.min(axis=0).tolist() if pts.size else None,
        "first scan bounds max m": pts.max(axis=0).tolist() if pts.size else None,
    }
    report(progress, 1, 1)
    return summary


FORMATS = [FormatSpec(name="scan_folder",
                      description="folder of 3D LiDAR scans (.pcd/.ply/KITTI .bin, sensor frame) + optional times.txt "
                                  "+ optional odometry.tum (posekit lidar-odometry)",
                      suffixes=(), summarize=summarize, sniff=_sniff,
                      readers={"lidar_scans": open_scan_folder}, folder=True)]
