"""The mesh likelihood's distance field, its compiled kernel, the stratified point budget and the
Scaling Series' early stop; a mesh model on a real Kinect frame agrees with the analytic box."""

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.objpose.distance_field import DistanceField
from posekit.objpose.likelihood import inlier_fractions
from posekit.objpose.models import BoxModel, DistanceFieldConfig, PointModel
from posekit.objpose.scaling_series import ScalingSeriesConfig, scaling_series
from posekit.objpose.subsample import stratified_subset

SIZE = (0.19, 0.25, 0.06)


def _box_mesh_model():
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.box(extents=SIZE)
    return PointModel.from_mesh(m.vertices, m.faces)


def test_field_distances_match_the_exact_box_surface(rng):
    pm, box = _box_mesh_model(), BoxModel(SIZE)
    s, _ = box.sample_surface(20000, rng)
    q = s + rng.normal(0, 0.006, s.shape)            # points about a surface width off the faces
    d = pm.distance_and_normal_xyz(q[:, 0], q[:, 1], q[:, 2])[0]
    exact = box.surface_distance(q)
    err = d - exact
    assert abs(err.mean()) < 3e-4 and np.percentile(np.abs(err), 95) < 1e-3
    # the inlier decision at the final surface width agrees with the exact one for >= 99 % of points
    assert ((d <= 0.006) == (exact <= 0.006)).mean() >= 0.99
    # normals are the outward face normals of the nearest face for points near a face centre
    face = np.array([[0.0, 0.0, 0.031]])
    _, *n = pm.distance_and_normal_xyz(face[:, 0], face[:, 1], face[:, 2])
    np.testing.assert_allclose(np.ravel(n), [0, 0, 1], atol=1e-9)
    # beyond the margin (half the radius): no sample can be within any surface width
    far = np.array([10.0]), np.array([0.0]), np.array([0.0])
    assert np.isinf(pm.distance_and_normal_xyz(*far)[0][0])


def test_a_surface_width_beyond_the_margin_widens_the_field():
    pytest.importorskip("trimesh")
    pm = _box_mesh_model()
    eps = 2.0 * pm.radius                            # wider than the default margin (half the radius)
    q = np.array([[0.0, 0.0, 0.03 + 1.5 * pm.radius]])  # 1.5 radii off the top face
    assert np.isinf(pm.distance_field().query_xyz(q[:, 0], q[:, 1], q[:, 2])[0][0])
    frac = inlier_fractions(pm, q, np.eye(3)[None], np.zeros((1, 3)), eps, visibility=False)
    assert frac[0] == 1.0                            # not lost as inf: the field was rebuilt wider
    d = pm.distance_field().query_xyz(q[:, 0], q[:, 1], q[:, 2])[0][0]
    assert np.isfinite(d) and abs(d - 1.5 * pm.radius) < 0.01


def test_compiled_kernel_equals_the_numpy_lookup_and_the_kdtree_is_close(rng):
    pytest.importorskip("trimesh")
    pm = _box_mesh_model()
    kd = PointModel(pm.points, pm.normals, field_config=DistanceFieldConfig(enabled=False))
    s, _ = BoxModel(SIZE).sample_surface(3000, rng)
    z = s + [0.0, 0.0, 0.8] + rng.normal(0, 0.002, s.shape)
    from posekit.geometry.so3 import so3_exp

    R = np.stack([np.eye(3)] + [so3_exp(rng.normal(0, 0.05, 3)) for _ in range(15)])
    t = np.tile([0.0, 0.0, 0.8], (16, 1)) + rng.normal(0, 0.004, (16, 3))
    fast = inlier_fractions(pm, z, R, t, 0.006)
    field = pm.distance_field()
    # the numpy path of the same field (what the kernel repeats operation for operation)
    Rt = np.swapaxes(R, 1, 2)
    p = np.einsum("pij,nj->pni", Rt, z) - np.einsum("pij,pj->pi", Rt, t)[:, None, :]
    d, ux, uy, uz = field.query_xyz(p[..., 0], p[..., 1], p[..., 2])
    ray = np.einsum("pij,nj->pni", Rt, z)
    facing = ux * ray[..., 0] + uy * ray[..., 1] + uz * ray[..., 2] < 0.25 * np.linalg.norm(z, axis=1)[None]
    np.testing.assert_array_equal(fast, ((d <= 0.006) & facing).mean(axis=1))
    assert fast[0] > 0.45                            # the true pose: the camera-facing half is inlier
    np.testing.assert_allclose(fast, inlier_fractions(kd, z, R, t, 0.006), atol=0.03)


