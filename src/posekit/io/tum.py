"""TUM RGB-D trajectories: ``timestamp tx ty tz qx qy qz qw`` per line.

One pose per line, whitespace separated; ``#`` starts a comment line.  The pose is
``T_world_body`` (camera to world in the TUM benchmark), the timestamp float seconds, the
quaternion **xyzw** (normalised on reading, with a logged warning when a norm is off by more
than 1e-3; a zero quaternion is an error).  Timestamps
must increase strictly (an unsorted file is a FormatError naming the line).

A 7-column variant without timestamps (``tx ty tz qx qy qz qw``, e.g. the slambook2
``pose.txt``) is read with ``layout="poses"`` (or recognised by ``"auto"``); its timestamps are
the line indices ``0, 1, 2, ...`` seconds.

The writer uses Python's shortest round-trip float representation, so timestamps and positions
read back bit-identical (quaternions to ~1e-16).  SE(2) trajectories are lifted to SE(3).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import ArgumentError, DataError, FormatError
from posekit.io._numeric_text import LineLookup, head_rows, read_numeric_table
from posekit.io.registry import FormatSpec
from posekit.types.trajectory import Trajectory
from posekit.util.atomic import atomic_write
from posekit.util.progress import Progress

__all__ = ["FORMATS", "read_tum", "trajectory_summary", "write_tum"]

log = logging.getLogger(__name__)

_LAYOUTS = {"tum": 8, "poses": 7}


def _check_increasing(path: Path, times: np.ndarray, lines: LineLookup) -> None:
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FormatError(path, f"timestamps must increase strictly: {times[i]!r} follows {times[i - 1]!r} "
                                f"(line {lines[i - 1]})", line=int(lines[i]))


def _check_quaternions(path: Path, quat: np.ndarray, lines: LineLookup) -> None:
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(norms < 1e-9)
    if bad.size:
        raise FormatError(path, "quaternion qx qy qz qw is zero (not a rotation)", line=int(lines[bad[0]]))
    bad = np.flatnonzero(~np.isfinite(norms) | (norms > 1e150))
    if bad.size:
        raise FormatError(path, f"quaternion qx qy qz qw has norm {norms[bad[0]]:.3g}: too large to normalise "
                                "(expected about 1)", line=int(lines[bad[0]]))
    off = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if off.size:  # normalised, as evo does, but say so: such a file was probably not written as TUM
        log.warning("%s:%d: quaternion norm %.6g (and %d more lines off by > 1e-3) normalised to 1",
                    path, int(lines[off[0]]), norms[off[0]], off.size - 1)


def read_tum(path: str | os.PathLike[str], *, layout: str = "auto", progress: Progress | None = None) -> Trajectory:
    """Read a TUM trajectory file.

    Parameters
    ----------
    path
        Text file, one pose per line.
    layout
        ``"tum"`` (8 columns with timestamp), ``"poses"`` (7 columns, timestamps = line index)
        or ``"auto"`` (decided by the first data line).

    Returns
    -------
    Trajectory
        SE(3) poses ``T_world_body``.

    Raises
    ------
    FormatError
        Wrong column count, non-numeric or non-finite values, zero quaternion, timestamps not
        increasing, no data; the message names file and line.
    """
    path = Path(path)
    if layout not in ("auto", *_LAYOUTS):
        raise ArgumentError(f"layout must be 'auto', 'tum' or 'poses', got {layout!r}")
    columns = tuple(_LAYOUTS.values()) if layout == "auto" else (_LAYOUTS[layout],)
    what = "timestamp tx ty tz qx qy qz qw" if columns == (8,) else (
        "tx ty tz qx qy qz qw" if columns == (7,)
        else "timestamp tx ty tz qx qy qz qw, or tx ty tz qx qy qz qw")
    values, lines = read_numeric_table(path, columns, what, progress=progress)
    if values.shape[1] == 8:
        times, pose_values = values[:, 0], values[:, 1:]
        _check_increasing(path, times, lines)
    else:
        log.info("%s has no timestamps (7 columns): using the line index as time", path)
        times, pose_values = np.arange(len(values), dtype=np.float64), values
    _check_quaternions(path, pose_values[:, 3:], lines)
    try:
        return Trajectory.from_positions_quat_xyzw(times, pose_values[:, :3], pose_values[:, 3:])
    except (DataError, ArgumentError) as exc:  # defensive: the checks above should have caught it with a line
        raise FormatError(path, str(exc)) from None


def write_tum(trajectory: Trajectory, path: str | Path, *, header: str | None = None) -> None:
    """Write ``timestamp tx ty tz qx qy qz qw`` lines atomically.

    Parameters
    ----------
    trajectory
        SE(3) or SE(2) (lifted) trajectory.
    header
        Optional comment text written as ``# ...`` lines first.
    """
    if len(trajectory) == 0:
        raise DataError("refusing to write an empty trajectory")
    traj = trajectory.as_se3()
    pos = traj.positions
    quat = traj.quat_xyzw()
    with atomic_write(path, "w") as handle:
        if header:
            for line in header.splitlines():
                handle.write(f"# {line}\n")
        rows = np.column_stack([traj.timestamps, pos, quat]).tolist()
        # repr of a Python float is the shortest text that reads back to the same float
        handle.write("".join(" ".join(map(repr, row)) + "\n" for row in rows))


def trajectory_summary(traj: Trajectory) -> dict[str, Any]:
    """Counts, time span, path length and bounds of a trajectory (for ``posekit info``)."""
    pos = traj.positions
    summary: dict[str, Any] = {
        "poses": len(traj),
        "pose type": "SE(2)" if traj.is_se2 else "SE(3)",
        "time start": float(traj.timestamps[0]),
        "time end": float(traj.timestamps[-1]),
        # full precision as text: tables print floats with 6 digits, too few for epoch seconds
        "time span": f"{traj.timestamps[0]:.6f} .. {traj.timestamps[-1]:.6f} s",
        "duration s": traj.duration,
    }
    if len(traj) > 1:
        summary["rate hz"] = (len(traj) - 1) / traj.duration
    summary["path length m"] = traj.path_length()
    summary["bounds min"] = pos.min(axis=0).tolist()
    summary["bounds max"] = pos.max(axis=0).tolist()
    return summary


def summarize(path: Path, progress: Progress | None = None) -> dict[str, Any]:
    """``posekit info`` summary of a TUM file."""
    traj = read_tum(path, progress=progress)
    return trajectory_summary(traj)


def _unit_quaternions(rows: list[list[float]], start: int) -> bool:
    q = np.asarray([r[start:start + 4] for r in rows])
    return bool(np.all(np.abs(np.linalg.norm(q, axis=1) - 1.0) < 1e-2))


def sniff(path: Path, head: bytes) -> bool:
    """A ``.tum`` name, or 8 (or 7) numbers per line whose last four form unit quaternions."""
    if path.name.lower().endswith(".tum"):
        return True
    rows = head_rows(path, head)
    if rows is None:
        return False
    widths = {len(r) for r in rows}
    if widths == {8}:
        return _unit_quaternions(rows, 4)
    if widths == {7}:
        return _unit_quaternions(rows, 3)
    return False


FORMATS = [
    FormatSpec(
        name="tum",
        description="TUM RGB-D trajectory (timestamp tx ty tz qx qy qz qw)",
        suffixes=(".tum", ".txt"),
        summarize=summarize,
        sniff=sniff,
        readers={"trajectory": read_tum},
        writers={"trajectory": write_tum},
        priority=1,  # the default trajectory format for a ".txt" output name
    ),
]
