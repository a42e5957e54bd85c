"""Height map: Algorithm 2 per cell, distance weights, classes, simulated and real LiDAR."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.mapping.height_map import (
    DRIVABLE,
    OBSTACLE,
    STEEP,
    UNCERTAIN,
    UNKNOWN,
    HeightMap,
    HeightMapConfig,
    distance_weight,
    ground_levels,
    height_map_image,
    write_height_map_png,
)
from posekit.mapping.terrain_sim import LidarConfig, SimulatedTerrain, TerrainConfig, simulate_lidar_scan


def _algorithm2(zw, k):
    """Algorithm 2 of the rover design, transcribed line by line."""
    zw = sorted(zw)
    n = len(zw)
    sz = sw = 0.0
    z_hat = None
    for i, (z, w) in enumerate(zw, start=1):
        if i > n / 2 and z_hat is not None and z - z_hat > k:
            break
        sz += w * z
        sw += w
        z_hat = sz / sw
    return z_hat, sw


def test_weights_follow_fig4():
    np.testing.assert_allclose(distance_weight(np.array([0.0, 8.0, 24.0])), [1.0, 2 ** -0.5, 0.5])


def test_ground_level_hand_examples():
    # 5 points: i = 3 is within k of the estimate, i = 4 jumps 0.49 above it: ground = mean of 3
    cells = np.zeros(5, dtype=np.int64)
    _, g, conf, _count, gcount, top = ground_levels(cells, np.array([0.5, 0.0, 0.6, 0.01, 0.02]),
                                                   np.ones(5), 0.1)
    assert g[0] == pytest.approx(0.01) and conf[0] == 3 and gcount[0] == 3 and top[0] == 0.6
    # the lower half always counts, even with a jump inside it
    _, g, *_ = ground_levels(np.zeros(4, dtype=np.int64), np.array([0.0, 0.5, 0.6, 0.7]), np.ones(4), 0.1)
    assert g[0] == pytest.approx(0.25)


def test_ground_levels_match_the_scalar_algorithm(rng):
    n = 3000
    cells = rng.integers(0, 200, n)
    z = rng.normal(0, 0.03, n) + np.where(rng.random(n) < 0.3, rng.uniform(0.1, 1.0, n), 0.0)
    w = rng.uniform(0.3, 1.0, n)
    ids, g, conf, *_ = ground_levels(cells, z, w, 0.08)
    for j, cid in enumerate(ids):
        sel = cells == cid
        ref, ref_w = _algorithm2(list(zip(z[sel], w[sel])), 0.08)
        assert g[j] == pytest.approx(ref, abs=1e-12) and conf[j] == pytest.approx(ref_w)


def test_classes_on_a_plane_a_ramp_and_a_box():
    res = 0.1
    xs = np.arange(0, 6, 0.02) + 0.01
    X, Y = np.meshgrid(xs, np.arange(0, 3, 0.02) + 0.01)
    Z = np.where(X < 2, 0.0, np.where(X < 4, (X - 2) * np.tan(np.deg2rad(25)), 2 * np.tan(np.deg2rad(25))))
    box = (X > 0.8) & (X < 1.2) & (Y > 1.3) & (Y < 1.7)
    Z = np.where(box, 0.4, Z)
    hm = HeightMap(HeightMapConfig(resolution=res, min_confidence=5.0))
    pts = np.column_stack((X.ravel(), Y.ravel(), Z.ravel()))
    hm.add_points(pts, np.array([3.0, 1.5, 10.0]))
    est = hm.estimate()
    cls = est.classes
    cx, cy = est.cell_centers()
    assert np.all(cls[(cx < 0.5) & (cy > 0.5) & (cy < 2.5)] == DRIVABLE)
    ramp = (cx > 2.3) & (cx < 3.7)
    assert np.all(cls[ramp] == STEEP)
    np.testing.assert_allclose(est.slope[ramp], np.deg2rad(25), atol=1e-6)
    assert np.all(cls[(np.abs(cx - 0.8) < 0.06) & (np.abs(cy - 1.5) < 0.1)] == OBSTACLE)  # box edge
    assert est.ground[np.argmin(np.abs(cy[:, 0] - 1.55)), np.argmin(np.abs(cx[0] - 1.05))] == pytest.approx(0.4)
    assert not np.any(cls == UNKNOWN) and not np.any(cls == UNCERTAIN)
    img = height_map_image(est)
    assert img.shape == cls.shape + (3,)
    top_row_box = img[::-1][np.argmin(np.abs(cy[:, 0] - 1.5)), np.argmin(np.abs(cx[0] - 0.85))]
    assert tuple(top_row_box) == (220, 20, 20)  # obstacles are red


@pytest.fixture(scope="module")
def small_terrain():
    cfg = TerrainConfig(size=14.0, raster=0.03, rocks=6)
    return SimulatedTerrain(cfg, np.random.default_rng(7))


@pytest.mark.parametrize("spurious", [0.0, 0.1])
def test_simulated_terrain_ground_error_below_2cm(small_terrain, spurious):
    ter = small_terrain
    rng = np.random.default_rng(11)
    lidar = LidarConfig(channels=24, elevation_deg=(-35.0, -3.0), azimuth_steps=360, max_range=12.0,
                        range_noise=0.01)
    hm = HeightMap(HeightMapConfig(resolution=0.1))
    spur = 0
    for x, y in [(-3, -3), (3, -3), (3, 3), (-3, 3), (0, 0), (0, -3), (-3, 0), (3, 0), (0, 3)]:
        origin = np.array([x, y, float(ter.height(np.array(x), np.array(y))) + 0.8])
        scan = simulate_lidar_scan(ter, origin, yaw=rng.uniform(0, 6.3), config=lidar,
                                   spurious_fraction=spurious, rng=rng)
        hm.add_points(scan.points_world, scan.origin_world)
        spur += scan.spurious.sum()
    assert spur / hm.point_count == pytest.approx(spurious, abs=0.01)
    est = hm.estimate()
    truth = ter.cell_truth(est.origin_xy, est.resolution, est.ground.shape)
    threshold = 10.0  # the stated confidence threshold (sum of weights)
    sel = est.confidence > threshold
    err = np.abs(est.ground - truth)[sel]
    assert sel.sum() > 400
    assert np.sqrt(np.mean(err ** 2)) < 0.02 and np.percentile(err, 99) < 0.02
    if spurious:
        # the naive "highest point per cell" map is ruined by the spurious points
        naive = np.abs(est.top - truth)[sel]
        assert np.sqrt(np.mean(naive ** 2)) > 5 * np.sqrt(np.mean(err ** 2))


def test_height_map_bad_input_and_png(tmp_path):
    hm = HeightMap()
    with pytest.raises(DataError, match="no points"):
        hm.estimate()
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        hm.add_points(np.zeros((4, 2)), np.zeros(3))
    hm.add_scan(np.array([[1.0, 0.0, -1.0], [1.02, 0.0, -1.0], [np.nan, 0, 0]]), np.eye(4))
    est = hm.estimate()
    assert est.classes.max() == UNCERTAIN and np.nanmax(est.ground) == -1.0
    write_height_map_png(est, tmp_path / "h.png")
    assert (tmp_path / "h.png").read_bytes()[:4] == b"\x89PNG"


def _trimmed_plane(x, y, z, iterations=10):
    """Least-squares plane z = a x + b y + c refitted on cells within 0.5 m, then 0.1 m of it."""
    A = np.column_stack((x, y, np.ones_like(x)))
    inl = np.ones(z.shape, dtype=bool)
    for it in range(iterations):
        coef, *_ = np.linalg.lstsq(A[inl], z[inl], rcond=None)
        r = z - A @ coef
        inl = np.abs(r) < (0.5 if it < 3 else 0.1)
    return coef, inl, r


def test_real_lidar_ground(shared_data):
    """Real scan, no ground truth: the drivable cells mostly lie on one plane ~2 m below the sensor."""
    from posekit.io.ply import read_ply_cloud

    cloud = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/source.ply"))
    pts = cloud.xyz[np.linalg.norm(cloud.xyz, axis=1) > 0.5]  # (0, 0, 0) rows are missing returns
    hm = HeightMap(HeightMapConfig(resolution=0.25, min_confidence=2.0))
    hm.add_points(pts, np.zeros(3))
    est = hm.estimate()
    frac = est.class_fractions()
    drivable = est.classes == DRIVABLE
    cx, cy = est.cell_centers()
    coef, inl, r = _trimmed_plane(cx[drivable], cy[drivable], est.ground[drivable])
    # measured on this file (bench/mapping.py prints the same): 2,778 known cells, 22 % drivable,
    # 42 % obstacle (walls, clutter), 35 % uncertain; 82 % of the drivable cells on the plane
    # z = -0.05 x - 0.10 y - 1.99 with 1.9 cm RMS residual
    assert est.classes.size and np.sum(est.classes != UNKNOWN) == 2778
    assert frac["drivable"] == pytest.approx(0.225, abs=0.02)
    assert frac["obstacle"] == pytest.approx(0.419, abs=0.03)
    assert inl.mean() > 0.75 and np.sqrt(np.mean(r[inl] ** 2)) < 0.025
    assert coef[2] == pytest.approx(-1.99, abs=0.05)
