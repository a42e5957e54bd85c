"""Multi-view candidate map: objects seen repeatedly become candidates, one-off false alarms fade."""

import numpy as np
import pytest

from posekit.errors import ConfigError
from posekit.geometry.se3 import transform_points
from posekit.objpose.candidates import CandidateMap
from posekit.objpose.models import BoxModel
from posekit.objpose.pipeline import points_from_mask
from posekit.objpose.scene_gen import default_camera, generate_scene


def test_false_alarm_fades_object_stays(rng):
    cmap = CandidateMap((-1.0, -1.0), (2.0, 2.0), 0.05)
    ground = np.c_[rng.uniform(-1, 1, (20000, 2)), np.zeros(20000)]
    obj = np.linalg.norm(ground[:, :2] - [0.3, -0.2], axis=1) < 0.08
    for view in range(4):
        fg = obj.copy()
        if view == 0:                                     # one false detection in one view
            fg |= np.linalg.norm(ground[:, :2] - [-0.5, 0.5], axis=1) < 0.08
        cmap.update(ground, fg)
    cands = cmap.candidates()
    assert len(cands) == 1
    np.testing.assert_allclose(cands[0].xy, [0.3, -0.2], atol=0.03)
    with pytest.raises(ConfigError):
        CandidateMap((0, 0), (1, 1), 0.05, p_detect=0.1, p_false_alarm=0.2)


def test_rendered_views_fuse_to_the_box_position():
    box = BoxModel((0.19, 0.26, 0.075))
    cam = default_camera(160, 120)
    cmap = CandidateMap((-0.5, -0.5), (1.0, 1.0), 0.03)
    for k, yaw in enumerate([0.0, 0.6, -0.6]):
        s = generate_scene([("battery", box, 0.05, -0.04, 0.3, (0.95, 0.85, 0.1))], camera=cam,
                           camera_yaw=yaw, rng=np.random.default_rng(k))
        valid = s.depth > 0
        pts_cam = points_from_mask(s.depth, valid, s.camera)
        fg = (s.labels == 1)[valid]
        cmap.update(transform_points(s.T_world_camera, pts_cam), fg)
    cands = cmap.candidates()
    assert len(cands) >= 1
    np.testing.assert_allclose(cands[0].xy, [0.05, -0.04], atol=0.03)
