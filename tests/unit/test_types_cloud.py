"""PointCloud and TriangleMesh: validation, organized grids, finite(), transform(), units."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posekit.types.cloud import PointCloud, TriangleMesh, Viewpoint


def _organized(rng: np.random.Generator) -> PointCloud:
    xyz = rng.normal(size=(12, 3))
    xyz[[1, 5, 6]] = np.nan  # invalid pixels keep their place in the grid
    return PointCloud(xyz=xyz, normals=rng.normal(size=(12, 3)), colors=rng.integers(0, 256, (12, 3), dtype=np.uint8),
                      labels=np.arange(12), intensities=rng.random(12), fields={"curvature": rng.random(12)},
                      width=4, height=3)


def test_organized_grid_keeps_nan_points_in_place(rng):
    cloud = _organized(rng)
    assert cloud.is_organized and (cloud.width, cloud.height) == (4, 3)
    assert len(cloud) == 12 and cloud.num_finite == 9
    grid = cloud.grid()
    assert grid.shape == (3, 4, 3)
    # point r * width + c is pixel (r, c)
    np.testing.assert_array_equal(grid[1, 2], cloud.xyz[1 * 4 + 2])
    assert np.isnan(grid[0, 1]).all() and np.isnan(grid[1, 1]).all()
    assert cloud.grid(cloud.labels)[2, 3] == 11


def test_finite_drops_nan_points_and_leaves_input_untouched(rng):
    cloud = _organized(rng)
    before = cloud.xyz.copy()
    finite = cloud.finite()
    assert len(finite) == 9 and not finite.is_organized and finite.width == 9
    assert np.isfinite(finite.xyz).all()
    np.testing.assert_array_equal(finite.labels, [0, 2, 3, 4, 7, 8, 9, 10, 11])
    np.testing.assert_array_equal(finite.fields["curvature"], cloud.fields["curvature"][finite.labels])
    np.testing.assert_array_equal(cloud.xyz, before)  # equal_nan: NaN rows still there
    assert len(cloud) == 12


def test_constructor_copies_the_callers_arrays(rng):
    xyz = rng.normal(size=(5, 3))
    cloud = PointCloud(xyz=xyz)
    xyz[0, 0] = 1e9
    assert cloud.xyz[0, 0] != 1e9


def test_transform_moves_points_normals_and_viewpoint(rng):
    cloud = _organized(rng).with_fields(viewpoint=Viewpoint(origin=[0.1, 0.2, 0.3], quat_wxyz=[1, 0, 0, 0]))
    rot = Rotation.from_rotvec([0.3, -0.2, 0.9])
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = [1.0, -2.0, 0.5]
    moved = cloud.transform(T)
    mask = cloud.finite_mask()
    np.testing.assert_allclose(moved.xyz[mask], rot.apply(cloud.xyz[mask]) + T[:3, 3], atol=1e-12)
    assert np.isnan(moved.xyz[~mask]).all()  # grid intact
    np.testing.assert_allclose(moved.normals, rot.apply(cloud.normals), atol=1e-12)
    np.testing.assert_allclose(moved.viewpoint.origin, rot.apply([0.1, 0.2, 0.3]) + T[:3, 3], atol=1e-12)
    q_xyzw = rot.as_quat()
    q_wxyz = np.r_[q_xyzw[3], q_xyzw[:3]]
    assert np.allclose(moved.viewpoint.quat_wxyz, q_wxyz, atol=1e-12) or \
        np.allclose(moved.viewpoint.quat_wxyz, -q_wxyz, atol=1e-12)
    np.testing.assert_array_equal(moved.labels, cloud.labels)
    # inverse transform gives the original back; input not mutated
    T_inv = np.linalg.inv(T)
    back = moved.transform(T_inv)
    assert back.allclose(cloud, atol=1e-12) or np.allclose(back.viewpoint.quat_wxyz, -cloud.viewpoint.quat_wxyz)
    np.testing.assert_allclose(back.xyz[mask], cloud.xyz[mask], atol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"xyz": np.zeros((4, 2))}, "shape \\(N, 3\\)"),
    ({"xyz": np.zeros((4, 3)), "normals": np.zeros((3, 3))}, "3 rows, expected 4"),
    ({"xyz": np.zeros((4, 3)), "colors": np.zeros((4, 3), dtype=np.int32)}, "uint8"),
    ({"xyz": np.zeros((4, 3)), "labels": np.zeros(4)}, "integers"),
    ({"xyz": np.zeros((4, 3)), "width": 3, "height": 2}, "3 x 2 = 6 does not match 4"),
    ({"xyz": np.zeros((4, 3)), "fields": {"x": np.zeros(4)}}, "clashes"),
])
def test_invalid_clouds_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PointCloud(**kwargs)


def test_bounds_ignore_nan_and_fail_on_empty(rng):
    cloud = _organized(rng)
    lo, hi = cloud.bounds()
    finite = cloud.xyz[cloud.finite_mask()]
    np.testing.assert_array_equal(lo, finite.min(axis=0))
    np.testing.assert_array_equal(hi, finite.max(axis=0))
    with pytest.raises(ValueError, match="no finite points"):
        PointCloud(xyz=np.full((2, 3), np.nan)).bounds()


def test_mesh_units_and_validation():
    vertices = np.array([[0, 0, 0], [10, 0, 0], [0, 20, 0], [0, 0, 30]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3]])
    mesh = TriangleMesh(vertices=vertices, faces=faces, units="mm")
    metres = mesh.to_metres()
    assert metres.units == "m"
    np.testing.assert_allclose(metres.vertices, vertices / 1000.0)
    np.testing.assert_array_equal(metres.faces, faces)
    np.testing.assert_allclose(mesh.to_units("cm").vertices, vertices / 10.0)
    assert mesh.vertices[1, 0] == 10.0  # input not changed
    with pytest.raises(ValueError, match="face indices"):
        TriangleMesh(vertices=vertices, faces=[[0, 1, 4]])
    with pytest.raises(ValueError, match="units"):
        TriangleMesh(vertices=vertices, units="inch")


def test_mesh_as_point_cloud_maps_known_fields():
    mesh = TriangleMesh(vertices=np.eye(3), vertex_fields={"intensity": np.array([1.0, 2.0, 3.0]),
                                                           "label": np.array([4, 5, 6]),
                                                           "confidence": np.array([0.1, 0.2, 0.3])})
    cloud = mesh.as_point_cloud()
    np.testing.assert_array_equal(cloud.intensities, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cloud.labels, [4, 5, 6])
    assert list(cloud.fields) == ["confidence"]
