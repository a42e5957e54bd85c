"""Pose-graph solver: Jacobians, reference optima on real/standard graphs, initialisation, gauge."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.graph.init_chain import fill_missing_poses
from posekit.graph.init_chordal import chordal_initialize
from posekit.graph.init_lago import lago_initialize
from posekit.graph.problem import GraphProblem
from posekit.graph.solver import SolverOptions, evaluate_chi2, optimize
from posekit.io.g2o import read_g2o
from posekit.types.posegraph import PoseGraph

PG = "posegraph/"
# Reference optima: ../shared/data/SOURCES.md (g2o chi2, pose 0 fixed, odometry/file start, GN).
REFERENCE = {
    "csail_pose_graph/csail.g2o": 38.956,
    "intel_pose_graph/intel_carlone_1728.g2o": 45.005,
    "manhattan_M3500/manhattanOlson3500_g2o.g2o": 146.077,
    "ring/ring.g2o": 11.163,
    "ringCity/ringCity.g2o": 262.818,
}


def _numeric_jacobian(problem, state, node, d, eps=1e-6):
    base = problem.residuals(state)
    cols = []
    for k in range(d):
        dx = np.zeros(problem.normal.size)
        step = np.zeros((problem.graph.num_nodes, d))
        step[node, k] = eps
        dx = step[problem.normal.free].reshape(-1)
        plus = problem.residuals(problem.retract(state, dx))
        step[node, k] = -eps
        minus = problem.residuals(problem.retract(state, step[problem.normal.free].reshape(-1)))
        cols.append((plus - minus) / (2 * eps))
    return np.stack(cols, axis=-1), base


def _random_graph(rng, dim, n=6):
    from posekit.geometry.se2 import se2_from_xytheta
    from posekit.geometry.so3 import so3_exp

    if dim == 2:
        poses = se2_from_xytheta(np.column_stack([rng.normal(size=(n, 2)) * 3, rng.uniform(-3, 3, n)]))
        meas = se2_from_xytheta(np.column_stack([rng.normal(size=(n - 1, 2)), rng.uniform(-3, 3, n - 1)]))
    else:
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, :3, :3] = so3_exp(rng.normal(size=(n, 3)))
        poses[:, :3, 3] = rng.normal(size=(n, 3)) * 3
        meas = np.tile(np.eye(4), (n - 1, 1, 1))
        meas[:, :3, :3] = so3_exp(rng.normal(size=(n - 1, 3)) * 0.5)
        meas[:, :3, 3] = rng.normal(size=(n - 1, 3))
    t = 3 if dim == 2 else 6
    edges = np.column_stack([np.arange(1, n), np.arange(0, n - 1)])  # j = i - 1: both orders exercised
    return PoseGraph(dim=dim, ids=np.arange(n), poses=poses, edges=edges, measurements=meas,
                     information=np.tile(np.eye(t), (n - 1, 1, 1)), is_loop=np.zeros(n - 1, bool),
                     fixed_nodes=[n - 1])


@pytest.mark.parametrize("dim, mode", [(2, "geodesic"), (3, "geodesic"), (3, "g2o"), (3, "boxminus"),
                                       (2, "sesync"), (3, "sesync")])
def test_analytic_jacobians_match_finite_differences(rng, dim, mode):
    graph = _random_graph(rng, dim)
    problem = GraphProblem(graph, se3_residual=mode)
    state = problem.initial_state()
    _, Ai, Aj = problem.residuals(state, jacobians=True)
    d = graph.tangent_dim
    for k, (i, j) in enumerate(graph.edges):
        num_i, _ = _numeric_jacobian(problem, state, i, d)
        num_j, _ = _numeric_jacobian(problem, state, j, d)
        if problem.fixed[i] is False or not problem.fixed[i]:
            np.testing.assert_allclose(Ai[k], num_i[k], atol=1e-6)
        if not problem.fixed[j]:
            np.testing.assert_allclose(Aj[k], num_j[k], atol=1e-6)


@pytest.mark.parametrize("rel", list(REFERENCE))
def test_reference_optima_gauss_newton(shared_data, rel):
    graph = read_g2o(shared_data(PG + rel))
    result = optimize(graph)
    assert result.converged
    assert result.chi2_final == pytest.approx(REFERENCE[rel], rel=1e-3)
    assert result.chi2_final < result.chi2_initial
    assert result.history[-1]["chi2"] == pytest.approx(result.chi2_final)


@pytest.mark.parametrize("method", ["lm", "dogleg"])
def test_lm_and_dogleg_reach_the_same_optimum(shared_data, method):
    for rel in ("intel_pose_graph/intel_carlone_1728.g2o", "ringCity/ringCity.g2o"):
        result = optimize(read_g2o(shared_data(PG + rel)), SolverOptions(method=method))
        assert result.chi2_final == pytest.approx(REFERENCE[rel], rel=1e-3)


def test_lago_starts_next_to_the_optimum(shared_data):
    graph = read_g2o(shared_data(PG + "manhattan_M3500/manhattanOlson3500_g2o.g2o"))
    init = graph.with_poses(lago_initialize(graph))
    assert evaluate_chi2(init) < 200.0 < evaluate_chi2(graph)  # file start: 69,143
    assert np.allclose(init.poses[0], graph.poses[0])  # same gauge as the optimiser
    result = optimize(init)
    assert result.iterations <= 3 and result.chi2_final == pytest.approx(146.077, rel=1e-3)


def test_ground_truth_graph_has_zero_cost(shared_data):
    graph = read_g2o(shared_data(PG + "ring/ring_groundtruth.g2o"))
    assert optimize(graph).chi2_final < 1e-9


def test_garage_3d_both_rotation_conventions(shared_data):
    graph = read_g2o(shared_data(PG + "parking_garage/parking-garage.g2o"))
    # GTSAM 4.3 LM reports error 0.634192 = chi2 / 2 (reference notes, section 2.6)
    geodesic = optimize(graph)
    assert geodesic.chi2_final == pytest.approx(2 * 0.634192, rel=1e-3)
    # g2o GN reports chi2 1.23868 with its quaternion-vector residual (same notes)
    g2o = optimize(graph, SolverOptions(se3_residual="g2o"))
    assert g2o.chi2_final == pytest.approx(1.23868, rel=1e-3)
    chordal = graph.with_poses(chordal_initialize(graph))
    assert evaluate_chi2(chordal) < 2.0 < evaluate_chi2(graph)
    assert optimize(chordal).chi2_final == pytest.approx(geodesic.chi2_final, rel=1e-4)


def test_disconnected_graph_is_rejected(rng):
    graph = _random_graph(rng, 2, n=6)
    keep = np.ones(graph.num_edges, bool)
    keep[2] = False  # cut the chain into two pieces
    cut = graph.subset_edges(keep)
    with pytest.raises(DataError, match="not connected: 2 components"):
        cut.check_connected("cut.g2o")
    with pytest.raises(DataError, match="nodes 0..2 .3.; nodes 3..5 .3."):
        optimize(cut)


def test_prior_fixes_the_gauge(rng):
    graph = _random_graph(rng, 3)
    from dataclasses import replace

    target = graph.poses[0].copy()
    target[:3, 3] += 1.0
    with_prior = replace(graph, fixed_nodes=np.zeros(0, np.int64), prior_nodes=[0], prior_poses=target[None],
                         prior_information=np.eye(6)[None] * 1e6)
    result = optimize(with_prior)
    assert np.allclose(result.graph.poses[0], target, atol=1e-5)
    assert result.chi2_final < 1e-8


@pytest.mark.parametrize("rel, published", [
    ("manhattan_M3500/manhattan_carlone_5453edges.g2o", 6.432e3),
    ("parking_garage/parking-garage.g2o", 1.263),
])
def test_sesync_objective_reaches_the_published_optimum(shared_data, rel, published):
    from posekit.graph.metrics import sesync_objective

    # Rosen et al., IJRR 2019, Tables 1-2 (globally optimal F, 4 significant digits)
    graph = fill_missing_poses(read_g2o(shared_data(PG + rel)))  # the 5453-edge file has no VERTEX lines
    geodesic = optimize(graph).graph
    assert sesync_objective(geodesic) > published * 1.002  # another objective's optimum
    result = optimize(geodesic, SolverOptions(se3_residual="sesync"))
    assert result.chi2_final == pytest.approx(sesync_objective(result.graph), rel=1e-9)
    assert result.chi2_final == pytest.approx(published, rel=1e-3)
