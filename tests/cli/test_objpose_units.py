"""``posekit objpose --units``: a mesh model in cm is read as metres; an implausible size is warned about."""

import logging

import numpy as np
import pytest

from posekit.errors import ConfigError
from posekit.io.ply_write import write_ply
from posekit.objpose.models import BoxModel, model_from_spec
from posekit.types.cloud import TriangleMesh

BOX = BoxModel((0.19, 0.26, 0.075))


def _box_mesh_cm(units_note: str = "m") -> TriangleMesh:
    """The 0.19 × 0.26 × 0.075 m box, its vertices written in centimetres."""
    import trimesh

    box = trimesh.creation.box(extents=(19.0, 26.0, 7.5))
    return TriangleMesh(np.asarray(box.vertices), np.asarray(box.faces), units=units_note)


@pytest.fixture
def cm_files(tmp_path):
    """A cm box as a PLY that notes its units, and as a PLY that does not."""
    noted, plain = tmp_path / "box_noted.ply", tmp_path / "box_cm.ply"
    write_ply(_box_mesh_cm("cm"), noted)
    write_ply(_box_mesh_cm("m"), plain)   # the same numbers, no units comment
    return noted, plain


def test_mesh_units(cm_files):
    noted, plain = cm_files
    assert model_from_spec(str(noted)).radius == pytest.approx(BOX.radius, rel=0.02)          # auto: the note
    assert model_from_spec(str(plain), units="cm").radius == pytest.approx(BOX.radius, rel=0.02)
    assert model_from_spec(str(noted), units="cm").radius == pytest.approx(BOX.radius, rel=0.02)
    assert model_from_spec(str(plain), units="m").radius == pytest.approx(100 * BOX.radius, rel=0.02)  # kept
    assert model_from_spec(str(noted), units="m").radius == pytest.approx(100 * BOX.radius, rel=0.02)
    # auto without a note: the rule of posekit train (mm above a 5-unit diagonal)
    assert model_from_spec(str(plain)).radius == pytest.approx(BOX.radius / 10, rel=0.02)
    assert model_from_spec("box:0.19x0.26x0.075", units="mm").size == (0.19, 0.26, 0.075)  # shapes: metres


def test_units_setting_checked():
    from posekit.apps.objpose import ObjposeSettings
    from posekit.config import override

    with pytest.raises(ConfigError):
        override(ObjposeSettings(), {"units": "inch"})
    with pytest.raises(ConfigError):
        override(ObjposeSettings(), {"auto_mm_above": 0})


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    from PIL import Image

    from posekit.io.opencv_calibration import write_camera_calibration
    from posekit.objpose.scene_gen import default_camera, generate_scene

    d = tmp_path_factory.mktemp("scene")
    scene = generate_scene([("battery", BOX, 0.0, 0.0, 0.4, (0.95, 0.85, 0.1))], camera=default_camera(320, 240),
                           rng=np.random.default_rng(3))
    Image.fromarray(scene.rgb).save(d / "rgb.png")
    Image.fromarray(np.round(scene.depth * 1000).astype(np.uint16)).save(d / "depth.png")
    Image.fromarray(((scene.labels == 1) * 255).astype(np.uint8)).save(d / "mask.png")
    write_camera_calibration(d / "cam.yaml", scene.camera)
    return d, scene


def _objpose(d, model, tmp_path, *extra):
    from posekit.cli.main import main

    return main(["objpose", str(d / "rgb.png"), str(d / "depth.png"), "--camera", str(d / "cam.yaml"),
                 "--model", str(model), "--mask", str(d / "mask.png"), "-o", str(tmp_path / "res"), "--no-plot",
                 *extra])


@pytest.mark.parametrize("units", ["cm", "auto"])
def test_cli_cm_mesh_read_as_metres(scene_files, cm_files, tmp_path, capsys, units):
    import json

    d, scene = scene_files
    noted, plain = cm_files
    rc = _objpose(d, plain if units == "cm" else noted, tmp_path, "--units", units)
    assert rc == 0
    assert "wrong units" not in capsys.readouterr().err
    out = json.loads(next((tmp_path / "res").rglob("objpose.json")).read_text())
    assert out["model"]["radius_m"] == pytest.approx(BOX.radius, rel=0.02)
    assert np.linalg.norm(np.array(out["T_camera_model"])[:3, 3] - scene.T_camera_model(0)[:3, 3]) < 0.02


def test_implausible_size_warns(scene_files, cm_files, tmp_path, caplog, capsys):
    from posekit.apps.objpose import ObjposeSettings, run_objpose

    d, _ = scene_files
    _, plain = cm_files
    kw = {"camera": d / "cam.yaml", "rgb": d / "rgb.png", "depth": d / "depth.png", "mask": d / "mask.png",
          "output": tmp_path / "res", "plot": False}
    with caplog.at_level(logging.WARNING, logger="posekit"):
        run_objpose(model=str(plain), settings=ObjposeSettings(units="m"), **kw)   # a 34 m box, a 0.3 m object
        run_objpose(model="box:0.002x0.002x0.002", **kw)                          # under a few mm
        run_objpose(model=str(plain), settings=ObjposeSettings(units="cm"), **kw)  # plausible: silent
    msgs = [r.getMessage() for r in caplog.records if "wrong units" in r.getMessage()]
    assert len(msgs) == 2, msgs
    assert "box_cm.ply" in msgs[0] and "0.00346 m across" in msgs[1]
    assert 30 < float(msgs[0].split(" is ")[1].split(" m")[0]) < 34       # the diagonal is 33.6 m
    extent = float(msgs[0].split("extend ")[1].split(" m")[0])
    assert 0.1 < extent < 0.4
    _objpose(d, plain, tmp_path, "--units", "m")  # the CLI says it on stderr
    assert "WARNING: model " in capsys.readouterr().err


def test_cli_units_choices(scene_files, tmp_path):
    d, _ = scene_files
    with pytest.raises(SystemExit):
        _objpose(d, "box:0.19x0.26x0.075", tmp_path, "--units", "inch")


def test_implausible_size_names_the_likely_unit_and_is_in_metrics(scene_files, cm_files, tmp_path, caplog):
    """Issue 23: the warning says which unit the file's numbers look like, and metrics.json keeps it."""
    import json

    from posekit.apps.objpose import ObjposeSettings, run_objpose

    d, _ = scene_files
    _, plain = cm_files
    kw = {"camera": d / "cam.yaml", "rgb": d / "rgb.png", "depth": d / "depth.png", "mask": d / "mask.png",
          "plot": False}
    with caplog.at_level(logging.WARNING, logger="posekit"):
        run_objpose(model=str(plain), settings=ObjposeSettings(units="m"), output=tmp_path / "m", **kw)
        run_objpose(model=str(plain), output=tmp_path / "auto", **kw)  # auto, no note: mm (> 5 units), 10x small
    as_m, as_mm = (r.getMessage() for r in caplog.records if "wrong units" in r.getMessage())
    assert "box_cm.ply" in as_m and "look like cm, read as m: try --units cm" in as_m
    assert "box_cm.ply" in as_mm and "look like cm, read as mm: try --units cm" in as_mm
    metrics = json.loads(next((tmp_path / "m").rglob("metrics.json")).read_text())
    assert metrics["warnings"] == [as_m]
