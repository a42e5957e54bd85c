"""Target-count pair weights: a target point averaged from N returns weighs its pairs N / (N + c)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ArgumentError
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.registration import build_target, compiled, icp_2d
from posekit.registration.config import (
    ConvergenceConfig,
    IcpConfig,
    MinimizerConfig,
    PreprocessConfig,
    SearchConfig,
    WeightingConfig,
)
from posekit.registration.preprocess import voxel_downsample, voxel_sums

needs_numba = pytest.mark.skipif(not compiled.available(),
                                 reason="numba is not installed (optional extra 'fast'): only the numpy engine exists")


@pytest.mark.parametrize("use_compiled", [False, pytest.param(True, marks=needs_numba)])
def test_voxel_sums_follow_the_order_of_the_downsampled_points(use_compiled):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 1.0, size=(500, 2))
    counts = voxel_sums(pts, np.ones(len(pts)), 0.2)
    assert counts.sum() == 500 and (counts >= 1).all()
    centroids = np.column_stack([voxel_sums(pts, pts[:, a], 0.2) / counts for a in range(2)])
    np.testing.assert_allclose(centroids, voxel_downsample(pts, 0.2, compiled=use_compiled), atol=1e-12)
    values = rng.uniform(size=len(pts))
    assert voxel_sums(pts, values, 0.0) is values


def test_a_target_keeps_the_counts_of_the_points_it_keeps_and_sums_them_per_voxel():
    pts = np.array([[0.01, 0.01], [0.02, 0.03], [np.nan, 0.0], [0.31, 0.0], [5.0, 5.0]])
    cfg = IcpConfig(preprocess=PreprocessConfig(max_range=1.0, min_points=1))
    target = build_target(pts, dim=2, config=cfg, voxel_size=0.1, point_counts=np.array([2.0, 3.0, 7.0, 4.0, 9.0]))
    # the NaN row and the point beyond 1 m go with their counts; the first two share a voxel
    np.testing.assert_allclose(target.points, [[0.015, 0.02], [0.31, 0.0]])
    np.testing.assert_array_equal(target.point_counts, [5.0, 4.0])
    np.testing.assert_allclose(target.count_weights_ext(3.0), [5 / 8, 4 / 7, 0.0])
    assert target.count_weights_ext(0.0) is None
    assert build_target(pts, dim=2, config=cfg).count_weights_ext(3.0) is None
    with pytest.raises(ArgumentError, match=r"point_counts must be \(5,\)"):
        build_target(pts, dim=2, config=cfg, point_counts=np.ones(4))


def _two_line_wall(n_a: float, n_b: float):
    """A wall y = 0 sampled at even x by points of ``n_a`` returns, at odd x by points of ``n_b``
    returns 2 cm higher, and an end wall x = 1.2 (``n_a`` returns) that pins x and the turn."""
    xs = np.arange(-1.0, 0.99, 0.04)  # 50 points: 25 on each line
    wall = np.column_stack([xs, np.where(np.arange(len(xs)) % 2, 0.02, 0.0)])
    ys = np.arange(-0.6, 0.6001, 0.04)
    end = np.column_stack([np.full(len(ys), 1.2), ys])
    counts = np.r_[np.where(np.arange(len(xs)) % 2, n_b, n_a), np.full(len(ys), n_a)]
    source = np.vstack([np.column_stack([xs, np.full(len(xs), 0.01)]), end])
    return np.vstack([wall, end]), counts, source


@pytest.mark.parametrize("engine", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_a_wall_of_many_returns_pulls_harder_than_one_of_few(engine):
    target_pts, counts, source = _two_line_wall(8.0, 1.0)

    def solve(prior: float, counts: np.ndarray = counts) -> np.ndarray:
        cfg = IcpConfig(engine=engine, search=SearchConfig(backend="boxing", max_distance=0.1),
                        weighting=WeightingConfig(target_count_prior=prior),
                        minimizer=MinimizerConfig(kernel="none"), preprocess=PreprocessConfig(normal_neighbors=3),
                        convergence=ConvergenceConfig(max_iterations=50, translation_tol=1e-10, rotation_tol=1e-10))
        target = build_target(target_pts, dim=2, config=cfg, voxel_size=0.0, point_counts=counts)
        res = icp_2d(source, target, se2_from_xytheta(np.zeros(3)), cfg)
        assert res.converged, res.reason
        return xytheta_from_se2(res.T_target_source)

    # every source point pairs with the target point at its x: 1 cm off each line; the weighted
    # least-squares shift is 1 cm × (w_b − w_a) / (w_a + w_b), w = N / (N + c)
    assert solve(0.0)[1] == pytest.approx(0.0, abs=3e-5)  # (end normals tilt a little)
    w_a, w_b = 8 / 11, 1 / 4
    assert solve(3.0)[1] == pytest.approx(0.01 * (w_b - w_a) / (w_a + w_b), abs=6e-5)  # -4.88 mm
    # equal counts scale every weight alike: the same pose as no counts
    np.testing.assert_allclose(solve(3.0, np.full(len(counts), 5.0)), solve(0.0), atol=1e-12)
