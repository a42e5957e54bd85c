"""Odometry inputs straight from a laser-log file: the boundary between :mod:`posekit.io` (any
registered laser-log format) and :func:`posekit.odometry.odometry_inputs`.  Used by
``posekit odometry``, ``posekit slam`` and the ``eval-slam`` batch tasks."""

from __future__ import annotations

import os
from pathlib import Path

from posekit.errors import DataError
from posekit.odometry.pipeline import OdometryInputs, odometry_inputs
from posekit.util.progress import Progress

__all__ = ["read_odometry_inputs"]


def read_odometry_inputs(path: str | os.PathLike[str], *, fmt: str | None = None, odometry: str = "auto",
                         first: int = 0, limit: int | None = None, progress: Progress | None = None):
    """Read a laser log of any registered format (``fmt`` skips detection) into odometry inputs
    cut to ``first`` / ``limit`` scans, without the scans whose time goes backwards (named in
    ``inputs.notes``); returns ``(format spec, laserlog, inputs)``.

    Raises
    ------
    DataError
        The file is missing, its format holds no laser scans, or no scan is left after the cut.
    """
    from posekit.io.registry import detect, get_format

    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: log file not found")
    spec = get_format(fmt) if fmt else detect(p, kind="laserlog")
    if "laserlog" not in spec.readers:
        raise DataError(f"{p}: format {spec.name} holds no laser scans")
    laserlog = spec.readers["laserlog"](p, progress=progress)
    inputs: OdometryInputs = odometry_inputs(laserlog, odometry=odometry)
    inputs = inputs.subset(first, None if limit is None else first + limit).without_backward_times()
    if len(inputs) == 0:
        raise DataError(f"{p}: no scans left after --first {first} --limit {limit}")
    return spec, laserlog, inputs
