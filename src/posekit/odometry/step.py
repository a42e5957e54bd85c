"""The decision taken for every scan: accept the match, fuse it with odometry, or fall back.

Shared by scan-to-scan and scan-to-local-map odometry.  A registration is *rejected* (and the
odometry prediction used for that scan) when

* it raised :class:`~posekit.errors.DataError` (e.g. too few valid points);
* it did not converge (``IcpResult.converged`` is false: max iterations, too few pairs, low
  fitness ...);
* its fitness is below ``failure.min_fitness``;
* it lands farther from the odometry prediction than ``failure.max_correction_*`` (a false
  minimum: the wheels do not slip by metres between two scans);
* it lands farther than ``failure.large_correction_*`` with fewer inliers than
  ``failure.large_correction_min_fitness`` (a large correction needs a good fit).

Every rejection is reported with its reason in :class:`~posekit.odometry.result.StepDiagnostics`.

Wheel odometry sometimes stalls and then jumps (the MIT CSAIL log repeats the same odometry pose
for several scans while the robot turns, then reports 85° at once).  When the match from the
odometry guess is rejected, :func:`match_with_fallbacks` tries the constant-velocity guess (the
last matched motion, :class:`ConstantVelocity`), gated against its own prediction; a recovered
match says so in its reason.  Wheels can also report the wrong motion outright (FR079, scans
1404-1425: forward while the scans show the robot backing up), and ICP from that guess may
settle in a false minimum inside the gate; so when the two guesses are more than
``failure.compare_*`` apart both are registered and the fitter match is kept.  (A standstill
guess was tried too and dropped: on CSAIL it accepted false minima within the gate during fast
turns.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se2 import xytheta_between, xytheta_compose, xytheta_from_se2
from posekit.odometry.config import OdometryConfig
from posekit.odometry.fused import fuse_increments, relative_covariance_from_icp
from posekit.odometry.motion_model import odometry_increment_covariance
from posekit.registration import Target, icp_2d
from posekit.registration.result import IcpResult

__all__ = ["ConstantVelocity", "StepOutcome", "decide", "match_with_fallbacks", "register"]


@dataclass(frozen=True, kw_only=True)
class StepOutcome:
    """The pose chosen for one scan and why."""

    pose: np.ndarray  # (3,) world pose [x, y, θ]
    accepted: bool
    status: str
    reason: str
    correction_translation: float = float("nan")
    correction_rotation: float = float("nan")
    omega: float = float("nan")


def register(points: np.ndarray, target: Target, T_init: np.ndarray, config: OdometryConfig) -> IcpResult:
    """ICP with a limit-cycle check.

    Point-to-line ICP on real scans sometimes ends in a 2-cycle: two correspondence sets that
    map into each other, the pose alternating between two points a fraction of a millimetre
    apart, until ``max_iterations``.  When a registration stops at the iteration limit, two
    more iterations (``failure.cycle_iterations``) are run from its result; if they come back within
    ``failure.cycle_translation`` / ``failure.cycle_rotation`` the result is accepted as
    converged and its reason says so.
    """
    result = icp_2d(points, target, T_init, config.icp)
    if result.converged or not result.reason.startswith("max_iterations") or config.failure.cycle_translation <= 0:
        return result
    icp = config.icp
    again = icp_2d(points, target, result.T_target_source,
                   replace(icp, convergence=replace(icp.convergence, max_iterations=config.failure.cycle_iterations)))
    diff = xytheta_between(xytheta_from_se2(result.T_target_source), xytheta_from_se2(again.T_target_source))
    dt, dr = float(np.hypot(diff[0], diff[1])), float(abs(diff[2]))
    if (dt <= config.failure.cycle_translation and dr <= config.failure.cycle_rotation
            and again.fitness >= icp.convergence.min_fitness):
        return replace(again, converged=True, iterations=result.iterations + again.iterations,
                       reason=f"converged: limit cycle of {dt * 1000:.2f} mm / {np.degrees(dr):.3f} deg "
                              f"after {result.iterations} iterations")
    return result


def decide(
    prev_pose: np.ndarray,
    increment_odom: np.ndarray,
    result: IcpResult | None,
    error: str | None,
    T_target_result_pose: np.ndarray | None,
    T_target_prev: np.ndarray | None,
    config: OdometryConfig,
) -> StepOutcome:
    """Choose the pose of the current scan.

    Parameters
    ----------
    prev_pose
        ``(3,)`` world pose of the previous scan.
    increment_odom
        ``(3,)`` predicted motion (odometry, or constant velocity) in the previous scan's frame.
    result
        The registration, or ``None`` when it could not run (then ``error`` says why).
    T_target_result_pose
        ``result.T_target_source`` mapped to world: ``(3, 3)`` of the ICP pose (world frame).
    T_target_prev
        ``(3, 3)`` of the previous pose in the registration's target frame (``None`` when the
        target frame is the previous scan's frame, scan-to-scan).
    """
    predicted = xytheta_compose(prev_pose, increment_odom)
    if result is None:
        return StepOutcome(pose=predicted, accepted=False, status="skipped", reason=error or "registration did not run")
    if T_target_result_pose is None:
        raise DataError("decide: a registration result needs its world pose T_target_result_pose, got None")
    icp_pose = xytheta_from_se2(T_target_result_pose)
    corr = xytheta_between(predicted, icp_pose)
    dt, dr = float(np.hypot(corr[0], corr[1])), float(abs(corr[2]))
    fail = config.failure
    reason = ""
    if not result.converged:
        reason = f"not converged: {result.reason}"
    elif result.fitness < fail.min_fitness:
        reason = f"low fitness: {result.fitness:.2f} < {fail.min_fitness}"
    elif dt > fail.max_correction_translation or dr > fail.max_correction_rotation:
        reason = (f"correction exceeds gate: {dt:.3f} m / {np.degrees(dr):.1f} deg from odometry "
                  f"(limits {fail.max_correction_translation} m / {np.degrees(fail.max_correction_rotation):.1f} deg)")
    elif ((dt > fail.large_correction_translation or dr > fail.large_correction_rotation)
          and result.fitness < fail.large_correction_min_fitness):
        reason = (f"large correction with low fitness: {dt:.3f} m / {np.degrees(dr):.1f} deg from the guess "
                  f"with fitness {result.fitness:.2f} < {fail.large_correction_min_fitness}")
    if reason:
        return StepOutcome(pose=predicted, accepted=False, status="failed", reason=reason, correction_translation=dt,
                           correction_rotation=dr)
    if config.fusion == "none" or result.covariance is None:
        return StepOutcome(pose=icp_pose, accepted=True, status="matched", reason="", correction_translation=dt,
                           correction_rotation=dr)
    # CI fusion of the two relative motions, in the previous scan's frame
    z_icp = xytheta_between(prev_pose, icp_pose)
    P_icp = relative_covariance_from_icp(result.covariance, result.T_target_source, T_target_prev)
    P_icp = P_icp + np.diag([1e-10, 1e-10, 1e-12])  # keep it positive definite
    P_odom = odometry_increment_covariance(increment_odom, config.motion_noise)
    z, _, omega = fuse_increments(z_icp, P_icp, increment_odom, P_odom, config.ci_method)
    return StepOutcome(pose=xytheta_compose(prev_pose, z), accepted=True, status="fused", reason="",
                       correction_translation=dt, correction_rotation=dr, omega=omega)


Attempt = Callable[[np.ndarray], tuple[IcpResult | None, str | None, np.ndarray | None]]


class ConstantVelocity:
    """The constant-velocity guess, remembered from *matched* scans only.

    A rejected scan takes the odometry prediction; had its motion become the next constant-velocity
    guess, one bad odometry stretch (FR079 reports forward motion for scans 1404-1425 while the
    scans show the robot backing up) would spoil the fallback as well and every later scan would
    start further off.  Instead the motion of the last matched scan is kept and, for the local
    map, extrapolated from the last matched *pose* over the scans since (at most ``max_gap``).
    """

    def __init__(self, max_gap: int = 10) -> None:
        self.max_gap = max_gap
        self.motion: np.ndarray | None = None  # (3,) per-scan motion of the last matched scans
        self._pose: np.ndarray | None = None  # last matched pose
        self._since = 0  # scans since it

    def increment(self, prev_pose: np.ndarray) -> np.ndarray | None:
        """The guessed motion from ``prev_pose`` (3,) to the current scan, or ``None``."""
        if self.motion is None or self._pose is None or self._since > self.max_gap:
            return None
        p = self._pose
        for _ in range(self._since + 1):
            p = xytheta_compose(p, self.motion)
        return xytheta_between(prev_pose, p)

    def update(self, prev_pose: np.ndarray | None, pose: np.ndarray, matched: bool) -> None:
        """Record the scan's outcome (``prev_pose`` ``None`` for the first scan)."""
        if not matched:
            self._since += 1
            return
        if prev_pose is not None and self._pose is not None:
            # after a gap, the mean motion per scan since the last match (small-motion average)
            self.motion = xytheta_between(self._pose, pose) / (self._since + 1)
        self._pose = np.array(pose, dtype=np.float64)
        self._since = 0


