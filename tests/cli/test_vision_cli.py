"""CLI smoke tests: posekit calibrate / obstacles / signs on real and simulated data."""

from __future__ import annotations

import json

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.cli.main import main


def test_calibrate_cli_writes_a_readable_calibration(shared_data, tmp_path):
    from posekit.io.opencv_calibration import read_camera_calibration

    imgs = [str(shared_data(f"images/opencv_chessboard_calib/left{i:02d}.jpg")) for i in (1, 3, 4, 5, 6, 12)]
    assert main(["-q", "calibrate", *imgs, "--board", "9x6", "--square", "0.025", "--fix-aspect-ratio",
                 "-o", str(tmp_path)]) == 0
    cal = read_camera_calibration(tmp_path / "calibrate" / "latest" / "camera.yml")
    assert cal.intrinsics.fx == pytest.approx(535.9, rel=0.02)
    assert cal.T_camera_board.shape == (6, 4, 4) and cal.reprojection_error < 0.5
    metrics = json.loads((tmp_path / "calibrate" / "latest" / "metrics.json").read_text())
    assert set(metrics["per_view_rms_px"]) == {f"left{i:02d}.jpg" for i in (1, 3, 4, 5, 6, 12)}
    bad = tmp_path / "not_an_image.jpg"
    bad.write_text("hello")
    assert main(["-q", "calibrate", str(bad), "-o", str(tmp_path)]) == 1


