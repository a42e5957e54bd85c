"""Worlds from floor plans, their missions, the sensor artefacts and people (known answers)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from posekit.sim.flight import plan_flight
from posekit.sim.imu_artefacts import BaroEffects, ImuVibration, baro_effects, imu_vibration
from posekit.sim.laser_artefacts import LaserArtefacts, apply_laser_artefacts
from posekit.sim.pedestrians import cylinder_hits, walk_pedestrians
from posekit.sim.plan_mission import TourConfig, plan_tour
from posekit.sim.raycast import HIT_GLASS, HIT_SURFACE, HIT_WALL, cast_rays, cast_rays_detailed
from posekit.sim.world_from_floor_plan import (
    FloorPlanConfig,
    floor_plan_from_probability,
    world_from_floor_plan,
)

RES = 0.05


def _two_rooms() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Probability grid of two rooms (8 × 6 m and 5 × 6 m) joined by a 1 m door, and a robot path."""
    nx, ny = int(16 / RES), int(10 / RES)
    p = np.full((ny, nx), 0.5)
    x = (np.arange(nx) + 0.5) * RES
    y = (np.arange(ny) + 0.5) * RES
    X, Y = np.meshgrid(x, y)
    inside = (X > 1.0) & (X < 15.0) & (Y > 2.0) & (Y < 8.0)
    p[inside] = 0.1
    wall = inside & ((X < 1.1) | (X > 14.9) | (Y < 2.1) | (Y > 7.9))
    wall |= (np.abs(X - 9.0) < 0.05) & ~((Y > 4.5) & (Y < 5.5)) & inside  # the wall with the door
    p[wall] = 0.95
    path = np.array([[3.0, 5.0], [8.0, 5.0], [12.0, 5.0]])
    return p, np.zeros(2), path


@pytest.fixture(scope="module")
def plan_world():
    p, origin, path = _two_rooms()
    plan = floor_plan_from_probability(p, origin, RES, path, name="two_rooms")
    return world_from_floor_plan(plan, FloorPlanConfig(glass_panels=1))


def test_floor_plan_keeps_the_door_and_the_rooms(plan_world):
    plan = plan_world.plan
    ij = np.floor(np.array([[9.0, 5.0], [9.0, 3.0], [5.0, 5.0], [0.5, 5.0]]) / RES).astype(int)
    free = plan.free[ij[:, 1], ij[:, 0]]
    assert free.tolist() == [True, False, True, False]  # door open, wall closed, room free, outside not
    # the shaft goes to the widest place: the ridge of largest clearance (2.9 m) of the larger room,
    # y = 5, x from 1.1 + 2.9 to 8.95 - 2.9
    x0, y0, x1, y1 = plan_world.world.shaft
    assert 3.9 <= (x0 + x1) / 2 <= 6.1 and (y0 + y1) / 2 == pytest.approx(5.0, abs=0.05)
    assert x1 - x0 == pytest.approx(FloorPlanConfig().shaft_size)


def test_grid_walls_ray_cast_at_known_distances(plan_world):
    world = plan_world.world
    o = np.array([[4.0, 3.0, 1.2]] * 4)
    d = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    r = cast_rays(world, o, d)
    # the door wall starts at cell x = 8.95, the outer west wall's inner face at 1.1, south at 2.1, ceiling 2.8
    np.testing.assert_allclose(r, [8.95 - 4.0, 4.0 - 1.1, 3.0 - 2.1, 1.6], atol=1e-9)
    hits = cast_rays_detailed(world, o, d)
    np.testing.assert_allclose(hits.ranges, r, atol=1e-9)
    assert hits.material[3] == HIT_SURFACE and set(hits.material[:3]) <= {HIT_WALL, HIT_GLASS}
    # through the door to the east outer wall (inner face at 14.9); the up ray in the shaft sees the roof
    assert cast_rays(world, np.array([[4.0, 5.0, 1.2]]), np.array([[1.0, 0, 0]]))[0] == pytest.approx(10.9)
    x0, y0, x1, y1 = world.shaft
    shaft_up = cast_rays(world, np.array([[(x0 + x1) / 2, (y0 + y1) / 2, 1.2]]), np.array([[0, 0, 1.0]]))[0]
    assert shaft_up == pytest.approx(5.8 - 1.2)
    # a diagonal ray agrees with fine sampling of the grid
    a = np.deg2rad(33.0)
    dd = np.array([np.cos(a), np.sin(a), 0.0])
    t = np.arange(0.01, 8, 0.001)
    pts = np.array([4.0, 3.0]) + t[:, None] * dd[:2]
    ij = np.floor(pts / RES).astype(int)
    first = t[np.argmax(world.grid.occupied[ij[:, 1], ij[:, 0]])]
    assert cast_rays(world, o[:1], dd[None])[0] == pytest.approx(first, abs=0.002)


