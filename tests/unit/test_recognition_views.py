"""Training viewpoints, the virtual depth camera and training from models."""

import numpy as np
import pytest
import trimesh

from posekit.errors import DataError
from posekit.recognition.pipeline_config import TrainingConfig
from posekit.recognition.train import ModelSource, train_database
from posekit.recognition.views import (
    CameraModel,
    camera_pose_looking_at,
    icosphere_viewpoints,
    render_points,
    sample_mesh_surface,
)
from posekit.types.cloud import PointCloud, TriangleMesh


@pytest.mark.parametrize("level,nv,nf", [(0, 12, 20), (1, 42, 80), (2, 162, 320)])
def test_icosphere_counts(level, nv, nf):
    v = icosphere_viewpoints(level, "vertices")
    f = icosphere_viewpoints(level, "faces")
    assert v.shape == (nv, 3) and f.shape == (nf, 3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0)
    # evenly spread: no two directions coincide
    d = np.linalg.norm(v[:, None] - v[None], axis=2) + np.eye(nv) * 9
    assert d.min() > 0.1


def test_design_161_views():
    dirs = icosphere_viewpoints(2, "vertices", drop_nadir=True)
    assert len(dirs) == 161
    assert dirs[:, 2].min() > -1 + 1e-9  # the straight-down view is the one removed


def test_camera_pose_looks_at_target():
    target = np.array([0.1, -0.2, 0.3])
    for d in icosphere_viewpoints(0, "faces"):
        T = camera_pose_looking_at(d, 0.5, target)
        p = T[:3, :3] @ target + T[:3, 3]
        np.testing.assert_allclose(p, [0, 0, 0.5], atol=1e-12)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_zbuffer_keeps_only_front_faces(rng):
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    pts, _ = sample_mesh_surface(box.vertices, box.faces, 40000, rng)
    T = camera_pose_looking_at(np.array([0, 0, 1.0]), 0.4)  # camera above, looking down -z
    view = render_points(pts, T, CameraModel(100, 100, 57.0), depth_tolerance=0.002)
    seen = pts[view.index]
    # only the top face (z = +0.05) is visible from straight above; at the outline, side
    # samples within the splat tolerance (2 mm + 6 pixel footprints) of the top edge may pass
    cam = CameraModel(100, 100, 57.0)
    tol = 0.002 + 6.0 * 0.35 / cam.focal
    assert seen[:, 2].min() >= 0.05 - tol
    assert np.mean(np.isclose(seen[:, 2], 0.05)) > 0.97
    assert len(seen) > 500
    # view points are the model points in the camera frame
    np.testing.assert_allclose(view.points_view, seen @ T[:3, :3].T + T[:3, 3])


def test_train_mesh_and_units(rng):
    box = trimesh.creation.box([120.0, 60.0, 40.0])  # millimetres
    mesh = TriangleMesh(box.vertices, box.faces)
    db = train_database([ModelSource("box", mesh)], TrainingConfig(level=0, esf_samples=2000,
                                                                   surface_samples=20000))
    assert db.objects[0]["units"] == "mm"  # inferred: diagonal 141 > 5 units
    assert db.objects[0]["diameter_m"] == pytest.approx(np.linalg.norm([0.12, 0.06, 0.04]), rel=0.02)
    assert db.n_views == 20
    # every view point, mapped back by T_view_model, lies on the box surface (m)
    for i in range(db.n_views):
        p, _ = db.view_cloud(i)
        pm = (p - db.T_view_model[i][:3, 3]) @ db.T_view_model[i][:3, :3]
        assert (np.abs(pm) <= np.array([0.06, 0.03, 0.02]) + 0.003).all()
    with pytest.raises(DataError, match="no faces"):
        train_database([ModelSource("empty", TriangleMesh(box.vertices))], TrainingConfig(level=0))
    flat = TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[0, 1, 2]]))
    with pytest.raises(DataError, match="degenerate"):
        train_database([ModelSource("flat", flat)], TrainingConfig(level=0))
    with pytest.raises(DataError, match="unique"):
        train_database([ModelSource("a", mesh), ModelSource("a", mesh)], TrainingConfig(level=0))


def test_point_model_views_are_subsets(rng):
    d = rng.normal(size=(5000, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.05
    db = train_database([ModelSource("ball", PointCloud(pts))], TrainingConfig(level=0, esf_samples=2000,
                                                                              voxel=0.004))
    fused, _ = db.model_cloud(0)
    # fused model of a point model = the original points that were seen (exact subset)
    from scipy.spatial import cKDTree

    dd, _ = cKDTree(pts).query(fused)
    assert dd.max() == 0.0 and len(fused) > 0.9 * len(pts)


def test_zbuffer_keeps_oblique_surfaces_and_hides_back_faces(rng):
    """A sphere seen from 0.9 m by the 640 × 480 camera: the splat used to hide every surface
    beyond ~55° incidence (objects lost their silhouettes); now surfaces up to 80° pass, and a
    4 mm plate seen face-on never shows its bottom face through the top."""
    from posekit.recognition.scene_gen import tilted_camera

    cam = CameraModel(640, 480, float(np.degrees(2 * np.arctan(320 / 525.0))))
    T = tilted_camera(0.0, 0.9)
    sphere = trimesh.creation.icosphere(4, radius=0.1)
    p, n = sample_mesh_surface(sphere.vertices, sphere.faces, int(4e6 * 4 * np.pi * 0.01), rng)
    view = render_points(p, T, cam, depth_tolerance=0.002)
    pc, nc = view.points_view, n[view.index] @ T[:3, :3].T
    ray = pc / np.linalg.norm(pc, axis=1, keepdims=True)
    incidence = np.degrees(np.arccos(np.abs(np.einsum("ij,ij->i", nc, ray))))
    assert np.einsum("ij,ij->i", nc, pc).max() <= 0  # front faces only
    assert (incidence > 75).sum() > 200 and incidence.max() > 80
    # the old rule (no slope term) loses every surface beyond ~61 degrees
    old = render_points(p, T, cam, depth_tolerance=0.002, occlusion_slope=0.0)
    nco = n[old.index] @ T[:3, :3].T
    po = old.points_view / np.linalg.norm(old.points_view, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.abs(np.einsum("ij,ij->i", nco, po)))).max() < 62
    plate = trimesh.creation.box([0.2, 0.2, 0.004])
    pp, _ = sample_mesh_surface(plate.vertices, plate.faces, int(4e6 * 0.08), rng)
    seen = pp[render_points(pp, T, cam, depth_tolerance=0.002).index]
    assert len(seen) > 5000 and (seen[:, 2] < 0).sum() == 0
