"""Multi-view object pose: views at known camera poses -> fused candidates -> pose, and the CLI."""

import json

import numpy as np
import pytest

from posekit.errors import DataError, FormatError
from posekit.objpose.metrics import pose_errors
from posekit.objpose.models import BoxModel
from posekit.objpose.multiview import View, estimate_poses_multiview, fuse_views
from posekit.objpose.scene_gen import default_camera, generate_scene

BOX = BoxModel((0.19, 0.26, 0.075))
YELLOW = (0.95, 0.85, 0.1)
YAWS = (-0.5, 0.0, 0.5)


@pytest.fixture(scope="module")
def three_views():
    """One scene (the same ground, rocks and box) seen from three camera headings."""
    objs = [("battery", BOX, 0.04, -0.03, 0.7, YELLOW)]
    cam = default_camera(320, 240)
    return [generate_scene(objs, camera=cam, camera_yaw=yaw, rng=np.random.default_rng(42)) for yaw in YAWS]


def _views(scenes, false_patch=True, shift_view=None):
    views = []
    for k, s in enumerate(scenes):
        mask = s.labels == 1
        if k == 0 and false_patch:                       # a false detection in one view only
            mask = mask.copy()
            mask[200:225, 20:60] = True
        T = s.T_world_camera.copy()
        if k == shift_view:
            T[:3, 3] += [0.0, 0.04, 0.0]                 # a view whose camera pose is wrong by 4 cm
        views.append(View(s.depth, mask, s.camera, T))
    return views


def test_views_fuse_to_one_candidate_with_an_accurate_pose(three_views):
    truth = three_views[0].objects[0].T_world_model
    res = estimate_poses_multiview(BOX, _views(three_views), rng=np.random.default_rng(0))
    assert len(res.poses) == 1                           # the one-off false detection faded
    cp = res.poses[0]
    np.testing.assert_allclose(cp.candidate.xy, truth[:2, 3], atol=0.02)
    assert cp.valid, cp.reason
    assert cp.views_seen == 3 and cp.agreement > 0.9
    e = pose_errors(BOX, cp.T_world_model, truth, up_camera=np.array([0.0, 0.0, 1.0]))
    assert e["position_m"] < 0.006, e
    assert e["heading_deg"] < 2.0, e
    # T_world_model is the chosen view's camera pose times its T_camera_model
    s = three_views[cp.view_index]
    np.testing.assert_allclose(cp.T_world_model, s.T_world_camera @ cp.pose.T_camera_model, atol=1e-12)
    assert cp.to_dict()["valid"] is True


def test_refinement_on_all_views_beats_the_single_view_pose(three_views):
    # ICP on the points of all three views sees more of the box than any one view
    from posekit.objpose.multiview import MultiViewConfig

    truth = three_views[0].objects[0].T_world_model
    for seed in (0, 1):
        err = {}
        for refine in (True, False):
            res = estimate_poses_multiview(BOX, _views(three_views), MultiViewConfig(refine_all_views=refine),
                                           rng=np.random.default_rng(seed))
            err[refine] = pose_errors(BOX, res.poses[0].T_world_model, truth)["position_m"]
        assert err[True] < 0.0015 and err[True] < err[False], err


def test_a_single_view_false_detection_is_a_candidate_without_fusion(three_views):
    # the same false patch seen once: with one view it *is* a candidate (nothing to undo it)
    one = fuse_views(_views(three_views)[:1])
    assert len(one.candidates(0.7, 2)) == 2
    assert len(fuse_views(_views(three_views)).candidates(0.7, 2)) == 1


def test_a_view_that_disagrees_marks_the_pose_invalid(three_views):
    res = estimate_poses_multiview(BOX, _views(three_views, false_patch=False, shift_view=1),
                                   rng=np.random.default_rng(0))
    assert res.poses and not any(p.valid for p in res.poses)
    assert any("disagrees" in p.reason for p in res.poses)


def test_bad_views():
    cam = default_camera(32, 24)
    with pytest.raises(DataError, match="differ in size"):
        View(np.ones((24, 32)), np.zeros((24, 31), bool), cam, np.eye(4))
    with pytest.raises(DataError, match="at least one view"):
        fuse_views([])
    empty = View(np.zeros((24, 32)), np.zeros((24, 32), bool), cam, np.eye(4))
    with pytest.raises(DataError, match="no view has valid depth"):
        fuse_views([empty])


def _write_views(tmp_path, scenes, with_masks=True):
    from PIL import Image

    from posekit.geometry.quaternion import quaternion_xyzw_from_matrix
    from posekit.io.opencv_calibration import write_camera_calibration

    lines = ["# rgb depth tx ty tz qx qy qz qw mask"]
    for k, s in enumerate(scenes):
        Image.fromarray(s.rgb).save(tmp_path / f"rgb{k}.png")
        Image.fromarray(np.round(s.depth * 1000).astype(np.uint16)).save(tmp_path / f"depth{k}.png")
        Image.fromarray(((s.labels == 1) * 255).astype(np.uint8)).save(tmp_path / f"mask{k}.png")
        t, q = s.T_world_camera[:3, 3], quaternion_xyzw_from_matrix(s.T_world_camera[:3, :3])
        lines.append(" ".join([f"rgb{k}.png", f"depth{k}.png", *(f"{v:.9f}" for v in (*t, *q))]
                              + ([f"mask{k}.png"] if with_masks else [])))
    (tmp_path / "views.txt").write_text("\n".join(lines) + "\n")
    write_camera_calibration(tmp_path / "cam.yaml", scenes[0].camera)


def test_cli_objpose_views(three_views, tmp_path):
    from posekit.cli.main import main

    _write_views(tmp_path, three_views)
    rc = main(["objpose", "--views", str(tmp_path / "views.txt"), "--camera", str(tmp_path / "cam.yaml"),
               "--model", "box:0.19x0.26x0.075", "-o", str(tmp_path / "res"), "--quiet"])
    assert rc == 0
    out = json.loads(next((tmp_path / "res").rglob("objpose.json")).read_text())
    assert out["mode"] == "multiview" and out["valid"] and len(out["candidates"]) == 1
    T = np.array(out["candidates"][0]["T_world_model"])
    assert np.linalg.norm(T[:3, 3] - three_views[0].objects[0].T_world_model[:3, 3]) < 0.008
    assert next((tmp_path / "res").rglob("candidates.png")).stat().st_size > 1000


def test_cli_objpose_views_bad_input(three_views, tmp_path, capsys):
    from posekit.cli.main import main
    from posekit.io.rgbd_views import read_views

    _write_views(tmp_path, three_views[:1], with_masks=False)
    common = ["--camera", str(tmp_path / "cam.yaml"), "--model", "box:0.19x0.26x0.075", "-o",
              str(tmp_path / "res"), "--quiet"]
    assert main(["objpose", "--views", str(tmp_path / "views.txt"), *common]) != 0
    assert "no MASK column" in capsys.readouterr().err
    assert main(["objpose", *common]) != 0
    assert "needs rgb and depth, or views" in capsys.readouterr().err
    (tmp_path / "bad.txt").write_text("# header\nrgb0.png depth0.png 0 0 0 0 0 0\n")
    with pytest.raises(FormatError, match="9 or 10 fields") as err:
        read_views(tmp_path / "bad.txt")
    assert err.value.line == 2
    (tmp_path / "badq.txt").write_text("rgb0.png depth0.png 0 0 0 0 0 0 2\n")
    with pytest.raises(FormatError, match="unit quaternion"):
        read_views(tmp_path / "badq.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(FormatError, match="at least one view"):
        read_views(tmp_path / "empty.txt")
