"""Units where users meet them: is a model's size plausible for the depth data, and in which unit
were its numbers probably written?  Shared by the ``objpose`` and ``recognize`` jobs (issue 23).

A mesh written in centimetres and read as metres is 100× too large; one in centimetres read as
millimetres (the ``auto`` rule of ``posekit train``: mm above a 5-unit diagonal) is 10× too small.
The check compares the model's size (m) with what the depth data says an object there measures
(the foreground points of ``objpose``; the clusters of ``recognize``) and names the unit that brings
the file's numbers closest to it.
"""

from __future__ import annotations

import math

import numpy as np

from posekit.types.cloud import UNIT_SCALE_TO_M

__all__ = ["likely_units", "points_extent", "size_warning"]


def points_extent(points: np.ndarray) -> float:
    """The diagonal (m) of the 1st–99th percentile box of ``(N, 3)`` points (0 for fewer than 2).

    Parameters
    ----------
    points
        ``(N, 3)`` points (m), any frame; rows with NaN are ignored.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2:
        return 0.0
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    return float(np.linalg.norm(hi - lo))


def likely_units(raw_size: float, expected_m: float) -> str:
    """The unit (``m``, ``cm``, ``mm``) in which a size of ``raw_size`` file units is closest to
    ``expected_m`` metres (by ratio).

    Parameters
    ----------
    raw_size
        The model's size in its file's numbers (> 0).
    expected_m
        The size (m) the depth data suggests (> 0).
    """
    return min(UNIT_SCALE_TO_M, key=lambda u: abs(math.log(raw_size * UNIT_SCALE_TO_M[u] / expected_m)))


def size_warning(what: str, size_m: float, expected_m: float, *, read_as: str | None, factor: float,
                 min_size: float, against: str = "the foreground depth points extend",
                 option: str = "--units", larger_only: bool = False,
                 object_m: float | None = None) -> str | None:
    """The warning for a model whose size is implausible for the depth data, or ``None``.

    Parameters
    ----------
    what
        The model (its file) as named in the message.
    size_m
        The model's size (m) as read: its bounding-box diagonal.
    expected_m
        What the depth data says an object measures (m); ``<= 0`` when unknown (then only the
        ``min_size`` test applies).
    read_as
        The unit its numbers were read in (``m``, ``cm``, ``mm``), or ``None`` when unknown (no
        likely unit is named then).
    factor
        Implausible above ``factor × expected_m`` or below ``expected_m / factor``.
    min_size
        Implausible below this size (m) whatever the depth data.
    against, option
        Wording: what ``expected_m`` measures; the option that sets the units.
    larger_only
        Only a model larger than ``factor × expected_m`` is implausible (``expected_m`` is a whole
        scene, which holds objects much smaller than itself).
    object_m
        The size (m) an object in the data measures, to name the likely unit by (default ``expected_m``).
    """
    too_small = size_m < min_size
    off = expected_m > 0 and (size_m > factor * expected_m or (not larger_only and size_m * factor < expected_m))
    if not (too_small or off):
        return None
    message = (f"model {what} is {size_m:.3g} m across (bounding-box diagonal) but {against} "
               f"{expected_m:.3g} m: wrong units?")
    reference = expected_m if object_m is None else object_m
    if read_as in UNIT_SCALE_TO_M and reference > 0:
        likely = likely_units(size_m / UNIT_SCALE_TO_M[read_as], reference)
        if likely != read_as:
            return f"{message} Its numbers look like {likely}, read as {read_as}: try {option} {likely}"
    return f"{message} (see {option})"
