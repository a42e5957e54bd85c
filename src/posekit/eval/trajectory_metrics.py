"""Trajectory error metrics: ATE (with Umeyama alignment), RPE and the Kümmerle relation metric.

All metrics compare an *estimate* against a *reference* and never modify either.  Errors are
split into a translational part (metres) and a rotational part (radians, the angle of the
error rotation).  Statistics (:class:`ErrorStats`) follow evo: rmse, mean, median, std (population),
min, max, sse.

- :func:`umeyama_alignment` -- least-squares rigid or similarity transform between two point
  sets (Umeyama 1991, "Least-squares estimation of transformation parameters between two
  point patterns", with the reflection correction ``S = diag(1, ..., det(U) det(V))``).
- :func:`absolute_trajectory_error` -- per-pose error after aligning the estimate with
  ``"none"``, ``"se2"`` (rotation about z and xy translation), ``"se3"`` or ``"sim3"`` (with scale).
- :func:`relative_pose_error` -- error of relative motions over a delta in frames, metres
  (travelled along the reference) or seconds.
- :func:`relation_error` -- Kümmerle et al. 2009, "On measuring the accuracy of SLAM
  algorithms": given relations ``(t1, t2, T_1_2)`` (the true relative pose from the pose at
  ``t1`` to the one at ``t2``), the error of the estimate's relative poses
  ``(T_1_2^ref)^-1 (T_w1^-1 T_w2)``; the paper reports mean and std of the absolute and squared
  translational and rotational errors.

The trajectories passed to ATE/RPE must already correspond pose by pose (same length), e.g.
from :meth:`posekit.types.trajectory.Trajectory.associate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import DataError
from posekit.geometry.euler import matrix_from_euler_zyx
from posekit.geometry.se2 import se2_from_xytheta, se2_inverse
from posekit.geometry.se3 import se3_from_rotation_translation, se3_inverse
from posekit.geometry.so2 import angle_from_so2
from posekit.geometry.so3 import so3_log
from posekit.types.trajectory import Trajectory

__all__ = [
    "Alignment",
    "AteResult",
    "ErrorStats",
    "RelationResult",
    "RpeResult",
    "absolute_trajectory_error",
    "align_trajectory",
    "delta_pairs",
    "relation_error",
    "relative_pose_error",
    "umeyama_alignment",
]

ALIGNMENTS = ("none", "se2", "se3", "sim3")
DELTA_UNITS = ("frames", "meters", "seconds")


@dataclass(frozen=True)
class ErrorStats:
    """Summary statistics of ``n`` non-negative errors."""

    n: int
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float

    @classmethod
    def from_errors(cls, errors: ArrayLike) -> ErrorStats:
        e = np.asarray(errors, dtype=np.float64).reshape(-1)
        if e.size == 0:
            raise DataError("no errors to summarise")
        sse = float(np.sum(e * e))
        return cls(n=int(e.size), rmse=float(np.sqrt(sse / e.size)), mean=float(e.mean()),
                   median=float(np.median(e)), std=float(e.std()), min=float(e.min()), max=float(e.max()),
                   sse=sse)

    def as_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in ("n", "rmse", "mean", "median", "std", "min", "max", "sse")}


@dataclass(frozen=True)
class Alignment:
    """A similarity ``x_ref = scale * rotation @ x_est + translation``.

    Attributes
    ----------
    method
        One of ``"none"``, ``"se2"``, ``"se3"``, ``"sim3"``.
    rotation
        ``(d, d)`` rotation (d = 2 for SE(2) trajectories, else 3).
    translation
        ``(d,)`` metres.
    scale
        1 unless ``method == "sim3"``.
    """

    method: str
    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    scale: float = 1.0

    @property
    def matrix(self) -> NDArray[np.float64]:
        """``(d+1, d+1)`` homogeneous similarity ``T_ref_est`` (scale in the rotation block)."""
        d = len(self.translation)
        M = np.eye(d + 1)
        M[:d, :d] = self.scale * self.rotation
        M[:d, d] = self.translation
        return M

    def apply(self, trajectory: Trajectory) -> Trajectory:
        """Poses ``T_ref_body``: rotation ``R @ R_i``, position ``s R p_i + t``."""
        d = trajectory.dim
        if len(self.translation) != d:
            raise DataError(f"a {len(self.translation)}-D alignment cannot move a {d}-D trajectory")
        T = np.array(trajectory.poses)
        T[:, :d, :d] = self.rotation @ T[:, :d, :d]
        T[:, :d, d] = self.scale * T[:, :d, d] @ self.rotation.T + self.translation
        return Trajectory(trajectory.timestamps, T)


def umeyama_alignment(source: ArrayLike, target: ArrayLike, *, with_scale: bool = False
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Least-squares ``(R, t, s)`` with ``target ≈ s R source + t``.

    Parameters
    ----------
    source, target
        ``(N, d)`` corresponding points (d = 2 or 3), metres.
    with_scale
        Also estimate the scale ``s`` (else ``s = 1``).

    Returns
    -------
    (R, t, s)
        ``(d, d)`` proper rotation, ``(d,)`` translation, scale.  For collinear points the
        rotation about the line is not unique; one minimiser is returned.

    Raises
    ------
    DataError
        Shapes differ, fewer than 1 point, non-finite values, or ``with_scale`` on coincident
        source points.
    """
    x = np.asarray(source, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] not in (2, 3):
        raise DataError(f"source and target must both be (N, 2) or (N, 3), got {x.shape} and {y.shape}")
    if len(x) == 0:
        raise DataError("umeyama_alignment needs at least one point pair")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise DataError("umeyama_alignment got NaN or Inf points")
    d = x.shape[1]
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma = yc.T @ xc / len(x)
    U, D, Vt = np.linalg.svd(sigma)
    S = np.eye(d)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    scale = 1.0
    if with_scale:
        var_x = float(np.mean(np.sum(xc * xc, axis=1)))
        if var_x <= 1e-300:
            raise DataError("cannot estimate a scale: all source points coincide")
        scale = float(np.sum(D * np.diag(S)) / var_x)
    t = my - scale * R @ mx
    return R, t, scale


