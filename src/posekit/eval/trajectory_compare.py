"""APE and RPE the way evo users ask for them: a pose relation, an alignment, per-pose errors.

:mod:`posekit.eval.trajectory_metrics` holds the metrics; this module adds what the ``evo_ape`` /
``evo_rpe`` command lines offer on top and what ``posekit traj`` reports:

- the *pose relation* (evo ``-r``): ``trans_part`` (metres), ``rot_part`` (unit-less
  ``|R_E - I|_F``), ``angle_deg`` / ``angle_rad`` (the angle of the error rotation), ``full``
  (unit-less ``|E - I|_F`` of the 4×4 error), with evo's error poses: APE ``E_i = P_i^-1 Q_i``
  (P estimate, Q reference), RPE ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``;
- the alignment: ``none``, ``origin`` (evo ``--align_origin``: the estimate's first pose moved
  onto the reference's), ``se2``, ``se3`` (evo ``-a``), ``sim3`` (evo ``-as``), each from the
  first ``n_align`` pairs when given (evo ``--n_to_align``);
- RPE pairs from the estimate by default (evo's default) or from the reference.

Both trajectories must already correspond pose by pose (:meth:`Trajectory.associate`); SE(2)
trajectories are lifted to SE(3) (z = 0) so every relation has evo's meaning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import (
    Alignment,
    ErrorStats,
    align_trajectory,
    delta_pairs,
)
from posekit.eval.trajectory_options import ALIGN_METHODS, DELTA_UNIT_NAMES, POSE_RELATIONS
from posekit.geometry.se3 import se3_inverse
from posekit.geometry.so3 import so3_log
from posekit.types.trajectory import Trajectory

__all__ = [
    "ALIGN_METHODS",
    "DELTA_UNIT_NAMES",
    "POSE_RELATIONS",
    "PoseErrors",
    "align_estimate",
    "ape",
    "relation_unit",
    "rpe",
]

def relation_unit(pose_relation: str) -> str:
    """The unit of a pose relation's errors: ``"m"``, ``"deg"``, ``"rad"`` or ``""`` (unit-less)."""
    return {"trans_part": "m", "angle_deg": "deg", "angle_rad": "rad"}.get(pose_relation, "")


@dataclass(frozen=True, kw_only=True)
class PoseErrors:
    """Per-pose (APE) or per-pair (RPE) errors of one estimate against a reference.

    Attributes
    ----------
    metric
        ``"ape"`` or ``"rpe"``.
    pose_relation
        One of :data:`POSE_RELATIONS`; :attr:`unit` is its unit.
    timestamps
        ``(K,)`` seconds: the pose's time (APE) or the pair's second pose's time (RPE).
    errors
        ``(K,)`` errors in :attr:`unit`.
    stats
        evo's statistics of :attr:`errors` (rmse, mean, median, std, min, max, sse).
    alignment
        The alignment applied to the estimate before the errors were taken.
    reference, aligned
        The associated reference and the aligned estimate, ``(K_poses,)`` poses each (SE(3)).
    pairs
        ``(K, 2)`` pose index pairs of an RPE; ``None`` for an APE.
    """

    metric: str
    pose_relation: str
    unit: str
    timestamps: NDArray[np.float64]
    errors: NDArray[np.float64]
    stats: ErrorStats
    alignment: Alignment
    reference: Trajectory
    aligned: Trajectory
    pairs: NDArray[np.intp] | None = None


def _lifted(reference: Trajectory, estimate: Trajectory) -> tuple[Trajectory, Trajectory]:
    if len(reference) != len(estimate):
        raise DataError(f"reference has {len(reference)} poses but estimate {len(estimate)}: associate them "
                        "first (Trajectory.associate)")
    if len(reference) == 0:
        raise DataError("empty trajectories")
    return reference.as_se3(), estimate.as_se3()


def align_estimate(reference: Trajectory, estimate: Trajectory, *, method: str = "none",
                   n_align: int | None = None) -> tuple[Trajectory, Alignment]:
    """``estimate`` aligned to ``reference`` (corresponding SE(3) trajectories).

    Parameters
    ----------
    method
        One of :data:`ALIGN_METHODS`; ``origin`` maps the estimate's first pose onto the
        reference's (``T = Q_0 P_0^-1``, rotation and translation), the others are Umeyama fits
        (:func:`posekit.eval.trajectory_metrics.align_trajectory`).
    n_align
        Fit on the first ``n_align`` pairs only (ignored by ``none`` and ``origin``).
    """
    if method not in ALIGN_METHODS:
        raise DataError(f"alignment must be one of {ALIGN_METHODS}, got {method!r}")
    reference, estimate = _lifted(reference, estimate)
    if method == "origin":
        T = reference.poses[0] @ se3_inverse(estimate.poses[0])
        alignment = Alignment("origin", T[:3, :3].copy(), T[:3, 3].copy())
        return alignment.apply(estimate), alignment
    return align_trajectory(estimate, reference, method=method, n_align=n_align)


