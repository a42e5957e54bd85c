"""KITTI odometry poses: 12 numbers per line, the 3x4 ``[R | t]`` of ``T_world_body`` row-major.

``r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz`` — in the KITTI benchmark the pose of the left
camera ``cam0`` (x right, y down, z forward) relative to the first ``cam0`` frame.  The rotation
block is kept as read (six significant digits are common) and must be orthonormal within
:data:`posekit.types.trajectory.ROTATION_TOLERANCE`.

**Timestamps.** KITTI pose files carry none; the benchmark keeps them in a separate
``sequences/XX/times.txt`` (one float per line).  The reader takes them from, in order:

1. ``times`` (an array) or ``times_path`` (a file) given by the caller;
2. a sidecar file ``<name>.times.txt`` beside the pose file (``00.txt`` -> ``00.times.txt``,
   ``traj.kitti`` -> ``traj.times.txt``), which :func:`write_kitti` writes;
3. otherwise the line index ``0, 1, 2, ...`` seconds (logged at INFO level).

:func:`write_kitti` writes the sidecar unless the timestamps are exactly the line index (or
``write_times=False``), so ``write -> read`` restores timestamps and poses.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from posekit.errors import ArgumentError, DataError, FormatError
from posekit.io._numeric_text import head_rows, read_numeric_table
from posekit.io.registry import FormatSpec
from posekit.io.tum import trajectory_summary
from posekit.types.trajectory import ROTATION_TOLERANCE, Trajectory
from posekit.util.atomic import atomic_write
from posekit.util.progress import Progress

__all__ = ["FORMATS", "read_kitti", "read_times", "times_sidecar_path", "write_kitti"]

log = logging.getLogger(__name__)


def times_sidecar_path(path: str | Path) -> Path:
    """``<name>.times.txt`` beside ``path`` (its last suffix replaced)."""
    path = Path(path)
    return path.with_name(path.stem + ".times.txt")


def read_times(path: str | Path) -> np.ndarray:
    """One timestamp (seconds) per line, strictly increasing; FormatError naming the line."""
    path = Path(path)
    values, lines = read_numeric_table(path, (1,), "one timestamp in seconds")
    times = values[:, 0]
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FormatError(path, f"timestamps must increase strictly: {times[i]!r} follows {times[i - 1]!r}",
                          line=int(lines[i]))
    return times


def read_kitti(path: str | Path, *, times: ArrayLike | None = None, times_path: str | Path | None = None,
               progress: Progress | None = None) -> Trajectory:
    """Read a KITTI pose file.

    Parameters
    ----------
    path
        Text file with 12 numbers per line.
    times, times_path
        Timestamps (seconds) as an array or a one-per-line file; see the module docstring for
        the default (sidecar, then line index).

    Returns
    -------
    Trajectory
        SE(3) poses ``T_world_body``.

    Raises
    ------
    FormatError
        Wrong column count, non-numeric or non-finite values, a rotation block that is not a
        rotation, a times file whose length differs; names file and line.
    """
    path = Path(path)
    values, lines = read_numeric_table(path, (12,), "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz",
                                       progress=progress)
    n = len(values)
    poses = np.zeros((n, 4, 4))
    poses[:, :3, :] = values.reshape(n, 3, 4)
    poses[:, 3, 3] = 1.0
    R = poses[:, :3, :3]
    ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((ortho > ROTATION_TOLERANCE) | (np.abs(det - 1.0) > ROTATION_TOLERANCE))
    if bad.size:
        i = int(bad[0])
        raise FormatError(path, f"the 3x3 block is not a rotation (max |R^T R - I| = {ortho[i]:.3g}, "
                                f"det = {det[i]:.6g})", line=int(lines[i]))
    if times is not None and times_path is not None:
        raise ArgumentError("give times or times_path, not both")
    source = "argument"
    if times is not None:
        stamps = np.asarray(times, dtype=np.float64).reshape(-1)
    else:
        sidecar = Path(times_path) if times_path is not None else times_sidecar_path(path)
        if times_path is not None or sidecar.exists():
            stamps = read_times(sidecar)
            source = str(sidecar)
        else:
            log.info("%s: no timestamps (no %s): using the line index as time", path, sidecar.name)
            stamps = np.arange(n, dtype=np.float64)
            source = "index"
    if len(stamps) != n:
        raise FormatError(path, f"{n} poses but {len(stamps)} timestamps (from {source})")
    try:
        return Trajectory(stamps, poses)
    except DataError as exc:
        raise FormatError(path, f"{exc} (timestamps from {source})") from None


def write_kitti(trajectory: Trajectory, path: str | Path, *, write_times: bool | None = None) -> None:
    """Write 12 numbers per pose atomically, and the ``.times.txt`` sidecar.

    Parameters
    ----------
    trajectory
        SE(3) or SE(2) (lifted) poses.
    write_times
        ``None``: write the sidecar unless the timestamps equal the line index; ``True``/``False``
        force it.  An existing stale sidecar is replaced or, when not written, removed, so the
        pair never disagrees.
    """
    if len(trajectory) == 0:
        raise DataError("refusing to write an empty trajectory")
    traj = trajectory.as_se3()
    path = Path(path)
    rows = traj.poses[:, :3, :].reshape(len(traj), 12)
    index_times = np.array_equal(traj.timestamps, np.arange(len(traj), dtype=np.float64))
    if write_times is None:
        write_times = not index_times
    with atomic_write(path, "w") as handle:
        handle.write("".join(" ".join(map(repr, row)) + "\n" for row in rows.tolist()))
    sidecar = times_sidecar_path(path)
    if write_times:
        with atomic_write(sidecar, "w") as handle:
            handle.write("".join(repr(t) + "\n" for t in traj.timestamps.tolist()))
    elif sidecar.exists():
        sidecar.unlink()


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info`` summary of a KITTI pose file."""
    traj = read_kitti(path, progress=progress)
    sidecar = times_sidecar_path(path)
    summary = trajectory_summary(traj)
    summary["timestamps from"] = sidecar.name if sidecar.exists() else "line index"
    return summary


def sniff(path: Path, head: bytes) -> bool:
    """A ``.kitti`` name, or 12 numbers per line whose 3x3 blocks are rotations."""
    if path.name.lower().endswith(".kitti"):
        return True
    rows = head_rows(path, head)
    if rows is None or {len(r) for r in rows} != {12}:
        return False
    M = np.asarray(rows).reshape(-1, 3, 4)[:, :, :3]
    return bool(np.all(np.abs(np.swapaxes(M, 1, 2) @ M - np.eye(3)) < 1e-3))


FORMATS = [
    FormatSpec(
        name="kitti",
        description="KITTI odometry poses (3x4 row-major per line; timestamps in a .times.txt sidecar)",
        suffixes=(".kitti", ".txt"),
        summarize=summarize,
        sniff=sniff,
        readers={"trajectory": read_kitti},
        writers={"trajectory": write_kitti},
    ),
]
