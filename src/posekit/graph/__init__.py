"""Pose-graph optimisation in SE(2) and SE(3).

Modules: ``residuals_se2``/``residuals_se3`` (batched residuals and analytic Jacobians),
``assembly`` (sparse normal equations), ``linear`` (sparse SPD solves), ``solver``
(Gauss-Newton, Levenberg-Marquardt, Powell's dog-leg), ``init_chain``/``init_lago``/
``init_chordal`` (initialisation), ``robust`` (robust loop closures), ``consistency``
(pairwise consistency of loop closures, for the robust start), ``incremental``, ``metrics`` and
``outliers`` (seeded false loop closures for experiments), ``certificate`` (SE-Sync's certificate
of global optimality) and ``staircase`` (SE-Sync's Riemannian staircase).

Examples
--------
>>> from posekit import graph, io
>>> g = io.read("M3500.g2o")                                     # doctest: +SKIP
>>> result = graph.optimize(g, graph.SolverOptions(method="lm"))  # doctest: +SKIP
"""

from posekit.graph.certificate import Certificate, certify
from posekit.graph.incremental import IncrementalOptimizer, replay_incremental
from posekit.graph.init_chain import chain_initialize, fill_missing_poses
from posekit.graph.init_chordal import chordal_initialize
from posekit.graph.init_global import StartChoice, choose_start, global_initialize
from posekit.graph.init_lago import lago_initialize
from posekit.graph.metrics import g2o_chi2, loop_closure_precision_recall, pose_graph_ate, sesync_objective
from posekit.graph.outliers import add_false_loop_closures
from posekit.graph.robust import (
    DCS,
    ROBUST_METHODS,
    Cauchy,
    Huber,
    MaxMixture,
    RobustMethod,
    RobustOptions,
    RobustResult,
    Switchable,
    robust_method,
    robust_optimize,
)
from posekit.graph.solver import OptimizeResult, SolverOptions, evaluate_chi2, optimize
from posekit.graph.staircase import (
    CertificateOptions,
    GlobalCheck,
    StaircaseOptions,
    StaircaseResult,
    certify_or_restart,
    riemannian_staircase,
)

__all__ = [
    "DCS",
    "ROBUST_METHODS",
    "Cauchy",
    "Certificate",
    "CertificateOptions",
    "GlobalCheck",
    "Huber",
    "IncrementalOptimizer",
    "MaxMixture",
    "OptimizeResult",
    "RobustMethod",
    "RobustOptions",
    "RobustResult",
    "SolverOptions",
    "StaircaseOptions",
    "StaircaseResult",
    "StartChoice",
    "Switchable",
    "add_false_loop_closures",
    "certify",
    "certify_or_restart",
    "chain_initialize",
    "choose_start",
    "chordal_initialize",
    "evaluate_chi2",
    "fill_missing_poses",
    "g2o_chi2",
    "global_initialize",
    "lago_initialize",
    "loop_closure_precision_recall",
    "optimize",
    "pose_graph_ate",
    "replay_incremental",
    "riemannian_staircase",
    "robust_method",
    "robust_optimize",
    "sesync_objective",
]
