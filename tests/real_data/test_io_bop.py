"""BOP annotations (LM-O scene 2): millimetres converted to metres, models vs models_info, round trips."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

from posekit.errors import FormatError
from posekit.io.bop import (
    BopCamera,
    BopModelInfo,
    read_bop_model,
    read_models_info,
    read_scene_camera,
    read_scene_gt,
    write_models_info,
    write_scene_camera,
    write_scene_gt,
)

LMO = "objects/lmo"
LMO_IDS = [1, 5, 6, 8, 9, 10, 11, 12]


def test_scene_gt_poses_in_metres(shared_data):
    gt = read_scene_gt(shared_data(f"{LMO}/test/000002/scene_gt.json"))
    assert len(gt) == 200  # SOURCES.md: all 200 test images
    assert sum(len(v) for v in gt.values()) == 1517
    assert {p.obj_id for v in gt.values() for p in v} == set(LMO_IDS)
    first = gt[3][0]
    # first entry of the file: cam_t_m2c [161.68945982, -113.74032768, 1112.83112737] mm, obj_id 1
    assert first.obj_id == 1
    np.testing.assert_allclose(first.T_camera_model[:3, 3], [0.16168945982, -0.11374032768, 1.11283112737])
    np.testing.assert_allclose(first.T_camera_model[0, :3], [0.87547542, 0.47867615, -0.06858282])
    np.testing.assert_array_equal(first.T_camera_model[3], [0, 0, 0, 1])
    # dataset_info.md: object distances 346 - 1500 mm
    dist = np.array([np.linalg.norm(p.T_camera_model[:3, 3]) for v in gt.values() for p in v])
    assert 0.34 < dist.min() and dist.max() < 1.51


def test_scene_camera_intrinsics(shared_data):
    cams = read_scene_camera(shared_data(f"{LMO}/test/000002/scene_camera.json"))
    assert len(cams) == 200
    K = cams[3].K
    # SOURCES.md: fx 572.4114, fy 573.57043, cx 325.2611, cy 242.04899
    np.testing.assert_allclose([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], [572.4114, 573.57043, 325.2611, 242.04899])
    assert cams[3].depth_scale_mm == 1.0 and cams[3].depth_scale_m == 1e-3
    assert cams[3].T_camera_world is None


def test_models_info_in_metres(shared_data):
    infos = read_models_info(shared_data(f"{LMO}/models/models_info.json"))
    assert sorted(infos) == LMO_IDS
    # models_info.json: obj 1 diameter 102.099 mm, min_x -37.9343 mm, size_z 91.769 mm
    assert infos[1].diameter_m == pytest.approx(0.102099)
    assert infos[1].bbox_min_m[0] == pytest.approx(-0.0379343)
    assert infos[1].bbox_size_m[2] == pytest.approx(0.091769)


@pytest.mark.parametrize("obj_id", LMO_IDS)
def test_lmo_meshes_in_mm_agree_with_models_info(shared_data, obj_id):
    info = read_models_info(shared_data(f"{LMO}/models/models_info.json"))[obj_id]
    mesh = read_bop_model(shared_data(f"{LMO}/models"), obj_id)
    assert mesh.units == "m"
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(lo, info.bbox_min_m, atol=2e-6)  # models_info rounds to 1e-4 mm .. 1e-3 mm
    np.testing.assert_allclose(hi - lo, info.bbox_size_m, atol=2e-6)
    hull = mesh.vertices[ConvexHull(mesh.vertices).vertices]
    assert pdist(hull).max() == pytest.approx(info.diameter_m, rel=1e-4)


def test_round_trips(tmp_path, shared_data):
    gt = read_scene_gt(shared_data(f"{LMO}/test/000002/scene_gt.json"))
    write_scene_gt(gt, tmp_path / "scene_gt.json")
    back = read_scene_gt(tmp_path / "scene_gt.json")
    assert sorted(back) == sorted(gt)
    for k in gt:
        assert [p.obj_id for p in back[k]] == [p.obj_id for p in gt[k]]
        for a, b in zip(back[k], gt[k]):
            np.testing.assert_allclose(a.T_camera_model, b.T_camera_model, rtol=1e-15, atol=1e-15)
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 1.5]
    cams = {0: BopCamera(K=np.array([[500.0, 0, 320], [0, 501, 240], [0, 0, 1]]), depth_scale_mm=0.1,
                         T_camera_world=T)}
    write_scene_camera(cams, tmp_path / "scene_camera.json")
    cam = read_scene_camera(tmp_path / "scene_camera.json")[0]
    np.testing.assert_allclose(cam.K, cams[0].K)
    np.testing.assert_allclose(cam.T_camera_world, T, atol=1e-15)
    assert cam.depth_scale_mm == 0.1
    sym = np.eye(4)
    sym[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    sym[:3, 3] = [0.0, 0.0, 0.002]
    infos = {3: BopModelInfo(obj_id=3, diameter_m=0.15, bbox_min_m=np.array([-0.05, -0.06, -0.07]),
                             bbox_size_m=np.array([0.1, 0.12, 0.14]), symmetries_discrete=sym[None],
                             symmetries_continuous=[(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.001]))])}
    write_models_info(infos, tmp_path / "models_info.json")
    text = (tmp_path / "models_info.json").read_text()
    assert '"diameter": 150.0' in text  # written back in millimetres
    info = read_models_info(tmp_path / "models_info.json")[3]
    assert info.diameter_m == pytest.approx(0.15)
    np.testing.assert_allclose(info.symmetries_discrete[0], sym, atol=1e-15)
    np.testing.assert_allclose(info.symmetries_continuous[0][1], [0, 0, 0.001], atol=1e-15)


@pytest.mark.parametrize("text, message, line", [
    ("", "file is empty", 1),
    ('{\n "1": [\n  {"obj_id": 1, "cam_R_m2c": [1, 0, 0]\n', "invalid JSON", 4),
    ('{\n "1": [{"obj_id": 1, "cam_t_m2c": [0, 0, 1]}]\n}', "entry '1' has no 'cam_R_m2c'", 2),
    ('{\n "1": [{"obj_id": 1, "cam_R_m2c": [2, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 1]}]\n}',
     "'cam_R_m2c' of entry '1' is not a rotation", 2),
    ('{\n "x": []\n}', "expected an integer image id as key, got 'x'", 2),
    ('{\n "1": [{"obj_id": 1, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 1]}]\n}',
     "'cam_t_m2c' of entry '1' must be 3 finite numbers, got 2", 2),
])
def test_bad_scene_gt(tmp_path, text, message, line):
    path = tmp_path / "scene_gt.json"
    path.write_text(text)
    with pytest.raises(FormatError, match=rf"scene_gt\.json:{line}: {message}"):
        read_scene_gt(path)


def test_cli_info_on_bop_files(shared_data, capsys):
    from posekit.cli.main import main

    assert main(["info", str(shared_data(f"{LMO}/models/models_info.json")), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"objects": 8' in out and "0.102099" in out
