"""Units where ``posekit recognize`` users meet them (issue 23): a scene in millimetres is detected
and read as mm as ``posekit train`` detects a model in mm; a trained model whose size is implausible
for the scene is a warning naming its file and the likely unit, in ``metrics.json`` too.  On the
PCL milk scene (metres, the milk carton at the identity pose)."""

from __future__ import annotations

import json
import logging
from dataclasses import replace

import numpy as np
import pytest

from posekit.apps.recognize import RecognitionConfig, model_size_warnings, run_recognize
from posekit.errors import DataError
from posekit.io.pcd import read_pcd
from posekit.io.pcd_write import write_pcd
from posekit.recognition.database import load_database, save_database
from posekit.recognition.pipeline_config import TrainingConfig
from posekit.recognition.recognize import RecognitionResult
from posekit.recognition.train import ModelSource, train_database
from posekit.types.cloud import PointCloud

MILK = "clouds/pcl_test/milk.pcd"
MILK_SCENE = "clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"


@pytest.fixture(scope="module")
def milk(tmp_path_factory):
    from conftest import data_path

    d = tmp_path_factory.mktemp("units")
    db = train_database([ModelSource("milk", read_pcd(data_path(MILK)), source="milk.pcd")], TrainingConfig(level=0))
    save_database(db, d / "milk.db.npz")
    scene = read_pcd(data_path(MILK_SCENE))
    write_pcd(PointCloud(xyz=scene.xyz * 1000.0), d / "scene_mm.pcd", precision="float64")
    return d, data_path(MILK_SCENE)


def _metrics(root):
    return json.loads(next(root.rglob("metrics.json")).read_text())


@pytest.mark.slow
def test_scene_in_mm_detected_and_metre_scene_silent(milk, tmp_path, caplog):
    d, scene_m = milk
    with caplog.at_level(logging.WARNING, logger="posekit"):
        plain = run_recognize(scene=scene_m, db=d / "milk.db.npz", output=tmp_path / "m", plot=False)
    assert [x.object_name for x in plain.detections] == ["milk"]
    assert plain.metrics["warnings"] == [] and not caplog.records  # a plausible model in a metre scene: silent
    with caplog.at_level(logging.WARNING, logger="posekit"):
        mm = run_recognize(scene=d / "scene_mm.pcd", db=d / "milk.db.npz", output=tmp_path / "mm", plot=False)
    assert any("read as millimetres" in r.getMessage() and "scene_mm.pcd" in r.getMessage() for r in caplog.records)
    assert [x.object_name for x in mm.detections] == ["milk"]
    T = mm.detections[0].T_camera_object  # metres: the true pose is the identity
    assert np.linalg.norm(T[:3, 3]) < 1e-3
    assert any("scaled by 0.001 to metres" in n for n in _metrics(tmp_path / "mm")["notes"])
    with pytest.raises(DataError, match="looks like millimetres"):  # units m: the scene is taken as it is
        run_recognize(RecognitionConfig(units="m"), scene=d / "scene_mm.pcd", db=d / "milk.db.npz",
                      output=tmp_path / "keep", plot=False)


@pytest.mark.slow
def test_model_in_the_wrong_units_is_named_with_the_likely_unit(milk):
    d, scene_m = milk
    db = load_database(d / "milk.db.npz")
    scene = read_pcd(scene_m).xyz
    true = float(db.objects[0]["diameter_m"])
    assert 0.15 < true < 0.4  # the carton: about 0.25 m
    nothing = RecognitionResult(detections=[], clusters=[], segmentation=None, timings={}, notes=[],
                                T_scene_sensor=np.eye(4))
    cfg = RecognitionConfig()
    assert model_size_warnings(db, scene, nothing, cfg) == []
    # the numbers of a cm file read as metres: 100x too large for the scene
    big = replace(db, objects=[{**db.objects[0], "diameter_m": true * 100, "units": "m", "source": "milk_cm.ply"}])
    (message,) = model_size_warnings(big, scene, nothing, cfg)
    assert "milk_cm.ply" in message and "look like cm, read as m" in message and "--units cm" in message
    # a cm file read as mm (train's auto rule: mm above 5 units), nothing detected, 10x smaller than the clusters
    small = replace(db, objects=[{**db.objects[0], "diameter_m": true / 10, "units": "mm", "source": "milk_cm.ply"}])
    clusters = _clusters([0.2, 0.25, 0.3])
    result = RecognitionResult(detections=[], clusters=clusters, segmentation=None, timings={}, notes=[],
                               T_scene_sensor=np.eye(4))
    (message,) = model_size_warnings(small, scene, result, cfg)
    assert "look like cm, read as mm" in message and "clusters measure" in message


def _clusters(extents):
    from posekit.recognition.recognize import ClusterReport

    return [ClusterReport(index=i, n_points=100, centroid=np.zeros(3), extent=e, n_hypotheses=0, detected=False,
                          reason="no match") for i, e in enumerate(extents)]