def _check_pair(reference: Trajectory, estimate: Trajectory) -> tuple[Trajectory, Trajectory]:
    if len(reference) != len(estimate):
        raise DataError(f"reference has {len(reference)} poses but estimate {len(estimate)}: associate them "
                        "first (Trajectory.associate)")
    if len(reference) == 0:
        raise DataError("empty trajectories")
    if reference.is_se2 != estimate.is_se2:
        return reference.as_se3(), estimate.as_se3()
    return reference, estimate


def align_trajectory(estimate: Trajectory, reference: Trajectory, *, method: str = "se3",
                     n_align: int | None = None) -> tuple[Trajectory, Alignment]:
    """Align ``estimate`` to ``reference`` by Umeyama on positions (a new trajectory is returned).

    Parameters
    ----------
    method
        ``"none"``, ``"se2"`` (yaw and xy only; z untouched), ``"se3"`` or ``"sim3"``.  On
        SE(2) trajectories ``"se3"`` is the planar rigid alignment and ``"sim3"`` the planar
        similarity.
    n_align
        Use only the first ``n_align`` pose pairs to estimate the alignment (all by default).
    """
    if method not in ALIGNMENTS:
        raise DataError(f"alignment method must be one of {ALIGNMENTS}, got {method!r}")
    reference, estimate = _check_pair(reference, estimate)
    d = estimate.dim
    if method == "none":
        return estimate, Alignment("none", np.eye(d), np.zeros(d))
    n = len(estimate) if n_align is None else int(n_align)
    if not 1 <= n <= len(estimate):
        raise DataError(f"n_align must be in [1, {len(estimate)}], got {n_align}")
    p_est, p_ref = estimate.positions[:n], reference.positions[:n]
    if method == "se2" and d == 3:
        R2, t2, _ = umeyama_alignment(p_est[:, :2], p_ref[:, :2])
        R = np.eye(3)
        R[:2, :2] = R2
        alignment = Alignment("se2", R, np.array([t2[0], t2[1], 0.0]))
    else:
        R, t, s = umeyama_alignment(p_est, p_ref, with_scale=method == "sim3")
        alignment = Alignment(method, R, t, s)
    return alignment.apply(estimate), alignment


