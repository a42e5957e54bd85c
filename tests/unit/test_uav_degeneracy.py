"""Scan-matching degeneracy (a corridor): the Hessian eigen-analysis, the across-only EKF update,
and the long-corridor world (issue 24)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.sim.flight import mission_by_name, plan_flight
from posekit.sim.raycast import cast_rays
from posekit.sim.world import CORRIDOR_LENGTH, CORRIDOR_WIDTH, world_by_name
from posekit.uav.pose_ekf import PoseEkf
from posekit.uav.slam import MultiLevelScanMap, ScanMapConfig, translation_observability


def _point_to_line_hessian(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``2 Σ J Jᵀ`` of point-to-line residuals ``nᵀ(R p + t - q)`` at the identity, (x, y, θ)."""
    J = np.column_stack([normals[:, 0], normals[:, 1],
                         normals[:, 1] * points[:, 0] - normals[:, 0] * points[:, 1]])
    return 2.0 * J.T @ J


def test_observability_of_a_corridor_and_of_a_room():
    x = np.linspace(-10, 10, 200)
    walls = np.r_[np.column_stack([x, np.full_like(x, -1.0)]), np.column_stack([x, np.full_like(x, 1.0)])]
    normals = np.tile([0.0, 1.0], (len(walls), 1))
    ratio, axis = translation_observability(_point_to_line_hessian(walls, normals))
    assert ratio == pytest.approx(0.0, abs=1e-12)  # two parallel walls: nothing along x
    assert abs(axis[0]) == pytest.approx(1.0)
    # a square room constrains both directions alike
    s = np.linspace(-2, 2, 100)
    room = np.r_[np.column_stack([s, np.full_like(s, -2)]), np.column_stack([s, np.full_like(s, 2)]),
                 np.column_stack([np.full_like(s, -2), s]), np.column_stack([np.full_like(s, 2), s])]
    n_room = np.r_[np.tile([0.0, 1.0], (200, 1)), np.tile([1.0, 0.0], (200, 1))]
    assert translation_observability(_point_to_line_hessian(room, n_room))[0] == pytest.approx(1.0, abs=1e-9)
    # a corridor turned by 30°: the axis turns with it
    c, sn = np.cos(np.pi / 6), np.sin(np.pi / 6)
    Rz = np.array([[c, -sn], [sn, c]])
    ratio, axis = translation_observability(_point_to_line_hessian(walls @ Rz.T, normals @ Rz.T))
    assert ratio < 1e-12
    assert abs(axis @ np.array([c, sn])) == pytest.approx(1.0, abs=1e-9)


def test_observability_does_not_depend_on_where_the_map_origin_is():
    s = np.linspace(-3, 3, 120)
    room = np.r_[np.column_stack([s * 5 / 3, np.full_like(s, -3)]), np.column_stack([s * 5 / 3, np.full_like(s, 3)]),
                 np.column_stack([np.full_like(s, -5), s]), np.column_stack([np.full_like(s, 5), s])]
    n_room = np.r_[np.tile([0.0, 1.0], (240, 1)), np.tile([1.0, 0.0], (240, 1))]
    here = translation_observability(_point_to_line_hessian(room, n_room))[0]
    for offset in ([50.0, 0.0], [0.0, -80.0], [60.0, 45.0]):
        far = room + np.array(offset)  # the same room 50-80 m from the map's origin, sensor at its centre
        H = _point_to_line_hessian(far, n_room)
        assert translation_observability(H)[0] < 0.1 * here  # about the far origin, a turn ~ a translation
        assert translation_observability(H, np.array(offset))[0] == pytest.approx(here, rel=1e-9)


