"""The size-plausibility check objpose and recognize share (apps/unit_checks.py, issue 23)."""

import numpy as np
import pytest

from posekit.apps.unit_checks import likely_units, points_extent, size_warning


def test_likely_unit_is_the_one_closest_by_ratio():
    assert likely_units(33.6, 0.3) == "cm"     # 33.6 file units, an object of 0.3 m: centimetres
    assert likely_units(336.0, 0.3) == "mm"
    assert likely_units(0.336, 0.3) == "m"
    assert likely_units(33.6, 3.0) == "cm"     # by ratio: 0.336 m is 8.9x off, 33.6 m 11.2x


def test_size_warning_bounds_and_wording():
    kw = {"factor": 5.0, "min_size": 0.005}
    assert size_warning("box.ply", 0.3, 0.25, read_as="m", **kw) is None
    big = size_warning("box.ply", 33.6, 0.3, read_as="m", **kw)
    assert big.startswith("model box.ply is 33.6 m across (bounding-box diagonal) but the foreground depth points "
                          "extend 0.3 m: wrong units?") and big.endswith("look like cm, read as m: try --units cm")
    small = size_warning("box.ply", 0.0336, 0.3, read_as="mm", **kw)
    assert small.endswith("look like cm, read as mm: try --units cm")
    assert size_warning("box:0.002x0.002x0.002", 0.0035, 0.0, read_as=None, **kw).endswith("(see --units)")
    # a whole scene: only larger is implausible; the likely unit from the object size
    assert size_warning("m.ply", 0.05, 2.0, read_as="m", larger_only=True, **kw) is None
    assert "look like cm" in size_warning("m.ply", 25.0, 2.0, read_as="m", larger_only=True, object_m=0.25, **kw)


def test_points_extent_is_the_robust_diagonal():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, size=(10000, 3))
    pts[:5] = 1e6  # a few far outliers and NaN rows do not count
    pts[5:10] = np.nan
    assert points_extent(pts) == pytest.approx(np.sqrt(3) * 0.98, rel=0.02)
    assert points_extent(np.zeros((1, 3))) == 0.0
