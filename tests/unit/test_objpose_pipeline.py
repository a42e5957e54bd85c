"""Scaling Series + ICP + validation on generated scenes with exact ground truth, bad input, CLI."""

import json

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.objpose.likelihood import FreeSpace
from posekit.objpose.metrics import pose_errors
from posekit.objpose.models import BoxModel, CylinderModel
from posekit.objpose.pipeline import estimate_pose, estimate_pose_from_points
from posekit.objpose.scene_gen import default_camera, generate_scene
from posekit.objpose.segmentation import ColourModel, segment, segmentation_scores

BOX = BoxModel((0.19, 0.26, 0.075))
CUP = CylinderModel(0.04, 0.1, closed_top=False)
YELLOW, RED = (0.95, 0.85, 0.1), (0.9, 0.2, 0.1)


@pytest.fixture(scope="module")
def scenes():
    rng = np.random.default_rng(5)
    cam = default_camera(320, 240)
    out = []
    for k in range(3):
        objs = [("battery", BOX, rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08), rng.uniform(-3, 3), YELLOW),
                ("cup", CUP, 0.17, 0.13, rng.uniform(-3, 3), RED)]
        out.append(generate_scene(objs, camera=cam, occluder=(k == 2), rng=rng))
    return out


def _up(scene):
    return np.linalg.inv(scene.T_world_camera)[:3, :3] @ [0, 0, 1.0]


@pytest.mark.parametrize("index", [0, 1])
def test_box_and_cup_pose_from_true_mask(scenes, index):
    scene = scenes[index + 1]
    rng = np.random.default_rng(index)
    for k, model in enumerate([BOX, CUP]):
        res = estimate_pose(model, scene.depth, scene.labels == k + 1, scene.camera, rng=rng)
        assert res.valid, res.reason
        e = pose_errors(model, res.T_camera_model, scene.T_camera_model(k), up_camera=_up(scene))
        assert e["position_m"] < 0.006, e
        assert e["heading_deg"] < 2.0, e
        assert res.inlier_fraction > 0.9


def test_segmentation_then_pose(scenes):
    train = scenes[0]
    colours = ColourModel.fit([train.rgb], [train.labels == 1], name="battery")
    scene = scenes[2]                                   # unseen, with an occluding rock
    truth = scene.labels == 1
    plain = segment(scene.rgb, colours)
    s = segmentation_scores(plain, truth)
    assert s["f1"] > 0.9, s
    res = estimate_pose(BOX, scene.depth, plain, scene.camera)
    assert res.valid, res.reason
    assert pose_errors(BOX, res.T_camera_model, scene.T_camera_model(0))["position_m"] < 0.008


def test_graph_cut_crf_does_not_hurt(scenes):
    pytest.importorskip("maxflow", reason="PyMaxflow (graph cuts) not installed")
    colours = ColourModel.fit([scenes[0].rgb], [scenes[0].labels == 1], name="battery")
    scene = scenes[2]
    truth = scene.labels == 1
    plain = segmentation_scores(segment(scene.rgb, colours), truth)["f1"]
    smooth = segmentation_scores(segment(scene.rgb, colours, crf_weight=2.0), truth)["f1"]
    assert smooth >= plain - 0.01, (plain, smooth)


