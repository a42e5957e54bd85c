"""Mirrored laser geometry, the simulated world and sensors (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ConfigError
from posekit.sim.flight import Waypoint, mission_by_name, plan_flight
from posekit.sim.raycast import cast_rays
from posekit.sim.uav_sensors import Faults, SensorConfig, simulate_sensors
from posekit.sim.world import world_by_name
from posekit.types.constants import GRAVITY
from posekit.types.laser_geometry import LaserGeometry, MirrorConfig
from posekit.types.uav_log import altitude_from_pressure, pressure_from_altitude


def test_virtual_laser_is_the_mirror_image():
    geo = LaserGeometry()
    down = geo.virtual_laser("down")
    # central beam of the down mirror points straight down, the origin is the laser's mirror image
    centre = len(down.indices) // 2
    np.testing.assert_allclose(down.directions[centre], [0, 0, -1], atol=1e-12)
    a_c = geo.angles[down.indices[centre]]
    np.testing.assert_allclose(down.origin, 0.06 * np.array([np.cos(a_c), np.sin(a_c), 1.0]), atol=1e-12)
    # every virtual beam: the path laser -> mirror -> endpoint has the measured length
    mirror = geo.mirror_down
    u = np.array([np.cos(a_c), np.sin(a_c), 0.0])
    n = (u + [0, 0, 1]) / np.sqrt(2)
    for k, idx in enumerate(down.indices):
        h = np.array([np.cos(geo.angles[idx]), np.sin(geo.angles[idx]), 0.0])
        s = (mirror.distance * u) @ n / (h @ n)  # distance to the mirror along the real beam
        r = 1.5
        expected = s * h + (r - s) * down.directions[k]
        np.testing.assert_allclose(down.endpoints(np.array([r]), np.arange(len(down.indices)) == k)[0], expected,
                                   atol=1e-12)
    up = geo.virtual_laser("up")
    np.testing.assert_allclose(up.directions[len(up.indices) // 2], [0, 0, 1], atol=1e-12)


def test_mirror_configuration_must_fit_the_beam_count():
    with pytest.raises(ConfigError, match="do not fit a laser of 541 beams"):
        LaserGeometry(mirror_down=MirrorConfig(530, 560, "down"))
    with pytest.raises(ConfigError, match="overlap"):
        LaserGeometry(mirror_up=MirrorConfig(0, 30, "up"), mirror_down=MirrorConfig(20, 40, "down"))
    with pytest.raises(ConfigError, match="'up' or 'down'"):
        LaserGeometry(mirror_up=MirrorConfig(0, 10, "sideways"))


def test_raycast_known_distances():
    world = world_by_name("office")
    o = np.array([[2.0, 7.0, 1.2]] * 4)
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [-1.0, 0, 0], [0, 1.0, 0]])
    r = cast_rays(world, o, d)
    # floor 1.2 below, ceiling at 2.8, west outer wall at x = 0, corridor wall at y = 8
    np.testing.assert_allclose(r, [1.2, 1.6, 2.0, 1.0], atol=1e-12)
    # over the table (top 0.75) in the first room
    assert cast_rays(world, np.array([[3.8, 1.9, 1.2]]), np.array([[0, 0, -1.0]]))[0] == pytest.approx(0.45)
    # in the shaft the floor below is the ground floor, far below
    assert cast_rays(world, np.array([[21.0, 11.0, 4.2]]), np.array([[0, 0, -1.0]]))[0] == pytest.approx(4.2)


def test_flight_is_smooth_and_clear_of_walls():
    for name in ("office", "warehouse"):
        world = world_by_name(name)
        flight = plan_flight(mission_by_name(name))
        assert flight.duration >= 300.0  # the issue asks for >= 5 minutes of flight
        states = flight.sample(np.arange(0.0, flight.duration, 0.1))
        P = states.position
        W = world.walls
        a, e = W[:, :2], W[:, 2:4] - W[:, :2]
        ap = P[:, None, :2] - a[None]
        u = np.clip((ap * e).sum(-1) / (e * e).sum(-1), 0, 1)
        dist = np.linalg.norm(ap - u[..., None] * e, axis=-1)
        same_height = (P[:, None, 2] >= W[:, 4] - 0.1) & (P[:, None, 2] <= W[:, 5] + 0.1)
        assert np.where(same_height, dist, np.inf).min() > 0.3
        tilt = np.degrees(np.arccos(states.R_world_body[:, 2, 2]))
        assert tilt.max() < 15.0
        # thrust axis of a quadrotor: the specific force has no body-x/y component
        f_body = np.einsum("nji,nj->ni", states.R_world_body, states.acceleration + [0, 0, GRAVITY])
        assert np.abs(f_body[:, :2]).max() < 1e-9


def test_sensors_are_deterministic_and_calibrated():
    world = world_by_name("office")
    flight = plan_flight([Waypoint(2.0, 7.0, 1.2, yaw=0.0, hover=3.0), Waypoint(4.0, 7.0, 1.2, yaw=0.0)])
    a = simulate_sensors(world, flight, seed=5)
    b = simulate_sensors(world, flight, seed=5)
    np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(a.imu, b.imu)
    assert len(a.scan_times) == pytest.approx(40 * flight.duration, abs=1)
    assert len(a.imu) == pytest.approx(200 * flight.duration, abs=1)
    # hovering level at z = 1.2: accelerometer measures +g on z, mirror ranges see floor and ceiling
    still = a.imu[:100]
    assert still[:, 6].mean() == pytest.approx(GRAVITY, abs=0.05)
    geo = a.laser
    down = a.ranges[:20, geo.mirror_down.first:geo.mirror_down.last + 1]
    assert np.nanmedian(down) == pytest.approx(1.2 + 0.08 + 0.06, abs=0.01)
    baro_z = altitude_from_pressure(a.baro[:, 1])
    assert np.abs(baro_z - 1.2).mean() < 1.0
    np.testing.assert_allclose(altitude_from_pressure(pressure_from_altitude(np.array([0.0, 10.0]))), [0, 10],
                               atol=1e-9)


def test_faults_are_injected():
    world = world_by_name("office")
    flight = plan_flight([Waypoint(2.0, 7.0, 1.2, yaw=0.0, hover=4.0), Waypoint(3.0, 7.0, 1.2, yaw=0.0)])
    faults = Faults(laser_dropout=(1.0, 2.0), mirror_occluded=(2.0, 3.0), baro_step=(3.0, 2.0))
    log = simulate_sensors(world, flight, config=SensorConfig(faults=faults), seed=1)
    t = log.scan_times
    assert np.isnan(log.ranges[(t >= 1.0) & (t < 2.0)]).all()
    geo = log.laser
    occluded = log.ranges[(t >= 2.0) & (t < 3.0), geo.mirror_down.first:geo.mirror_down.last + 1]
    assert occluded.max() < 1.5 and occluded.std() > 0.2
    z = altitude_from_pressure(log.baro[:, 1])
    tb = log.baro[:, 0]
    assert z[tb >= 3.0].mean() - z[tb < 3.0].mean() == pytest.approx(2.0, abs=0.4)