def match_with_fallbacks(prev_pose: np.ndarray, increment_odom: np.ndarray, increment_cv: np.ndarray | None,
                         attempt: Attempt, T_target_prev: np.ndarray | None,
                         config: OdometryConfig) -> tuple[StepOutcome, IcpResult | None]:
    """Register from the odometry guess, then (if rejected) from the constant-velocity guess.

    Parameters
    ----------
    attempt
        ``attempt(increment) -> (result, error, T_world_pose)``: one registration from the
        guess ``prev_pose ⊕ increment``.
    increment_cv
        The constant-velocity guess of the motion from ``prev_pose`` (:class:`ConstantVelocity`),
        or ``None``.

    Returns
    -------
    The accepted outcome (or the odometry guess's rejection when every guess failed) and its
    registration result.
    """
    fail = config.failure
    guesses = [("odometry", np.asarray(increment_odom, dtype=np.float64))]
    if fail.retry_guesses:
        for name, g in (("constant-velocity", increment_cv),):
            if g is None:
                continue
            if all(np.hypot(*(g - other)[:2]) > fail.distinct_guess_translation
                   or abs(g[2] - other[2]) > fail.distinct_guess_rotation for _, other in guesses):
                guesses.append((name, np.asarray(g, dtype=np.float64)))
    compare = len(guesses) > 1 and (np.hypot(*(guesses[1][1] - guesses[0][1])[:2]) > fail.compare_translation
                                    or abs(guesses[1][1][2] - guesses[0][1][2]) > fail.compare_rotation)
    first: tuple[StepOutcome, IcpResult | None] | None = None
    best: tuple[StepOutcome, IcpResult | None] | None = None
    for name, inc in guesses:
        result, error, T_world = attempt(inc)
        outcome = decide(prev_pose, inc, result, error, T_world, T_target_prev, config)
        if outcome.accepted:
            if first is not None and not first[0].accepted:
                outcome = replace(outcome, reason=f"matched from the {name} guess; the odometry guess failed "
                                                  f"({first[0].reason})")
            elif first is not None and result is not None and first[1] is not None:
                if result.fitness <= first[1].fitness:
                    return first
                outcome = replace(outcome, reason=f"matched from the {name} guess (fitness {result.fitness:.2f} "
                                                  f"against {first[1].fitness:.2f} from the odometry guess)")
            if not compare or name != "odometry":
                return outcome, result
            best = (outcome, result)
        if first is None:
            first = (outcome, result)
        if result is None:  # nothing to register (too few points, no map): no guess helps
            break
    if best is not None:
        return best
    assert first is not None
    return first
