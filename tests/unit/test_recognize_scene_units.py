"""``recognize --units auto`` (apps/recognize.py): a scene too far for metres is read as millimetres
only when the millimetre reading is plausible; otherwise it is refused naming the file (issue 23)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from posekit.apps.recognize import RecognitionConfig, _scene_in_metres
from posekit.apps.report_md import metrics_tables
from posekit.errors import DataError
from posekit.types.cloud import PointCloud


def _scene(median_range: float) -> PointCloud:
    """Points in every direction at 0.9 to 1.1 × ``median_range`` (units) from the sensor."""
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(2001, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return PointCloud(xyz=directions * median_range * rng.uniform(0.9, 1.1, (2001, 1)))


def test_a_plausible_millimetre_scene_is_scaled_with_a_note():
    cloud = _scene(1200.0)  # 1.2 m read as mm
    median = float(np.median(np.linalg.norm(cloud.xyz, axis=1)))
    scaled, _, notes = _scene_in_metres(cloud, Path("scene_mm.pcd"), RecognitionConfig(), None)
    np.testing.assert_allclose(scaled.xyz, cloud.xyz * 0.001)
    (note,) = notes
    assert "read as millimetres" in note and "scaled by 0.001 to metres" in note and f"{median:.4g} units" in note
    text = "\n".join(metrics_tables({"notes": notes}))
    assert "read as millimetres" in text  # the report's metrics tables carry the note


@pytest.mark.parametrize("median_range", [60.0, 3.0e4])  # 6 cm or 30 m when read as mm: neither plausible
def test_an_implausible_scene_is_refused_naming_the_file(median_range):
    with pytest.raises(DataError, match=r"far\.pcd: the scene's median range is .* give its units with --units"):
        _scene_in_metres(_scene(median_range), Path("far.pcd"), RecognitionConfig(), None)


def test_metre_scenes_and_explicit_units_are_untouched():
    cloud = _scene(3.0)
    same, _, notes = _scene_in_metres(cloud, Path("m.pcd"), RecognitionConfig(), None)
    assert same is cloud and notes == []
    far, _, notes = _scene_in_metres(_scene(3.0e4), Path("far.pcd"), RecognitionConfig(units="mm"), None)
    assert notes == ["scene read in mm and scaled by 0.001 to metres: poses are in metres"]
    assert float(np.median(np.linalg.norm(far.xyz, axis=1))) == pytest.approx(30.0, rel=0.1)
