"""LaserScan: beam geometry, REP-117 special values, end points, immutability."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posekit.errors import DataError
from posekit.types.scan import LaserScan, raw_from_rep117, rep117_from_raw


def test_angles_follow_min_and_increment():
    scan = LaserScan(np.ones(180), -math.pi / 2, math.radians(1.0))
    assert scan.beam_count == 180
    assert scan.angles[0] == -math.pi / 2
    assert scan.angles[90] == pytest.approx(0.0, abs=1e-15)
    assert scan.angle_max == pytest.approx(math.radians(89.0))
    assert np.allclose(np.diff(scan.angles), math.radians(1.0))


def test_valid_mask_applies_rep117_and_limits():
    ranges = [1.0, np.nan, np.inf, -np.inf, 0.05, 30.0, 0.1, 20.0]
    scan = LaserScan(ranges, 0.0, 0.1, range_min=0.1, range_max=20.0)
    assert scan.valid_mask().tolist() == [True, False, False, False, False, False, True, True]
    assert scan.no_return_mask().tolist() == [False, False, True, False, False, False, False, False]


def test_points_known_answer():
    # beams at 0, 90, 180, 270 deg; the third is "no return", the fourth invalid
    scan = LaserScan([1.0, 2.0, np.inf, np.nan], 0.0, math.pi / 2)
    pts = scan.points()
    assert pts.shape == (2, 2)
    np.testing.assert_allclose(pts, [[1.0, 0.0], [0.0, 2.0]], atol=1e-15)


def test_points_empty_when_nothing_valid():
    pts = LaserScan([np.inf, np.nan], 0.0, 0.1).points()
    assert pts.shape == (0, 2)


def test_scan_copies_and_freezes_its_arrays():
    raw = np.array([1.0, 2.0, 3.0])
    scan = LaserScan(raw, 0.0, 0.1, intensities=[5.0, 6.0, 7.0])
    raw[0] = 99.0
    assert scan.ranges[0] == 1.0
    with pytest.raises(ValueError):
        scan.ranges[1] = 0.0
    with pytest.raises(ValueError):
        scan.intensities[0] = 0.0  # type: ignore[index]
    with pytest.raises(AttributeError):
        scan.time = 3.0  # type: ignore[misc]


def test_scan_rejects_bad_shapes_and_limits():
    with pytest.raises(DataError, match="dimension"):
        LaserScan(np.ones((2, 3)), 0.0, 0.1)
    with pytest.raises(DataError, match="intensities have shape"):
        LaserScan(np.ones(3), 0.0, 0.1, intensities=np.ones(4))
    with pytest.raises(DataError, match="range_min <= range_max"):
        LaserScan(np.ones(3), 0.0, 0.1, range_min=5.0, range_max=1.0)
    with pytest.raises(DataError, match="finite"):
        LaserScan(np.ones(3), np.nan, 0.1)


def test_equality_treats_nan_as_equal():
    a = LaserScan([1.0, np.nan, np.inf], 0.0, 0.1, time=np.nan)
    b = LaserScan([1.0, np.nan, np.inf], 0.0, 0.1, time=np.nan)
    c = LaserScan([1.0, np.nan, -np.inf], 0.0, 0.1, time=np.nan)
    assert a == b
    assert a != c


def test_rep117_from_raw_carmen_and_hokuyo_conventions():
    carmen = rep117_from_raw([1.07, 81.83, 81.91, 0.0, -1.0, 80.5], no_return_at_or_above=81.0,
                             invalid_below=0.0, invalid_values=(0.0,))
    assert carmen[0] == 1.07 and carmen[5] == 80.5
    assert np.isposinf(carmen[1]) and np.isposinf(carmen[2])
    assert np.isnan(carmen[3]) and np.isnan(carmen[4])
    hokuyo = rep117_from_raw(np.array([0, 1, 19, 20, 4000]) / 1000.0, no_return_values=(0.0,),
                             invalid_below=0.02)
    assert np.isposinf(hokuyo[0])
    assert np.isnan(hokuyo[1]) and np.isnan(hokuyo[2])
    assert hokuyo[3] == 0.02 and hokuyo[4] == 4.0
    close = rep117_from_raw([0.01, 0.5], too_close_below=0.02)
    assert np.isneginf(close[0]) and close[1] == 0.5


def test_raw_from_rep117_inverts_the_sentinels():
    ranges = np.array([1.5, np.inf, np.nan, -np.inf])
    raw = raw_from_rep117(ranges, no_return_value=81.91, invalid_value=0.0)
    assert raw.tolist() == [1.5, 81.91, 0.0, 0.0]
    back = rep117_from_raw(raw, no_return_at_or_above=81.0, invalid_values=(0.0,))
    assert back[0] == 1.5 and np.isposinf(back[1]) and np.isnan(back[2]) and np.isnan(back[3])
    raw = raw_from_rep117(ranges, no_return_value=5.6, invalid_value=0.0, too_close_value=0.001)
    assert raw.tolist() == [1.5, 5.6, 0.0, 0.001]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.05, 50.0), min_size=1, max_size=50),
       st.floats(-math.pi, 0.0), st.floats(1e-3, 0.1))
def test_points_lie_at_their_range_and_bearing(ranges, angle_min, increment):
    scan = LaserScan(ranges, angle_min, increment)
    pts = scan.points()
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), ranges, rtol=1e-12)
    bearing = np.arctan2(pts[:, 1], pts[:, 0])
    diff = np.angle(np.exp(1j * (bearing - scan.angles)))
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)


def test_real_intel_scan_no_return_beams_are_infinite(shared_data):
    from itertools import islice

    from posekit.io.carmen import stream_carmen
    from posekit.types.laserlog import ScanRecord

    stream = stream_carmen(shared_data("laser/intel.clf.bz2"))
    scans = [r for r in islice(stream, 400) if isinstance(r, ScanRecord)]
    assert scans
    for rec in scans:
        scan = rec.scan
        assert scan.beam_count == 180
        finite = scan.ranges[np.isfinite(scan.ranges)]
        assert np.all(finite < 81.0)  # the 81.83 m codes are +inf now
        valid = scan.valid_mask()
        assert scan.points().shape == (int(valid.sum()), 2)
        assert np.all(np.isposinf(scan.ranges[~valid]))
    assert any(np.isposinf(s.scan.ranges).any() for s in scans)
