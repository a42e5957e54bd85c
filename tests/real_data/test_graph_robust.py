"""Robust loop closures: kernels, seeded false closures on M3500, all-correct closures kept."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.geometry.se2 import se2_from_xytheta
from posekit.graph.init_chain import chain_initialize, fill_missing_poses
from posekit.graph.metrics import loop_closure_precision_recall, pose_graph_ate
from posekit.graph.outliers import add_false_loop_closures
from posekit.graph.robust import DCS, Cauchy, Huber, MaxMixture, RobustOptions, Switchable, robust_optimize
from posekit.graph.solver import SolverOptions, optimize
from posekit.io.g2o import read_g2o

M3500 = "posegraph/manhattan_M3500/manhattanOlson3500_g2o.g2o"


@pytest.mark.parametrize("kernel", [Huber(1.345), Cauchy(2.0), DCS(1.5), Switchable(3.0)])
def test_kernel_weight_is_the_derivative_of_rho(kernel):
    s = np.linspace(0.01, 50, 400)
    h = 1e-6
    numeric = (kernel.rho(s + h) - kernel.rho(s - h)) / (2 * h)
    np.testing.assert_allclose(kernel.weight(s), numeric, rtol=1e-5, atol=1e-8)
    assert np.allclose(kernel.rho(s[:1] * 0), 0.0)


def test_max_mixture_picks_the_more_likely_component():
    mm = MaxMixture(null_weight=1e-3, null_scale=1e-6, dof=3)
    threshold = mm.offset / (1 - 1e-6)
    assert mm.weight(np.array([threshold * 0.99]))[0] == 1.0
    assert mm.weight(np.array([threshold * 1.01]))[0] == 1e-6
    assert 40 < threshold < 70  # -2 log(1e-3) - 3 log(1e-6) = 55.3


def test_false_closure_generator_is_seeded(shared_data):
    graph = read_g2o(shared_data(M3500))
    a, out_a = add_false_loop_closures(graph, 0.3, rng=np.random.default_rng(5))
    b, out_b = add_false_loop_closures(graph, 0.3, rng=np.random.default_rng(5))
    assert np.array_equal(out_a, out_b)
    assert out_a.sum() == round(0.3 * 2099) and np.array_equal(a.edges, b.edges)
    assert np.all(np.abs(np.diff(a.ids[a.edges[out_a]], axis=1)) >= 10)
    assert a.is_loop[out_a].all()


@pytest.mark.parametrize("method", ["dcs", "switchable"])
def test_m3500_with_false_closures_recovers_the_clean_solution(shared_data, method):
    graph = read_g2o(shared_data(M3500))
    truth = se2_from_xytheta(np.loadtxt(shared_data(
        "posegraph/manhattan_M3500/manhattanOlson3500_nodes_groundTruth.dat")))
    clean_ate = pose_graph_ate(optimize(graph).graph, truth)["rmse"]
    noisy, is_outlier = add_false_loop_closures(graph, 0.1, rng=np.random.default_rng(1))
    noisy = noisy.with_poses(chain_initialize(noisy.subset_edges(~noisy.is_loop)))
    plain = optimize(noisy, SolverOptions(max_iterations=10))
    assert pose_graph_ate(plain.graph, truth)["rmse"] > 5 * clean_ate  # the outliers do break L2
    robust = robust_optimize(noisy, RobustOptions(method=method))
    pr = loop_closure_precision_recall(noisy, robust.accepted, ~is_outlier)
    assert pr["precision"] == 1.0 and pr["recall"] == 1.0
    assert pose_graph_ate(robust.result.graph, truth)["rmse"] <= 1.05 * clean_ate


@pytest.mark.parametrize("rel, optimum", [("ring/ring.g2o", 11.163), ("ringCity/ringCity.g2o", 262.818)])
def test_ring_and_ringcity_keep_every_correct_closure(shared_data, rel, optimum):
    from posekit.graph.init_lago import lago_initialize

    graph = read_g2o(shared_data("posegraph/" + rel))  # SOURCES.md: all closures are correct
    odometry = graph.with_poses(chain_initialize(graph.subset_edges(~graph.is_loop)))
    gnc = robust_optimize(odometry, RobustOptions(method="gnc"))
    assert gnc.accepted.all()
    assert gnc.result.chi2_final == pytest.approx(optimum, rel=1e-3)
    # the kernels judge closures by their current error: they need a start inside the basin
    lago = graph.with_poses(lago_initialize(graph))
    for method in ("dcs", "switchable", "max-mixture"):
        result = robust_optimize(lago, RobustOptions(method=method, init="given"))
        assert result.accepted[graph.is_loop].all(), method
        # the kernels re-weight the closures, so the plain chi2 sits slightly above the L2 optimum
        assert optimum <= result.result.chi2_final * (1 + 1e-4) <= optimum * 1.05, method


def _m3500_with_false_closures(shared_data, fraction, seed):
    graph = read_g2o(shared_data(M3500))
    noisy, is_outlier = add_false_loop_closures(graph, fraction, rng=np.random.default_rng(seed))
    return graph, noisy.with_poses(chain_initialize(noisy.subset_edges(~noisy.is_loop))), is_outlier


def test_pairwise_consistency_separates_closure_groups_from_random_false_ones(shared_data):
    from posekit.graph.consistency import pairwise_loop_support

    _, noisy, is_outlier = _m3500_with_false_closures(shared_data, 0.5, 1)
    support = pairwise_loop_support(noisy, noisy.poses, window=5)
    true = noisy.is_loop & ~is_outlier
    assert support[~noisy.is_loop].sum() == 0
    assert (support[true] > 0).mean() > 0.75  # measured 1668 / 2099
    assert (support[is_outlier] > 0).sum() <= 10  # measured 4 / 1050


@pytest.mark.parametrize("method", ["gnc", "max-mixture", "dcs", "switchable"])
def test_every_method_from_odometry_on_m3500_with_half_false_closures(shared_data, method):
    graph, noisy, is_outlier = _m3500_with_false_closures(shared_data, 0.5, 2)
    truth = se2_from_xytheta(np.loadtxt(shared_data(
        "posegraph/manhattan_M3500/manhattanOlson3500_nodes_groundTruth.dat")))
    clean_ate = pose_graph_ate(optimize(graph).graph, truth)["rmse"]
    robust = robust_optimize(noisy, RobustOptions(method=method))  # default init: consistent seed
    pr = loop_closure_precision_recall(noisy, robust.accepted, ~is_outlier)
    # one of the 1,050 false closures (seed 2) happens to agree with the map: s = 0.06 at the optimum
    assert pr["precision"] >= 0.999 and pr["recall"] == 1.0
    assert robust.chi2_inliers == pytest.approx(146.077, rel=1e-3)  # SOURCES.md optimum (+ that one edge)
    assert pose_graph_ate(robust.result.graph, truth)["rmse"] <= 1.05 * clean_ate


def test_gnc_from_plain_odometry_falls_into_a_local_minimum(shared_data):
    # the reason for the consistent seed: from odometry, GNC's convex start lets the 1,050 false
    # closures drag the estimate out of the basin (and every single-edge kernel can drop the
    # ~110 correct closures that close M3500's longest loop, see posekit.graph.consistency)
    _, noisy, _ = _m3500_with_false_closures(shared_data, 0.5, 1)
    given = robust_optimize(noisy, RobustOptions(method="gnc", init="given"))
    assert given.chi2_inliers > 1.2 * 146.077


def test_kitti00_real_closures_at_the_075_detector_setting(shared_data):
    base = "posegraph/kitti_robust_lc/00/"
    graph = read_g2o(shared_data(base + "kitti_00_alpha_0.75.g2o"))
    truth = fill_missing_poses(read_g2o(shared_data(base + "kitti_00_GT.g2o"))).poses  # file: edges only
    pairs = np.loadtxt(shared_data(base + "kitti_00_alpha_0.75_GT_LC.txt"), dtype=np.int64).reshape(-1, 2)
    key = set(map(tuple, pairs.tolist())) | set(map(tuple, pairs[:, ::-1].tolist()))
    correct = np.array([tuple(e) in key for e in graph.ids[graph.edges].tolist()]) & graph.is_loop
    assert graph.is_loop.sum() == 231 and correct.sum() == 129
    start = graph.with_poses(chain_initialize(graph.subset_edges(~graph.is_loop)))
    reference = optimize(start.subset_edges(~graph.is_loop | correct))  # odometry + the correct closures
    reference_ate = pose_graph_ate(reference.graph, truth)["rmse"]  # 2.085 m
    # xi = 1e3: KITTI's closure information is large (1/sigma_theta^2 = 2.9e5), so the switch prior
    # must be too; with xi = 1e4 the false closure 4540 -> 100 (12.5 m off) keeps its switch at 0.985
    robust = robust_optimize(start, RobustOptions(method="switchable", switch_prior=1e3))
    pr = loop_closure_precision_recall(graph, robust.accepted, correct)
    assert pr["precision"] == 1.0 and pr["recall"] == 1.0
    assert pose_graph_ate(robust.result.graph, truth)["rmse"] <= 1.02 * reference_ate  # measured 0.999x
