"""Point-cloud processing of the recognition pipeline: filters, normals, plane, clustering."""

import numpy as np
import pytest

from posekit.config import load_config
from posekit.errors import ConfigError, DataError
from posekit.recognition.clustering import euclidean_clusters
from posekit.recognition.filters import (
    pass_through,
    radius_outlier_removal,
    statistical_outlier_removal,
    voxel_grid,
)
from posekit.recognition.normals import estimate_normals
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.plane import fit_dominant_plane
from posekit.recognition.segment import apply_filters


def test_voxel_grid_centroid_and_centre():
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [0.11, 0.0, 0.0], [np.nan, 0, 0]])
    out, vox = voxel_grid(pts, 0.1, mode="centroid")
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[0], [0.02, 0.02, 0.02])
    np.testing.assert_allclose(out[1], [0.11, 0.0, 0.0])
    assert list(vox) == [0, 0, 1, -1]
    out_c, _ = voxel_grid(pts, 0.1, mode="centre")
    np.testing.assert_allclose(out_c, [[0.05, 0.05, 0.05], [0.15, 0.05, 0.05]])
    with pytest.raises(ConfigError):
        voxel_grid(pts, 0.0)


def test_pass_through_and_outlier_filters(rng):
    grid = np.stack(np.meshgrid(np.arange(20), np.arange(20), [0]), -1).reshape(-1, 3) * 0.01
    outliers = np.array([[1.0, 1.0, 1.0], [-1.0, 0.5, 0.2]])
    pts = np.vstack([grid, outliers])
    keep = radius_outlier_removal(pts, 0.015, 2)
    assert set(keep) == set(range(len(grid)))
    keep = statistical_outlier_removal(pts, 8, 1.0)
    assert len(grid) not in keep and len(grid) + 1 not in keep
    assert len(keep) >= 0.9 * len(grid)
    assert list(pass_through(pts, "x", 0.0, 0.05)) == [i for i in range(len(grid)) if grid[i, 0] <= 0.05]
    assert set(pass_through(pts, "z", -0.1, 0.1, negative=True)) == {len(grid), len(grid) + 1}


def test_normals_oriented_to_viewpoint(rng):
    # a plane z = 1 seen from the origin: normals must point towards -z (to the camera)
    xy = rng.uniform(-0.2, 0.2, size=(500, 2))
    pts = np.column_stack([xy, np.ones(500)])
    for kw in ({"k": 10}, {"radius": 0.05}):
        n, curv = estimate_normals(pts, **kw)
        np.testing.assert_allclose(n, np.tile([0, 0, -1.0], (500, 1)), atol=1e-9)
        assert np.nanmax(curv) < 1e-12
    # sphere seen from outside its centre: normals along ±radius, curvature > 0
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sph = d * 0.1 + [0, 0, 1.0]
    n, _ = estimate_normals(sph, k=15, viewpoint=np.zeros(3))
    assert np.abs(np.abs(np.einsum("ij,ij->i", n, d)) - 1).max() < 0.01
    assert (np.einsum("ij,ij->i", n, -sph) >= 0).all()
    with pytest.raises(ConfigError):
        estimate_normals(pts, k=5, radius=0.1)


def test_plane_ransac_seeded(rng):
    xy = rng.uniform(-0.5, 0.5, size=(3000, 2))
    table = np.column_stack([xy, 1.0 + 0.5 * xy[:, 0] + rng.normal(0, 0.002, 3000)])  # tilted plane
    clutter = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 0.6], size=(1500, 3))  # plane z in [0.75, 1.25]
    pts = np.vstack([table, clutter])
    a = fit_dominant_plane(pts, 0.01, rng=np.random.default_rng(3))
    b = fit_dominant_plane(pts, 0.01, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.inliers, b.inliers)
    true_n = np.array([0.5, 0, -1.0]) / np.linalg.norm([0.5, 0, -1.0])
    assert abs(abs(a.normal @ true_n) - 1) < 1e-4
    assert a.d > 0  # normal points to the sensor at the origin
    inl = np.zeros(len(pts), bool)
    inl[a.inliers] = True
    assert inl[:3000].mean() > 0.999  # the table (noise 2 mm, threshold 1 cm)
    assert not inl[3000:].any()  # the clutter lies >= 15 cm in front of it
    # no plane: points on a sphere
    d = rng.normal(size=(2000, 3))
    none = fit_dominant_plane(d / np.linalg.norm(d, axis=1, keepdims=True), 0.005, min_inliers=500)
    assert not none and len(none.inliers) == 0 and "no plane" in none.reason


def test_euclidean_clusters_sizes(rng):
    a = rng.normal(0, 0.01, size=(300, 3))
    b = rng.normal(0, 0.01, size=(100, 3)) + [0.5, 0, 0]
    c = rng.normal(0, 0.01, size=(10, 3)) + [0, 0.5, 0]
    pts = np.vstack([a, b, c])
    clusters, big = euclidean_clusters(pts, 0.03, min_size=50)
    assert [len(x) for x in clusters] == [300, 100] and big == 0
    assert set(clusters[0]) == set(range(300))
    clusters, big = euclidean_clusters(pts, 0.03, min_size=50, max_size=200)
    assert [len(x) for x in clusters] == [100] and big == 1


def test_filter_order_from_yaml(tmp_path):
    cfg_file = tmp_path / "p.yaml"
    cfg_file.write_text("filters:\n  - {kind: pass_through, axis: z, min: 0.0, max: 1.0}\n"
                        "  - {kind: voxel_grid, leaf: 0.5, mode: centre}\n")
    cfg = load_config(RecognitionConfig, cfg_file)
    assert [s.kind for s in cfg.filters] == ["pass_through", "voxel_grid"]
    pts = np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [0.1, 0.1, 2.0]])
    np.testing.assert_allclose(apply_filters(pts, cfg.filters), [[0.25, 0.25, 0.25]])
    with pytest.raises(ConfigError):
        load_config(RecognitionConfig, {"filters": [{"kind": "median"}]})
    with pytest.raises(DataError):
        voxel_grid(np.zeros((3, 2)), 0.1)
