"""The Riemannian staircase (SE-Sync's saddle escape) and the Stiefel-product helpers it runs on."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.geometry.se2 import se2_from_xytheta, se2_inverse
from posekit.graph.certificate import (
    certificate_matrix,
    certify,
    data_matrix,
    dual_gap_test,
    negative_curvature,
    optimal_translations,
    stacked_poses,
)
from posekit.graph.metrics import sesync_objective
from posekit.graph.solver import SolverOptions, optimize
from posekit.graph.staircase import (
    CertificateOptions,
    StaircaseOptions,
    certify_or_restart,
    riemannian_staircase,
)
from posekit.graph.stiefel import lift, project_tangent, retract, round_to_rotations
from posekit.types.posegraph import PoseGraph

SESYNC = SolverOptions(se3_residual="sesync", max_iterations=300, rel_tol=1e-12)


def _ring(n: int = 40, noise: float = 0.05, seed: int = 0) -> PoseGraph:
    """A 2D ring of ``n`` poses, odometry and three loop closures, noisy measurements (truth as poses)."""
    rng = np.random.default_rng(seed)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    truth = se2_from_xytheta(np.c_[10 * np.cos(ang), 10 * np.sin(ang), ang + np.pi / 2])
    pairs = [(k, k + 1) for k in range(n - 1)] + [(n - 1, 0), (0, n // 2), (n // 4, 3 * n // 4)]
    meas = [se2_inverse(truth[i]) @ truth[j] @ se2_from_xytheta(rng.normal(0, [noise, noise, noise / 5]))
            for i, j in pairs]
    info = np.tile(np.diag([1 / noise**2, 1 / noise**2, 25 / noise**2]), (len(pairs), 1, 1))
    return PoseGraph(dim=2, ids=np.arange(n), poses=truth.copy(), edges=np.array(pairs), measurements=np.array(meas),
                     information=info, is_loop=np.array([abs(i - j) != 1 for i, j in pairs]))


def _local_minimum(g: PoseGraph, seed: int) -> PoseGraph:
    rng = np.random.default_rng(seed)
    bad = se2_from_xytheta(np.c_[rng.normal(0, 10, (g.num_nodes, 2)), rng.uniform(-np.pi, np.pi, g.num_nodes)])
    return optimize(g.with_poses(bad), SESYNC).graph


def test_stiefel_projection_retraction_and_rounding():
    rng = np.random.default_rng(1)
    n, d, r = 7, 3, 5
    Y = retract(rng.normal(size=(r, n * (d + 1))), np.zeros((r, n * (d + 1))), n, d)
    B = Y[:, n:].reshape(r, n, d).transpose(1, 0, 2)
    np.testing.assert_allclose(np.swapaxes(B, 1, 2) @ B, np.broadcast_to(np.eye(d), (n, d, d)), atol=1e-12)
    V = rng.normal(size=Y.shape)
    P = project_tangent(Y, V, n, d)
    np.testing.assert_allclose(project_tangent(Y, P, n, d), P, atol=1e-12)  # a projection
    assert abs(np.vdot(V - P, P)) < 1e-10  # orthogonal
    Pb = P[:, n:].reshape(r, n, d).transpose(1, 0, 2)
    np.testing.assert_allclose(np.swapaxes(B, 1, 2) @ Pb + np.swapaxes(Pb, 1, 2) @ B, 0, atol=1e-12)  # tangent
    np.testing.assert_array_equal(P[:, :n], V[:, :n])  # translations are free
    # a rank-d point embedded at rank r and rotated by an orthogonal Q rounds back to its rotations
    Rs = np.linalg.qr(rng.normal(size=(n, d, d)))[0]
    Rs *= np.sign(np.linalg.det(Rs))[:, None, None]  # det(-Q) = -det(Q) in 3D: now rotations
    t = rng.normal(size=(n, d))
    X = np.concatenate([t.T, np.transpose(Rs, (1, 0, 2)).reshape(d, -1)], axis=1)
    Q = np.linalg.qr(rng.normal(size=(r, r)))[0]
    t2, R2 = round_to_rotations(Q @ lift(X, r), n, d)
    # equal up to one global rotation G (SE-Sync's gauge): R2_i = G R_i
    G = R2[0] @ Rs[0].T
    np.testing.assert_allclose(R2, G @ Rs, atol=1e-10)
    np.testing.assert_allclose(t2, t @ G.T, atol=1e-10)
    assert np.linalg.det(G) == pytest.approx(1.0)


def test_negative_curvature_is_the_smallest_eigenpair():
    g = _ring()
    local = _local_minimum(g, 7)
    M = data_matrix(local)
    S = certificate_matrix(M, stacked_poses(local), local.num_nodes, 2)
    lam, v = negative_curvature(S, 1e-9)
    w = np.linalg.eigvalsh(S.toarray())
    assert lam == pytest.approx(w[0], rel=1e-5) and w[0] < -1e-3
    assert v is not None and v @ (S @ v) == pytest.approx(lam, rel=1e-9)


@pytest.mark.parametrize("seed", [7, 11])
def test_staircase_escapes_a_local_minimum_to_the_certified_optimum(seed):
    g = _ring()
    best = optimize(g, SESYNC).graph  # from the truth: the global optimum (certified)
    assert certify(best).certified
    local = _local_minimum(g, seed)
    assert sesync_objective(local) > 1.5 * sesync_objective(best) and not certify(local).certified
    out = riemannian_staircase(local)
    assert out.relaxation_certified and out.rank > 2
    assert out.objective == pytest.approx(sesync_objective(best), rel=1e-6)
    assert out.relaxation_objective == pytest.approx(sesync_objective(best), rel=1e-6)  # the relaxation is exact
    np.testing.assert_allclose(out.poses[0], local.poses[0], atol=1e-9)  # node 0 stays where it was
    polished = optimize(g.with_poses(out.poses), SESYNC).graph
    assert certify(polished).certified


def test_staircase_does_not_move_a_certified_optimum():
    g = _ring()
    best = optimize(g, SESYNC).graph
    out = riemannian_staircase(best)
    assert out.rank == 2 and out.relaxation_certified
    np.testing.assert_allclose(out.poses, best.poses, atol=1e-6)  # the same poses, the same frame
    assert out.objective == pytest.approx(sesync_objective(best), rel=1e-9)


def test_certify_or_restart_keeps_the_lower_cost_from_the_staircase():
    g = _ring()
    opts = SolverOptions(max_iterations=100)
    local_poses = _local_minimum(g, 7).poses
    stuck = optimize(g.with_poses(local_poses), opts)
    # the global start given is the local minimum itself: only the staircase can do better
    check = certify_or_restart(g, stuck, opts, global_poses=local_poses)
    assert check.source.startswith("staircase") and check.certificate.certified
    truth_start = optimize(g, opts)
    assert check.result is not None and check.result.chi2_final == pytest.approx(truth_start.chi2_final, rel=1e-6)
    assert check.result.chi2_final < 0.5 * stuck.chi2_final
    off = certify_or_restart(g, stuck, opts, global_poses=local_poses, staircase=False)
    assert off.result is None and not off.certificate.certified and off.staircase is None


def test_staircase_and_certify_share_one_dual_test():
    """"certified" means one thing: certify's verdict and margin are dual_gap_test's, which the
    staircase runs too; the staircase's options reach it."""
    g = _ring()
    best, local = optimize(g, SESYNC).graph, _local_minimum(g, 7)
    for graph in (best, local):
        M, n = data_matrix(graph), graph.num_nodes
        X = optimal_translations(M, stacked_poses(graph), n)
        ok, eps = dual_gap_test(certificate_matrix(M, X, n, 2), n, 2, float(np.trace(X @ (M @ X.T))),
                                float(np.abs(M.diagonal()).max()))
        cert = certify(graph, estimate=False)
        assert ok == cert.certified and eps == pytest.approx(cert.epsilon, rel=1e-9)
    assert certify(best).certified and not certify(local).certified
    stay = riemannian_staircase(local, StaircaseOptions(max_rank_steps=0))  # no rank step allowed
    assert stay.rank == 2 and not stay.relaxation_certified
    assert stay.objective > 1.5 * sesync_objective(best)
    opts = SolverOptions(max_iterations=100)
    strict = certify_or_restart(g, optimize(g, opts), opts, options=CertificateOptions(rel_gap=1e-6))
    assert strict.certificate.certified and strict.certificate.relative_gap == pytest.approx(1e-6, rel=1e-3)