def _rotation_angles(R: NDArray[np.float64]) -> NDArray[np.float64]:
    if R.shape[-1] == 2:
        return np.abs(angle_from_so2(R))
    return np.linalg.norm(so3_log(R), axis=-1)


def _inverse(T: NDArray[np.float64]) -> NDArray[np.float64]:
    return se2_inverse(T) if T.shape[-1] == 3 else se3_inverse(T)


@dataclass(frozen=True, kw_only=True)
class AteResult:
    """Absolute trajectory error.

    Attributes
    ----------
    translation_errors
        ``(N,)`` ``|p_ref - p_est_aligned|`` in metres.
    rotation_errors
        ``(N,)`` angle of ``R_ref^T R_est_aligned`` in radians.
    translation, rotation
        Their statistics (metres, radians).
    alignment
        The alignment applied to the estimate.
    aligned
        The aligned estimate.
    """

    translation_errors: NDArray[np.float64]
    rotation_errors: NDArray[np.float64]
    translation: ErrorStats
    rotation: ErrorStats
    alignment: Alignment
    aligned: Trajectory


def absolute_trajectory_error(reference: Trajectory, estimate: Trajectory, *, align: str = "se3",
                              n_align: int | None = None) -> AteResult:
    """ATE of ``estimate`` (pose-by-pose corresponding to ``reference``) after alignment.

    Parameters
    ----------
    reference, estimate
        Trajectories of equal length whose poses correspond (associate them first).
    align
        ``"none"``, ``"se2"``, ``"se3"`` (default) or ``"sim3"``; see :func:`align_trajectory`.
    n_align
        Estimate the alignment from the first ``n_align`` pairs only.
    """
    reference, estimate = _check_pair(reference, estimate)
    aligned, alignment = align_trajectory(estimate, reference, method=align, n_align=n_align)
    trans = np.linalg.norm(reference.positions - aligned.positions, axis=1)
    rot = _rotation_angles(np.swapaxes(reference.rotations, 1, 2) @ aligned.rotations)
    return AteResult(translation_errors=trans, rotation_errors=rot, translation=ErrorStats.from_errors(trans),
                     rotation=ErrorStats.from_errors(rot), alignment=alignment, aligned=aligned)


def delta_pairs(reference: Trajectory, delta: float, unit: str, all_pairs: bool) -> NDArray[np.intp]:
    """``(P, 2)`` index pairs ``(i, j)`` whose ``j`` lies ``delta`` ``unit`` (``"frames"``,
    ``"meters"`` or ``"seconds"``) after ``i``; ``reference`` is the trajectory whose path/time
    defines the deltas; ``all_pairs``: from every ``i``, else from every ``delta`` only."""
    n = len(reference)
    if unit == "frames":
        step = int(delta)
        if step != delta or step < 1:
            raise DataError(f"a delta in frames must be a positive integer, got {delta}")
        if all_pairs:
            i = np.arange(0, n - step)
            return np.column_stack([i, i + step])
        ids = np.arange(0, n, step)
        return np.column_stack([ids[:-1], ids[1:]])
    if delta <= 0:
        raise DataError(f"delta must be positive, got {delta} {unit}")
    key = reference.distances() if unit == "meters" else reference.timestamps - reference.timestamps[0]
    # for each i the first j with key[j] - key[i] >= delta
    j_of_i = np.searchsorted(key, key + delta * (1 - 1e-12), side="left")
    if all_pairs:
        i = np.flatnonzero(j_of_i < n)
        return np.column_stack([i, j_of_i[i]])
    out: list[tuple[int, int]] = []
    first = 0
    while first < n and j_of_i[first] < n:
        out.append((first, int(j_of_i[first])))
        first = int(j_of_i[first])
    return np.asarray(out, dtype=np.intp).reshape(-1, 2)


@dataclass(frozen=True, kw_only=True)
class RpeResult:
    """Relative pose error over pose pairs ``(i, j)``.

    Attributes
    ----------
    pairs
        ``(K, 2)`` index pairs used.
    translation_errors, rotation_errors
        ``(K,)`` metres and radians of ``(Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (Q reference, P estimate).
    translation, rotation
        Their statistics.
    """

    pairs: NDArray[np.intp]
    translation_errors: NDArray[np.float64]
    rotation_errors: NDArray[np.float64]
    translation: ErrorStats
    rotation: ErrorStats
    delta: float
    delta_unit: str


