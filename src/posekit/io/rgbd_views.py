"""Registered colour + depth images, and the views file of ``posekit objpose --views``.

A views file lists one view a line::

    # RGB DEPTH tx ty tz qx qy qz qw [MASK]
    rgb0.png depth0.png 0.1 0.0 0.5 0 0 0 1 mask0.png

the camera pose ``T_world_camera`` (metres; quaternion in x y z w order, world z up), image
paths relative to the file, ``#`` starting a comment.  DEPTH is a 16-bit PNG in units of
``depth_scale`` metres or a ``.npy`` array in metres; 0 means no return.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.geometry.quaternion import matrix_from_quaternion_xyzw
from posekit.io.image_files import read_image_array
from posekit.util.paths import listed_path

__all__ = ["ViewEntry", "read_rgbd", "read_views"]

#: Fields of a view line without and with the optional MASK column.
_VIEW_FIELDS = (9, 10)
#: How far the quaternion's norm may be from 1 before the line is refused.
_UNIT_TOLERANCE = 1e-3


@dataclass(frozen=True, kw_only=True)
class ViewEntry:
    """One line of a views file: the image paths and the camera pose (4, 4)."""

    rgb: Path
    depth: Path
    T_world_camera: np.ndarray
    mask: Path | None = None


def read_rgbd(rgb_path: str | os.PathLike[str], depth_path: str | os.PathLike[str],
              depth_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Colour ``(H, W, 3)`` uint8 and depth ``(H, W)`` in metres, checked to be the same size.

    Parameters
    ----------
    rgb_path, depth_path
        The colour image and the depth image registered to it.
    depth_scale
        Metres per unit of an integer depth image (a float array is metres already).

    Raises
    ------
    FormatError
        A file is not an image or ``.npy`` array.
    DataError
        The colour image has no three channels, the depth image more than one, or their sizes differ.
    """
    rgb = read_image_array(rgb_path)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise DataError(f"{rgb_path}: expected a colour image, got array shape {rgb.shape}")
    rgb = np.ascontiguousarray(rgb[..., :3]).astype(np.uint8)
    depth = read_image_array(depth_path)
    if depth.ndim != 2:
        raise DataError(f"{depth_path}: expected a single-channel depth image, got shape {depth.shape}")
    depth = depth.astype(np.float64) * (depth_scale if np.issubdtype(depth.dtype, np.integer) else 1.0)
    if depth.shape != rgb.shape[:2]:
        raise DataError(f"colour {rgb.shape[1]}x{rgb.shape[0]} and depth {depth.shape[1]}x{depth.shape[0]} "
                        "images differ in size; register depth to colour first")
    return rgb, depth


def _view_line(path: Path, fields: list[str], no: int, allow_outside: bool = False) -> ViewEntry:
    """One view from the fields of line ``no`` of ``path``."""
    if len(fields) not in _VIEW_FIELDS:
        raise FormatError(path, f"expected RGB DEPTH tx ty tz qx qy qz qw [MASK] (9 or 10 fields), "
                                f"got {len(fields)}", line=no)
    try:
        t = np.array([float(v) for v in fields[2:5]])
        q_xyzw = np.array([float(v) for v in fields[5:9]])
    except ValueError as exc:
        raise FormatError(path, f"expected numbers for tx ty tz qx qy qz qw: {exc}", line=no) from exc
    norm = float(np.linalg.norm(q_xyzw))
    if not (np.isfinite(t).all() and np.isfinite(q_xyzw).all()) or abs(norm - 1.0) > _UNIT_TOLERANCE:
        raise FormatError(path, f"expected a finite position and a unit quaternion (|q| = {norm:.4f})", line=no)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = matrix_from_quaternion_xyzw(q_xyzw / norm), t
    def image(written: str) -> Path:  # kept in the file's folder (posekit.util.paths)
        return listed_path(path.parent, written, source=path, line=no, allow_outside=allow_outside)

    return ViewEntry(rgb=image(fields[0]), depth=image(fields[1]), T_world_camera=T,
                     mask=image(fields[9]) if len(fields) == _VIEW_FIELDS[1] else None)


def read_views(path: str | os.PathLike[str], *, allow_outside: bool = False) -> list[ViewEntry]:
    """The views of a views file (see the module notes), in file order; an image path that leaves
    the file's folder (``../``) is a :class:`DataError` naming the line unless ``allow_outside``.

    Raises
    ------
    FormatError
        The file cannot be read, a line has the wrong number of fields, non-numbers, a non-unit
        quaternion, or the file holds no view at all; the error names the line.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise FormatError(path, f"cannot read the views file: {exc}") from exc
    views = []
    for no, line in enumerate(lines, start=1):
        fields = line.split("#", 1)[0].split()
        if fields:
            views.append(_view_line(path, fields, no, allow_outside))
    if not views:
        raise FormatError(path, "expected at least one view line, found none")
    return views
