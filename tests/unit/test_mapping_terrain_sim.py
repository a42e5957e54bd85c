"""Simulated terrain and LiDAR: returns lie on the known surface; spurious returns lie above it."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.mapping.terrain_sim import LidarConfig, SimulatedTerrain, TerrainConfig, simulate_lidar_scan


@pytest.fixture(scope="module")
def terrain():
    return SimulatedTerrain(TerrainConfig(size=10.0, raster=0.04, rocks=4), np.random.default_rng(2))


def test_noise_free_returns_lie_on_the_surface(terrain):
    lidar = LidarConfig(channels=8, azimuth_steps=90, range_noise=0.0, max_range=8.0)
    origin = np.array([0.5, -0.5, float(terrain.height(np.array(0.5), np.array(-0.5))) + 1.0])
    scan = simulate_lidar_scan(terrain, origin, config=lidar)
    p = scan.points_world
    assert p.shape[0] > 8 * 90 * 0.5 and not scan.spurious.any()  # upper channels miss within 8 m
    np.testing.assert_allclose(p[:, 2], terrain.height(p[:, 0], p[:, 1]), atol=1e-6)
    # the ranges respect the sensor geometry: lowest channel at -30 deg
    d = p - origin
    elevation = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    assert elevation.min() == pytest.approx(-30.0, abs=1e-6) and np.linalg.norm(d, axis=1).max() <= 8.0


def test_spurious_returns_are_above_ground_and_rocks_are_on_top(terrain):
    lidar = LidarConfig(channels=8, azimuth_steps=90, range_noise=0.0, max_range=8.0)
    origin = np.array([0.0, 0.0, float(terrain.height(np.array(0.0), np.array(0.0))) + 1.0])
    scan = simulate_lidar_scan(terrain, origin, config=lidar, spurious_fraction=0.3,
                               rng=np.random.default_rng(4))
    p = scan.points_world[scan.spurious]
    assert 0.2 < scan.spurious.mean() < 0.4
    assert np.all(p[:, 2] > terrain.height(p[:, 0], p[:, 1]))
    assert np.all(terrain.raster >= terrain.ground_raster)
    cx, cy = terrain.rock_centers[0]
    top = terrain.height(np.array(cx), np.array(cy)) - terrain.height(np.array(cx), np.array(cy), rocks=False)
    assert top == pytest.approx(terrain.rock_heights[0], abs=0.02)
