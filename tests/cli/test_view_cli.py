"""The rerun viewer end to end: ``slam`` and ``recognize`` with ``--rerun-save`` write a ``.rrd`` that
rerun's own reader (``rerun.chunk.RrdReader``) reads back with the expected entities and rows;
``posekit view`` on a folder; the clear error without rerun."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.errors import DependencyError
from posekit.io.g2o import read_g2o
from posekit.io.tum import read_tum
from posekit.mapping.map_io import read_map_server

pytest.importorskip("rerun", reason="the viewer tests need rerun-sdk (the viz / test extras)")

from rerun_readback import positions, read_rrd  # after the skip: it imports rerun


def test_slam_recording_reads_back_with_every_entity(shared_data, tmp_path):
    log = shared_data("laser/loop5.log")
    rrd = tmp_path / "slam.rrd"
    assert main(["slam", str(log), "--limit", "120", "--no-plot", "-q", "-o", str(tmp_path), "--rerun-save",
                 str(rrd)]) == 0
    folder = tmp_path / "slam" / "latest"
    ents = read_rrd(rrd)
    # the trajectory: one pose per line of trajectory.tum, on the frame line 0..N-1, at its positions
    traj = read_tum(folder / "trajectory.tum")
    pose = ents["world/trajectory/pose"]
    assert pose.rows == len(traj) == 120
    assert pose.frames == list(range(120))
    np.testing.assert_allclose(positions(pose.columns["Transform3D:translation"]),
                               np.column_stack([traj.positions[:, :2], np.zeros(120)]), atol=1e-5)
    strip = ents["world/trajectory"].static["LineStrips3D:strips"]
    assert len(strip) == 1 and len(strip[0]) == 120
    assert ents["world/odometry/pose"].rows == len(read_tum(folder / "odometry.tum"))
    # the graph: a node per vertex, odometry edges and loop closures apart
    graph = read_g2o(folder / "graph.g2o")
    assert len(ents["world/graph/nodes"].static["Points3D:positions"]) == len(graph.ids) >= 2
    assert len(ents["world/graph/edges"].static["LineStrips3D:strips"]) == int((~graph.is_loop).sum())
    assert len(ents["world/graph/loop_closures"].static.get("LineStrips3D:strips", [])) == int(graph.is_loop.sum())
    # the map: one point per occupied cell of map.yaml
    grid = read_map_server(folder / "map.yaml")
    assert len(ents["world/map"].static["Points3D:positions"]) == int((grid.data == 100).sum()) > 100
    # the scans at the laser poses: scan 0 is the log's first scan moved by the first laser pose
    scan = ents["world/scan"]
    assert scan.rows == 120 and scan.frames == list(range(120))
    from posekit.io.dpslam import read_dpslam

    first = read_dpslam(log).scans[0].scan.points()
    laser = read_tum(folder / "trajectory_laser.tum").as_se3().poses[0]
    expected = np.column_stack([first, np.zeros(len(first))]) @ laser[:3, :3].T + laser[:3, 3]
    np.testing.assert_allclose(positions(scan.columns["Points3D:positions"][0]), expected, atol=1e-4)
    metrics = ents["metrics"].static["TextDocument:text"][0]
    assert '"scans": 120' in metrics
    assert "ViewCoordinates:xyz" in ents["world"].static  # z up
    # posekit view on the command's folder shows its latest run; --no-scans leaves the log unread
    again = tmp_path / "again.rrd"
    assert main(["view", str(tmp_path / "slam"), "--rerun-save", str(again), "--no-scans", "-q"]) == 0
    shown = read_rrd(again)
    assert "world/scan" not in shown and shown["world/trajectory/pose"].rows == 120
    # a cap on the scan points keeps every k-th scan: 120 scans x 181 beams over 5,000 -> every 5th
    from posekit.apps.view import ViewSettings, run_view

    capped = run_view(folder, save=tmp_path / "capped.rrd", settings=ViewSettings(max_scan_points=5000))
    assert capped.rows["world/scan"] == 24
    assert read_rrd(tmp_path / "capped.rrd")["world/scan"].frames == list(range(0, 120, 5))


@pytest.mark.slow
def test_recognize_recording_reads_back_with_the_detection(shared_data, tmp_path):
    from posekit.io.pcd import read_pcd
    from posekit.recognition.database import save_database
    from posekit.recognition.pipeline_config import TrainingConfig
    from posekit.recognition.train import ModelSource, train_database

    model = read_pcd(shared_data("clouds/pcl_test/milk.pcd"))
    db = tmp_path / "milk.db.npz"
    save_database(train_database([ModelSource("milk", model)], TrainingConfig(level=0)), db)
    scene = shared_data("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd")
    rrd = tmp_path / "milk.rrd"
    assert main(["recognize", str(scene), "--db", str(db), "--no-plot", "-q", "-o", str(tmp_path),
                 "--rerun-save", str(rrd)]) == 0
    detections = json.loads((tmp_path / "recognize" / "latest" / "detections.json").read_text())["detections"]
    ents = read_rrd(rrd)
    found = sorted(e for e in ents if e.startswith("world/detections/") and e.count("/") == 3)
    assert found == ["world/detections/milk/0"] and len(detections) == 1
    T = np.asarray(detections[0]["T_camera_object"])
    frame = ents["world/detections/milk/0"].static
    np.testing.assert_allclose(positions(frame["Transform3D:translation"])[0], T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(np.asarray(frame["Transform3D:mat3x3"]).reshape(3, 3).T, T[:3, :3], atol=1e-6)
    # the box: the model's bounds in its own frame; the posed model points; the whole scene
    lo, hi = model.xyz.min(axis=0), model.xyz.max(axis=0)
    box = ents["world/detections/milk/0/box"].static
    np.testing.assert_allclose(positions(box["Boxes3D:half_sizes"])[0], (hi - lo) / 2, rtol=0.05)
    assert box["Boxes3D:labels"][0].startswith("milk 0.9")
    scene_points = read_pcd(scene).xyz
    assert len(ents["world/scene_cloud"].static["Points3D:positions"]) == int(
        np.all(np.isfinite(scene_points), axis=1).sum())


def test_view_command_writes_a_recording_of_a_folder(tmp_path, capsys):
    from posekit.io.tum import write_tum
    from posekit.types.trajectory import Trajectory

    folder = tmp_path / "run"
    folder.mkdir()
    xyt = np.column_stack([np.linspace(0, 4, 9), np.zeros(9), np.linspace(0, np.pi / 2, 9)])
    write_tum(Trajectory.from_xytheta(0.5 * np.arange(9), xyt), folder / "trajectory.tum")
    (folder / "metrics.json").write_text(json.dumps({"path_length_m": 4.0}))
    rrd = tmp_path / "view.rrd"
    assert main(["view", str(folder), "--rerun-save", str(rrd)]) == 0
    assert "world/trajectory/pose: 9" in capsys.readouterr().out
    pose = read_rrd(rrd)["world/trajectory/pose"]
    # SE(2) yaw theta about z: quaternion xyzw (0, 0, sin theta/2, cos theta/2)
    q = np.asarray(pose.columns["Transform3D:quaternion"], dtype=np.float64).reshape(-1, 4)
    half = xyt[:, 2] / 2
    np.testing.assert_allclose(q, np.column_stack([np.zeros((9, 2)), np.sin(half), np.cos(half)]), atol=1e-6)
    # not a results folder: exit 1 naming it
    assert main(["view", str(tmp_path / "nothing"), "--rerun-save", str(rrd)]) == 1
    assert "not a folder" in capsys.readouterr().err


def test_without_rerun_the_command_stops_before_its_job(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ModuleNotFoundError
    rc = main(["slam", str(tmp_path / "never_read.clf"), "-o", str(tmp_path), "--rerun-save", str(tmp_path / "a.rrd")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "pip install 'posekit[viz]'" in err and "rerun" in err
    assert not (tmp_path / "slam").exists()  # refused before the job: no results folder, no log read
    from posekit.apps.view import run_view

    with pytest.raises(DependencyError, match=r"posekit\[viz\]"):
        run_view(tmp_path, save=tmp_path / "a.rrd")
    assert main(["slam", str(tmp_path / "never_read.clf"), "-o", str(tmp_path)]) == 1  # no --rerun: the job runs
    assert "not found" in capsys.readouterr().err


#: The commands that produce geometry: each takes the viewer's options.
GEOMETRY = ["slam", "odometry", "fly", "demo", "optimize", "recognize", "objpose", "lidar-odometry", "traj", "view"]


@pytest.mark.parametrize("name", GEOMETRY)
def test_every_geometry_command_takes_the_viewer_options(name):
    import argparse
    from pathlib import Path

    from posekit.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    opts = {o: a for a in sub._actions for o in a.option_strings}
    assert opts["--rerun-save"].type is Path and opts["--rerun-save"].metavar == "FILE"
    assert opts["--rerun"].nargs == 0 and opts["--rerun-connect"].metavar == "URL"


def test_optimize_recording_keeps_the_loop_closures_apart(shared_data, tmp_path):
    g2o = shared_data("posegraph/intel_pose_graph/intel_g2o_943.g2o")
    rrd = tmp_path / "opt.rrd"
    assert main(["optimize", str(g2o), "--no-plot", "-q", "-o", str(tmp_path), "--rerun-save", str(rrd)]) == 0
    graph = read_g2o(tmp_path / "optimize" / "latest" / "graph.g2o")
    ents = read_rrd(rrd)
    assert len(ents["world/graph/nodes"].static["Points3D:positions"]) == len(graph.ids) == 943
    loops = len(ents["world/graph/loop_closures"].static["LineStrips3D:strips"])
    assert loops == int(graph.is_loop.sum()) > 800
    assert len(ents["world/graph/edges"].static["LineStrips3D:strips"]) + loops == len(graph.edges)
    np.testing.assert_allclose(positions(ents["world/graph/nodes"].static["Points3D:positions"])[:, :2],
                               graph.poses[:, :2, 2], atol=1e-4)


@pytest.mark.slow
def test_demo_recording_holds_estimate_truth_and_floor_map(tmp_path):
    rrd = tmp_path / "demo.rrd"
    assert main(["demo", "--duration", "5", "--no-plot", "-q", "-o", str(tmp_path), "--rerun-save", str(rrd)]) == 0
    folder = tmp_path / "demo" / "latest"
    ents = read_rrd(rrd)
    for name in ("trajectory", "groundtruth"):
        traj = read_tum(folder / f"{name}.tum")
        pose = ents[f"world/{name}/pose"]
        assert pose.rows == len(traj) > 100
        np.testing.assert_allclose(positions(pose.columns["Transform3D:translation"]), traj.positions, atol=1e-4)
    grid = read_map_server(folder / "map_level0.yaml")
    assert len(ents["world/map_level0"].static["Points3D:positions"]) == int((grid.data == 100).sum()) > 50


@pytest.mark.slow
def test_lidar_odometry_recording_holds_scans_cloud_and_height_map(shared_data, tmp_path):
    from posekit.io.pcd import read_pcd
    from posekit.io.scan_folder import open_scan_folder
    from posekit.mapping.height_map_io import read_height_map

    scans = shared_data("lidar3d/mulran_riverside02_keyframes")
    rrd = tmp_path / "lidar.rrd"
    assert main(["lidar-odometry", str(scans), "--limit", "3", "--no-plot", "-q", "-o", str(tmp_path),
                 "--rerun-save", str(rrd)]) == 0
    folder = tmp_path / "lidar-odometry" / "latest"
    ents = read_rrd(rrd)
    assert ents["world/trajectory/pose"].rows == len(read_tum(folder / "trajectory.tum")) == 3
    assert len(ents["world/map_cloud"].static["Points3D:positions"]) == len(read_pcd(folder / "map.pcd").xyz)
    hm = read_height_map(folder / "height_map.yaml")
    assert len(ents["world/height_map"].static["Points3D:positions"]) == int(np.isfinite(hm.ground).sum())
    # the scans at their poses: scan 0 at the first pose, every k-th of its finite points (20,000 at most)
    scan = ents["world/scan"]
    assert scan.rows == 3 and scan.frames == [0, 1, 2]
    first = next(open_scan_folder(scans).frames_from(0)).points
    first = first[np.all(np.isfinite(first), axis=1)]
    first = first[:: int(np.ceil(len(first) / 20_000))]
    T0 = read_tum(folder / "trajectory.tum").as_se3().poses[0]
    np.testing.assert_allclose(positions(scan.columns["Points3D:positions"][0]), first @ T0[:3, :3].T + T0[:3, 3],
                               atol=1e-3)


def test_objpose_recording_holds_the_posed_box(tmp_path):
    from PIL import Image

    from posekit.io.opencv_calibration import write_camera_calibration
    from posekit.objpose.models import BoxModel
    from posekit.objpose.scene_gen import default_camera, generate_scene

    box = BoxModel(size=(0.19, 0.26, 0.075))
    scene = generate_scene([("battery", box, 0.0, 0.0, 0.4, (0.95, 0.85, 0.1))], camera=default_camera(320, 240),
                           rng=np.random.default_rng(3))
    Image.fromarray(scene.rgb).save(tmp_path / "rgb.png")
    Image.fromarray(np.round(scene.depth * 1000).astype(np.uint16)).save(tmp_path / "depth.png")
    Image.fromarray(((scene.labels == 1) * 255).astype(np.uint8)).save(tmp_path / "mask.png")
    write_camera_calibration(tmp_path / "cam.yaml", scene.camera)
    rrd = tmp_path / "box.rrd"
    assert main(["objpose", str(tmp_path / "rgb.png"), str(tmp_path / "depth.png"), "--camera", str(tmp_path / "cam.yaml"),
                 "--model", "box:0.19x0.26x0.075", "--mask", str(tmp_path / "mask.png"), "-o", str(tmp_path / "res"),
                 "--no-plot", "-q", "--rerun-save", str(rrd)]) == 0
    out = json.loads(next((tmp_path / "res").rglob("objpose.json")).read_text())
    ents = read_rrd(rrd)
    T = np.asarray(out["T_camera_model"])
    np.testing.assert_allclose(positions(ents["world/detections/box/0"].static["Transform3D:translation"])[0],
                               T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(positions(ents["world/detections/box/0/box"].static["Boxes3D:half_sizes"])[0],
                               [0.095, 0.13, 0.0375], atol=1e-6)
    assert np.linalg.norm(T[:3, 3] - scene.T_camera_model(0)[:3, 3]) < 0.02  # and the pose is the scene's
    assert "ViewCoordinates:xyz" in ents["world"].static  # the camera's frame
