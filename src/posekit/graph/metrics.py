"""Pose-graph metrics: g2o chi2, SE-Sync's objective, ATE against ground truth, loop verdicts.

SE-Sync's objective (Rosen et al., IJRR 2019) of poses ``(R_n, t_n)``::

    F = sum_k kappa_k ||R_j - R_i R_z||_F^2 + tau_k ||t_j - t_i - R_i t_z||^2

with ``tau = d / tr(Omega_tt^-1)`` and ``kappa = Omega_theta`` (2D) or
``3 / (2 tr(Omega_RR^-1))`` (3D).  It is the value SE-Sync's tables report for the global
optimum; posekit minimises the geodesic (g2o/GTSAM) cost, so F at posekit's optimum lies
slightly above SE-Sync's minimum.

ATE and RPE come from :mod:`posekit.eval.trajectory_metrics`; this module only wraps node
poses as trajectories (timestamps = node order).
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import absolute_trajectory_error
from posekit.graph.residuals_sesync import sesync_precisions
from posekit.graph.solver import evaluate_chi2
from posekit.types.posegraph import PoseGraph
from posekit.types.trajectory import Trajectory

__all__ = ["g2o_chi2", "loop_closure_precision_recall", "pose_graph_ate", "sesync_objective"]


def g2o_chi2(graph: PoseGraph, *, se3_residual: str = "geodesic") -> float:
    """``sum e^T Omega e`` at the graph's poses (g2o convention; GTSAM reports half)."""
    return evaluate_chi2(graph, se3_residual=se3_residual)


def sesync_objective(graph: PoseGraph) -> float:
    """SE-Sync's objective ``F`` at the graph's poses (see module docstring)."""
    d = graph.dim
    kappa, tau = sesync_precisions(graph)
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    R = graph.poses[:, :d, :d]
    t = graph.poses[:, :d, d]
    Rz = graph.measurements[:, :d, :d]
    tz = graph.measurements[:, :d, d]
    rot = R[j] - np.matmul(R[i], Rz)
    tr = t[j] - t[i] - np.einsum("mij,mj->mi", R[i], tz)
    return float(np.sum(kappa * np.sum(rot ** 2, axis=(1, 2))) + np.sum(tau * np.sum(tr ** 2, axis=1)))


def pose_graph_ate(estimate: PoseGraph | np.ndarray, reference: PoseGraph | np.ndarray, *,
                   align: bool = True) -> dict:
    """ATE of node poses against reference poses (same node order).

    Parameters
    ----------
    estimate, reference
        Graphs or ``(N, 3, 3)``/``(N, 4, 4)`` pose arrays.
    align
        Rigid alignment first (``se2`` in 2D, ``se3`` in 3D) or none.

    Returns
    -------
    dict
        ``rmse``, ``mean``, ``max`` translation error (m) and ``rotation_rmse`` (rad).
    """
    est = estimate.poses if isinstance(estimate, PoseGraph) else np.asarray(estimate)
    ref = reference.poses if isinstance(reference, PoseGraph) else np.asarray(reference)
    if est.shape != ref.shape:
        raise DataError(f"estimate has poses {est.shape}, reference {ref.shape}")
    stamps = np.arange(len(est), dtype=np.float64)
    dim = est.shape[-1] - 1
    mode = ("se2" if dim == 2 else "se3") if align else "none"
    ate = absolute_trajectory_error(Trajectory(stamps, ref), Trajectory(stamps, est), align=mode)
    return {"rmse": float(ate.translation.rmse), "mean": float(ate.translation.mean),
            "max": float(ate.translation.max), "rotation_rmse": float(ate.rotation.rmse)}


def loop_closure_precision_recall(graph: PoseGraph, accepted: np.ndarray, true_loops: np.ndarray) -> dict:
    """Precision and recall of the accepted loop closures.

    Parameters
    ----------
    accepted
        ``(M,)`` bool verdict per edge (odometry ignored).
    true_loops
        ``(M,)`` bool: the loop closures that are correct.
    """
    loops = graph.is_loop
    acc = accepted & loops
    tp = int(np.sum(acc & true_loops))
    fp = int(np.sum(acc & ~true_loops))
    fn = int(np.sum(~acc & loops & true_loops))
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    return {"precision": precision, "recall": recall, "true_positives": tp, "false_positives": fp,
            "false_negatives": fn, "proposed": int(loops.sum()), "correct": int(np.sum(loops & true_loops))}
