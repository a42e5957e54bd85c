"""resolve_sensor_frame: the order of evidence (sensor pose, VIEWPOINT, auto axis) and its errors."""

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.recognition.sensor_frame import R_MINUS_Z, resolve_sensor_frame


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_auto_axis_turns_a_minus_z_cloud_and_keeps_a_plus_z_one(rng):
    front = rng.uniform([-0.5, -0.4, 0.6], [0.5, 0.4, 2.0], size=(500, 3))
    keep = resolve_sensor_frame(front)
    assert keep.source == "identity" and keep.is_identity and keep.note == ""
    minus = front * [1, -1, -1]
    frame = resolve_sensor_frame(minus)
    assert frame.source == "identity+minus_z" and "-z" in frame.note
    np.testing.assert_array_equal(frame.T_scene_sensor[:3, :3], R_MINUS_Z)
    np.testing.assert_allclose(frame.to_sensor(minus), front, atol=1e-15)  # back in front of the sensor
    # 90 % behind is not "almost every point": auto keeps +z, which still sees 10 %
    mixed = np.vstack([minus[:450], front[:50]])
    assert resolve_sensor_frame(mixed).is_identity
    assert resolve_sensor_frame(mixed, min_axis_fraction=0.85).source == "identity+minus_z"


def test_sensor_pose_and_viewpoint_win_and_map_poses_back(rng):
    p_sensor = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5], size=(200, 3))
    c, s = np.cos(0.7), np.sin(0.7)
    T = _pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ R_MINUS_Z, [0.1, -0.2, 0.3])
    p_scene = p_sensor @ T[:3, :3].T + T[:3, 3]
    for kw, source in (({"sensor_pose": T}, "sensor_pose"), ({"viewpoint": T}, "viewpoint"),
                       ({"sensor_pose": T, "viewpoint": np.eye(4)}, "sensor_pose")):
        frame = resolve_sensor_frame(p_scene, **kw)
        assert frame.source == source and frame.note == ""  # a given pose is not second-guessed
        np.testing.assert_allclose(frame.to_sensor(p_scene), p_sensor, atol=1e-12)
        T_obj = _pose(np.eye(3), [0, 0, 1.0])
        np.testing.assert_allclose(frame.to_scene_pose(T_obj)[:3, 3], T[:3, :3] @ [0, 0, 1.0] + T[:3, 3])
    # an explicit axis applies on top of the given pose
    T_minus = T.copy()
    T_minus[:3, :3] = T[:3, :3] @ R_MINUS_Z  # a sensor looking along its own -z
    p_minus = p_sensor @ T_minus[:3, :3].T + T_minus[:3, 3]
    flipped = resolve_sensor_frame(p_minus, sensor_pose=T, optical_axis="minus_z")
    assert flipped.source == "sensor_pose+minus_z"
    np.testing.assert_allclose(flipped.to_sensor(p_minus), p_sensor, atol=1e-12)


def test_errors_name_what_is_wrong(rng):
    behind = rng.uniform([-0.5, -0.5, -2.0], [0.5, 0.5, -0.5], size=(100, 3))
    with pytest.raises(DataError, match="no scene point lies in front of the sensor"):
        resolve_sensor_frame(behind, optical_axis="plus_z")
    with pytest.raises(DataError, match="no scene point lies in front"):
        resolve_sensor_frame(-behind, optical_axis="minus_z")
    with pytest.raises(DataError, match="not a proper rotation"):
        resolve_sensor_frame(-behind, sensor_pose=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(DataError, match=r"\(4, 4\)"):
        resolve_sensor_frame(-behind, sensor_pose=np.eye(3))


def test_points_behind_are_dropped_only_in_a_given_or_derived_frame(rng):
    from posekit.recognition.pipeline_config import RecognitionConfig
    from posekit.recognition.recognize import _in_sensor_frame

    p = rng.uniform(-1.0, 1.0, (200, 3))
    p[:150, 2] = np.abs(p[:150, 2]) + 0.1                  # 150 in front, up to 50 behind (z-up table)
    n_front = int((p[:, 2] > 0).sum())
    kept, frame, notes = _in_sensor_frame(p, RecognitionConfig(), None, None)
    assert frame.source == "identity" and len(kept) == len(p) and not notes
    given, _, notes = _in_sensor_frame(p, RecognitionConfig(), np.eye(4), None)
    assert len(given) == n_front < len(p) and "behind the sensor" in notes[0]


def test_viewpoint_pose_of_a_cloud(rng):
    from posekit.recognition.sensor_frame import viewpoint_pose
    from posekit.types.cloud import PointCloud, Viewpoint

    xyz = rng.uniform(-1.0, 1.0, (10, 3))
    assert viewpoint_pose(PointCloud(xyz=xyz)) is None           # the identity says nothing
    c, s = np.cos(0.25), np.sin(0.25)                            # 0.5 rad about z, w first
    cloud = PointCloud(xyz=xyz, viewpoint=Viewpoint(origin=np.array([0.1, 0.2, 0.3]),
                                                    quat_wxyz=np.array([c, 0.0, 0.0, s])))
    T = viewpoint_pose(cloud)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(T[:2, :2], [[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]], atol=1e-12)
