"""The compiled voxel downsampling gives the numpy one's array bit for bit.

Random clouds **[SIMULATED]** in 2D and 3D, with many points per voxel, exact duplicates,
points on voxel boundaries and negative coordinates.
"""

from __future__ import annotations

import numpy as np
import pytest

from posekit.registration import compiled
from posekit.registration.preprocess import voxel_downsample

needs_numba = pytest.mark.skipif(not compiled.available(),
                                 reason="numba is not installed (optional extra 'fast'): only the numpy engine exists")


@needs_numba
@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_voxel_downsample_equals_numpy_bit_for_bit(dim):
    rng = np.random.default_rng(dim)
    for trial in range(40):
        n = int(rng.integers(1, 3000))
        pts = rng.normal(0.0, rng.uniform(0.1, 30.0), (n, dim)) + rng.uniform(-50, 50, dim)
        if trial % 4 == 0:
            pts = np.vstack([pts, pts[: n // 3]])  # exact duplicates
        if trial % 5 == 0:
            pts[: n // 2] = np.round(pts[: n // 2] / 0.05) * 0.05  # on voxel boundaries
        voxel = float(rng.choice([0.01, 0.05, 0.08, 0.5, 3.0]))
        ref = voxel_downsample(pts, voxel)
        got = voxel_downsample(pts, voxel, compiled=True)
        assert got.shape == ref.shape and got.dtype == ref.dtype
        assert np.array_equal(got, ref), (trial, voxel)


@needs_numba
def test_compiled_voxel_downsample_edge_cases():
    """No voxel (returned as is), one point, and a 2D centroid known by hand."""
    pts = np.array([[0.01, 0.01], [0.03, 0.02], [0.2, -0.1]])
    assert voxel_downsample(pts, 0.0, compiled=True) is pts
    np.testing.assert_array_equal(voxel_downsample(pts[:1], 0.1, compiled=True), pts[:1])
    np.testing.assert_allclose(voxel_downsample(pts, 0.1, compiled=True), [[0.02, 0.015], [0.2, -0.1]], rtol=1e-15)


@needs_numba
def test_compiled_voxel_downsample_on_large_clouds_both_paths():
    """A dense map (counted voxel keys) and a large sparse cloud (the numpy sort): the same arrays."""
    rng = np.random.default_rng(8)
    dense = rng.uniform(-10.0, 10.0, (30000, 2))  # 400 x 400 voxels: counted
    sparse = rng.uniform(-500.0, 500.0, (30000, 3))
    for pts, voxel in ((dense, 0.05), (sparse, 0.2)):
        assert np.array_equal(voxel_downsample(pts, voxel, compiled=True), voxel_downsample(pts, voxel))
