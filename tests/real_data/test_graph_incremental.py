"""Incremental optimisation reaches the batch optimum; metrics of known answers; the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.geometry.se2 import se2_from_xytheta
from posekit.graph.incremental import IncrementalOptimizer
from posekit.graph.metrics import g2o_chi2, pose_graph_ate, sesync_objective
from posekit.graph.solver import SolverOptions, optimize
from posekit.io.g2o import read_g2o


def test_incremental_reaches_the_batch_optimum(shared_data):
    graph = read_g2o(shared_data("posegraph/ring/ring.g2o"))
    inc = IncrementalOptimizer(2, SolverOptions(max_iterations=3))
    order = np.argsort(graph.ids)
    edge_last = np.max(graph.edges, axis=1)
    for step, n in enumerate(order):
        inc.add_node(int(graph.ids[n]), graph.poses[n] if step == 0 else None)
        for k in np.flatnonzero(edge_last == n):
            a, b = graph.edges[k]
            inc.add_edge(int(graph.ids[a]), int(graph.ids[b]), graph.measurements[k], graph.information[k])
        if step % 50 == 49:
            result = inc.optimize()
            assert result.iterations <= 3
    inc.options = SolverOptions(max_iterations=10)
    last = inc.optimize()  # the final batch closes the ring
    assert last.chi2_final == pytest.approx(11.163, rel=1e-3)
    final = optimize(inc.graph())
    assert final.iterations <= 2  # warm start: already at the batch optimum


def test_metrics_known_answers(shared_data):
    gt = read_g2o(shared_data("posegraph/ring/ring_groundtruth.g2o"))
    assert sesync_objective(gt) < 1e-6 and g2o_chi2(gt) < 1e-6  # file rounded to 6 decimals
    assert pose_graph_ate(gt, gt.poses)["rmse"] < 1e-9
    graph = read_g2o(shared_data("posegraph/manhattan_M3500/manhattanOlson3500_g2o.g2o"))
    truth = se2_from_xytheta(np.loadtxt(shared_data(
        "posegraph/manhattan_M3500/manhattanOlson3500_nodes_groundTruth.dat")))
    opt = optimize(graph).graph
    # measured with posekit (GN optimum, SE(2) alignment): 0.794 m; the odometry start is far worse
    assert pose_graph_ate(opt, truth)["rmse"] == pytest.approx(0.794, abs=0.01)
    assert pose_graph_ate(graph, truth)["rmse"] > 3.0
    # SE-Sync objective at the geodesic optimum, same value GTSAM's optimum scores (notes 2.6): 209.56
    assert sesync_objective(opt) == pytest.approx(209.56, rel=1e-3)


def test_cli_optimize_writes_graph_and_plot(shared_data, tmp_path, capsys):
    from posekit.cli.main import main

    out = tmp_path / "ring_opt.g2o"
    assert main(["optimize", str(shared_data("posegraph/ring/ring.g2o")), "-o", str(tmp_path), "--write", str(out),
                 "--init", "lago"]) == 0
    assert out.exists() and (tmp_path / "optimize/latest/before_after.png").stat().st_size > 10_000
    assert g2o_chi2(read_g2o(out)) == pytest.approx(11.163, rel=1e-3)
    text = capsys.readouterr().out
    assert "rejected loop closures" in text and "11.16" in text
