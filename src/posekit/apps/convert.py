"""The ``posekit convert`` job: a file in another format.

The readers return what a file holds; a pose graph whose file has no poses (iSAM text, a g2o
file without VERTEX lines) is read with ``poses_missing`` set, and here its poses are chained
from the odometry edges before it is written, so that the output starts where the tools of the
field expect it to.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from posekit.graph.init_chain import fill_missing_poses
from posekit.io.registry import FormatSpec, convert
from posekit.types.posegraph import PoseGraph
from posekit.util.progress import Progress

__all__ = ["convert_file"]


def _prepare(kind: str, obj: Any) -> Any:
    if kind == "posegraph" and isinstance(obj, PoseGraph) and obj.poses_missing:
        return fill_missing_poses(obj)
    return obj


def convert_file(src: str | Path, dst: str | Path, *, src_format: str | None = None, dst_format: str | None = None,
                 progress: Progress | None = None) -> tuple[FormatSpec, FormatSpec, str]:
    """Read ``src`` and write it to ``dst`` (formats detected unless given); returns (from, to, kind)."""
    return convert(Path(src), Path(dst), src_format=src_format, dst_format=dst_format, progress=progress,
                   prepare=_prepare)
