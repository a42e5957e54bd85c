"""The KITTI odometry benchmark's relative error: drift in % of distance travelled, in deg/m.

For every ``step``-th first frame and every segment length ``L``, the last frame is the first one
at least ``L`` metres of reference path further on; the error of the segment is
``(T_ref_first⁻¹ T_ref_last)⁻¹ (T_est_first⁻¹ T_est_last)``, its translation divided by ``L``
(and its rotation angle by ``L``).  The figure is the mean over all segments and lengths
(Geiger et al. 2012, the devkit's ``evaluate_odometry``); KITTI's lengths are 100 … 800 m.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse

__all__ = ["KITTI_LENGTHS", "KittiDrift", "kitti_drift"]

KITTI_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


@dataclass(frozen=True, kw_only=True)
class KittiDrift:
    """``translation_pct`` (% of distance), ``rotation_deg_per_m`` and the number of ``segments``
    averaged, with the ``lengths`` (m) used."""

    translation_pct: float
    rotation_deg_per_m: float
    segments: int
    lengths: tuple[float, ...]


def kitti_drift(reference: np.ndarray, estimate: np.ndarray, *, lengths: Sequence[float] = KITTI_LENGTHS,
                step: int = 10) -> KittiDrift:
    """KITTI relative error of ``estimate`` against ``reference``, both ``(N, 4, 4)`` in frame order.

    Raises
    ------
    DataError
        Different lengths, or no segment as long as the shortest length.
    """
    ref = np.asarray(reference, dtype=np.float64)
    est = np.asarray(estimate, dtype=np.float64)
    if ref.shape != est.shape or ref.ndim != 3 or ref.shape[1:] != (4, 4):
        raise DataError(f"need two (N, 4, 4) trajectories of equal length, got {ref.shape} and {est.shape}")
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(ref[:, :3, 3], axis=0), axis=1))))
    t_err, r_err = [], []
    for first in range(0, len(ref), max(1, step)):
        for length in lengths:
            last = int(np.searchsorted(dist, dist[first] + length))
            if last >= len(ref):
                continue
            d_ref = se3_inverse(ref[first]) @ ref[last]
            d_est = se3_inverse(est[first]) @ est[last]
            err = se3_inverse(d_est) @ d_ref
            cos = np.clip((np.trace(err[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
            t_err.append(np.linalg.norm(err[:3, 3]) / length)
            r_err.append(np.degrees(np.arccos(cos)) / length)
    if not t_err:
        raise DataError(f"the reference path ({dist[-1]:.1f} m) is shorter than every segment length {list(lengths)}")
    return KittiDrift(translation_pct=100.0 * float(np.mean(t_err)), rotation_deg_per_m=float(np.mean(r_err)),
                      segments=len(t_err), lengths=tuple(float(v) for v in lengths))
