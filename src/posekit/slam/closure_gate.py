"""Online acceptance of verified loop closures: the innovation gate and confirmation by agreement.

A max-mixture kernel judges a closure by its error at the *current* estimate.  That is right for
a closure that moves the graph a little, and wrong at the end of a long loop: after 100 m of
exploration the returning robot may be 1.5 m off, every correct closure then looks like an
outlier on its own (χ² ≈ 2,500 against the null component's switch point of 76), the back-end
rejects it and the rest of the run is never pulled back onto the map (intel, the last three
minutes: 180 Kümmerle relations off by 1.4 m).

So a verified closure whose χ² at the current estimate (:func:`innovation_chi2`) stays below the
gate goes to the robust back-end at once, as before.  One above it is held as a *hypothesis*
(:class:`PendingClosure`) until a second, independently matched closure of a later keyframe agrees
with it (:func:`closure_disagreement`: the cycle ``Z_a O(q1, q2) Z_b⁻¹ O(p2, p1)`` of the two
closures and the current estimates between their ends is close to identity).  The second closure
must be matched from other scans (``q2 - q1`` more than the ``source_nodes`` keyframes joined to
the new scan), or one alias would confirm itself.  The pipeline also
searches where the hypothesis says the robot now is (:func:`predicted_pose`), so the confirming
closure is found while the estimate is still off.  Confirmed pairs enter the graph and are solved
without the kernel once (least squares pulls the graph into their basin), after which the
max-mixture judges them, and everything else, as usual.  A hypothesis that no later closure
confirms within ``confirm_nodes`` keyframes is dropped: one wrong closure costs more than ten
missed ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.geometry.se2 import se2_from_xytheta, se2_inverse, xytheta_from_se2

__all__ = ["PendingClosure", "closure_disagreement", "innovation_chi2", "predicted_pose"]


@dataclass(frozen=True, kw_only=True)
class PendingClosure:
    """A verified closure with a large correction, waiting for a second closure that agrees.

    Attributes
    ----------
    candidate, new
        Nodes ``(old, new)`` of the closure.
    T_candidate_new
        ``(3, 3)`` measured pose of the new node in the candidate's frame.
    information
        ``(3, 3)`` information of the closure edge.
    attempt
        Index of its :class:`~posekit.slam.pipeline.ClosureAttempt` (to record the verdict).
    chi2
        Its χ² at the estimate when it was verified.
    """

    candidate: int
    new: int
    T_candidate_new: np.ndarray
    information: np.ndarray
    attempt: int
    chi2: float


def _se2(xytheta: np.ndarray) -> np.ndarray:
    return se2_from_xytheta(np.asarray(xytheta, dtype=np.float64))


def innovation_chi2(candidate_xytheta: np.ndarray, new_xytheta: np.ndarray, T_candidate_new: np.ndarray,
                    information: np.ndarray) -> float:
    """χ² ``eᵀ Ω e`` of a closure at the current estimate.

    Parameters
    ----------
    candidate_xytheta, new_xytheta
        ``(3,)`` current estimates of the two nodes (world frame).
    T_candidate_new
        ``(3, 3)`` the closure's measurement.
    information
        ``(3, 3)`` its information ``Ω`` (in ``[x, y, θ]``).
    """
    T_est = se2_inverse(_se2(candidate_xytheta)) @ _se2(new_xytheta)
    e = xytheta_from_se2(se2_inverse(T_candidate_new) @ T_est)
    return float(e @ information @ e)


def predicted_pose(pending: PendingClosure, estimates: np.ndarray, node: int) -> np.ndarray:
    """``(3,)`` world pose of ``node`` if ``pending`` is right: ``X_p Z (E_q⁻¹ E_node)``.

    ``estimates`` ``(N, 3)`` are the current node estimates; the motion from the closure's new
    node ``q`` to ``node`` is taken from them (a few keyframes of odometry).
    """
    X_p = _se2(estimates[pending.candidate])
    O = se2_inverse(_se2(estimates[pending.new])) @ _se2(estimates[node])
    return xytheta_from_se2(X_p @ pending.T_candidate_new @ O)


def closure_disagreement(a: PendingClosure, candidate: int, new: int, T_candidate_new: np.ndarray,
                         estimates: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (rad) of the cycle of two closures; ``(0, 0)`` when they agree.

    The cycle is ``Z_a O(q1, q2) Z_b⁻¹ O(p2, p1)`` with ``a: p1 → q1``, ``b: p2 → q2`` and
    ``O(u, v) = E_u⁻¹ E_v`` from the current estimates ``(N, 3)``: between the two new nodes that
    is a short stretch of odometry, between the two old ones the (already consistent) old map.
    """
    E = [_se2(estimates[k]) for k in (a.new, new, candidate, a.candidate)]
    O_q = se2_inverse(E[0]) @ E[1]
    O_p = se2_inverse(E[2]) @ E[3]
    T = a.T_candidate_new @ O_q @ se2_inverse(T_candidate_new) @ O_p
    d = xytheta_from_se2(T)
    return float(np.hypot(d[0], d[1])), float(abs(d[2]))
