"""Hypothesis refinement and verification (issue 7 follow-up): the lean coarse-to-fine ICP,
the occlusion test, occlusion-aware verification, the compiled ESF line tracing, and a fast
real check on two LM-O objects in a rendered table scene."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from posekit.recognition.esf import esf, line_counts
from posekit.recognition.occlusion import OccluderDepth
from posekit.recognition.pose import transform, verify, verify_visible
from posekit.recognition.refine import _kabsch_rt, refine_point_to_point
from posekit.recognition.views import sample_mesh_surface
from posekit.registration.minimize import closed_form_step


def _pose(rotvec, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _kabsch(a, b):
    R, t = _kabsch_rt(a, b)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_kabsch_recovers_a_known_transform(rng):
    a = rng.normal(size=(50, 3))
    T = _pose([0.3, -0.2, 0.9], [0.1, -0.05, 0.4])
    np.testing.assert_allclose(_kabsch(a, transform(T, a)), T, atol=1e-12)
    # a reflection is never returned: mirrored points still give a rotation
    assert np.linalg.det(_kabsch(a, a * [1, 1, -1])[:3, :3]) == pytest.approx(1.0)
    # the same transform as the registration module's closed-form step
    b = transform(T, a) + rng.normal(scale=0.01, size=a.shape)
    np.testing.assert_allclose(_kabsch(a, b), closed_form_step(a, b, None), atol=1e-10)


def test_coarse_to_fine_icp_converges_from_a_coarse_view_match(rng):
    """An L-shaped bracket (no symmetry), 20° and 1 cm off: the 20 -> 10 -> 5 mm schedule lands
    on the true pose exactly when the source is the seen part; with an extra third the scene
    lacks (a view from elsewhere) it stays within the coarse bound the fine stage starts from."""
    m1 = trimesh.creation.box([0.12, 0.02, 0.06])
    m2 = trimesh.creation.box([0.02, 0.08, 0.06])
    m2.apply_translation([0.05, 0.05, 0.0])
    mesh = trimesh.util.concatenate([m1, m2])
    pts, _ = sample_mesh_surface(mesh.vertices, mesh.faces, 4000, rng)
    T_true = _pose([0.1, 0.4, -0.2], [0.02, -0.01, 0.8])
    seen = pts[:, 2] > -0.02  # the bottom third is not seen
    tree = cKDTree(transform(T_true, pts[seen]))
    T0 = _pose(Rotation.from_matrix(T_true[:3, :3]).as_rotvec() + np.radians([12.0, -10.0, 10.0]),
               T_true[:3, 3] + [0.01, 0.0, -0.005])
    stages = [(0.02, 15), (0.01, 15), (0.005, 15)]

    def errors(T):
        return (np.linalg.norm(T[:3, 3] - T_true[:3, 3]),
                np.degrees(Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).magnitude()))

    r = refine_point_to_point(pts[seen][::20], tree, T0, stages, tolerance=1e-9)
    assert r.ok
    err_t, err_r = errors(r.T_target_source)
    assert err_t < 1e-9 and err_r < 1e-6
    r = refine_point_to_point(pts[::20], tree, T0, stages, tolerance=1e-9)
    err_t, err_r = errors(r.T_target_source)
    assert r.ok and err_t < 0.01 and err_r < 5.0
    # nothing within reach: a visible failure, not a pose
    far = refine_point_to_point(pts[::20], tree, _pose([0, 0, 0], [1.0, 0, 0]), [(0.02, 5)])
    assert not far.ok and far.n_pairs < 6


def test_occluder_depth_marks_points_behind_a_wall():
    wall = np.array([[x, y, 0.5] for x in np.linspace(-0.1, 0.0, 41) for y in np.linspace(-0.1, 0.1, 81)])
    occ = OccluderDepth(wall, cell=0.01)
    # a plane at 1 m: the rays x/z in [-0.2, 0] of the wall are hidden
    q = np.array([[x, 0.0, 1.0] for x in (-0.25, -0.15, -0.05, 0.05, 0.15)])
    np.testing.assert_array_equal(occ.occluded(q, margin=0.005), [False, True, True, False, False])
    # a point in front of the wall, or within the margin behind it, is not hidden
    assert not occ.occluded(np.array([[-0.05, 0.0, 0.4], [-0.05, 0.0, 0.503]]), margin=0.005).any()
    assert not OccluderDepth(np.zeros((0, 3)), cell=0.01).occluded(q, margin=0.005).any()
    # an object cut by the image border: rays outside the scene's field of view are hidden
    fov = OccluderDepth.field_of_view_of(np.array([[-0.2, -0.1, 1.0], [0.1, 0.1, 1.0]]))
    assert fov == pytest.approx((-0.2, 0.1, -0.1, 0.1))
    cut = OccluderDepth(np.zeros((0, 3)), cell=0.01, field_of_view=fov)
    np.testing.assert_array_equal(cut.occluded(q, margin=0.005), [True, False, False, False, True])


def _box_scene(rng):
    box = trimesh.creation.box([0.12, 0.08, 0.06])
    model, _ = sample_mesh_surface(box.vertices, box.faces, 30000, rng)
    T = _pose([0.5, 0.3, 0.2], [0.0, 0.0, 0.7])
    from posekit.recognition.pose import visible_model_points

    seen = transform(T, visible_model_points(model, T, pixel=0.002))
    return model, T, seen


def test_verification_ignores_occluded_model_points(rng):
    from posekit.recognition.filters import voxel_grid

    model, T, seen = _box_scene(rng)
    keep = seen[:, 0] / seen[:, 2] > -0.02  # an object in front hides the left part of the box
    cluster = seen[keep]
    occluder = seen[~keep] * (0.6 / seen[~keep][:, 2:3])  # on the same rays, at 0.6 m
    mvox, _ = voxel_grid(model, 0.005)
    tree, mtree = cKDTree(cluster), cKDTree(model)
    occ = OccluderDepth(np.vstack([cluster, occluder]), cell=1.5 * 0.005 / 0.7)
    aware = verify_visible(mvox, T, cluster, 0.005, tree, mtree, pixel=0.005, occluders=occ)
    blind = verify_visible(mvox, T, cluster, 0.005, tree, mtree, pixel=0.005)
    assert aware.inlier_fraction > 0.9 and aware.explained_fraction > 0.99
    assert blind.inlier_fraction < aware.inlier_fraction - 0.15  # the hidden part counted as missing
    assert 0.3 < aware.visible_fraction < 0.9
    # a model pushed 3 cm behind its cluster is hidden, not explained: it fails verification
    T_back = T.copy()
    T_back[:3, 3] *= (0.73 / 0.7)
    bad = verify_visible(mvox, T_back, cluster, 0.005, tree, mtree, pixel=0.005, occluders=occ)
    assert not bad.passes(0.6, 0.6, 0.3)
    # the plain verification of the design agrees on the unoccluded cluster
    plain = verify(transform(T, mvox), seen, 0.005, None, mtree, T)
    assert plain.explained_fraction > 0.99


def test_esf_engines_agree(rng):
    pytest.importorskip("numba")
    occ = rng.random((64, 64, 64)) < 0.3
    a, b = rng.integers(0, 64, (20000, 3)), rng.integers(0, 64, (20000, 3))
    h1, t1 = line_counts(occ, a, b, engine="numpy")
    h2, t2 = line_counts(occ, a, b, engine="numba")
    np.testing.assert_array_equal(h1, h2)
    np.testing.assert_array_equal(t1, t2)
    # the whole descriptor (numba traces, classes and bins in one pass): identical histograms
    box = trimesh.creation.box([0.12, 0.05, 0.2])
    for pts in (rng.normal(size=(400, 3)) * [0.05, 0.03, 0.01], np.asarray(box.sample(3000, seed=1))):
        np.testing.assert_array_equal(esf(pts, rng=np.random.default_rng(3), engine="numpy"),
                                      esf(pts, rng=np.random.default_rng(3), engine="numba"))


@pytest.mark.slow
def test_two_lmo_objects_on_a_table_are_found_with_their_poses(shared_data):
    """Fast real check of the LM-O experiment: the ape and the driller (which the old splat
    split in two clusters) on the table at -15° tilt, recognised with ESF and VFH."""
    from posekit.apps.model_files import read_model
    from posekit.config import load_config
    from posekit.recognition.evaluate import add_error, table_layout
    from posekit.recognition.pipeline_config import RecognitionConfig, TrainingConfig
    from posekit.recognition.recognize import recognize
    from posekit.recognition.scene_gen import render_scene, tilted_camera
    from posekit.recognition.train import train_database
    from posekit.types.cloud import TriangleMesh

    models = [read_model(shared_data(f"objects/lmo/models/{o}.ply"), units="mm")
              for o in ("obj_000001", "obj_000008")]
    db = train_database(models, TrainingConfig(level=1, esf_samples=5000))
    meshes = {m.name: TriangleMesh(m.geometry.vertices * 0.001, m.geometry.faces) for m in models}
    sc = render_scene(table_layout(meshes), tilted_camera(-15, distance=0.9), rng=np.random.default_rng(0))
    diam = {o["name"]: o["diameter_m"] for o in db.objects}
    for desc in ("esf", "vfh"):
        cfg = load_config(RecognitionConfig, {"matching": {"descriptor": desc, "k": 10, "esf_samples": 5000},
                                              "segmentation": {"plane_threshold": 0.005, "cluster_tolerance": 0.03}})
        res = recognize(sc.points, db, cfg)
        assert len(res.segmentation.clusters) == 2  # one cluster per object
        found = {d.object_name: d for d in res.detections}
        assert set(found) == set(meshes), [c.reason for c in res.clusters]
        for name, det in found.items():
            e = add_error(np.asarray(meshes[name].vertices), det.T_camera_object, sc.T_camera_object[name])
            assert e < 0.1 * diam[name], (desc, name, e)
            assert det.inlier_fraction > 0.8 and det.explained_fraction > 0.9
