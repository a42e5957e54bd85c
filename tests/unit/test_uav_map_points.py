"""The level map's points as voxel means of the keyframe returns (issue 24)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.uav.slam import MultiLevelScanMap, ScanMapConfig, nearest_mean_merge, voxel_mean_merge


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


def _reference_nearest_means(batches, voxel, max_count, radius):
    """Brute force of nearest_mean_merge: loops over every return and every point."""
    pts: list[list[float]] = []
    sums: list[list[float]] = []
    for new, w in batches:
        old_n = np.array([s[3] for s in sums])
        old_pts = np.array(pts).reshape(-1, 2)
        add = np.zeros((len(pts), 4))
        near = np.zeros(len(new), dtype=bool)
        for i, p in enumerate(new):
            if len(old_pts):
                d = np.hypot(*(old_pts - p).T)
                j = int(np.argmin(d))
                if d[j] <= radius:
                    near[i] = True
                    if old_n[j] < max_count:
                        add[j] += [w[i], w[i] * p[0], w[i] * p[1], 1.0]
        for j in range(len(pts)):
            if add[j, 3]:
                sums[j] = [a + b for a, b in zip(sums[j], add[j])]
                pts[j] = [sums[j][1] / sums[j][0], sums[j][2] / sums[j][0]]
        taken = {(int(np.floor(x / voxel)), int(np.floor(y / voxel))) for x, y in pts}
        for i in np.flatnonzero(~near):
            key = (int(np.floor(new[i, 0] / voxel)), int(np.floor(new[i, 1] / voxel)))
            if key not in taken:
                taken.add(key)
                pts.append([new[i, 0], new[i, 1]])
                sums.append([w[i], w[i] * new[i, 0], w[i] * new[i, 1], 1.0])
    return np.array(pts), np.array(sums)


@pytest.mark.parametrize("max_count", [1, 3, 1000])
def test_nearest_means_equal_the_brute_force_means(max_count):
    rng = np.random.default_rng(7)
    voxel = 0.05
    points, sums = np.empty((0, 2)), np.empty((0, 4))
    batches = []
    for _ in range(5):
        new = rng.uniform(-0.3, 0.3, size=(250, 2))
        w = rng.uniform(0.5, 2.0, size=250)
        batches.append((new, w))
        points, sums = nearest_mean_merge(points, sums, new, w, voxel, max_count, voxel)
    ref_points, ref_sums = _reference_nearest_means(batches, voxel, max_count, voxel)
    np.testing.assert_allclose(points, ref_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sums, ref_sums, rtol=1e-12)
    assert sums[:, 3].max() <= max_count + 250  # a point takes a batch only while below max_count
    with pytest.raises(DataError, match=r"sums must be \(2, 4\)"):
        nearest_mean_merge(points[:2], sums[:1], points[:1], np.ones(1), voxel, max_count, voxel)


def test_a_wall_on_a_voxel_boundary_is_one_unbiased_line_of_nearest_means():
    # the wall x = 0 lies on the boundary between two columns of 5 cm voxels: fixed voxels cut
    # the returns' noise in two and give two lines ±0.8 σ off the wall; windows about the points do not
    rng = np.random.default_rng(3)
    sigma, voxel, ys = 0.01, 0.05, np.linspace(-1.0, 1.0, 400)
    p_vox, s_vox = np.empty((0, 2)), np.empty((0, 4))
    p_near, s_near = np.empty((0, 2)), np.empty((0, 4))
    for _ in range(8):
        new = np.column_stack([rng.normal(0.0, sigma, len(ys)), ys])
        p_vox, s_vox = voxel_mean_merge(p_vox, s_vox, new, np.ones(len(ys)), voxel, 1000)
        p_near, s_near = nearest_mean_merge(p_near, s_near, new, np.ones(len(ys)), voxel, 1000, voxel)
    vox_left, vox_right = p_vox[p_vox[:, 0] < 0, 0], p_vox[p_vox[:, 0] >= 0, 0]
    assert vox_left.mean() < -0.6 * sigma and vox_right.mean() > 0.6 * sigma
    assert abs(p_near[:, 0].mean()) < 0.1 * sigma
    # both columns start a line in the first batch; the later returns split between them at
    # their midline, so the two lines come together (RMS 0.52 σ here, the fixed voxels' 0.8 σ)
    assert np.sqrt(np.mean(p_near[:, 0] ** 2)) < 0.7 * sigma < np.sqrt(np.mean(p_vox[:, 0] ** 2))


@pytest.mark.parametrize(("prior", "target_voxel"), [(0.0, 0.0), (3.0, 0.0), (3.0, 0.05)])
def test_the_map_target_carries_the_returns_behind_its_points(prior, target_voxel):
    base = ScanMapConfig(dynamic_rejection=False)
    icp = replace(base.icp, weighting=replace(base.icp.weighting, target_count_prior=prior),
                  preprocess=replace(base.icp.preprocess, target_voxel_size=target_voxel))
    cfg = replace(base, icp=icp)
    scan_map = MultiLevelScanMap(cfg)
    scan_map.level_for(0.0)
    rng = np.random.default_rng(5)
    for x_uav in (0.0, 0.5, 1.0):
        scan_map.maybe_insert(_wall_scan(rng, x_uav, cfg), np.array([x_uav, 0.0, 0.0]), force=True)
    level = scan_map.active
    assert level.target is not None
    if prior == 0.0:  # off: the target holds no counts and the ICP weighs no pair by them
        assert level.target.point_counts is None
        return
    counts = level.target.point_counts
    assert counts is not None and len(counts) == len(level.target.points)
    # of the 3 × 200 returns, those reaching a point that already holds map_mean_max are not counted
    assert counts.sum() == level.sums[:, 3].sum() < 3 * 200
    if target_voxel == 0.0:  # the defaults: the map's own points, each with its own count
        np.testing.assert_array_equal(level.target.points, level.points)
        np.testing.assert_array_equal(counts, level.sums[:, 3])
    else:  # a coarser grid over the map sums the returns of the points in each cell
        assert len(counts) < len(level.points) and counts.max() > cfg.map_mean_max
    weights = level.target.count_weights_ext(prior)
    assert weights is not None and weights[-1] == 0.0 and np.all((weights[:-1] >= 0.25) & (weights[:-1] < 1.0))