@pytest.fixture(scope="module")
def obstacle_files(tmp_path_factory):
    from posekit.vision.distance_experiment import default_camera
    from posekit.vision.sim_camera import T_world_camera_from_position_yaw, design_experiment_scene

    d = tmp_path_factory.mktemp("obstacles")
    cam = default_camera()
    scene = design_experiment_scene(np.random.default_rng(0))
    for i, x in enumerate((2.5, 3.0)):
        cv2.imwrite(str(d / f"img{i + 1}.png"), scene.render(cam, T_world_camera_from_position_yaw([x, 0, 0.5])))
    (d / "poses.tum").write_text("0 2.5 0 0.5 0 0 0 1\n1 3.0 0 0.5 0 0 0 1\n")
    (d / "same.tum").write_text("0 2.5 0 0.5 0 0 0 1\n1 2.5 0 0.5 0 0 0 1\n")
    fs = cv2.FileStorage(str(d / "cam.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", cam.dist.reshape(5, 1))
    fs.release()
    return d


@pytest.mark.parametrize("method", ["optimal", "design_full"])
def test_obstacles_cli(obstacle_files, tmp_path, method):
    d = obstacle_files
    argv = ["-q", "obstacles", str(d / "img1.png"), str(d / "img2.png"), "--poses", str(d / "poses.tum"),
            "--camera", str(d / "cam.yml"), "--method", method, "-o", str(tmp_path)]
    assert main(argv) == 0
    run = tmp_path / "obstacles" / "latest"
    report = json.loads((run / "obstacles.json").read_text())
    valid = [p for p in report["points"] if p["valid"]]
    assert len(valid) > 100
    # the box front is 2 m ahead of the second camera; its keypoints are the nearest ones
    assert 1.9 < np.percentile([p["distance_m"] for p in valid], 5) < 2.3
    assert report["waypoint"]["valid"] and (run / "obstacles.png").stat().st_size > 10_000
    assert (run / "config.yml").exists() and len((run / "path.txt").read_text().splitlines()) == 50


def test_obstacles_cli_rerun_save_holds_the_points_path_and_image(obstacle_files, tmp_path):
    pytest.importorskip("rerun", reason="the viewer test needs rerun-sdk (the viz / test extras)")
    from rerun_readback import positions, read_rrd

    d = obstacle_files
    rrd = tmp_path / "obstacles.rrd"
    assert main(["-q", "obstacles", str(d / "img1.png"), str(d / "img2.png"), "--poses", str(d / "poses.tum"),
                 "--camera", str(d / "cam.yml"), "-o", str(tmp_path), "--rerun-save", str(rrd)]) == 0
    run = tmp_path / "obstacles" / "latest"
    report = json.loads((run / "obstacles.json").read_text())
    ents = read_rrd(rrd)
    points = positions(ents["world/obstacles/points"].static["Points3D:positions"])
    valid = np.array([p["point_world"] for p in report["points"] if p["valid"]])
    np.testing.assert_allclose(points, valid, atol=1e-5)  # float32 in the recording
    path = positions(ents["world/obstacles/path"].static["LineStrips3D:strips"])
    np.testing.assert_allclose(path, np.loadtxt(run / "path.txt"), atol=1e-5)
    np.testing.assert_allclose(positions(ents["world/obstacles/waypoint"].static["Points3D:positions"])[0],
                               report["waypoint"]["waypoint_world"], atol=1e-5)
    assert "images/obstacles" in ents and "report" in ents


def test_obstacles_cli_zero_baseline_is_an_error(obstacle_files, tmp_path, caplog):
    d = obstacle_files
    argv = ["obstacles", str(d / "img1.png"), str(d / "img2.png"), "--poses", str(d / "same.tum"),
            "--camera", str(d / "cam.yml"), "-o", str(tmp_path)]
    assert main(argv) == 1


def test_signs_cli(tmp_path):
    from posekit.vision.sim_camera import (
        SimCamera,
        T_world_camera_from_position_yaw,
        corridor_sign_scene,
        sign_texture,
    )

    rng = np.random.default_rng(3)
    templates = {"exit": sign_texture(rng, "EXIT"), "restroom": sign_texture(rng, "WC")}
    (tmp_path / "templates").mkdir()
    for name, img in templates.items():
        cv2.imwrite(str(tmp_path / "templates" / f"{name}.png"), img)
    scene = corridor_sign_scene(templates, {"exit": (np.array([6.0, 0.8, 1.6]), 0.6)}, rng)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cam, b = SimCamera(K), 0.1234
    args = []
    for i, x in enumerate((3.5, 4.0)):
        TL = T_world_camera_from_position_yaw([x, 0, 1.2])
        TR = TL.copy()
        TR[:3, 3] += TL[:3, 0] * b
        for side, T in (("l", TL), ("r", TR)):
            cv2.imwrite(str(tmp_path / f"{side}{i}.png"), scene.render(cam, T))
        args += [str(tmp_path / f"l{i}.png"), str(tmp_path / f"r{i}.png")]
    (tmp_path / "robot.tum").write_text("0 3.5 0 1.2 0 0 0 1\n1 4.0 0 1.2 0 0 0 1\n")
    fs = cv2.FileStorage(str(tmp_path / "stereo.yml"), cv2.FILE_STORAGE_WRITE)
    for key, val in (("M1", K), ("D1", np.zeros((1, 5))), ("M2", K), ("D2", np.zeros((1, 5))),
                     ("R", np.eye(3)), ("T", np.array([[-b], [0.0], [0.0]]))):
        fs.write(key, val)
    fs.release()
    assert main(["-q", "signs", *args, "--templates", str(tmp_path / "templates"), "--camera",
                 str(tmp_path / "stereo.yml"), "--poses", str(tmp_path / "robot.tum"), "-o", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "signs" / "latest" / "signs.json").read_text())
    assert report["baseline_m"] == pytest.approx(b)
    (sign,) = report["signs"]
    assert sign["name"] == "exit" and sign["sightings"] == 2
    assert np.linalg.norm(np.array(sign["position_world"]) - [6.0, 0.8, 1.6]) < 0.05
    assert "restroom" in report["pairs"][0]["missed"]
    assert len(sign["ellipse_xy"]["semi_axes"]) == 2
    # the same pairs through the rectification path (identity here: R = I, T along x)
    assert main(["-q", "signs", *args, "--templates", str(tmp_path / "templates"), "--camera",
                 str(tmp_path / "stereo.yml"), "--poses", str(tmp_path / "robot.tum"), "--rectify",
                 "-o", str(tmp_path)]) == 0
    again = json.loads((tmp_path / "signs" / "latest" / "signs.json").read_text())
    assert again["rectified"] and again["focal_px"] == pytest.approx(600.0, rel=1e-6)
    np.testing.assert_allclose(again["signs"][0]["position_world"], sign["position_world"], atol=0.01)
    assert main(["-q", "signs", args[0], "--templates", str(tmp_path / "templates"), "--camera",
                 str(tmp_path / "stereo.yml"), "-o", str(tmp_path)]) == 1  # odd number of images


def test_obstacles_cli_config_file(obstacle_files, tmp_path):
    import yaml

    d = obstacle_files
    good = tmp_path / "good.yml"
    good.write_text("two_view:\n  detector: orb\n  matching:\n    matcher: flann\npath:\n  delta: 0.2\n")
    base = ["-q", "obstacles", str(d / "img1.png"), str(d / "img2.png"), "--poses", str(d / "poses.tum"),
            "--camera", str(d / "cam.yml"), "-o", str(tmp_path)]
    assert main([*base, "--config", str(good)]) == 0
    used = yaml.safe_load((tmp_path / "obstacles" / "latest" / "config.yml").read_text())
    assert used["two_view"]["detector"] == "orb" and used["two_view"]["matching"]["matcher"] == "flann"
    assert used["path"]["delta"] == 0.2 and used["path"]["sigma_y"] == 0.05  # defaults kept
    bad = tmp_path / "bad.yml"
    bad.write_text("two_view:\n  detectr: orb\n")
    assert main([*base, "--config", str(bad)]) == 1