def test_across_only_update_leaves_the_along_direction_to_the_imu():
    full, across = (PoseEkf(np.zeros(3), np.eye(3)) for _ in range(2))
    cov = np.diag([1e-4, 1e-4, 1e-6])
    measured = (0.05, 0.03, 0.0)  # the match says 5 cm along x (the corridor), 3 cm across
    full.update_pose_2d(*measured, cov)
    across.update_pose_2d(*measured, cov, keep=np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    assert full.p[0] > 0.01 and full.p[1] > 0.005
    assert across.p[0] == pytest.approx(0.0, abs=1e-12)  # nothing learnt along the corridor
    assert across.p[1] == pytest.approx(full.p[1], rel=1e-6)  # across it: the same as the full update
    assert across.P[0, 0] == pytest.approx(PoseEkf(np.zeros(3), np.eye(3)).P[0, 0])


def _corridor_scan(x: float, length: float = 40.0, seed: int = 0) -> np.ndarray:
    """Points (level frame) of a bare corridor y = ±1 m seen from (x, 0), beams every 0.5°, 30 m,
    1 cm range noise."""
    a = np.radians(np.arange(-135.0, 135.0, 0.5)) + 1e-3
    d = np.column_stack([np.cos(a), np.sin(a)])
    with np.errstate(divide="ignore"):
        r = np.abs(1.0 / d[:, 1])
    end = np.where(d[:, 0] > 0, (length - x) / d[:, 0], np.inf)
    r = np.minimum(r, end)
    keep = r < 30.0
    r = r + np.random.default_rng([seed, int(100 * x)]).normal(0.0, 0.01, size=len(r))
    return r[keep, None] * d[keep]


def _corridor_map(xs: tuple[float, ...], config: ScanMapConfig) -> MultiLevelScanMap:
    m = MultiLevelScanMap(config)
    m.level_for(0.0)
    for x in xs:
        m.maybe_insert(_corridor_scan(x), np.array([x, 0.0, 0.0]), force=True)
    return m


def test_bare_corridor_is_weak_along_its_axis():
    """Mid-corridor the translation information along the axis is under 2 % of that across it
    (noisy normals give a little), both tests flag it, and the match is right across."""
    for test in ("ratio", "normals"):
        m = _corridor_map((2.0, 4.0, 6.0, 8.0), ScanMapConfig(degeneracy_test=test))
        mid = m.match(_corridor_scan(5.0, seed=1), np.array([5.02, 0.01, 0.0]))
        assert mid.accepted
        assert mid.observability < 0.02
        assert abs(mid.xytheta[1]) < 0.005  # across the corridor: right
        assert mid.degenerate_axis is not None and abs(mid.degenerate_axis[0]) > 0.99


def test_end_wall_pins_the_corridor():
    """5 m from the end wall the position along the corridor is right to 1 cm: its ~50 points,
    about the sensor, give the along direction a large share of the information, so neither test
    flags the match (about the map's far origin the ratio was below 0.05: the pivot matters)."""
    for test in ("ratio", "normals"):
        m = _corridor_map((30.0, 32.0, 34.0, 36.0), ScanMapConfig(degeneracy_test=test))
        near = m.match(_corridor_scan(35.0, seed=1), np.array([35.03, 0.01, 0.0]))
        assert near.accepted
        assert near.xytheta[0] == pytest.approx(35.0, abs=0.01)
        assert near.observability > 0.1
        assert near.degenerate_axis is None
        axis = np.array([1.0, 0.0])
        assert m.facing_points(_corridor_scan(35.0, seed=1), near.xytheta, axis) > 30


def test_long_corridor_world_and_mission():
    world = world_by_name("long_corridor")
    assert len(world.levels) == 1
    flight = plan_flight(mission_by_name("long_corridor"))
    t = np.linspace(0, flight.duration, 400)
    p = flight.sample(t).position
    assert p[:, 0].max() == pytest.approx(58.0, abs=0.05)  # the far end of the corridor ...
    assert np.all(np.abs(p[p[:, 0] > 0.5, 1] - CORRIDOR_WIDTH / 2) < 1e-6)  # ... along its middle
    # flown out facing the far end (the laser's blind sector behind), turned there, flown back
    R = flight.sample(t).R_world_body
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    out = (p[:, 0] > 0.5) & (t < t[np.argmax(p[:, 0])])
    assert np.abs(yaw[out]).max() < 1e-6
    assert np.abs(np.abs(yaw[-1]) - np.pi) < 1e-6
    # from the middle of the corridor the laser reaches the side walls, not the ends
    o = np.array([[CORRIDOR_LENGTH / 2 - 1.0, CORRIDOR_WIDTH / 2, 1.2]] * 4)
    d = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    r = cast_rays(world, o, d, max_range=30.0)
    np.testing.assert_allclose(r[:2], CORRIDOR_WIDTH / 2, atol=1e-9)
    assert np.all(np.isinf(r[2:]))