def test_certificate_proves_a_lower_bound_on_the_optimum():
    g = _ring()
    best = optimize(g, SESYNC).graph
    cert = certify(best, estimate=False)
    assert cert.certified and cert.lower_bound <= cert.objective
    assert cert.relative_gap == pytest.approx(1e-4, rel=1e-6)  # the bound the test proves: rel_gap
    # no point has a lower SE-Sync cost than the bound: the local minimum, the truth, random poses
    rng = np.random.default_rng(5)
    for poses in (_local_minimum(g, 7).poses, g.poses,
                  se2_from_xytheta(np.c_[rng.normal(0, 10, (g.num_nodes, 2)), rng.uniform(-3, 3, g.num_nodes)])):
        assert sesync_objective(g.with_poses(poses)) >= cert.lower_bound
    # a stricter gap needs a smaller margin and still holds at this (converged) optimum
    strict = certify(best, estimate=False, rel_gap=1e-8)
    assert strict.certified and strict.epsilon < cert.epsilon
    assert strict.objective - strict.lower_bound == pytest.approx(1e-8 * strict.objective, rel=1e-3)


@pytest.mark.slow
def test_mit_killian_climbs_the_staircase_to_a_certified_optimum(shared_data, tmp_path):
    """MIT Killian (SOURCES.md: 770.66, "may be a local minimum"; g2o LM 526.3 in the reference
    notes): from the default command the staircase reaches rank 4, where the relaxation's optimum
    has rank 2 (exact), and the rounded poses lead to a certified chi2 of 41.163."""
    import json

    from posekit.cli.main import main

    path = shared_data("posegraph/mit_killian_pose_graph/MIT_carlone.g2o")
    assert main(["-q", "optimize", str(path), "-o", str(tmp_path), "--no-plot"]) == 0
    s = json.loads((tmp_path / "optimize" / "latest" / "metrics.json").read_text())
    assert s["certificate"]["certified"] and "staircase (rank" in s["global_optimum"]
    assert s["chi2_final"] == pytest.approx(41.163, rel=1e-4)  # measured 41.16327 (GN from the file: 770.668)
    assert s["certificate"]["sesync_objective"] == pytest.approx(61.154, rel=1e-4)  # F* of the isotropic problem


