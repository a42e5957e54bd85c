"""The ``posekit convert`` job: a file in another format.

The readers return what a file holds; a pose graph whose file has no poses (iSAM text, a g2o
file without VERTEX lines) is read with ``poses_missing`` set, and here its poses are chained
from the odometry edges before it is written, so that the output starts where the tools of the
field expect it to.

A pose graph written to a trajectory format (``posekit convert graph.g2o poses.tum``) becomes its
vertex poses in id order, timed by the vertex id (g2o and iSAM files hold no time stamps):
:func:`posekit.apps.trajectory_files.posegraph_trajectory`.  A laser log written to a ROS bag
holds its scans, odometry and TF (:func:`posekit.io.rosbag.write_laserlog`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from posekit.apps.trajectory_files import posegraph_trajectory
from posekit.graph.init_chain import fill_missing_poses
from posekit.io.registry import FormatSpec, all_formats, convert, detect, get_format
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress

__all__ = ["GRAPH_AS_TRAJECTORY", "convert_file"]

#: The kind ``convert_file`` reports for a pose graph written as a trajectory.
GRAPH_AS_TRAJECTORY = "trajectory (pose-graph vertex poses in id order, time = vertex id)"


def _prepare(kind: str, obj: Any) -> Any:
    if kind == "posegraph" and isinstance(obj, PoseGraph) and obj.poses_missing:
        return fill_missing_poses(obj)
    return obj


def convert_file(src: str | Path, dst: str | Path, *, src_format: str | None = None, dst_format: str | None = None,
                 progress: Progress | None = None) -> tuple[FormatSpec, FormatSpec, str]:
    """Read ``src`` and write it to ``dst`` (formats detected unless given); returns (from, to, kind)."""
    src = Path(src)
    dst = Path(dst)
    src_spec = get_format(src_format) if src_format else detect(src)
    if "posegraph" in src_spec.readers and "trajectory" not in src_spec.readers:
        dst_spec = _trajectory_writer(dst, dst_format)
        if dst_spec is not None:
            _graph_to_trajectory(src, dst, src_spec, dst_spec, progress)
            return src_spec, dst_spec, GRAPH_AS_TRAJECTORY
    return convert(Path(src), Path(dst), src_format=src_format, dst_format=dst_format, progress=progress,
                   prepare=_prepare)


def _trajectory_writer(dst: Path, dst_format: str | None) -> FormatSpec | None:
    """The format ``dst`` would be written in if it writes trajectories (and not pose graphs)."""
    if dst_format:
        spec = get_format(dst_format)
    else:
        name = dst.name.lower()
        options = [s for s in all_formats() if any(name.endswith(suf) for suf in s.suffixes)]
        if not options:
            return None
        spec = max(options, key=lambda s: s.priority)
    return spec if "trajectory" in spec.writers and "posegraph" not in spec.writers else None


def _graph_to_trajectory(src: Path, dst: Path, src_spec: FormatSpec, dst_spec: FormatSpec,
                         progress: Progress | None) -> None:
    reader = src_spec.readers["posegraph"]
    try:
        graph = reader(src, progress=progress)
    except TypeError as exc:
        if "progress" not in str(exc):
            raise
        graph = reader(src)
    dst_spec.writers["trajectory"](posegraph_trajectory(graph), dst)
