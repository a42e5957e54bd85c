"""Timestamped trajectories: ``N`` poses ``T_world_body`` in SE(2) or SE(3).

A :class:`Trajectory` holds ``timestamps`` ``(N,)`` (float64 seconds, strictly increasing) and
``poses`` ``(N, 4, 4)`` (SE(3)) or ``(N, 3, 3)`` (SE(2)), each mapping body coordinates into the
world frame.  Both arrays are copied and made read-only, so a trajectory never changes under a
caller's feet, and every operation returns a new one.

Validation on construction rejects, with a :class:`~posekit.errors.DataError` naming the index:
non-finite timestamps or poses, timestamps that do not increase, rotation blocks that are not
orthonormal with determinant +1 (tolerance :data:`ROTATION_TOLERANCE`, loose enough for the six
significant digits of KITTI files), and bottom rows other than ``[0, ..., 0, 1]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.errors import DataError
from posekit.geometry.quaternion import (
    matrix_from_quaternion_wxyz,
    matrix_from_quaternion_xyzw,
    quaternion_slerp_wxyz,
    quaternion_wxyz_from_matrix,
    quaternion_xyzw_from_matrix,
)
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.geometry.so2 import wrap_angle

__all__ = ["ROTATION_TOLERANCE", "Trajectory", "TrajectoryIndex", "associate"]

#: What :meth:`Trajectory.__getitem__` accepts: a position, a slice, positions or a boolean mask.
TrajectoryIndex: TypeAlias = (
    int | np.integer[Any] | slice | Sequence[int] | NDArray[np.integer[Any]] | NDArray[np.bool_]
)

#: Largest accepted ``max |R^T R - I|`` and ``|det R - 1|`` for a pose's rotation block.
ROTATION_TOLERANCE = 1e-4


def _validate(timestamps: NDArray[np.float64], poses: NDArray[np.float64]) -> None:
    n = len(timestamps)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 3)):
        raise DataError(f"poses must have shape (N, 4, 4) or (N, 3, 3), got {poses.shape}")
    if timestamps.ndim != 1 or len(poses) != n:
        raise DataError(f"timestamps must have shape (N,) with N = {len(poses)} poses, "
                        f"got {timestamps.shape}")
    bad = np.flatnonzero(~np.isfinite(timestamps))
    if bad.size:
        raise DataError(f"timestamp {bad[0]} is not finite ({timestamps[bad[0]]})")
    bad = np.flatnonzero(~np.all(np.isfinite(poses.reshape(n, -1)), axis=1))
    if bad.size:
        raise DataError(f"pose {bad[0]} (t = {timestamps[bad[0]]}) contains NaN or Inf")
    if n > 1:
        bad = np.flatnonzero(np.diff(timestamps) <= 0)
        if bad.size:
            i = bad[0] + 1
            raise DataError(f"timestamps must increase strictly: timestamp {i} ({timestamps[i]!r}) "
                            f"follows {timestamps[i - 1]!r}")
    d = poses.shape[1] - 1
    bottom = np.zeros(d + 1)
    bottom[d] = 1.0
    bad = np.flatnonzero(np.any(poses[:, d, :] != bottom, axis=1))
    if bad.size:
        raise DataError(f"pose {bad[0]} has bottom row {poses[bad[0], d].tolist()}, "
                        f"expected {bottom.tolist()}")
    R = poses[:, :d, :d]
    ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(d)).max(axis=(1, 2)) if n else np.zeros(0)
    det = np.linalg.det(R) if n else np.zeros(0)
    bad = np.flatnonzero((ortho > ROTATION_TOLERANCE) | (np.abs(det - 1.0) > ROTATION_TOLERANCE))
    if bad.size:
        i = bad[0]
        raise DataError(f"pose {i} (t = {timestamps[i]}) has a rotation block that is not a rotation "
                        f"(max |R^T R - I| = {ortho[i]:.3g}, det = {det[i]:.6g})")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timestamped poses ``T_world_body`` in SE(2) or SE(3).

    Parameters
    ----------
    timestamps
        ``(N,)`` seconds, strictly increasing.
    poses
        ``(N, 4, 4)`` SE(3) or ``(N, 3, 3)`` SE(2) homogeneous matrices ``T_world_body``
        (metres).
    """

    timestamps: NDArray[np.float64]
    poses: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.array(self.timestamps, dtype=np.float64, copy=True)
        T = np.array(self.poses, dtype=np.float64, copy=True)
        _validate(t, T)
        t.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "timestamps", t)
        object.__setattr__(self, "poses", T)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_xytheta(cls, timestamps: ArrayLike, xytheta: ArrayLike) -> Trajectory:
        """SE(2) trajectory from ``(N, 3)`` ``[x, y, theta]`` (metres, rad)."""
        xyt = np.asarray(xytheta, dtype=np.float64)
        if xyt.ndim != 2 or xyt.shape[1] != 3:
            raise DataError(f"xytheta must have shape (N, 3), got {xyt.shape}")
        if not np.all(np.isfinite(xyt)):
            i = int(np.flatnonzero(~np.all(np.isfinite(xyt), axis=1))[0])
            raise DataError(f"pose {i} contains NaN or Inf: {xyt[i].tolist()}")
        return cls(np.asarray(timestamps, dtype=np.float64), se2_from_xytheta(xyt))

    @classmethod
    def from_positions_quat_xyzw(cls, timestamps: ArrayLike, positions: ArrayLike,
                                 quat_xyzw: ArrayLike) -> Trajectory:
        """SE(3) trajectory from ``(N, 3)`` positions (metres) and ``(N, 4)`` ``[x, y, z, w]``."""
        q = np.asarray(quat_xyzw, dtype=np.float64)
        return cls._from_positions_rotations(timestamps, positions, q, matrix_from_quaternion_xyzw)

    @classmethod
    def from_positions_quat_wxyz(cls, timestamps: ArrayLike, positions: ArrayLike,
                                 quat_wxyz: ArrayLike) -> Trajectory:
        """SE(3) trajectory from ``(N, 3)`` positions (metres) and ``(N, 4)`` ``[w, x, y, z]``."""
        q = np.asarray(quat_wxyz, dtype=np.float64)
        return cls._from_positions_rotations(timestamps, positions, q, matrix_from_quaternion_wxyz)

    @classmethod
    def _from_positions_rotations(cls, timestamps: ArrayLike, positions: ArrayLike, q: NDArray[np.float64],
                                  to_matrix) -> Trajectory:
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise DataError(f"positions must have shape (N, 3), got {p.shape}")
        if q.shape != (len(p), 4):
            raise DataError(f"quaternions must have shape ({len(p)}, 4), got {q.shape}")
        finite = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(~finite | (norms < 1e-9))
        if bad.size:
            i = int(bad[0])
            raise DataError(f"pose {i} is invalid: position {p[i].tolist()}, quaternion {q[i].tolist()} "
                            "(NaN/Inf or zero quaternion)")
        T = np.zeros((len(p), 4, 4))
        T[:, :3, :3] = to_matrix(q)
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return cls(np.asarray(timestamps, dtype=np.float64), T)

    # --------------------------------------------------------------------- accessors

    def __repr__(self) -> str:  # one line, not the poses
        kind = "SE(2)" if self.is_se2 else "SE(3)"
        if len(self) == 0:
            return f"Trajectory(0 {kind} poses)"
        return (f"Trajectory({len(self)} {kind} poses, t=[{float(self.timestamps[0])!r}, {float(self.timestamps[-1])!r}] s, "
                f"path {self.path_length():.3f} m)")

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, index: TrajectoryIndex) -> Trajectory:
        """A sub-trajectory (an int gives a one-pose trajectory)."""
        if isinstance(index, (int, np.integer)):
            index = slice(int(index), int(index) + 1 if int(index) != -1 else None)
        return Trajectory(self.timestamps[index], self.poses[index])

    @property
    def is_se2(self) -> bool:
        """True for planar ``(N, 3, 3)`` poses."""
        return self.poses.shape[1] == 3

    @property
    def dim(self) -> int:
        """Spatial dimension: 2 (SE(2)) or 3 (SE(3))."""
        return 2 if self.is_se2 else 3

    @property
    def positions(self) -> NDArray[np.float64]:
        """``(N, 2)`` or ``(N, 3)`` body origins in the world frame (metres)."""
        d = self.dim
        return self.poses[:, :d, d].copy()

    @property
    def rotations(self) -> NDArray[np.float64]:
        """``(N, 2, 2)`` or ``(N, 3, 3)`` rotation blocks ``R_world_body``."""
        d = self.dim
        return self.poses[:, :d, :d].copy()

    def quat_xyzw(self) -> NDArray[np.float64]:
        """``(N, 4)`` canonical (w >= 0) ``[x, y, z, w]`` orientations (SE(2) is lifted)."""
        return quaternion_xyzw_from_matrix(self.as_se3().poses[:, :3, :3])

    def quat_wxyz(self) -> NDArray[np.float64]:
        """``(N, 4)`` canonical (w >= 0) ``[w, x, y, z]`` orientations (SE(2) is lifted)."""
        return quaternion_wxyz_from_matrix(self.as_se3().poses[:, :3, :3])

    def xytheta(self) -> NDArray[np.float64]:
        """``(N, 3)`` ``[x, y, theta]`` of an SE(2) trajectory (theta in [-pi, pi])."""
        if not self.is_se2:
            raise DataError("xytheta() needs an SE(2) trajectory; project an SE(3) one explicitly")
        return xytheta_from_se2(self.poses)

    def as_se3(self) -> Trajectory:
        """The same trajectory with SE(3) poses (an SE(2) pose becomes a rotation about z, z = 0)."""
        if not self.is_se2:
            return self
        T = np.zeros((len(self), 4, 4))
        T[:, :2, :2] = self.poses[:, :2, :2]
        T[:, :2, 3] = self.poses[:, :2, 2]
        T[:, 2, 2] = 1.0
        T[:, 3, 3] = 1.0
        return Trajectory(self.timestamps, T)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` in seconds (0 for fewer than two poses)."""
        return float(self.timestamps[-1] - self.timestamps[0]) if len(self) > 1 else 0.0

    def path_length(self) -> float:
        """Sum of distances between consecutive positions (metres)."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def distances(self) -> NDArray[np.float64]:
        """``(N,)`` cumulative path length from the first pose (metres)."""
        if len(self) == 0:
            return np.zeros(0)
        steps = np.linalg.norm(np.diff(self.positions, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def transformed(self, T_new_world: ArrayLike) -> Trajectory:
        """Poses expressed in another frame: ``T_new_body = T_new_world @ T_world_body``."""
        T = np.asarray(T_new_world, dtype=np.float64)
        if T.shape != self.poses.shape[1:]:
            raise DataError(f"T_new_world must have shape {self.poses.shape[1:]}, got {T.shape}")
        return Trajectory(self.timestamps, T @ self.poses)

    def with_timestamps(self, timestamps: ArrayLike) -> Trajectory:
        """The same poses with other timestamps."""
        return Trajectory(np.asarray(timestamps, dtype=np.float64), self.poses)

    def equals(self, other: Trajectory, *, atol: float = 1e-12) -> bool:
        """Same shape, and timestamps and poses equal within ``atol``."""
        return (self.poses.shape == other.poses.shape
                and np.allclose(self.timestamps, other.timestamps, rtol=0, atol=atol)
                and np.allclose(self.poses, other.poses, rtol=0, atol=atol))

    # ---------------------------------------------------------------- interpolation

    def interpolate(self, times: ArrayLike) -> Trajectory:
        """Poses at ``times`` (seconds, increasing, within ``[t[0], t[-1]]``).

        Positions are interpolated linearly, rotations by slerp (SE(3)) or along the shorter
        arc of the heading (SE(2)), between the two neighbouring poses.

        Raises
        ------
        DataError
            A time outside the trajectory's span (no extrapolation), or fewer than one pose.
        """
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        if len(self) == 0:
            raise DataError("cannot interpolate an empty trajectory")
        if t.size == 0:
            raise DataError("no times to interpolate at")
        outside = np.flatnonzero((t < self.timestamps[0]) | (t > self.timestamps[-1]) | ~np.isfinite(t))
        if outside.size:
            i = outside[0]
            raise DataError(f"time {i} ({t[i]!r}) lies outside the trajectory's span "
                            f"[{self.timestamps[0]!r}, {self.timestamps[-1]!r}]; no extrapolation")
        hi = np.clip(np.searchsorted(self.timestamps, t, side="right"), 1, max(len(self) - 1, 1))
        lo = hi - 1
        if len(self) == 1:
            return Trajectory(t, np.repeat(self.poses[:1], len(t), axis=0))
        t0, t1 = self.timestamps[lo], self.timestamps[hi]
        s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        p = self.positions
        pos = p[lo] + s[:, None] * (p[hi] - p[lo])
        if self.is_se2:
            theta = xytheta_from_se2(self.poses)[:, 2]
            dtheta = wrap_angle(theta[hi] - theta[lo])
            out = se2_from_xytheta(np.column_stack([pos, theta[lo] + s * dtheta]))
        else:
            q = quaternion_wxyz_from_matrix(self.poses[:, :3, :3])
            out = np.zeros((len(t), 4, 4))
            out[:, :3, :3] = matrix_from_quaternion_wxyz(quaternion_slerp_wxyz(q[lo], q[hi], s))
            out[:, :3, 3] = pos
            out[:, 3, 3] = 1.0
        # exact poses where a time hits a sample
        exact_lo = s == 0.0
        exact_hi = s == 1.0
        out[exact_lo] = self.poses[lo[exact_lo]]
        out[exact_hi] = self.poses[hi[exact_hi]]
        return Trajectory(t, out)

    # ------------------------------------------------------------------ association

    def associate(self, other: Trajectory, *, max_difference: float = 0.01,
                  offset: float = 0.0) -> tuple[Trajectory, Trajectory]:
        """Matched sub-trajectories of ``self`` and ``other`` (see :func:`associate`)."""
        i, j = associate(self.timestamps, other.timestamps, max_difference=max_difference, offset=offset)
        return self[i], other[j]


def associate(timestamps_a: ArrayLike, timestamps_b: ArrayLike, *, max_difference: float = 0.01,
              offset: float = 0.0) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pair timestamps of two increasing sequences, each used at most once.

    Candidate pairs are each stamp's nearest neighbours in the other sequence with
    ``|a - (b + offset)| <= max_difference``; they are accepted greedily from the smallest
    difference on (as in the TUM RGB-D ``associate.py``), and the result keeps time order.

    Parameters
    ----------
    timestamps_a, timestamps_b
        ``(N,)`` and ``(M,)`` increasing times (seconds).
    max_difference
        Largest accepted time difference (seconds).
    offset
        Added to ``timestamps_b`` before matching (seconds).

    Returns
    -------
    (ia, ib)
        Index arrays of equal length ``K``, both increasing.

    Raises
    ------
    DataError
        No pair lies within ``max_difference``.
    """
    a = np.asarray(timestamps_a, dtype=np.float64).reshape(-1)
    b = np.asarray(timestamps_b, dtype=np.float64).reshape(-1) + offset
    if max_difference < 0:
        raise DataError(f"max_difference must be >= 0, got {max_difference}")
    if a.size == 0 or b.size == 0:
        raise DataError("cannot associate an empty timestamp sequence")
    cand_a: list[NDArray[np.intp]] = []
    cand_b: list[NDArray[np.intp]] = []
    # nearest b for every a, and nearest a for every b (left and right neighbours)
    for src, dst, flip in ((a, b, False), (b, a, True)):
        k = np.searchsorted(dst, src)
        for nb in (np.clip(k - 1, 0, len(dst) - 1), np.clip(k, 0, len(dst) - 1)):
            idx_src = np.arange(len(src))
            if flip:
                cand_a.append(nb)
                cand_b.append(idx_src)
            else:
                cand_a.append(idx_src)
                cand_b.append(nb)
    ca = np.concatenate(cand_a)
    cb = np.concatenate(cand_b)
    diff = np.abs(a[ca] - b[cb])
    keep = diff <= max_difference
    ca, cb, diff = ca[keep], cb[keep], diff[keep]
    if ca.size == 0:
        raise DataError(f"found no matching timestamps within {max_difference} s: first sequence spans "
                        f"[{a[0]!r}, {a[-1]!r}], second (with offset {offset}) [{b[0]!r}, {b[-1]!r}]")
    order = np.lexsort((cb, ca, diff))
    used_a = np.zeros(len(a), dtype=bool)
    used_b = np.zeros(len(b), dtype=bool)
    pairs: list[tuple[int, int]] = []
    for ia, ib in zip(ca[order].tolist(), cb[order].tolist()):
        if not used_a[ia] and not used_b[ib]:
            used_a[ia] = used_b[ib] = True
            pairs.append((ia, ib))
    pairs.sort()
    out_a: list[int] = []
    out_b: list[int] = []
    for ia, ib in pairs:  # drop crossing pairs so that both index lists increase
        if not out_b or ib > out_b[-1]:
            out_a.append(ia)
            out_b.append(ib)
    return np.asarray(out_a, dtype=np.intp), np.asarray(out_b, dtype=np.intp)