@pytest.mark.slow
def test_staircase_escapes_a_3d_local_minimum():
    """SE-Sync-style cube (8³ poses, σ_r 0.2): odometry chaining leads Gauss-Newton to χ² 8097
    (not certified); the staircase from there reaches the certified optimum, the one the chordal
    start finds (χ² 1505.29)."""
    from posekit.graph.init_chordal import chordal_initialize
    from posekit.sim.pose_graphs import grid_graph

    g, _ = grid_graph(8, 3, p_loop=0.3, sigma_t=0.1, sigma_r=0.2, seed=1)
    opts = SolverOptions(max_iterations=100)
    local = optimize(g, opts)
    polished = optimize(local.graph, SolverOptions(se3_residual="sesync", method="gn", max_iterations=10, rel_tol=1e-6))
    assert not certify(polished.graph, estimate=False).certified
    out = riemannian_staircase(polished.graph)
    assert out.relaxation_certified and out.rank >= 3
    assert np.allclose(np.linalg.det(out.poses[:, :3, :3]), 1.0)  # rotations, not reflections
    climbed = optimize(g.with_poses(out.poses), opts)
    best = optimize(g.with_poses(chordal_initialize(g)), opts)
    assert climbed.chi2_final == pytest.approx(best.chi2_final, rel=1e-6) and climbed.chi2_final < 0.2 * local.chi2_final
    again = optimize(climbed.graph, SolverOptions(se3_residual="sesync", method="gn", max_iterations=10, rel_tol=1e-6))
    assert certify(again.graph, estimate=False).certified