def test_field_build_checks_its_input():
    with pytest.raises(DataError):
        DistanceField.build(np.zeros((0, 3)), np.zeros((0, 3)), margin=0.01, cell=0.001)
    with pytest.raises(DataError):
        DistanceField.build(np.zeros((4, 3)), np.zeros((4, 3)), margin=0.01, cell=0.0)
    f = DistanceField.build(np.random.default_rng(0).uniform(-1, 1, (50, 3)), np.tile([0, 0, 1.0], (50, 1)),
                            margin=0.5, cell=0.001, max_voxels=100_000)
    assert np.prod(f.shape) <= 100_000 and f.cell > 0.001   # coarsened to the voxel budget


def test_stratified_subset_is_even_and_within_budget(rng):
    # a dense near patch and a sparse far one: a random subset follows the density, this does not
    dense = np.c_[rng.uniform(0, 0.1, (20000, 2)), np.zeros(20000)]
    sparse = np.c_[rng.uniform(0.1, 0.2, (2000, 2)), np.zeros(2000)]
    p = np.vstack([dense, sparse])
    idx = stratified_subset(p, 200, rng)
    assert 150 <= len(idx) <= 200 and len(np.unique(idx)) == len(idx)
    share_sparse = float((idx >= 20000).mean())
    assert 0.35 < share_sparse < 0.65                 # half the area, about half the budget (random: 9 %)
    assert len(stratified_subset(p[:50], 200, rng)) == 50
    np.testing.assert_array_equal(stratified_subset(p, 200, np.random.default_rng(3)),
                                  stratified_subset(p, 200, np.random.default_rng(3)))


def test_early_stop_ends_the_series_once_collapsed(rng):
    box = BoxModel((0.1, 0.2, 0.05))
    p, n = box.sample_surface(4000, rng)
    pc = p + [0.0, 0.0, 0.7]
    z = pc[(n * pc).sum(1) < 0]
    full = scaling_series(box, z, z.mean(0), rng=np.random.default_rng(1))
    assert not full.collapsed and full.rounds == int(np.ceil(6 * np.log2(1 / ScalingSeriesConfig().delta_final)))
    # a reach wide enough to hold the box's symmetric twins (180° apart): collapsed after min_rounds
    cfg = ScalingSeriesConfig(early_stop=True, collapse_translation=0.05, collapse_rotation=3.2, min_rounds=4)
    early = scaling_series(box, z, z.mean(0), cfg, rng=np.random.default_rng(1))
    assert early.collapsed and early.rounds < full.rounds
    assert np.linalg.norm(early.T_camera_model[:3, 3] - [0, 0, 0.7]) < 0.05


@pytest.mark.slow
def test_mesh_model_on_a_real_frame_agrees_with_the_analytic_box(shared_data):
    from posekit.io.pcd import read_pcd
    from posekit.objpose.pipeline import PoseConfig, estimate_pose_from_points
    from posekit.objpose.sizing import plane_frame, size_models_on_plane

    trimesh = pytest.importorskip("trimesh")
    cloud = read_pcd(shared_data("clouds/mosd/test/test0.pcd"))
    xyz, lab = cloud.xyz, cloud.labels
    up, c0 = plane_frame(xyz[(lab > 0) & (lab < 10)])
    pts = xyz[(lab // 10 == 3) & np.isfinite(xyz).all(1)]            # the flat box, ~9,800 points
    box = size_models_on_plane(pts, up, c0)[0]
    m = trimesh.creation.box(extents=box.size)
    mesh = PointModel.from_mesh(m.vertices, m.faces)
    a = estimate_pose_from_points(box, pts, PoseConfig(), rng=np.random.default_rng(3))
    b = estimate_pose_from_points(mesh, pts, PoseConfig(), rng=np.random.default_rng(3))
    assert a.valid and b.valid and b.icp_converged, (b.reason, b.icp_reason)
    assert np.linalg.norm(a.T_camera_model[:3, 3] - b.T_camera_model[:3, 3]) < 0.003
    assert abs(a.T_camera_model[:3, int(np.argmin(box.size))] @ b.T_camera_model[:3, int(np.argmin(box.size))]) > 0.999