def _relative_errors(ref_rel: NDArray[np.float64], est_rel: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    E = _inverse(ref_rel) @ est_rel
    d = E.shape[-1] - 1
    return np.linalg.norm(E[:, :d, d], axis=1), _rotation_angles(E[:, :d, :d])


def relative_pose_error(reference: Trajectory, estimate: Trajectory, *, delta: float = 1,
                        delta_unit: str = "frames", all_pairs: bool = False,
                        pairs_from: str = "reference") -> RpeResult:
    """RPE between corresponding trajectories (no alignment needed: it is invariant to it).

    Parameters
    ----------
    delta, delta_unit
        Pair poses ``delta`` frames apart, or the first pose at least ``delta`` metres
        (travelled along the reference) or seconds later.
    all_pairs
        Start a pair at every pose; otherwise pairs are consecutive, non-overlapping segments.
    pairs_from
        ``"reference"`` (default, as the KITTI devkit: distances along the ground truth) or
        ``"estimate"`` (evo's default) trajectory defines the metre/second deltas.
    """
    if delta_unit not in DELTA_UNITS:
        raise DataError(f"delta_unit must be one of {DELTA_UNITS}, got {delta_unit!r}")
    if pairs_from not in ("reference", "estimate"):
        raise DataError(f"pairs_from must be 'reference' or 'estimate', got {pairs_from!r}")
    reference, estimate = _check_pair(reference, estimate)
    pairs = delta_pairs(reference if pairs_from == "reference" else estimate, delta, delta_unit, all_pairs)
    if len(pairs) == 0:
        raise DataError(f"no pose pairs {delta} {delta_unit} apart in a trajectory of {len(reference)} poses "
                        f"(duration {reference.duration:.6g} s, length {reference.path_length():.6g} m)")
    Q, P = reference.poses, estimate.poses
    i, j = pairs[:, 0], pairs[:, 1]
    trans, rot = _relative_errors(_inverse(Q[i]) @ Q[j], _inverse(P[i]) @ P[j])
    return RpeResult(pairs=pairs, translation_errors=trans, rotation_errors=rot,
                     translation=ErrorStats.from_errors(trans), rotation=ErrorStats.from_errors(rot),
                     delta=float(delta), delta_unit=delta_unit)


@dataclass(frozen=True, kw_only=True)
class RelationResult:
    """Kümmerle relation metric.

    Attributes
    ----------
    translation_errors, rotation_errors
        ``(K,)`` per used relation, metres and radians.
    translation, rotation
        Statistics of the absolute errors (the paper's "abs" columns: mean, std).
    translation_squared, rotation_squared
        Statistics of the squared errors (m², rad²; the paper's "sqr" columns).
    used
        ``(K,)`` indices into the given relations that were evaluated.
    skipped
        Indices of relations without matching poses (only with ``missing="skip"``).
    """

    translation_errors: NDArray[np.float64]
    rotation_errors: NDArray[np.float64]
    translation: ErrorStats
    rotation: ErrorStats
    translation_squared: ErrorStats
    rotation_squared: ErrorStats
    used: NDArray[np.intp]
    skipped: NDArray[np.intp]


def _lift(T: NDArray[np.float64]) -> NDArray[np.float64]:
    if T.shape[-1] == 4:
        return T
    out = np.zeros(T.shape[:-2] + (4, 4))
    out[..., :2, :2] = T[..., :2, :2]
    out[..., :2, 3] = T[..., :2, 2]
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    return out


def _nearest(times: NDArray[np.float64], query: NDArray[np.float64]
             ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    k = np.searchsorted(times, query)
    lo = np.clip(k - 1, 0, len(times) - 1)
    hi = np.clip(k, 0, len(times) - 1)
    pick = np.where(np.abs(times[hi] - query) < np.abs(times[lo] - query), hi, lo)
    return pick, np.abs(times[pick] - query)


def _relation_triples(relations: Any) -> list[tuple[float, float, NDArray[np.float64]]]:
    """``(t1, t2, T_1_2)`` triples from a sequence of triples or a PoseRelations-like object."""
    if all(hasattr(relations, name) for name in ("t1", "t2", "translation", "rpy")):
        t1, t2 = np.asarray(relations.t1, dtype=np.float64), np.asarray(relations.t2, dtype=np.float64)
        xyz = np.asarray(relations.translation, dtype=np.float64)
        rpy = np.asarray(relations.rpy, dtype=np.float64)
        if np.all(xyz[:, 2] == 0) and np.all(rpy[:, :2] == 0):
            T = se2_from_xytheta(np.column_stack([xyz[:, :2], rpy[:, 2]]))
        else:  # roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)
            T = se3_from_rotation_translation(matrix_from_euler_zyx(rpy[:, 0], rpy[:, 1], rpy[:, 2]), xyz)
        return [(float(a), float(b), M) for a, b, M in zip(t1, t2, T)]
    return [(float(r[0]), float(r[1]), np.asarray(r[2], dtype=np.float64)) for r in relations]


def relation_error(trajectory: Trajectory, relations: Sequence[tuple[float, float, ArrayLike]] | Any, *,
                   max_difference: float = 1e-3, missing: str = "error") -> RelationResult:
    """Kümmerle et al. (2009) metric of a SLAM trajectory against reference relations.

    Parameters
    ----------
    trajectory
        The estimate ``T_world_body`` (SE(2) or SE(3)).
    relations
        ``(t1, t2, T_1_2)``: times (seconds) and the reference relative pose ``(3, 3)`` or
        ``(4, 4)`` from the pose at ``t1`` to the one at ``t2`` (``T_w1^-1 T_w2``).  Planar and
        spatial inputs may be mixed (planar ones are lifted).  A
        :class:`posekit.types.laserlog.PoseRelations` (``t1 t2 x y z roll pitch yaw``, as read
        by :func:`posekit.io.relations.read_relations`) is accepted too: relations with
        ``z = roll = pitch = 0`` everywhere are planar, otherwise ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    max_difference
        A relation time matches the trajectory pose nearest to it within this many seconds.
    missing
        ``"error"`` (default): a relation without matching poses raises DataError;
        ``"skip"``: it is left out and listed in :attr:`RelationResult.skipped`.
    """
    if missing not in ("error", "skip"):
        raise DataError(f"missing must be 'error' or 'skip', got {missing!r}")
    triples = _relation_triples(relations)
    if len(triples) == 0:
        raise DataError("no relations given")
    if len(trajectory) == 0:
        raise DataError("empty trajectory")
    t1 = np.array([r[0] for r in triples])
    t2 = np.array([r[1] for r in triples])
    rel = [r[2] for r in triples]
    for k, T in enumerate(rel):
        if T.shape not in ((3, 3), (4, 4)) or not np.all(np.isfinite(T)):
            raise DataError(f"relation {k} must be a finite (3, 3) or (4, 4) pose, got shape {T.shape}")
    planar = all(T.shape == (3, 3) for T in rel) and trajectory.is_se2
    ref = np.stack(rel) if planar else np.stack([_lift(T) for T in rel])
    poses = trajectory.poses if planar else trajectory.as_se3().poses
    i1, d1 = _nearest(trajectory.timestamps, t1)
    i2, d2 = _nearest(trajectory.timestamps, t2)
    ok = (d1 <= max_difference) & (d2 <= max_difference)
    skipped = np.flatnonzero(~ok)
    if skipped.size and missing == "error":
        k = int(skipped[0])
        raise DataError(f"{skipped.size} of {len(triples)} relations have no trajectory pose within "
                        f"{max_difference} s; first: relation {k} (t1 = {t1[k]!r}, t2 = {t2[k]!r}); "
                        "pass missing='skip' to leave them out")
    used = np.flatnonzero(ok)
    if used.size == 0:
        raise DataError(f"none of the {len(triples)} relations matches trajectory poses within "
                        f"{max_difference} s")
    est_rel = _inverse(poses[i1[used]]) @ poses[i2[used]]
    trans, rot = _relative_errors(ref[used], est_rel)
    return RelationResult(translation_errors=trans, rotation_errors=rot,
                          translation=ErrorStats.from_errors(trans), rotation=ErrorStats.from_errors(rot),
                          translation_squared=ErrorStats.from_errors(trans ** 2),
                          rotation_squared=ErrorStats.from_errors(rot ** 2), used=used, skipped=skipped)
