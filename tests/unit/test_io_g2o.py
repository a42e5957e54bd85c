"""g2o and iSAM pose-graph files: counts on the real files, round trips, bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.graph.init_chain import fill_missing_poses
from posekit.io.g2o import read_g2o, write_g2o
from posekit.io.isam import read_isam, write_isam

EDGE = "EDGE_SE2 {} {} 1 0 0 10 0 0 10 0 10\n"


def _write(tmp_path, text, name="g.g2o"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_counts_m3500_and_sphere(shared_data):
    g = read_g2o(shared_data("posegraph/manhattan_M3500/manhattanOlson3500_g2o.g2o"))
    assert (g.dim, g.num_nodes, g.num_edges, g.num_loops) == (2, 3500, 5598, 2099)
    assert np.allclose(g.information[0], np.eye(3) * 44.72135955)
    s = read_g2o(shared_data("posegraph/sphere2500/sphere2500.g2o"))
    assert (s.dim, s.num_nodes, s.num_edges) == (3, 2500, 4949)
    # VERTEX 1 of the file: t = (0.341895, -0.0416997, 0.0330394)
    assert np.allclose(s.poses[1, :3, 3], [0.341895, -0.0416997, 0.0330394])
    assert np.allclose(s.poses[:, :3, :3] @ np.swapaxes(s.poses[:, :3, :3], 1, 2), np.eye(3), atol=1e-9)


def test_round_trip_2d_and_3d(shared_data, tmp_path):
    for rel in ("posegraph/csail_pose_graph/csail.g2o", "posegraph/parking_garage/parking-garage.g2o"):
        g = read_g2o(shared_data(rel))
        out = tmp_path / "rt.g2o"
        write_g2o(g, out)
        h = read_g2o(out)
        assert np.array_equal(g.ids, h.ids) and np.array_equal(g.edges, h.edges)
        assert np.allclose(g.poses, h.poses, atol=1e-12)
        assert np.allclose(g.measurements, h.measurements, atol=1e-12)
        assert np.array_equal(g.information, h.information)


def test_edges_only_file_is_chained(shared_data):
    full = read_g2o(shared_data("posegraph/csail_pose_graph/csail.g2o"))
    raw = read_g2o(shared_data("posegraph/csail_pose_graph/CSAIL_carlone_edges_only.g2o"))
    # the reader returns what the file holds: no poses (identity placeholders, marked missing)
    assert raw.poses_missing and not full.poses_missing
    assert np.array_equal(raw.poses, np.tile(np.eye(3), (raw.num_nodes, 1, 1)))
    assert fill_missing_poses(full) is full
    edges_only = fill_missing_poses(raw)
    assert not edges_only.poses_missing and raw.poses_missing
    assert edges_only.num_nodes == 1045 and edges_only.num_edges == 1172
    # chaining the odometry reproduces the file's odometry vertices of csail.g2o near the start
    assert np.allclose(edges_only.poses[:20, :2, 2], full.poses[:20, :2, 2], atol=1e-3)


def test_graph_without_poses_is_written_without_vertices(shared_data, tmp_path):
    raw = read_g2o(shared_data("posegraph/csail_pose_graph/CSAIL_carlone_edges_only.g2o"))
    out = tmp_path / "edges.g2o"
    write_g2o(raw, out)
    assert "VERTEX" not in out.read_text()
    back = read_g2o(out)
    assert back.poses_missing and np.array_equal(back.edges, raw.edges)
    assert np.allclose(fill_missing_poses(back).poses, fill_missing_poses(raw).poses, atol=1e-9)
    write_g2o(fill_missing_poses(raw), out)
    assert out.read_text().count("VERTEX_SE2") == raw.num_nodes


def test_isam_sqrt_information_and_round_trip(shared_data, tmp_path):
    g = read_isam(shared_data("posegraph/manhattan_M3500/manhattanOlson3500_isam.txt"))
    assert g.num_nodes == 3500 and g.num_edges == 5598
    assert g.poses_missing  # iSAM text holds edges only
    # sqrt information 44.72135955 on the diagonal -> information 2000
    assert np.allclose(g.information[0], np.eye(3) * 2000.0)
    out = tmp_path / "m_isam.txt"
    write_isam(g, out)
    h = read_isam(out)
    assert np.allclose(h.information, g.information, rtol=1e-12)
    assert np.allclose(h.measurements, g.measurements, atol=1e-12)


def test_isam_3d_matches_g2o_measurements(shared_data):
    s = read_isam(shared_data("posegraph/sphere2500/sphere2500_isam.txt"), information="full")
    g = read_g2o(shared_data("posegraph/sphere2500/sphere2500.g2o"))
    key = {tuple(e): k for k, e in enumerate(g.ids[g.edges].tolist())}
    idx = np.array([key[tuple(e)] for e in s.ids[s.edges].tolist()])
    assert np.allclose(s.measurements, g.measurements[idx], atol=1e-5)  # file has 6 digits


@pytest.mark.parametrize("text, message, line", [
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n" + EDGE.format(0, 7), "node 7, which has no VERTEX line", 3),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n", "duplicate vertex id 0 (first defined on line 1)", 2),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 nan 0 0\n", "NaN or infinite value after VERTEX_SE2", 2),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0\n", "expected 4 numbers after VERTEX_SE2, got 3", 2),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 x\n", "non-numeric value 'x' after VERTEX_SE2", 2),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 10 0 0 -1 0 10\n", "not positive definite", 3),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_XY 5 1 2\n", "unknown g2o tag 'VERTEX_XY'", 2),
    ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 0 1 0 0 10 0 0 10 0 10\n", "edge from node 0 to itself", 2),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n", "is a 3D tag in a 2D graph", 2),
    ("VERTEX_SE3:QUAT 1 0 0 0 0 0 0 2\n", "quaternion (qx qy qz qw) has norm 2", 1),
])
def test_bad_input_names_file_and_line(tmp_path, text, message, line):
    path = _write(tmp_path, text)
    with pytest.raises(FormatError) as info:
        read_g2o(path, information="strict")  # the default repairs indefinite information instead
    assert message in str(info.value)
    assert info.value.line == line
    assert str(path) in str(info.value)


def test_safe_tags_are_skipped_with_a_warning(tmp_path, caplog):
    path = _write(tmp_path, "VERTEX_SE2 0 0 0 0\nVERTEX_TAG 0 1 2\nVERTEX_SE2 1 1 0 0\n" + EDGE.format(0, 1))
    with caplog.at_level(logging.WARNING):
        g = read_g2o(path)
    assert g.num_nodes == 2 and "skipping g2o tag VERTEX_TAG" in caplog.text
    path = _write(tmp_path, "VERTEX_SE2 0 0 0 0\nVERTEX_XY 5 1 2\nVERTEX_SE2 1 1 0 0\n" + EDGE.format(0, 1))
    assert read_g2o(path, skip_unknown=True).num_nodes == 2


def test_disconnected_edges_only_graph_names_components(tmp_path):
    text = EDGE.format(0, 1) + EDGE.format(1, 2) + EDGE.format(10, 11)
    with pytest.raises(DataError, match=r"not connected: 2 components: nodes 0\.\.2 \(3\); nodes 10\.\.11"):
        read_g2o(_write(tmp_path, text))


def test_prior_and_fix_tags(tmp_path):
    text = ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n" + EDGE.format(0, 1)
            + "EDGE_PRIOR_SE2 0 0.5 0 0 100 0 0 100 0 100\nFIX 1\n")
    g = read_g2o(_write(tmp_path, text))
    assert g.prior_nodes.tolist() == [0] and g.fixed_nodes.tolist() == [1]
    out = tmp_path / "p.g2o"
    write_g2o(g, out)
    h = read_g2o(out)
    assert h.prior_nodes.tolist() == [0] and np.allclose(h.prior_poses, g.prior_poses)