def test_wrong_shape_is_rejected(scenes):
    scene = scenes[1]
    # a cup model on the box's points, and the box model on the cup's points: both rejected
    for k, model in [(0, CUP), (1, BOX)]:
        res = estimate_pose(model, scene.depth, scene.labels == k + 1, scene.camera)
        assert not res.valid and "surface" in res.reason
    # a blue bag: a lumpy ellipsoid blob of points is no box
    rng = np.random.default_rng(1)
    d = rng.normal(size=(800, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bag = d * [0.12, 0.09, 0.07] * (1 + 0.05 * rng.normal(size=(800, 1))) + [0, 0, 0.8]
    bag = bag[bag[:, 2] < 0.8]                           # the half the camera sees
    res = estimate_pose_from_points(BOX, bag, rng=rng)
    assert not res.valid


def test_free_space_counts_see_through():
    cam = default_camera(64, 48)
    depth = np.full((48, 64), 1.0)                       # a wall 1 m away
    fs = FreeSpace(depth, cam.fx, cam.fy, cam.cx, cam.cy)
    pts, nrm = BOX.sample_surface(300)
    R = np.eye(3)[None]
    assert fs.violations(pts, nrm, R, np.array([[0, 0, 0.6]]))[0] == pytest.approx(1.0)  # in front: sees through
    assert fs.violations(pts, nrm, R, np.array([[0, 0, 1.3]]))[0] == 0.0                  # behind: occluded


def test_bad_input(scenes):
    scene = scenes[0]
    none = estimate_pose(BOX, scene.depth, np.zeros_like(scene.labels, bool), scene.camera)
    assert not none.valid and "no foreground" in none.reason
    holes = estimate_pose(BOX, np.where(scene.labels == 1, 0.0, scene.depth), scene.labels == 1, scene.camera)
    assert not holes.valid and "depth" in holes.reason
    with pytest.raises(DataError, match="different sizes"):
        estimate_pose(BOX, scene.depth[:-1], scene.labels == 1, scene.camera)
    huge = estimate_pose(BoxModel((2.0, 2.0, 1.0)), scene.depth, scene.labels == 2, scene.camera)
    assert not huge.valid


def test_cli_objpose(scenes, tmp_path):
    from PIL import Image

    from posekit.cli.main import main
    from posekit.io.opencv_calibration import write_camera_calibration

    scene = scenes[1]
    Image.fromarray(scene.rgb).save(tmp_path / "rgb.png")
    Image.fromarray(np.round(scene.depth * 1000).astype(np.uint16)).save(tmp_path / "depth.png")
    write_camera_calibration(tmp_path / "cam.yaml", scene.camera)
    ColourModel.fit([scenes[0].rgb], [scenes[0].labels == 1], name="battery").save(tmp_path / "yellow.npz")
    rc = main(["objpose", str(tmp_path / "rgb.png"), str(tmp_path / "depth.png"), "--camera",
               str(tmp_path / "cam.yaml"), "--model", "box:0.19x0.26x0.075", "--class-model",
               str(tmp_path / "yellow.npz"), "-o", str(tmp_path / "res"), "--quiet"])
    assert rc == 0
    out = json.loads(next((tmp_path / "res").rglob("objpose.json")).read_text())
    assert out["valid"]
    T = np.array(out["T_camera_model"])
    assert np.linalg.norm(T[:3, 3] - scene.T_camera_model(0)[:3, 3]) < 0.008
    assert next((tmp_path / "res").rglob("overlay.png")).stat().st_size > 1000
    # with learned CRF weights (structured SVM) in place of the per-pixel colour decision
    from posekit.objpose.crf_learning import UnaryWeights

    colours = ColourModel.load(tmp_path / "yellow.npz")
    UnaryWeights.fit([scenes[0].rgb], [scenes[0].labels == 1], colours).save(tmp_path / "crf.npz")
    rc = main(["objpose", str(tmp_path / "rgb.png"), str(tmp_path / "depth.png"), "--camera",
               str(tmp_path / "cam.yaml"), "--model", "box:0.19x0.26x0.075", "--class-model",
               str(tmp_path / "yellow.npz"), "--crf-weights", str(tmp_path / "crf.npz"), "-o",
               str(tmp_path / "res2"), "--no-plot", "--quiet"])
    assert rc == 0
    out = json.loads(next((tmp_path / "res2").rglob("objpose.json")).read_text())
    assert out["valid"]
    assert np.linalg.norm(np.array(out["T_camera_model"])[:3, 3] - scene.T_camera_model(0)[:3, 3]) < 0.008
    # a finished run whose pose is rejected (a cup fitted to the box's points) exits with 3
    Image.fromarray(((scene.labels == 1) * 255).astype(np.uint8)).save(tmp_path / "mask.png")
    rc = main(["objpose", str(tmp_path / "rgb.png"), str(tmp_path / "depth.png"), "--camera",
               str(tmp_path / "cam.yaml"), "--model", "cup:0.04,0.1", "--mask", str(tmp_path / "mask.png"), "-o",
               str(tmp_path / "res3"), "--no-plot", "--quiet"])
    assert rc == 3
    run = next((tmp_path / "res3").rglob("objpose.json")).parent
    assert not json.loads((run / "objpose.json").read_text())["valid"]
    assert (run / "config.yml").exists() and (run / "metrics.json").exists() and not (run / "overlay.png").exists()


def test_upside_down_sample_is_turned_over(scenes, monkeypatch):
    # the Scaling Series handing back the cup upside down (its wall fits the points as well):
    # validation rejects it (the camera sees through the hypothesised bottom) and the 180° turn
    # about a model axis recovers the true pose; without the turn the result stays rejected
    from posekit.objpose import pipeline
    from posekit.objpose.pipeline import PoseConfig
    from posekit.objpose.scaling_series import ScalingSeriesResult

    scene = scenes[1]
    truth = scene.T_camera_model(1)
    wrong = truth @ np.diag([1.0, -1.0, -1.0, 1.0])

    def upside_down(model, pts, t_initial, config, free_space=None, rng=None):
        return ScalingSeriesResult(T_camera_model=wrong.copy(), inlier_fraction=1.0, rounds=1, evaluations=1,
                                   particles_R=wrong[None, :3, :3], particles_t=wrong[None, :3, 3])

    monkeypatch.setattr(pipeline, "scaling_series", upside_down)
    up = _up(scene)
    res = estimate_pose(CUP, scene.depth, scene.labels == 2, scene.camera, PoseConfig(restarts=0))
    assert res.valid, res.reason
    assert pose_errors(CUP, res.T_camera_model, truth, up_camera=up)["rotation_deg"] < 2.0
    stuck = estimate_pose(CUP, scene.depth, scene.labels == 2, scene.camera, PoseConfig(restarts=0, try_flips=False))
    assert not stuck.valid and "sees through" in stuck.reason