def test_tour_is_collision_free_and_visits_both_storeys(plan_world):
    cfg = TourConfig(storey_budget=30.0)
    mission = plan_tour(plan_world, cfg)
    pts = np.array([[w.x, w.y, w.z] for w in mission])
    assert pts[0, 2] == pytest.approx(0.25) and pts[-1, 2] == pytest.approx(0.25)
    np.testing.assert_allclose(pts[0, :2], pts[-1, :2])
    z1 = plan_world.world.levels[1].z_floor
    assert (pts[:, 2] > z1).any() and (np.abs(pts[:, 2] - 1.2) < 1e-9).any()
    clear = plan_world.plan.clearance()
    for a, b in itertools.pairwise(pts):
        s = np.linspace(0, 1, 200)[:, None]
        xy = a[:2] + s * (b[:2] - a[:2])
        ij = np.floor(xy / RES).astype(int)
        assert clear[ij[:, 1], ij[:, 0]].min() >= cfg.line_clearance - 1e-9
    assert plan_flight(mission).duration > 60.0


def test_laser_artefacts_glass_noise_and_edges():
    rng = np.random.default_rng(0)
    cfg = LaserArtefacts(phantom_rate=0.0, mixed_pixel_rate=0.0, divergence_rate=0.0)
    n = 20000
    ranges = np.tile([2.0, 20.0], (n, 1))
    material = np.full(ranges.shape, HIT_WALL, dtype=np.int8)
    out = apply_laser_artefacts(ranges, material, np.ones(ranges.shape), cfg, rng,
                                horizontal=np.array([False, False]))
    std = out.std(axis=0)
    np.testing.assert_allclose(std, [cfg.sigma0 + 2 * cfg.sigma_per_m, cfg.sigma0 + 20 * cfg.sigma_per_m], rtol=0.05)
    grazing = apply_laser_artefacts(ranges[:, :1], material[:, :1], np.full((n, 1), 0.25), cfg, rng,
                                    horizontal=np.array([False]))
    assert grazing.std() == pytest.approx((cfg.sigma0 + 2 * cfg.sigma_per_m) / 0.5, rel=0.05)
    glass = np.full((1, 2), HIT_GLASS, dtype=np.int8)
    g = apply_laser_artefacts(np.array([[3.0, 3.0]]), glass, np.array([[0.5, 0.999]]), cfg, rng,
                              horizontal=np.array([False, False]))
    assert np.isinf(g[0, 0]) and g[0, 1] == pytest.approx(3.0, abs=0.1)
    # mixed pixels only at the depth edge, between the two surfaces
    edge_cfg = LaserArtefacts(phantom_rate=0.0, mixed_pixel_rate=1.0, sigma0=0.0, sigma_per_m=0.0)
    step = np.tile(np.r_[np.full(5, 2.0), np.full(5, 6.0)], (200, 1))
    m = apply_laser_artefacts(step, np.full(step.shape, HIT_WALL, dtype=np.int8), np.ones(step.shape), edge_cfg,
                              rng, horizontal=np.ones(10, dtype=bool))
    np.testing.assert_array_equal(m[:, [0, 1, 2, 3, 6, 7, 8, 9]], step[:, [0, 1, 2, 3, 6, 7, 8, 9]])
    assert ((m[:, 4:6] >= 2.0) & (m[:, 4:6] <= 6.0)).all() and m[:, 4:6].std() > 0.5


def test_people_are_cylinders_on_the_free_space(plan_world):
    o = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0]])
    d = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    centres = np.tile([[3.0, 0.0]], (3, 1, 1))
    t = cylinder_hits(o, d, centres, np.array([0.0]), 0.2, 1.75)
    assert t[0] == pytest.approx(2.8) and np.isinf(t[1]) and np.isinf(t[2])  # above the head: missed
    plan = plan_world.plan
    tracks = walk_pedestrians(plan_world.flyable, plan.origin_xy, plan.resolution, [0.0, 3.0], 60.0,
                              np.random.default_rng(3))
    assert tracks.xy.shape[1] == 6
    ij = np.floor(tracks.xy.reshape(-1, 2) / RES).astype(int)
    assert plan_world.flyable[ij[:, 1], ij[:, 0]].all()
    speed = np.linalg.norm(np.diff(tracks.xy, axis=0), axis=2) / np.diff(tracks.t)[:, None]
    assert speed.max() <= 1.3 + 1e-6 and speed.max() > 0.5


def test_people_need_a_walkable_cell():
    from posekit.errors import DataError
    from posekit.sim.pedestrians import PedestrianConfig

    blocked = np.zeros((20, 30), dtype=bool)
    with pytest.raises(DataError, match="no walkable cell in the 20 x 30 grid"):
        walk_pedestrians(blocked, np.zeros(2), RES, [0.0], 5.0, np.random.default_rng(0))
    nobody = walk_pedestrians(blocked, np.zeros(2), RES, [0.0], 5.0, np.random.default_rng(0),
                              PedestrianConfig(per_storey=0))
    assert nobody.xy.shape == (len(nobody.t), 0, 2)


def test_imu_and_barometer_effects():
    rng = np.random.default_rng(1)
    t = np.arange(0, 10, 0.005)
    height = np.where(t < 5, 0.0, 1.0)
    g, a = imu_vibration(t, height, ImuVibration(warmup_gyro=0.0, warmup_accel=0.0), rng)
    assert np.abs(a[t < 5]).max() == 0.0 and np.sqrt(np.mean(a[t >= 5] ** 2)) > 0.2
    assert np.abs(g[t >= 5]).max() <= ImuVibration().gyro_amplitude * 1.3 + 1e-12
    e = baro_effects(t, np.where(t < 5, 0.0, 2.0), BaroEffects(door_events_per_minute=0.0), rng)
    assert e[0] == pytest.approx(-0.15) and e[-1] == 0.0