def _angles(R: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.linalg.norm(so3_log(R), axis=-1), dtype=np.float64)


def _relation_errors(E: NDArray[np.float64], pose_relation: str) -> NDArray[np.float64]:
    """``(K,)`` errors of ``(K, 4, 4)`` error poses under a pose relation."""
    if pose_relation == "trans_part":
        return np.asarray(np.linalg.norm(E[:, :3, 3], axis=1), dtype=np.float64)
    if pose_relation == "rot_part":
        return np.asarray(np.linalg.norm(E[:, :3, :3] - np.eye(3), axis=(1, 2)), dtype=np.float64)
    if pose_relation == "full":
        return np.asarray(np.linalg.norm(E - np.eye(4), axis=(1, 2)), dtype=np.float64)
    if pose_relation == "angle_rad":
        return _angles(E[:, :3, :3])
    if pose_relation == "angle_deg":
        return np.degrees(_angles(E[:, :3, :3]))
    raise DataError(f"pose relation must be one of {POSE_RELATIONS}, got {pose_relation!r}")


def ape(reference: Trajectory, estimate: Trajectory, *, pose_relation: str = "trans_part", align: str = "none",
        n_align: int | None = None) -> PoseErrors:
    """Absolute pose error (evo ``evo_ape``) of corresponding trajectories.

    ``trans_part`` is ``|p_ref - p_est|`` (metres); the other relations use ``E_i = P_i^-1 Q_i``
    as evo does.  evo's default alignment is ``none``, and so is this one's.
    """
    if pose_relation not in POSE_RELATIONS:
        raise DataError(f"pose relation must be one of {POSE_RELATIONS}, got {pose_relation!r}")
    aligned, alignment = align_estimate(reference, estimate, method=align, n_align=n_align)
    ref = reference.as_se3()
    if pose_relation == "trans_part":
        errors = np.linalg.norm(ref.positions - aligned.positions, axis=1)
    else:
        errors = _relation_errors(se3_inverse(aligned.poses) @ ref.poses, pose_relation)
    return PoseErrors(metric="ape", pose_relation=pose_relation, unit=relation_unit(pose_relation),
                      timestamps=ref.timestamps.copy(), errors=errors, stats=ErrorStats.from_errors(errors),
                      alignment=alignment, reference=ref, aligned=aligned)


def rpe(reference: Trajectory, estimate: Trajectory, *, pose_relation: str = "trans_part", delta: float = 1,
        delta_unit: str = "f", all_pairs: bool = False, pairs_from: str = "estimate", align: str = "none",
        n_align: int | None = None) -> PoseErrors:
    """Relative pose error (evo ``evo_rpe``) of corresponding trajectories.

    Parameters
    ----------
    delta, delta_unit
        Pairs ``delta`` frames (``f``), metres travelled (``m``) or seconds (``s``) apart.  Without
        ``all_pairs`` the pairs are consecutive segments from the first pose (evo's rule); with it
        a pair starts at every pose and ends at the first pose at least ``delta`` later (evo's
        all-pairs rule in metres, nearest within a tolerance, differs).
    pairs_from
        ``"estimate"`` (evo's default) or ``"reference"``: whose path or clock measures ``delta``.
    align, n_align
        The alignment applied first (only ``sim3``'s scale changes an RPE).
    """
    if delta_unit not in DELTA_UNIT_NAMES:
        raise DataError(f"delta unit must be one of {sorted(DELTA_UNIT_NAMES)}, got {delta_unit!r}")
    if pairs_from not in ("estimate", "reference"):
        raise DataError(f"pairs_from must be 'estimate' or 'reference', got {pairs_from!r}")
    if pose_relation not in POSE_RELATIONS:
        raise DataError(f"pose relation must be one of {POSE_RELATIONS}, got {pose_relation!r}")
    aligned, alignment = align_estimate(reference, estimate, method=align, n_align=n_align)
    ref = reference.as_se3()
    unit = DELTA_UNIT_NAMES[delta_unit]
    pairs = delta_pairs(aligned if pairs_from == "estimate" else ref, delta, unit, all_pairs)
    if len(pairs) == 0:
        raise DataError(f"no pose pairs {delta} {unit} apart in a trajectory of {len(ref)} poses "
                        f"(duration {ref.duration:.6g} s, length {ref.path_length():.6g} m)")
    Q, P = ref.poses, aligned.poses
    i, j = pairs[:, 0], pairs[:, 1]
    E = se3_inverse(se3_inverse(Q[i]) @ Q[j]) @ (se3_inverse(P[i]) @ P[j])
    errors = _relation_errors(E, pose_relation)
    return PoseErrors(metric="rpe", pose_relation=pose_relation, unit=relation_unit(pose_relation),
                      timestamps=ref.timestamps[j].copy(), errors=errors, stats=ErrorStats.from_errors(errors),
                      alignment=alignment, reference=ref, aligned=aligned, pairs=pairs)
