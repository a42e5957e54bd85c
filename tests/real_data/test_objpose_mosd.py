"""Real Kinect scenes (mOSD): colour segmentation against the per-point labels, and a sized box
fitted to a labelled object that puts its points on the model surface (bench/objpose.py runs all)."""

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.objpose.models import BoxModel
from posekit.objpose.pipeline import PoseConfig, estimate_pose_from_points
from posekit.objpose.segmentation import ColourModel, segment, segmentation_scores
from posekit.objpose.sizing import plane_frame, size_models_on_plane
from posekit.objpose.validation import surface_fraction


def _load(shared_data, rel):
    from posekit.io.pcd import read_pcd

    c = read_pcd(shared_data(f"clouds/mosd/{rel}.pcd"))
    return c.xyz, c.labels, c.colors[:, :3].reshape(480, 640, 3)


def test_mosd_box_pose_puts_the_labelled_points_on_the_surface(shared_data):
    xyz, labels, _ = _load(shared_data, "test/test0")
    up, c0 = plane_frame(xyz[(labels > 0) & (labels < 10)])          # the table
    pts = xyz[(labels // 10 == 3) & np.isfinite(xyz).all(1)]          # the flat box on it
    box, _, _ = size_models_on_plane(pts, up, c0)
    # the mOSD box lies flat: about 19 x 25 cm, 6 cm high (independent of the fitted pose)
    assert sorted(box.size) == pytest.approx([0.06, 0.194, 0.246], abs=0.01)
    res = estimate_pose_from_points(box, pts, PoseConfig(), rng=np.random.default_rng(3))
    assert res.valid, res.reason
    assert surface_fraction(box, pts, res.T_camera_model, 0.01, visibility=False) >= 0.98
    # the fitted box's shortest edge stands on the table normal
    k = int(np.argmin(box.size))
    assert abs(res.T_camera_model[:3, k] @ up) > 0.99


def test_mosd_colour_segmentation_on_an_unseen_scene(shared_data):
    _, lab_train, rgb_train = _load(shared_data, "test/test16")
    _, lab_test, rgb_test = _load(shared_data, "test/test0")
    colours = ColourModel.fit([rgb_train], [lab_train.reshape(480, 640) >= 20], name="objects")
    lab = lab_test.reshape(480, 640)
    valid = lab > 0
    s = segmentation_scores(segment(rgb_test, colours)[valid], (lab >= 20)[valid])
    assert s["precision"] > 0.9 and s["f1"] > 0.75, s


def test_sizing_bad_input():
    with pytest.raises(DataError):
        plane_frame(np.zeros((2, 3)))
    with pytest.raises(DataError):
        size_models_on_plane(np.zeros((5, 3)), np.array([0, 0, 1.0]), np.zeros(3))
    assert isinstance(size_models_on_plane(np.random.default_rng(0).uniform(0, 0.1, (100, 3)),
                                           np.array([1.0, 0, 0]), np.zeros(3))[0], BoxModel)
