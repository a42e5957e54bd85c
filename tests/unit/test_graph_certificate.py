"""Global-optimality certificate (SE-Sync's dual certificate) and degenerate information in g2o files."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from posekit.errors import FormatError
from posekit.geometry.se2 import se2_from_xytheta, se2_inverse
from posekit.graph.certificate import certify, data_matrix
from posekit.graph.metrics import sesync_objective
from posekit.graph.solver import SolverOptions, optimize
from posekit.io.g2o import read_g2o, write_g2o
from posekit.types.posegraph import PoseGraph


def _ring(n: int = 40, noise: float = 0.05, seed: int = 0) -> PoseGraph:
    """A 2D ring of ``n`` poses with odometry and a few loop closures, noisy measurements."""
    rng = np.random.default_rng(seed)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    truth = se2_from_xytheta(np.c_[10 * np.cos(ang), 10 * np.sin(ang), ang + np.pi / 2])
    pairs = [(k, k + 1) for k in range(n - 1)] + [(n - 1, 0), (0, n // 2), (n // 4, 3 * n // 4)]
    meas = []
    for i, j in pairs:
        z = se2_inverse(truth[i]) @ truth[j]
        meas.append(z @ se2_from_xytheta(rng.normal(0, [noise, noise, noise / 5])))
    edges = np.array(pairs)
    info = np.tile(np.diag([1 / noise**2, 1 / noise**2, 25 / noise**2]), (len(pairs), 1, 1))
    return PoseGraph(dim=2, ids=np.arange(n), poses=truth.copy(), edges=edges, measurements=np.array(meas),
                     information=info, is_loop=np.array([abs(i - j) != 1 for i, j in pairs]))


def test_data_matrix_reproduces_the_sesync_objective():
    g = _ring()
    rng = np.random.default_rng(3)
    poses = g.poses @ se2_from_xytheta(rng.normal(0, 0.3, (g.num_nodes, 3)))
    g = g.with_poses(poses)
    M = data_matrix(g)
    d, n = 2, g.num_nodes
    X = np.concatenate([poses[:, :d, d].T, np.transpose(poses[:, :d, :d], (1, 0, 2)).reshape(d, -1)], axis=1)
    assert np.trace(X @ (M @ X.T)) == pytest.approx(sesync_objective(g), rel=1e-10)
    assert abs(M - M.T).max() < 1e-12
    np.testing.assert_allclose(M @ np.r_[np.ones(n), np.zeros(d * n)], 0, atol=1e-9)  # translations' common shift


def test_optimum_is_certified_and_a_local_minimum_is_not():
    g = _ring()
    opt = optimize(g, SolverOptions(se3_residual="sesync", max_iterations=100, rel_tol=1e-12))
    cert = certify(opt.graph)
    assert cert.certified and cert.stationarity < 1e-6
    assert abs(cert.lambda_min) < 1e-6 and "certified global optimum" in cert.line()
    # a far-off start (every heading flipped at random) settles in a worse critical point
    rng = np.random.default_rng(7)
    bad = se2_from_xytheta(np.c_[rng.normal(0, 10, (g.num_nodes, 2)), rng.uniform(-np.pi, np.pi, g.num_nodes)])
    local = optimize(g.with_poses(bad), SolverOptions(se3_residual="sesync", max_iterations=300, rel_tol=1e-12))
    worse = sesync_objective(local.graph) > 1.01 * sesync_objective(opt.graph)
    assert worse and not certify(local.graph).certified


def test_real_graphs_at_the_published_sesync_optima_are_certified(shared_data):
    from posekit.graph.init_global import global_initialize

    for name, published, rel in (("posegraph/csail_pose_graph/csail.g2o", 31.70, 2e-3),
                                 ("posegraph/parking_garage/parking-garage.g2o", 1.263, 2e-3)):
        g = read_g2o(shared_data(name))
        start = global_initialize(g)
        opt = optimize(g.with_poses(start), SolverOptions(se3_residual="sesync", max_iterations=100, rel_tol=1e-12))
        assert sesync_objective(opt.graph) == pytest.approx(published, rel=rel), name
        assert certify(opt.graph).certified, name


def _write_indefinite(tmp_path, singular: bool = True):
    g = _ring(12)
    info = g.information.copy()
    # indefinite as a whole, though its translation and rotation blocks are positive definite
    info[3] = np.array([[100.0, 0.0, 150.0], [0.0, 100.0, 0.0], [150.0, 0.0, 100.0]])
    info[7] = np.diag([100.0, 100.0, 0.0]) if singular else info[7]
    path = tmp_path / ("bad.g2o" if singular else "indefinite.g2o")
    write_g2o(g.with_poses(g.poses), path)
    lines = path.read_text().splitlines()
    edge_lines = [k for k, line in enumerate(lines) if line.startswith("EDGE_SE2")]
    for e in ((3, 7) if singular else (3,)):
        f = lines[edge_lines[e]].split()
        I = info[e]
        f[6:12] = [repr(float(I[a, b])) for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
        lines[edge_lines[e]] = " ".join(f)
    path.write_text("\n".join(lines) + "\n")
    return path, edge_lines


def test_indefinite_information_is_repaired_refused_or_made_isotropic(tmp_path, caplog):
    path, edge_lines = _write_indefinite(tmp_path)
    with pytest.raises(FormatError, match=rf"bad.g2o.*{edge_lines[3] + 1}|line {edge_lines[3] + 1}"):
        read_g2o(path, information="strict")
    with caplog.at_level(logging.WARNING):
        g = read_g2o(path)  # nearest-pd (default)
    assert "2 edge information matrices are not symmetric positive definite" in caplog.text
    assert f"lines {edge_lines[3] + 1}, {edge_lines[7] + 1}" in caplog.text
    eig = np.linalg.eigvalsh(g.information)
    assert np.all(eig[:, 0] > 0)
    # the indefinite block: eigenvalues 250, 100, -50 -> 250, 100, 250e-9 (same eigenvectors)
    np.testing.assert_allclose(eig[3], [250e-9, 100.0, 250.0], rtol=1e-6)
    np.testing.assert_allclose(eig[7], [100e-9, 100.0, 100.0], rtol=1e-6)
    with pytest.raises(FormatError, match="no positive isotropic weights"):  # kappa = 0 on edge 7
        read_g2o(path, information="isotropic")
    iso = read_g2o(_write_indefinite(tmp_path, singular=False)[0], information="isotropic")
    # every block diag(tau, tau, 2 kappa) with tau = 2 / tr(Sigma_tt), kappa = Omega_thth
    np.testing.assert_allclose(np.diag(iso.information[0]), [400.0, 400.0, 2 * 10_000.0], rtol=1e-9)
    np.testing.assert_allclose(iso.information[3], np.diag([100.0, 100.0, 200.0]), rtol=1e-9)


def test_optimize_command_certifies_and_writes_the_summary(shared_data, tmp_path):
    from posekit.cli.main import main

    out = tmp_path / "csail_opt.g2o"
    assert main(["-q", "optimize", str(shared_data("posegraph/csail_pose_graph/csail.g2o")), "-o", str(tmp_path),
                 "--write", str(out)]) == 0
    run = tmp_path / "optimize" / "latest"
    summary = json.loads((run / "metrics.json").read_text())
    assert summary["certificate"]["certified"] is True
    assert summary["chi2_final"] == pytest.approx(38.956, rel=1e-4)  # the reference optimum (SOURCES.md)
    assert summary["initialisation"].startswith("auto:")
    assert (run / "before_after.png").exists() and (run / "config.yml").exists()
    assert out.read_text() == (run / "graph.g2o").read_text()
    assert main(["-q", "optimize", str(shared_data("posegraph/csail_pose_graph/csail.g2o")), "-o", str(tmp_path),
                 "--no-plot", "--no-certify", "--init", "file"]) == 0
    s2 = json.loads((run / "metrics.json").read_text())
    assert s2["certificate"] is None and not (run / "before_after.png").exists()


def test_optimize_settings_reach_the_certificate_options():
    from posekit.apps.optimize import OptimizeSettings
    from posekit.config import config_to_dict, override
    from posekit.graph.staircase import CertificateOptions, StaircaseOptions

    assert OptimizeSettings().certificate == CertificateOptions(staircase=StaircaseOptions())
    s = override(OptimizeSettings(), {"certificate.rel_gap": 1e-6, "certificate.staircase.max_rank_steps": 5})
    assert s.certificate.rel_gap == 1e-6 and s.certificate.staircase.max_rank_steps == 5
    assert config_to_dict(s)["certificate"]["staircase"]["precon_shift"] == StaircaseOptions().precon_shift


def test_synthetic_cube_file_start_is_a_local_minimum_the_default_command_is_not(tmp_path):
    from posekit.cli.main import main
    from posekit.graph.init_chordal import chordal_initialize
    from posekit.sim.pose_graphs import grid_graph

    g, truth = grid_graph(8, 3, p_loop=0.3, sigma_t=0.1, sigma_r=0.2, seed=1)
    assert g.num_nodes == 512 and g.is_loop.sum() > 50
    np.testing.assert_allclose(g.poses[0], truth[0])
    # odometry chaining (the file's poses) leads Gauss-Newton into a local minimum: not certified
    local = optimize(g, SolverOptions(max_iterations=100))
    polished = optimize(local.graph, SolverOptions(se3_residual="sesync", max_iterations=10, rel_tol=1e-6))
    assert not certify(polished.graph).certified
    best = optimize(g.with_poses(chordal_initialize(g)), SolverOptions(max_iterations=100))
    assert best.chi2_final < 0.25 * local.chi2_final  # measured 1505.3 vs 8097.3
    path = tmp_path / "cube.g2o"
    write_g2o(g, path)
    assert main(["-q", "optimize", str(path), "-o", str(tmp_path), "--no-plot"]) == 0
    s = json.loads((tmp_path / "optimize" / "latest" / "metrics.json").read_text())
    assert s["initialisation"].startswith("auto: global") and s["certificate"]["certified"]
    assert s["chi2_final"] == pytest.approx(best.chi2_final, rel=1e-6)


def test_grid_graph_is_seeded_and_checks_its_arguments():
    from posekit.errors import DataError
    from posekit.sim.pose_graphs import grid_graph

    a, _ = grid_graph(4, 2, seed=3)
    b, _ = grid_graph(4, 2, seed=3)
    np.testing.assert_array_equal(a.measurements, b.measurements)
    assert a.num_nodes == 16 and a.dim == 2
    with pytest.raises(DataError):
        grid_graph(1, 3)
