"""The level map's points as voxel means of the keyframe returns (issue 24)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.uav.slam import MultiLevelScanMap, ScanMapConfig, voxel_mean_merge


def _reference_means(batches, voxel, max_count):
    """Brute force: per voxel, the weighted mean of the returns taken while it held < max_count."""
    acc: dict[tuple[int, int], list[float]] = {}
    order: list[tuple[int, int]] = []
    for pts, w in batches:
        batch = defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
        for p, wi in zip(pts, w):
            key = (int(np.floor(p[0] / voxel)), int(np.floor(p[1] / voxel)))
            b = batch[key]
            b[0] += wi
            b[1] += wi * p[0]
            b[2] += wi * p[1]
            b[3] += 1
        for key, b in batch.items():  # dict order = first appearance in the batch
            if key not in acc:
                acc[key] = list(b)
                order.append(key)
            elif acc[key][3] < max_count:
                acc[key] = [a + c for a, c in zip(acc[key], b)]
    return np.array([[acc[k][1] / acc[k][0], acc[k][2] / acc[k][0]] for k in order]), \
        np.array([acc[k] for k in order])


@pytest.mark.parametrize("max_count", [1, 3, 1000])
def test_voxel_means_equal_the_brute_force_weighted_means(max_count):
    rng = np.random.default_rng(4)
    voxel = 0.05
    points, sums = np.empty((0, 2)), np.empty((0, 4))
    batches = []
    for _ in range(6):
        new = rng.uniform(-0.4, 0.4, size=(300, 2))
        w = rng.uniform(0.5, 2.0, size=300)
        batches.append((new, w))
        points, sums = voxel_mean_merge(points, sums, new, w, voxel, max_count)
    ref_points, ref_sums = _reference_means(batches, voxel, max_count)
    np.testing.assert_allclose(points, ref_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sums, ref_sums, rtol=1e-12)
    # every mean stays in its voxel, one point per voxel
    keys = np.floor(points / voxel).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(points)


def test_a_full_voxel_stops_moving_and_an_empty_batch_changes_nothing():
    p0, s0 = voxel_mean_merge(np.empty((0, 2)), np.empty((0, 4)), np.array([[0.01, 0.01], [0.02, 0.03]]),
                              np.ones(2), 0.05, 2)
    np.testing.assert_allclose(p0, [[0.015, 0.02]])
    p1, s1 = voxel_mean_merge(p0, s0, np.array([[0.04, 0.04]]), np.ones(1), 0.05, 2)
    np.testing.assert_array_equal(p1, p0)  # two returns already: frozen
    np.testing.assert_array_equal(s1, s0)
    p2, s2 = voxel_mean_merge(p1, s1, np.empty((0, 2)), np.empty(0), 0.05, 2)
    np.testing.assert_array_equal(p2, p1)
    np.testing.assert_array_equal(s2, s1)
    with pytest.raises(DataError, match=r"sums must be \(1, 4\)"):
        voxel_mean_merge(p0, np.empty((0, 4)), np.array([[0.0, 0.0]]), np.ones(1), 0.05, 2)


WALL_X = 10.025


def _wall_scan(rng, x_uav, cfg):
    """The wall x = 10.025 m (mid-voxel), y in [-1, 1] m, seen head-on from (x_uav, 0), heading 0,
    with the range noise σ(r) the map weights assume."""
    ys = np.linspace(-1.0, 1.0, 200)
    pts = np.column_stack([np.full_like(ys, WALL_X - x_uav), ys])
    r = np.hypot(pts[:, 0], pts[:, 1])
    sigma = cfg.map_sigma0 + cfg.map_sigma_per_m * r
    return pts * (1 + rng.normal(0, 1, len(r)) * sigma / r)[:, None]


def test_a_wall_seen_from_far_then_near_is_closer_to_the_truth_as_voxel_means():
    errors = {}
    for mode in ("first", "mean"):
        cfg = ScanMapConfig(map_point=mode, dynamic_rejection=False)
        scan_map = MultiLevelScanMap(cfg)
        scan_map.level_for(0.0)
        rng = np.random.default_rng(11)
        for x_uav in np.arange(-18.0, 8.0, 0.5):  # from 28 m (σ 4.4 cm) to 2.5 m (σ 1.3 cm)
            scan_map.maybe_insert(_wall_scan(rng, x_uav, cfg), np.array([x_uav, 0.0, 0.0]), force=True)
        pts = scan_map.active.points
        # the voxels most returns hit
        on_wall = np.floor(pts[:, 0] / cfg.voxel) == np.floor(WALL_X / cfg.voxel)
        assert 40 <= on_wall.sum() <= 44  # the 2 m wall in 5 cm voxels (noise reaches past its ends)
        errors[mode] = float(np.sqrt(np.mean((pts[on_wall, 0] - WALL_X) ** 2)))
    # "first" keeps one return from 28 m (anywhere in the voxel: RMS ≈ 1.4 cm); a mean averages
    # the first map_mean_max returns of its voxel
    assert 0.01 < errors["first"] < 0.02, errors
    assert errors["mean"] < 0.5 * errors["first"], errors
