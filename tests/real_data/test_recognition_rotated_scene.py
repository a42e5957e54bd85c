"""Recognition in the sensor's frame: PCL's correspondence-grouping scene (the test scene turned
180° about x, every point at z < 0), a given sensor pose, and scenes the sensor cannot see."""

import json

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.recognition.database import load_database, save_database
from posekit.recognition.pipeline_config import RecognitionConfig, TrainingConfig
from posekit.recognition.recognize import recognize
from posekit.recognition.sensor_frame import R_MINUS_Z
from posekit.recognition.train import ModelSource, train_database

MILK = "clouds/pcl_test/milk.pcd"
ROTATED_SCENE = "clouds/pcl_tutorials/correspondence_grouping/milk_cartoon_all_small_clorox.pcd"
#: the milk's pose in the rotated scene: identity in the test scene (milk.pcd is cut out of it),
#: then the scene's own 180° turn about x
T_TRUE = np.diag([1.0, -1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def milk_db(tmp_path_factory):
    from conftest import data_path

    from posekit.io.pcd import read_pcd

    db = train_database([ModelSource("milk", read_pcd(data_path(MILK)))], TrainingConfig(level=0))
    path = tmp_path_factory.mktemp("db") / "milk.db.npz"
    save_database(db, path)
    return path


def _errors(T, T_true):
    dR = T[:3, :3].T @ T_true[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    return float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])), angle


def _rotated_scene(shared_data):
    from posekit.io.pcd import read_pcd

    cloud = read_pcd(shared_data(ROTATED_SCENE))
    xyz = cloud.xyz[np.isfinite(cloud.xyz).all(axis=1)]
    assert (xyz[:, 2] < 0).all()  # the file's premise: the camera looks along -z
    return xyz


@pytest.mark.slow
def test_rotated_pcl_scene_finds_the_milk_at_the_turned_pose(milk_db, shared_data):
    xyz = _rotated_scene(shared_data)
    db = load_database(milk_db)
    result = recognize(xyz, db, RecognitionConfig())  # optical axis auto-detected as -z
    assert any("-z" in n for n in result.notes), result.notes
    np.testing.assert_array_equal(result.T_scene_sensor[:3, :3], R_MINUS_Z)
    milk = [d for d in result.detections if d.object_name == "milk"]
    assert len(milk) == 1 and len(result.detections) == 1, [c.reason for c in result.clusters]
    dt, dr = _errors(milk[0].T_camera_object, T_TRUE)
    assert dt <= 1e-3 and dr <= 0.5, (dt, dr)
    # the cluster centroids are reported in the cloud's frame too (z < 0 like the points)
    assert all(c.centroid[2] < 0 for c in result.clusters)
    # the same with the sensor pose given (180° about x): no auto-detection note, same pose
    given = recognize(xyz, db, RecognitionConfig(), sensor_pose=T_TRUE)
    assert not any("-z" in n for n in given.notes)
    dt, dr = _errors(given.detections[0].T_camera_object, T_TRUE)
    assert dt <= 1e-3 and dr <= 0.5, (dt, dr)


def test_a_sensor_that_sees_nothing_is_an_error(milk_db, shared_data):
    xyz = _rotated_scene(shared_data)
    db = load_database(milk_db)
    with pytest.raises(DataError, match="no scene point lies in front of the sensor"):
        recognize(xyz, db, RecognitionConfig(optical_axis="plus_z"))
    # filters that keep nothing: named, not an empty segmentation's traceback
    from posekit.config import load_config

    cut = load_config(RecognitionConfig, {"filters": [{"kind": "pass_through", "axis": "z", "min": 5.0, "max": 6.0}]})
    with pytest.raises(DataError, match="pass_through"):
        recognize(xyz, db, cut)


@pytest.mark.slow
def test_cli_rotated_scene_and_exit_code_1(milk_db, shared_data, tmp_path, capsys):
    from posekit.cli.main import main

    scene = str(shared_data(ROTATED_SCENE))
    out = tmp_path / "res"
    assert main(["recognize", scene, "--db", str(milk_db), "-o", str(out), "--no-plot", "--quiet"]) == 0
    det = json.loads((out / "recognize" / "latest" / "detections.json").read_text())
    assert [d["object"] for d in det["detections"]] == ["milk"]
    dt, dr = _errors(np.array(det["detections"][0]["T_camera_object"]), T_TRUE)
    assert dt <= 1e-3 and dr <= 0.5
    assert np.array_equal(np.array(det["T_scene_sensor"]), T_TRUE)
    # --sensor-pose in the VIEWPOINT order (t, q_wxyz): 180° about x is q = (0, 1, 0, 0)
    assert main(["recognize", scene, "--db", str(milk_db), "-o", str(out), "--no-plot", "--quiet",
                 "--sensor-pose", "0", "0", "0", "0", "1", "0", "0"]) == 0
    det = json.loads((out / "recognize" / "latest" / "detections.json").read_text())
    assert _errors(np.array(det["detections"][0]["T_camera_object"]), T_TRUE)[0] <= 1e-3
    assert main(["recognize", scene, "--db", str(milk_db), "-o", str(out), "--no-plot",
                 "--set", "optical_axis=plus_z"]) == 1
    assert "no scene point lies in front of the sensor" in capsys.readouterr().err
