"""Object models: exact surface distances, normals, samples and spec parsing."""

import numpy as np
import pytest

from posekit.errors import ConfigError
from posekit.objpose.models import BoxModel, CylinderModel, PointModel, model_from_spec


def test_box_distance_known_values():
    box = BoxModel((0.2, 0.4, 0.1))
    pts = np.array([[0, 0, 0.15],        # 0.1 above the top face
                    [0, 0, 0.0],         # centre: 0.05 below the top/bottom faces
                    [0.2, 0.3, 0.05],    # outside an edge: (0.1, 0.1, 0)
                    [0.1, 0.2, 0.05],    # a corner
                    [0.05, 0.0, 0.0]])   # inside, 0.05 from x and z faces
    np.testing.assert_allclose(box.surface_distance(pts), [0.1, 0.05, np.hypot(0.1, 0.1), 0.0, 0.05], atol=1e-12)
    d, n = box.distance_and_normal(np.array([[0.0, 0.0, 0.2], [-0.3, 0.0, 0.0]]))
    np.testing.assert_allclose(n, [[0, 0, 1], [-1, 0, 0]])
    np.testing.assert_allclose(d, [0.15, 0.2])


def test_cylinder_distance_known_values():
    cyl = CylinderModel(0.05, 0.2)
    pts = np.array([[0.1, 0, 0], [0, 0, 0.15], [0.08, 0, 0.14], [0, 0, 0], [0.049, 0, 0]])
    np.testing.assert_allclose(cyl.surface_distance(pts), [0.05, 0.05, np.hypot(0.03, 0.04), 0.05, 0.001],
                               atol=1e-12)
    cup = CylinderModel(0.05, 0.2, closed_top=False)
    assert cup.surface_distance(np.array([[0.0, 0, 0.1]]))[0] == pytest.approx(0.05)  # no lid
    assert cup.two_sided and not cyl.two_sided


@pytest.mark.parametrize("model", [BoxModel((0.19, 0.26, 0.075)), CylinderModel(0.04, 0.1),
                                   CylinderModel(0.04, 0.1, closed_top=False)])
def test_samples_lie_on_surface_with_outward_normals(model, rng):
    pts, nrm = model.sample_surface(2000, rng)
    assert np.abs(model.surface_distance(pts)).max() < 1e-9
    # moving along the normal by 1 mm leaves the surface by 1 mm, outwards
    np.testing.assert_allclose(model.surface_distance(pts + 1e-3 * nrm), 1e-3, atol=2e-4)
    np.testing.assert_allclose(model.closest_normal(pts + 1e-3 * nrm)[:, 2], nrm[:, 2], atol=1e-9)


def test_point_model_from_mesh_matches_box(rng):
    import trimesh

    mesh = trimesh.creation.box(extents=(0.2, 0.1, 0.05))
    pm = PointModel.from_mesh(mesh.vertices + 5.0, mesh.faces, n=40000, rng=rng)  # re-centred
    box = BoxModel((0.2, 0.1, 0.05))
    q = rng.uniform(-0.15, 0.15, (500, 3))
    err = pm.surface_distance(q) - box.surface_distance(q)
    assert err.min() > -1e-9 and err.max() < 4e-3   # nearest sample overestimates a little
    assert pm.radius == pytest.approx(box.radius, abs=2e-3)


def test_model_from_spec():
    assert model_from_spec("box:0.19x0.26x0.075").size == (0.19, 0.26, 0.075)
    c = model_from_spec("cylinder:0.04,0.1")
    assert (c.radius_m, c.height, c.closed_top) == (0.04, 0.1, True)
    assert not model_from_spec("cup:0.04,0.1").closed_top
    for bad in ["box:0.1x0.2", "cylinder:0.1", "box:-1x1x1", "nothing.ply"]:
        with pytest.raises(ConfigError):
            model_from_spec(bad)


@pytest.mark.parametrize("model", [BoxModel((0.19, 0.26, 0.075)), CylinderModel(0.04, 0.1),
                                   CylinderModel(0.04, 0.1, closed_top=False)])
def test_component_wise_distance_matches_stacked(model, rng):
    # the likelihood's fast path (x, y, z arrays) must agree with the (..., 3) methods
    pts = rng.uniform(-0.2, 0.2, (7, 50, 3))
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    d, n = model.distance_and_normal(pts)
    d2, nx, ny, nz = model.distance_and_normal_xyz(x, y, z)
    np.testing.assert_allclose(d2, d, atol=1e-12)
    np.testing.assert_allclose(np.stack([nx, ny, nz], axis=-1), n, atol=1e-12)
    np.testing.assert_allclose(model.surface_distance_xyz(x, y, z), model.surface_distance(pts), atol=1e-12)
