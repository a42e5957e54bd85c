"""What laser odometry returns: poses, and per-scan diagnostics saying what happened."""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields

import numpy as np

from posekit.types.trajectory import Trajectory

__all__ = ["STATUS", "OdometryResult", "StepDiagnostics"]

#: Per-scan status values: ``first`` (the first scan: the origin), ``matched`` (ICP accepted),
#: ``fused`` (ICP accepted and fused with odometry by CI), ``failed`` (ICP rejected: the
#: odometry prediction was used; ``reason`` says why), ``skipped`` (the scan could not be matched
#: at all, e.g. all readings invalid: the odometry prediction was used).
log = logging.getLogger(__name__)

STATUS = ("first", "matched", "fused", "failed", "skipped")


@dataclass(frozen=True, kw_only=True)
class StepDiagnostics:
    """One scan's record.

    Attributes
    ----------
    index, time
        Scan index in the input and its time stamp (s).
    status, reason
        See :data:`STATUS`; ``reason`` is empty for accepted matches.
    x, y, theta
        Estimated pose (m, m, rad) in the odometry frame of the first scan.
    valid_points
        Valid readings in the scan.
    fitness, rmse, n_pairs, iterations
        From the registration (NaN / 0 when none ran).
    correction_translation, correction_rotation
        Distance (m) / angle (rad) between the ICP pose and the odometry prediction.
    omega
        CI weight of the ICP estimate (NaN without fusion).
    map_points, map_scans
        Size of the local map after this scan (scan-to-map) or of the previous scan.
    inserted
        Whether this scan entered the local map (or became the new reference scan).
    icp_seconds
        Wall time of the registration.
    """

    index: int
    time: float
    status: str
    reason: str
    x: float
    y: float
    theta: float
    valid_points: int
    fitness: float = float("nan")
    rmse: float = float("nan")
    n_pairs: int = 0
    iterations: int = 0
    correction_translation: float = float("nan")
    correction_rotation: float = float("nan")
    omega: float = float("nan")
    map_points: int = 0
    map_scans: int = 0
    inserted: bool = False
    icp_seconds: float = 0.0

    @classmethod
    def of_step(cls, index: int, time_s: float, outcome, pose, n_valid: int, result, *, map_points: int,
                map_scans: int, inserted: bool, icp_seconds: float) -> StepDiagnostics:
        """The record of one odometry step: the matching ``outcome`` (status, reason, corrections,
        CI weight), the new ``pose`` ``[x, y, θ]`` and the registration ``result`` (or ``None``)."""
        return cls(index=index, time=time_s, status=outcome.status, reason=outcome.reason, x=pose[0], y=pose[1],
                   theta=pose[2], valid_points=n_valid,
                   fitness=result.fitness if result is not None else float("nan"),
                   rmse=result.rmse if result is not None else float("nan"),
                   n_pairs=result.n_pairs if result is not None else 0,
                   iterations=result.iterations if result is not None else 0,
                   correction_translation=outcome.correction_translation,
                   correction_rotation=outcome.correction_rotation, omega=outcome.omega,
                   map_points=map_points, map_scans=map_scans, inserted=inserted, icp_seconds=icp_seconds)

    @classmethod
    def first_scan(cls, index: int, time_s: float, pose: np.ndarray, n_valid: int, min_valid_points: int, *,
                   map_points: int, map_scans: int, inserted: bool) -> StepDiagnostics:
        """The record of the first scan (the origin ``pose``); its reason says when it had fewer than
        ``min_valid_points`` valid points (and so did not become the reference)."""
        reason = "" if inserted else f"too few valid points: {n_valid} < {min_valid_points}"
        return cls(index=index, time=time_s, status="first", reason=reason, x=pose[0], y=pose[1], theta=pose[2],
                   valid_points=n_valid, map_points=map_points, map_scans=map_scans, inserted=inserted)

    @classmethod
    def columns(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def row(self) -> list:
        return [getattr(self, name) for name in self.columns()]


@dataclass(frozen=True, kw_only=True)
class OdometryResult:
    """Laser odometry over a sequence of scans.

    Attributes
    ----------
    times
        ``(N,)`` scan times (s).
    poses_xytheta
        ``(N, 3)`` estimated laser poses ``[x, y, θ]`` in the frame of the first scan's
        odometry pose (the first pose equals the first odometry pose, or the origin).
    steps
        One :class:`StepDiagnostics` per scan.
    """

    times: np.ndarray
    poses_xytheta: np.ndarray
    steps: tuple[StepDiagnostics, ...]

    def counts(self) -> dict[str, int]:
        """``{status: number of scans}``."""
        out = {s: 0 for s in STATUS}
        for step in self.steps:
            out[step.status] += 1
        return out

    def failure_reasons(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for step in self.steps:
            if step.status in ("failed", "skipped"):
                key = step.reason.split(":")[0]
                out[key] = out.get(key, 0) + 1
        return out

    def trajectory(self) -> Trajectory:
        """The poses as an SE(2) :class:`~posekit.types.trajectory.Trajectory`.

        A trajectory needs strictly increasing times; CARMEN scan stamps (``ipc_ts``) are not
        always in order (the Intel log has scans stamped earlier than the one before), so the
        poses are sorted by time (stable) and a pose whose time repeats the previous one is
        dropped, with a log message giving the count.
        """
        order = np.argsort(self.times, kind="stable")
        times = self.times[order]
        keep = np.concatenate(([True], np.diff(times) > 0))
        if not (keep.all() and np.array_equal(order, np.arange(len(order)))):
            log.info("scan times not strictly increasing: sorted %d poses, dropped %d repeated time(s)",
                     len(order), int((~keep).sum()))
        return Trajectory.from_xytheta(times[keep], self.poses_xytheta[order][keep])
