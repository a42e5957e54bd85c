"""ICP step 1: invalid readings, gating, downsampling and normals."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.registration.preprocess import (
    _smallest_eigen_3x3,
    angular_downsample,
    as_points,
    estimate_normals,
    points_from_ranges,
    range_gate,
    remove_duplicates,
    valid_points,
    voxel_downsample,
)


def test_points_from_ranges_drops_rep117_invalid_readings():
    ranges = np.array([1.0, np.nan, np.inf, -np.inf, 0.05, 2.0, 30.0])
    angles = np.radians([0.0, 10, 20, 30, 40, 90, 180])
    pts = points_from_ranges(ranges, angles, range_min=0.1, range_max=30.0)
    # 30.0 is the "no return" maximum reading: invalid, like NaN/±Inf and the too-close 0.05
    np.testing.assert_allclose(pts, [[1.0, 0.0], [0.0, 2.0]], atol=1e-12)
    with pytest.raises(DataError, match="3 ranges but 2"):
        points_from_ranges(np.ones(3), np.ones(2))


def test_as_points_accepts_scans_clouds_and_checks_shape():
    from posekit.types.scan import LaserScan

    scan = LaserScan(np.array([1.0, np.inf, 2.0]), angle_min=0.0, angle_increment=np.pi / 2)
    np.testing.assert_allclose(as_points(scan, 2), [[1, 0], [-2, 0]], atol=1e-12)
    assert as_points(scan, 3).shape == (2, 3)
    with pytest.raises(DataError, match=r"shape \(N, 2\)"):
        as_points(np.zeros((4, 3)), 2)


def test_valid_points_and_range_gate():
    p = np.array([[1.0, 0.0], [np.nan, 1.0], [0.0, np.inf], [3.0, 4.0]])
    v = valid_points(p)
    np.testing.assert_array_equal(v, [[1.0, 0.0], [3.0, 4.0]])
    np.testing.assert_array_equal(range_gate(v, 2.0, 10.0), [[3.0, 4.0]])
    np.testing.assert_array_equal(range_gate(v, 0.0, 1.5), [[1.0, 0.0]])
    assert range_gate(v) is v


def test_voxel_downsample_gives_cell_centroids(rng):
    pts = np.array([[0.1, 0.1], [0.3, 0.2], [1.2, 0.1], [1.4, 0.5], [-0.5, 0.1]])
    out = voxel_downsample(pts, 1.0)
    expect = {(-0.5, 0.1), (0.2, 0.15), (1.3, 0.3)}
    assert {tuple(np.round(r, 12)) for r in out} == expect
    cloud = rng.uniform(0, 10, (20000, 3))
    ds = voxel_downsample(cloud, 1.0)
    assert len(ds) == 1000  # every 1 m cell of the 10 m cube is occupied
    assert voxel_downsample(cloud, 0.0) is cloud


def test_angular_downsample_and_duplicates():
    p = np.arange(20.0).reshape(10, 2)
    np.testing.assert_array_equal(angular_downsample(p, 3), p[[0, 3, 6, 9]])
    d = np.array([[1.0, 2.0], [0.0, 0.0], [1.0, 2.0], [3.0, 3.0]])
    np.testing.assert_array_equal(remove_duplicates(d), [[1.0, 2.0], [0.0, 0.0], [3.0, 3.0]])


def test_normals_2d_on_noisy_lines_and_corner_rejection(rng):
    t = rng.uniform(0, 10, 200)
    line = np.column_stack([t, 0.5 * t + 1]) + rng.normal(0, 0.0005, (200, 2))
    n, ok = estimate_normals(line)
    assert ok.all()
    true_n = np.array([-1.0, 2.0]) / np.sqrt(5.0)
    assert np.abs(n @ true_n).min() > 0.995
    blob = rng.normal(0, 1.0, (50, 2))  # no line structure: most normals refused
    _, ok = estimate_normals(blob)
    assert ok.mean() < 0.5


def test_normals_3d_plane_and_line_refused(rng):
    xy = rng.uniform(-1, 1, (500, 2))
    plane = np.column_stack([xy, 0.3 * xy[:, 0] - 0.2 * xy[:, 1]]) + rng.normal(0, 1e-3, (500, 3))
    n, ok = estimate_normals(plane, neighbors=10)
    true_n = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    assert ok.mean() > 0.95 and np.abs(n[ok] @ true_n).min() > 0.99
    line = np.column_stack([np.linspace(0, 5, 100), np.zeros(100), np.zeros(100)])
    _, ok = estimate_normals(line + rng.normal(0, 1e-4, (100, 3)))
    assert not ok.any()  # a "plane" that is really a line has no normal


def test_closed_form_eigen_matches_eigh(rng):
    X = rng.normal(size=(2000, 6, 3)) * rng.uniform(0.001, 2, (2000, 1, 3))
    A = np.einsum("nki,nkj->nij", X, X)
    lam, v = _smallest_eigen_3x3(A)
    w, V = np.linalg.eigh(A)
    np.testing.assert_allclose(lam, w, atol=1e-9 * w[:, -1:].max())
    assert np.abs(np.abs(np.einsum("nd,nd->n", v, V[:, :, 0])) - 1).max() < 1e-6
