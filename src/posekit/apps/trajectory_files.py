"""Any file posekit reads as a trajectory: what ``posekit traj`` and ``posekit convert`` share.

A format with a trajectory reader (TUM, KITTI with its ``.times.txt`` sidecar, CARMEN odometry,
DP-SLAM, ROS bags' ``nav_msgs/Odometry``, the truth of a UAV log) gives its trajectory; a pose
graph (g2o, iSAM) gives its vertex poses in vertex order, timed by the **vertex id** (g2o and
iSAM files carry no time stamps; the ids are usually 0, 1, 2, ...), its poses chained from the
odometry edges first when the file holds none.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.graph.init_chain import fill_missing_poses
from posekit.io.registry import FormatSpec, detect, get_format
from posekit.types.posegraph import PoseGraph
from posekit.types.trajectory import Trajectory
from posekit.util.progress import Progress

__all__ = ["posegraph_trajectory", "read_trajectory"]


def posegraph_trajectory(graph: PoseGraph) -> Trajectory:
    """A pose graph's vertex poses ``T_world_node`` as a trajectory timed by vertex id (s).

    Vertices are sorted by id; poses are chained from the edges first when the graph's file held
    none (:attr:`PoseGraph.poses_missing`).

    Raises
    ------
    DataError
        The graph has no vertices.
    """
    if len(graph.ids) == 0:
        raise DataError("the pose graph has no vertices")
    if graph.poses_missing:
        graph = fill_missing_poses(graph)
    order = np.argsort(graph.ids, kind="stable")
    return Trajectory(graph.ids[order].astype(np.float64), np.asarray(graph.poses)[order])


def read_trajectory(path: str | os.PathLike[str], *, fmt: str | None = None,
                    progress: Progress | None = None) -> tuple[FormatSpec, Trajectory]:
    """Read ``path`` as a trajectory; returns ``(format spec, trajectory)``.

    Parameters
    ----------
    path
        A trajectory file (see the module notes) or a ROS 2 bag folder.
    fmt
        A format name (``posekit info --formats``) to skip detection.

    Raises
    ------
    FormatError
        The file is missing or its format holds neither a trajectory nor a pose graph.
    """
    p = Path(path)
    if not p.exists():
        raise FormatError(p, "no such file or folder")
    spec = get_format(fmt) if fmt else detect(p)
    if "trajectory" in spec.readers:
        return spec, _call(spec.readers["trajectory"], p, progress)
    if "posegraph" in spec.readers:
        return spec, posegraph_trajectory(_call(spec.readers["posegraph"], p, progress))
    raise FormatError(p, f"{spec.name} files hold {sorted(spec.readers)}, not a trajectory or a pose graph")


def _takes_progress(reader: Callable[..., Any]) -> bool:
    """Whether ``reader`` accepts a ``progress=`` keyword (by name or through ``**kwargs``)."""
    try:
        params = inspect.signature(reader).parameters.values()
    except (TypeError, ValueError):  # no signature to inspect (some builtins): call it plainly
        return False
    return any(p.name == "progress" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
               or p.kind == p.VAR_KEYWORD for p in params)


def _call(reader: Callable[..., Any], path: Path, progress: Progress | None) -> Any:
    """``reader(path)``, passing ``progress`` to the readers that take it."""
    return reader(path, progress=progress) if _takes_progress(reader) else reader(path)
