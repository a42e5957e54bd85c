"""The global initialisation of a pose graph by its dimension (LAGO in 2D, chordal relaxation in
3D), and the choice between it and the graph's own poses by their cost."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.graph.init_chordal import chordal_initialize
from posekit.graph.init_lago import lago_initialize
from posekit.graph.solver import evaluate_chi2
from posekit.types.posegraph import PoseGraph

__all__ = ["StartChoice", "choose_start", "global_initialize"]


def global_initialize(graph: PoseGraph) -> np.ndarray:
    """``(N, d+1, d+1)`` poses from LAGO (2D) or the chordal relaxation (3D)."""
    return lago_initialize(graph) if graph.dim == 2 else chordal_initialize(graph)


@dataclass(frozen=True)
class StartChoice:
    """Result of :func:`choose_start`: the start poses, whether they are the global ones, both costs
    (chi2 under the chosen residual) and the global poses (for a later restart)."""

    poses: np.ndarray
    is_global: bool
    file_chi2: float
    global_chi2: float
    global_poses: np.ndarray


def choose_start(graph: PoseGraph, *, se3_residual: str = "geodesic") -> StartChoice:
    """The graph's own poses or its global initialisation, whichever costs less."""
    global_poses = global_initialize(graph)
    file_cost = evaluate_chi2(graph, se3_residual=se3_residual)
    global_cost = evaluate_chi2(graph.with_poses(global_poses), se3_residual=se3_residual)
    use_global = global_cost < file_cost
    return StartChoice(global_poses if use_global else graph.poses, bool(use_global), file_cost, global_cost,
                       global_poses)
