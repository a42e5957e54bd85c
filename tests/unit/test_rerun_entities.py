"""posekit data as rerun entities, written to a ``.rrd`` and read back: pose graphs (loop closures
apart), stamp matching, the time line, height maps, the aligned estimates of ``posekit traj``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posekit.apps.rerun_scans import match_stamps
from posekit.types.posegraph import PoseGraph

rr = pytest.importorskip("rerun", reason="the viewer tests need rerun-sdk (the viz / test extras)")

from rerun_readback import positions, read_rrd  # after the skip: it imports rerun


def _recording(path):
    rec = rr.RecordingStream("posekit-test")
    rec.save(str(path))
    return rec


def test_match_stamps_known_answer():
    scans = np.array([3.0, 1.0, 2.0, 10.0])  # unsorted, as a log with jitter may be
    poses = np.array([1.0, 2.00004, 2.5, 10.0, 11.0])
    np.testing.assert_array_equal(match_stamps(poses, scans, 1e-4), [1, 2, -1, 3, -1])
    np.testing.assert_array_equal(match_stamps(poses, np.zeros(0), 1.0), [-1] * 5)


def test_pose_graph_nodes_edges_and_loop_closures(tmp_path):
    from posekit.apps.rerun_entities import log_pose_graph

    yaw = np.linspace(0, 1.5 * np.pi, 4)
    poses = np.tile(np.eye(3), (4, 1, 1))
    poses[:, 0, 2], poses[:, 1, 2] = np.cos(yaw), np.sin(yaw)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [2, 0]])
    graph = PoseGraph(dim=2, ids=np.arange(4), poses=poses, edges=edges, measurements=np.tile(np.eye(3), (5, 1, 1)),
                      information=np.tile(np.eye(3), (5, 1, 1)), is_loop=[False, False, False, True, True])
    rec = _recording(tmp_path / "g.rrd")
    assert log_pose_graph(rec, "world/graph", graph) == {"nodes": 4, "edges": 3, "loop_closures": 2}
    rec.flush()
    rec.disconnect()
    ents = read_rrd(tmp_path / "g.rrd")
    np.testing.assert_allclose(positions(ents["world/graph/nodes"].static["Points3D:positions"]),
                               np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(4)]), atol=1e-6)
    loops = ents["world/graph/loop_closures"].static["LineStrips3D:strips"]
    assert len(loops) == 2
    np.testing.assert_allclose(np.asarray(loops[0]), [[np.cos(yaw[3]), np.sin(yaw[3]), 0], [1, 0, 0]], atol=1e-6)
    assert len(ents["world/graph/edges"].static["LineStrips3D:strips"]) == 3


def test_relative_and_unix_stamps_go_on_two_time_lines(tmp_path):
    from posekit.apps.rerun_entities import log_trajectory
    from posekit.types.trajectory import Trajectory

    rec = _recording(tmp_path / "t.rrd")
    xyt = np.zeros((3, 3))
    log_trajectory(rec, "world/a", Trajectory.from_xytheta([0.0, 0.25, 0.5], xyt))
    log_trajectory(rec, "world/b", Trajectory.from_xytheta([1.6e9, 1.6e9 + 1, 1.6e9 + 2], xyt))
    rec.flush()
    rec.disconnect()
    from rerun.chunk import RrdReader

    kinds = {}
    for chunk in RrdReader(tmp_path / "t.rrd").stream():
        if not chunk.is_static and chunk.entity_path.endswith("/pose"):
            schema = chunk.to_record_batch().schema
            kinds[chunk.entity_path] = {name: str(schema.field(name).type) for name in ("time", "unix_time")
                                        if schema.get_field_index(name) >= 0}
    # one type per time line: relative stamps on `time` (duration), Unix stamps on `unix_time` (timestamp)
    assert list(kinds["/world/a/pose"]) == ["time"] and kinds["/world/a/pose"]["time"].startswith("duration")
    assert list(kinds["/world/b/pose"]) == ["unix_time"]
    assert kinds["/world/b/pose"]["unix_time"].startswith("timestamp")


def test_height_map_and_traj_folder(tmp_path):
    """A height map shows each known cell at its height; ``traj`` estimates are drawn aligned as the
    metrics say (an estimate that is the truth moved rigidly lands on the truth under se3)."""
    from posekit.apps.view import run_view
    from posekit.cli.main import main
    from posekit.geometry.se3 import se3_exp
    from posekit.io.tum import write_tum
    from posekit.types.trajectory import Trajectory

    t = np.arange(20, dtype=np.float64)
    p = np.column_stack([np.cos(t / 3), np.sin(t / 3), 0.1 * t])
    truth = Trajectory.from_positions_quat_xyzw(t, p, np.tile([0, 0, 0, 1.0], (20, 1)))
    T = se3_exp(np.array([1.0, -2.0, 0.5, 0.1, -0.2, 0.7]))
    write_tum(truth, tmp_path / "gt.tum")
    write_tum(truth.transformed(T), tmp_path / "est.tum")
    rrd = tmp_path / "traj.rrd"
    assert main(["traj", str(tmp_path / "est.tum"), "--truth", str(tmp_path / "gt.tum"), "--align", "se3", "-q",
                 "--no-plot", "-o", str(tmp_path / "out"), "--rerun-save", str(rrd)]) == 0
    ents = read_rrd(rrd)
    np.testing.assert_allclose(positions(ents["world/truth/pose"].columns["Transform3D:translation"]), p, atol=1e-5)
    name = next(iter(json.loads(next((tmp_path / "out").rglob("metrics.json")).read_text())["estimates"]))
    est = positions(ents[f"world/estimates/{name}/pose"].columns["Transform3D:translation"])
    np.testing.assert_allclose(est, p, atol=1e-4)
    # a height map folder: 2 known cells of 3, at their heights
    from posekit.mapping.height_map_io import write_height_map

    folder = tmp_path / "hm"
    folder.mkdir()
    (folder / "status.json").write_text("{}")
    _write_small_height_map(write_height_map, folder / "height_map.yaml")
    summary = run_view(folder, save=tmp_path / "hm.rrd")
    assert summary.rows == {"world/height_map": 2}
    cells = positions(read_rrd(tmp_path / "hm.rrd")["world/height_map"].static["Points3D:positions"])
    np.testing.assert_allclose(cells[np.argsort(cells[:, 0])], [[10.25, 20.25, 1.0], [10.75, 20.75, -0.5]],
                               atol=1e-3)


def _write_small_height_map(write_height_map, path):
    """A 2 x 2 grid at 0.5 m, origin (10, 20): ground 1.0 at cell (0, 0), -0.5 at (1, 1), rest unknown."""
    from posekit.mapping.height_map import HeightMapEstimate

    ground = np.array([[1.0, np.nan], [np.nan, -0.5]])
    known = np.isfinite(ground)
    zeros = np.zeros((2, 2))
    write_height_map(HeightMapEstimate(origin_xy=np.array([10.0, 20.0]), resolution=0.5, ground=ground,
                                       confidence=np.where(known, 5.0, 0.0), count=known.astype(np.int64),
                                       ground_count=known.astype(np.int64), top=ground, slope=zeros, step=zeros,
                                       classes=known.astype(np.uint8)), path)


def test_kitti_without_times_edge_only_graph_and_a_cloud(tmp_path):
    """A KITTI file without times is timed by row; a g2o without vertices is chained from its edges;
    a cloud keeps its NaN rows out."""
    from posekit.apps.view import run_view
    from posekit.io.g2o import write_g2o
    from posekit.io.kitti import write_kitti
    from posekit.io.pcd_write import write_pcd
    from posekit.types.cloud import PointCloud
    from posekit.types.trajectory import Trajectory

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "metrics.json").write_text("{}")
    p = np.column_stack([np.arange(5.0), np.zeros(5), np.ones(5)])
    write_kitti(Trajectory.from_positions_quat_xyzw(np.arange(5.0), p, np.tile([0, 0, 0, 1.0], (5, 1))),
                folder / "poses.kitti", write_times=False)
    step = np.eye(3)
    step[0, 2] = 2.0  # each edge: 2 m ahead
    graph = PoseGraph(dim=2, ids=np.arange(3), poses=np.tile(np.eye(3), (3, 1, 1)), edges=[[0, 1], [1, 2]],
                      measurements=np.stack([step, step]), information=np.tile(np.eye(3), (2, 1, 1)),
                      is_loop=[False, False])
    write_g2o(graph, folder / "graph.g2o", write_vertices=False)
    xyz = np.array([[0.0, 0, 0], [np.nan, 0, 0], [1.0, 2, 3]])
    write_pcd(PointCloud(xyz=xyz), folder / "extra.pcd", encoding="ascii")
    summary = run_view(folder, save=tmp_path / "k.rrd")
    assert summary.rows == {"world/poses/pose": 5, "world/graph/nodes": 3, "world/graph/edges": 2,
                            "world/graph/loop_closures": 0, "world/cloud/extra": 2}
    ents = read_rrd(tmp_path / "k.rrd")
    np.testing.assert_allclose(positions(ents["world/poses/pose"].columns["Transform3D:translation"]), p, atol=1e-6)
    np.testing.assert_allclose(positions(ents["world/graph/nodes"].static["Points3D:positions"])[:, 0], [0, 2, 4],
                               atol=1e-6)
    np.testing.assert_allclose(positions(ents["world/cloud/extra"].static["Points3D:positions"]),
                               [[0, 0, 0], [1, 2, 3]])


def test_recognize_scene_scale_follows_the_units_of_the_run():
    from posekit.apps.rerun_log import _scene_scale

    assert _scene_scale({"notes": ["scene read in mm and scaled by 0.001 to metres: poses are in metres"]}) == 0.001
    assert _scene_scale({"config": {"units": "cm"}}) == 0.01
    assert _scene_scale({"config": {"units": "auto"}, "notes": []}) == 1.0


def test_uav_storeys_at_their_floor_heights(tmp_path):
    """``map_level<k>`` of a fly/demo run at ``storeys[k]`` (m); an occupied cell at its centre."""
    from posekit.apps.view import run_view

    folder = tmp_path / "fly"
    folder.mkdir()
    (folder / "metrics.json").write_text(json.dumps({"storeys": [0.0, 3.2]}))
    image = np.full((2, 3), 254, dtype=np.uint8)  # free, one occupied pixel: row 0 (top), column 2
    image[0, 2] = 0
    for k in (0, 1):
        (folder / f"map_level{k}.pgm").write_bytes(b"P5\n3 2\n255\n" + image.tobytes())
        (folder / f"map_level{k}.yaml").write_text(
            f"image: map_level{k}.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    run_view(folder, save=tmp_path / "f.rrd")
    ents = read_rrd(tmp_path / "f.rrd")
    # the top row is the largest y: cell (ix 2, iy 1) -> centre (1 + 2.5 * 0.5, 2 + 1.5 * 0.5)
    np.testing.assert_allclose(positions(ents["world/map_level0"].static["Points3D:positions"]), [[2.25, 2.75, 0.0]])
    np.testing.assert_allclose(positions(ents["world/map_level1"].static["Points3D:positions"]), [[2.25, 2.75, 3.2]],
                               atol=1e-6)
