"""Occupancy grid: Bresenham rays, log-odds updates, clamping, growth, re-rendering."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posekit.errors import ConfigError, DataError
from posekit.mapping.occupancy_grid import (
    OccupancyGrid,
    OccupancyGridConfig,
    bresenham_cells,
    probability_from_log_odds,
    render_occupancy_grid,
)


@settings(max_examples=200, deadline=None)
@given(st.integers(-40, 40), st.integers(-40, 40), st.integers(-40, 40), st.integers(-40, 40))
def test_bresenham_cells_are_the_connected_line(x0, y0, x1, y1):
    ray, cells = bresenham_cells(np.array([[x0, y0]]), np.array([[x1, y1]]))
    n = max(abs(x1 - x0), abs(y1 - y0))
    assert cells.shape == (n, 2) and np.all(ray == 0)
    if n == 0:
        return
    assert tuple(cells[0]) == (x0, y0)
    path = np.vstack([cells, [[x1, y1]]])
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max() == 1 and np.all(steps.max(axis=1) == 1)  # 8-connected, one cell per step
    # each cell lies within half a cell of the exact line, measured along the minor axis
    major = 0 if abs(x1 - x0) >= abs(y1 - y0) else 1
    minor = 1 - major
    d = np.array([x1 - x0, y1 - y0], dtype=float)
    s = (cells[:, major] - (x0, y0)[major]) / d[major]
    exact = (x0, y0)[minor] + s * d[minor]
    assert np.all(np.abs(cells[:, minor] - exact) <= 0.5 + 1e-12)


def test_bresenham_known_line():
    # (0,0) -> (5,2): the textbook Bresenham cells (ties at t*2/5 = 0.5 do not occur)
    _, cells = bresenham_cells(np.array([[0, 0]]), np.array([[5, 2]]))
    assert cells.tolist() == [[0, 0], [1, 0], [2, 1], [3, 1], [4, 2]]


def _reference_grid(cfg, poses, ranges, angles, range_max):
    """Scan-by-scan reference: Python sets per scan, hits override misses, clamp per scan."""
    fast = render_occupancy_grid(poses, ranges, angles, config=cfg, range_max=range_max)
    grid = fast.copy()  # same extent and lattice as the fast grid, emptied
    grid.reset()
    lo = np.zeros(grid.shape, dtype=np.float64)
    for pose, r in zip(poses, ranges):
        origin = grid.cell_of(pose[:2])[0]
        hits, frees = set(), set()
        for a, rr in zip(angles, r):
            if not (np.isfinite(rr) and rr <= range_max):
                continue
            length = min(rr, cfg.usable_range)
            end_xy = pose[:2] + length * np.array([np.cos(pose[2] + a), np.sin(pose[2] + a)])
            end = grid.cell_of(end_xy)[0]
            _, cells = bresenham_cells(origin[None], end[None])
            frees.update(map(tuple, cells))
            if rr <= cfg.usable_range:
                hits.add(tuple(end))
        frees -= hits
        for ix, iy in hits:
            lo[iy, ix] = np.clip(lo[iy, ix] + cfg.hit, cfg.log_odds_min, cfg.log_odds_max)
        for ix, iy in frees:
            lo[iy, ix] = np.clip(lo[iy, ix] + cfg.miss, cfg.log_odds_min, cfg.log_odds_max)
    return fast, lo


@pytest.mark.parametrize("batch", [1, 7, 64])
def test_batched_updates_equal_scan_by_scan_reference(rng, batch):
    cfg = OccupancyGridConfig(resolution=0.1, scans_per_batch=batch, usable_range=4.0,
                              log_odds_min=-1.0, log_odds_max=1.5)  # tight bounds: clamping matters
    n, b = 25, 40
    poses = np.column_stack((np.linspace(0, 1.0, n), np.zeros(n), np.linspace(0, 0.5, n)))
    angles = np.linspace(-np.pi, np.pi, b, endpoint=False)
    # a square room of half-side 3 m seen from near the centre, plus noise and bad readings
    ranges = np.empty((n, b))
    for i, (x, y, th) in enumerate(poses):
        dirs = np.column_stack((np.cos(th + angles), np.sin(th + angles)))
        dirs[np.abs(dirs) < 1e-12] = 1e-12
        tx = np.where(dirs[:, 0] > 0, (3 - x) / dirs[:, 0], (-3 - x) / dirs[:, 0])
        ty = np.where(dirs[:, 1] > 0, (3 - y) / dirs[:, 1], (-3 - y) / dirs[:, 1])
        ranges[i] = np.minimum(np.abs(tx), np.abs(ty)) + rng.normal(0, 0.01, b)
    ranges[3, 5] = np.nan
    ranges[4, 6] = np.inf
    ranges[5, :10] = 9.0  # beyond usable range: free to 4 m, no hit
    fast, lo = _reference_grid(cfg, poses, ranges, angles, range_max=10.0)
    assert np.abs(lo).max() == pytest.approx(1.5)  # the clamp was reached
    np.testing.assert_allclose(fast.log_odds, lo, atol=1e-5)
    assert fast.scans_inserted == n


def test_wall_is_occupied_and_room_is_free():
    cfg = OccupancyGridConfig(resolution=0.05)
    angles = np.deg2rad(np.arange(-60, 61, 1.0))
    x_wall = 2.02  # not on a cell border
    ranges = x_wall / np.cos(angles)
    grid = OccupancyGrid(cfg)
    for _ in range(5):
        grid.insert_scan(np.array([0.0, 0.0, 0.0]), ranges, angles)
    p = grid.probability()
    wall = grid.cell_of(np.array([[2.02, 0.0], [2.02, 1.0], [2.02, -1.0]]))
    free = grid.cell_of(np.array([[1.0, 0.0], [1.5, 0.5], [0.5, -0.2]]))
    assert np.all(p[wall[:, 1], wall[:, 0]] > 0.95)
    assert np.all(p[free[:, 1], free[:, 0]] < 0.2)
    # the wall cell reached the upper bound after 5 hits (5 * 0.847 > 3.5)
    assert grid.log_odds[wall[0, 1], wall[0, 0]] == pytest.approx(cfg.log_odds_max)
    behind = grid.cell_of(np.array([[2.5, 0.0]]))[0]
    if 0 <= behind[0] < grid.shape[1]:
        assert not grid.observed[behind[1], behind[0]]


def test_grid_grows_and_keeps_lattice():
    cfg = OccupancyGridConfig(resolution=0.1, grow_margin=1.0)
    grid = OccupancyGrid(cfg, bounds=(0.0, 0.0, 1.0, 1.0))
    angles = np.array([0.0])
    grid.insert_scan(np.array([0.55, 0.55, 0.0]), np.array([0.3]), angles)
    before = grid.log_odds.copy()
    hit = grid.cell_of(np.array([[0.85, 0.55]]))[0]
    value = grid.log_odds[hit[1], hit[0]]
    grid.insert_scan(np.array([-2.95, -1.95, 0.0]), np.array([0.3]), angles)  # far outside
    assert grid.extent[0] <= -4.0 + 1e-9 and grid.extent[1] <= -3.0 + 1e-9
    hit2 = grid.cell_of(np.array([[0.85, 0.55]]))[0]
    assert grid.log_odds[hit2[1], hit2[0]] == value
    assert np.count_nonzero(grid.log_odds) == np.count_nonzero(before) + 4  # 3 free + 1 hit
    # origin moved by whole cells
    shift = (grid.origin_xy - 0.0) / cfg.resolution
    np.testing.assert_allclose(shift, np.round(shift), atol=1e-9)


def test_rerender_from_new_poses_moves_the_wall():
    angles = np.deg2rad(np.arange(-30, 31, 2.0))
    ranges = np.tile(1.0 / np.cos(angles), (3, 1))
    poses = np.zeros((3, 3))
    a = render_occupancy_grid(poses, ranges, angles, config=OccupancyGridConfig(resolution=0.05))
    b = render_occupancy_grid(poses + [2.0, 0.0, 0.0], ranges, angles,
                              config=OccupancyGridConfig(resolution=0.05))
    pa = a.cell_center(np.argwhere(a.probability().T > 0.7))
    pb = b.cell_center(np.argwhere(b.probability().T > 0.7))
    assert pa[:, 0].mean() == pytest.approx(1.0, abs=0.05)
    assert pb[:, 0].mean() == pytest.approx(3.0, abs=0.05)


def test_no_return_beams_clear_only_when_asked():
    angles = np.array([0.0])
    g0 = OccupancyGrid(OccupancyGridConfig(resolution=0.1))
    g0.insert_scan(np.zeros(3), np.array([np.inf]), angles)
    assert g0.scans_inserted == 1 and not g0.observed.any()
    g1 = OccupancyGrid(OccupancyGridConfig(resolution=0.1, no_return_ray_length=2.0))
    g1.insert_scan(np.zeros(3), np.array([np.inf]), angles)
    assert g1.observed.sum() == 20 and np.all(g1.log_odds[g1.observed] < 0)


def test_bad_input_messages():
    grid = OccupancyGrid()
    with pytest.raises(DataError, match="pose 1 is not finite"):
        grid.insert_scans(np.array([[0, 0, 0], [np.nan, 0, 0]]), np.ones((2, 3)), np.zeros(3))
    with pytest.raises(DataError, match="angles must have shape"):
        grid.insert_scans(np.zeros((2, 3)), np.ones((2, 3)), np.zeros(4))
    with pytest.raises(ConfigError, match="prob_hit"):
        OccupancyGridConfig(prob_hit=0.4)
    assert probability_from_log_odds(np.array([0.0]))[0] == 0.5


def test_laser_scan_and_per_scan_angles_give_the_same_grid(rng):
    from posekit.types.scan import LaserScan

    angles = np.deg2rad(np.arange(-90, 90, 1.0))
    ranges = rng.uniform(0.5, 3.0, (4, 180))
    ranges[0, :5] = [np.nan, np.inf, -np.inf, 0.01, 50.0]  # invalid, no return, too close, < min, > max
    poses = np.column_stack((np.arange(4) * 0.3, np.zeros(4), np.arange(4) * 0.2))
    cfg = OccupancyGridConfig(resolution=0.05)
    a = render_occupancy_grid(poses, ranges, angles, config=cfg, range_min=0.02, range_max=40.0)
    b = render_occupancy_grid(poses, ranges, np.tile(angles, (4, 1)), config=cfg, range_min=0.02, range_max=40.0)
    c = OccupancyGrid(cfg)
    for pose, r in zip(poses, ranges):
        c.insert_laser_scan(pose, LaserScan(r, angle_min=angles[0], angle_increment=np.deg2rad(1.0),
                                            range_min=0.02, range_max=40.0))
    np.testing.assert_array_equal(a.log_odds, b.log_odds)
    # grids grown in different steps share the lattice anchored at the world origin: compare
    # the observed cells by their global lattice index
    def cells(g):
        iy, ix = np.nonzero(g.observed)
        base = np.round(g.origin_xy / cfg.resolution).astype(int)
        order = np.lexsort((iy + base[1], ix + base[0]))
        return np.column_stack((ix + base[0], iy + base[1]))[order], g.log_odds[iy, ix][order]

    (ka, va), (kc, vc) = cells(a), cells(c)
    np.testing.assert_array_equal(ka, kc)
    np.testing.assert_allclose(va, vc, atol=1e-5)
    # the five bad beams of scan 0 added nothing: only 175 end cells (at most) were hit by it
    d = render_occupancy_grid(poses[:1], ranges[:1], angles, config=cfg, range_min=0.02, range_max=40.0)
    assert np.sum(d.log_odds > 0) <= 175
