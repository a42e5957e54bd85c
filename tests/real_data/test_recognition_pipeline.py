"""End to end: the PCL milk scene, the database format, mOSD segmentation, bad input, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from posekit.config import load_config
from posekit.errors import FormatError
from posekit.recognition.database import load_database, save_database
from posekit.recognition.pipeline_config import RecognitionConfig, SegmentationConfig, TrainingConfig
from posekit.recognition.recognize import recognize
from posekit.recognition.segment import segment_scene
from posekit.recognition.train import ModelSource, train_database

MILK = "clouds/pcl_test/milk.pcd"
MILK_SCENE = "clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"


@pytest.fixture(scope="module")
def milk_db(tmp_path_factory):
    from conftest import data_path

    from posekit.io.pcd import read_pcd

    model = read_pcd(data_path(MILK))
    db = train_database([ModelSource("milk", model)], TrainingConfig(level=0))
    path = tmp_path_factory.mktemp("db") / "milk.db.npz"
    save_database(db, path)
    return path


def _rotation_error_deg(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_milk_scene_found_with_identity_pose(milk_db, shared_data):
    from posekit.io.pcd import read_pcd

    scene = read_pcd(shared_data(MILK_SCENE))
    db = load_database(milk_db)
    result = recognize(scene.xyz, db, RecognitionConfig())
    milk = [d for d in result.detections if d.object_name == "milk"]
    assert len(milk) == 1, [c.reason for c in result.clusters]
    T = milk[0].T_camera_object  # true pose: identity (milk.pcd is cut out of the scene)
    assert np.linalg.norm(T[:3, 3]) < 1e-3
    assert _rotation_error_deg(T[:3, :3]) < 0.5
    assert milk[0].inlier_fraction > 0.95
    # the other clusters are not milk: no second detection
    assert len(result.detections) == 1
    # reproducible: same scene, same seed -> same detections
    again = recognize(scene.xyz, db, RecognitionConfig())
    np.testing.assert_array_equal(again.detections[0].T_camera_object, T)
    # a VFH database query finds it too
    vfh = recognize(scene.xyz, db, load_config(RecognitionConfig, {"matching": {"descriptor": "vfh"}}))
    assert [d.object_name for d in vfh.detections] == ["milk"]
    assert np.linalg.norm(vfh.detections[0].T_camera_object[:3, 3]) < 1e-3


def test_database_round_trip_and_version(milk_db, tmp_path):
    db = load_database(milk_db)
    assert db.object_names == ["milk"] and db.desc_vfh.shape == (db.n_views, 308)
    assert db.desc_esf.shape == (db.n_views, 640) and db.crh_view_ray.shape == (db.n_views, 90)
    assert db.desc_cvfh.shape[1] == 308 and set(db.cvfh_view) == set(range(db.n_views))
    # another version: a clear error
    with np.load(milk_db, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    manifest = json.loads(bytes(arrays["manifest"]).decode())
    manifest["version"] = 99
    arrays["manifest"] = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
    bad = tmp_path / "old.npz"
    np.savez(bad, **arrays)
    with pytest.raises(FormatError, match="version 99"):
        load_database(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(FormatError):
        load_database(junk)


def test_bad_scenes_give_documented_empty_results(milk_db, rng):
    db = load_database(milk_db)
    # no plane: a ball in mid-air -> "no dominant plane" note, the ball is still clustered
    d = rng.normal(size=(3000, 3))
    ball = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.05 + [0, 0, 1.0]
    res = recognize(ball, db, RecognitionConfig())
    assert any("no dominant plane" in n for n in res.notes)
    assert res.detections == [] and len(res.clusters) == 1 and not res.clusters[0].detected
    # a wall larger than any model: reported, not matched
    xy = rng.uniform(-1, 1, size=(20000, 2))
    wall = np.column_stack([xy, 2.0 + 0.3 * xy[:, 0] ** 2])
    res = recognize(wall, db, load_config(RecognitionConfig, {"segmentation": {"remove_plane": False,
                                                                                "max_cluster_size": None}}))
    assert res.detections == []
    assert "larger than any model" in res.clusters[0].reason
    with pytest.raises(Exception, match="no finite points"):
        recognize(np.full((10, 3), np.nan), db)
    with pytest.raises(Exception, match="millimetres"):  # mixed units: a scene in mm
        recognize(ball * 1000.0, db)


def test_mosd_segmentation_precision_recall(shared_data):
    from posekit.io.pcd import read_pcd

    cloud = read_pcd(shared_data("clouds/mosd/test/test0.pcd"))
    ok = cloud.finite_mask()
    xyz, lab = cloud.xyz[ok], cloud.labels[ok].astype(int)
    obj = np.where(lab >= 20, lab // 10, np.where(lab >= 1, 1, 0))
    cfg = SegmentationConfig(plane_threshold=0.01, cluster_tolerance=0.01, min_cluster_size=300,
                             max_cluster_size=None)
    seg = segment_scene(xyz, cfg, np.random.default_rng(0))
    # object_points are rows of xyz (no filter ran): map back exactly
    from scipy.spatial import cKDTree

    _, rows = cKDTree(xyz).query(seg.object_points)
    assert (obj[rows] == 1).mean() < 0.01  # table removed
    assert len(seg.clusters) == 2  # one cluster per object
    for o in (2, 3):
        best = max(seg.clusters, key=lambda c: (obj[rows[c]] == o).sum())
        tp = (obj[rows[best]] == o).sum()
        assert tp / len(best) > 0.99  # precision
        assert tp / (obj == o).sum() > 0.95  # recall


@pytest.mark.slow
def test_cli_train_and_recognize(tmp_path, shared_data):
    milk = shared_data(MILK)
    scene = shared_data(MILK_SCENE)
    db = tmp_path / "m.npz"
    cfg = tmp_path / "t.yaml"
    cfg.write_text("level: 0\nesf_samples: 5000\n")
    r = subprocess.run([sys.executable, "-m", "posekit", "train", str(milk), "--write", str(db), "--config", str(cfg),
                        "--quiet"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    pipe = tmp_path / "p.yaml"
    pipe.write_text("matching: {descriptor: vfh}\n")
    r = subprocess.run([sys.executable, "-m", "posekit", "recognize", str(scene), "--db", str(db), "--config",
                        str(pipe), "-o", str(tmp_path / "res"), "--quiet"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "res" / "recognize" / "latest" / "detections.json").read_text())
    assert [d["object"] for d in out["detections"]] == ["milk"]
    assert np.abs(np.array(out["detections"][0]["T_camera_object"]) - np.eye(4)).max() < 1e-3
    assert (tmp_path / "res" / "recognize" / "latest" / "overlay.png").stat().st_size > 1000
    assert "filters" in out["timings_s"]
    run = tmp_path / "res" / "recognize" / "latest"
    assert {"config.yml", "metrics.json"} <= {p.name for p in run.iterdir()}
    assert json.loads((run / "metrics.json").read_text())["detections"] == 1
    from posekit.batch.jobs import job_spec

    assert set(job_spec("recognize").inputs()) == {"scene", "db", "plot", "sensor_pose"}


def test_derived_structures_are_built_once_per_database_and_dropped_with_it():
    import gc

    from posekit.recognition import database

    class Db:  # any object that can be weakly referenced stands in for a ViewDatabase
        pass

    db, builds = Db(), []

    def build():
        builds.append(1)
        return [len(builds)]

    first = database.derived(db, "test", (0.005,), build)
    assert database.derived(db, "test", (0.005,), build) is first and len(builds) == 1
    assert database.derived(db, "test", (0.01,), build) == [2]  # other settings: built again
    n = len(database._DERIVED)
    del db
    gc.collect()
    assert len(database._DERIVED) == n - 2
