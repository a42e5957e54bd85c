"""The view sweep's batched pieces (distance grids, CRH roll peaks of many views, batched
initial poses, prescore, batched alignment), the lazy sweep, the scene-to-model
point-to-plane polish and verification next to unclustered fragments — on shapes with
known answers."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from posekit.recognition.candidates import ClusterQuery, SweepHypotheses
from posekit.recognition.crh import crh, roll_hypotheses, rotation_z
from posekit.recognition.describe import axis_rotation
from posekit.recognition.hypotheses import DistanceGrid, align_batch, initial_poses, prescore, roll_peaks
from posekit.recognition.pose import initial_pose, transform, verify_visible
from posekit.recognition.views import sample_mesh_surface


def _pose(rotvec, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _bracket(rng, n=4000):
    """An L-shaped bracket (no symmetry): surface points and outward normals (m)."""
    m1 = trimesh.creation.box([0.12, 0.02, 0.06])
    m2 = trimesh.creation.box([0.02, 0.08, 0.06])
    m2.apply_translation([0.05, 0.05, 0.0])
    mesh = trimesh.util.concatenate([m1, m2])
    return sample_mesh_surface(mesh.vertices, mesh.faces, n, rng)


def test_distance_grid_matches_the_kdtree_within_a_cell(rng):
    pts = rng.uniform(0.0, 0.1, (300, 3))
    grid = DistanceGrid(pts, cell=0.004, cap=0.02)
    q = rng.uniform(-0.05, 0.15, (3000, 3))
    d_true = np.minimum(cKDTree(pts).query(q)[0], 0.02)
    d = grid.lookup(q)
    assert d.shape == (3000,) and d.max() <= 0.02 + 1e-7
    # cell centres stand for the points: off by at most a cell diagonal
    assert np.abs(d - d_true).max() <= 0.004 * np.sqrt(3) + 1e-7
    far = grid.lookup(np.array([[5.0, 5.0, 5.0], [-5.0, 0.0, 0.0]]))
    np.testing.assert_allclose(far, 0.02)  # outside the grid: the cap
    assert grid.lookup(pts[:10].reshape(2, 5, 3)).shape == (2, 5)  # any leading shape


def test_roll_peaks_agree_with_the_single_view_correlation(rng):
    normals = rng.normal(size=(500, 3))
    normals[:, 2] = -np.abs(normals[:, 2]) - 0.5
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    h_view = crh(normals, np.eye(3))
    views = []
    for deg in (0.0, 40.0, 212.0):  # the scene is the view rolled by deg about +z
        views.append(crh(normals @ rotation_z(np.radians(deg)).T, np.eye(3)))
    h_views = np.stack([h_view, h_view, h_view])
    for h_s, deg in zip(views, (0.0, 40.0, 212.0)):
        rolls, valid = roll_peaks(h_s, h_views, max_peaks=3, peak_ratio=0.5)
        assert rolls.shape == valid.shape == (3, 3) and valid[:, 0].all()
        np.testing.assert_allclose(np.degrees(rolls[:, 0]), deg, atol=2.0 + 1e-9)
        single = roll_hypotheses(h_s, h_view, max_peaks=3, peak_ratio=0.5)
        assert np.degrees(single[0]) == pytest.approx(np.degrees(rolls[0, 0]))


def test_initial_poses_batch_equals_the_single_formula(rng):
    c_s = np.array([0.05, -0.02, 0.8])
    R_s = axis_rotation(c_s, np.array([0.0, 0.0, -1.0]), "view_ray")
    H = 7
    c_v = rng.normal(0, 0.05, (H, 3)) + [0, 0, 0.4]
    R_v = np.stack([axis_rotation(c, np.array([0.0, 0.0, -1.0]), "view_ray") for c in c_v])
    rolls = rng.uniform(0, 2 * np.pi, H)
    T_vm = np.stack([_pose(rng.normal(size=3), rng.normal(size=3)) for _ in range(H)])
    batch = initial_poses(c_s, R_s, c_v, R_v, rolls, T_vm)
    for h in range(H):
        np.testing.assert_allclose(batch[h], initial_pose(c_s, R_s, c_v[h], R_v[h], rolls[h], T_vm[h]), atol=1e-12)


def test_prescore_and_batched_alignment_prefer_the_true_pose(rng):
    pts, _ = _bracket(rng)
    T_true = _pose([0.1, 0.4, -0.2], [0.02, -0.01, 0.8])
    seen = pts[pts[:, 2] > -0.02]  # the scene sees part of the object
    cluster = transform(T_true, seen)[::4]
    probes = np.stack([seen[np.linspace(0, len(seen) - 1, 64).astype(int)]] * 3)
    cgrid = DistanceGrid(cluster, 0.004, 0.02)
    mgrid = DistanceGrid(pts, 0.004, 0.02)
    cprobe = cluster[np.linspace(0, len(cluster) - 1, 64).astype(int)]
    off = _pose(np.radians([8.0, -6.0, 5.0]), [0.006, -0.004, 0.003])
    T = np.stack([T_true, T_true @ off, _pose([0, 0, 0], [1.0, 0, 0])])  # true, near, nowhere
    pre = prescore(T, probes, cprobe, cgrid, mgrid)
    assert pre[0] < 0.004 and pre[0] < pre[1] < pre[2] and pre[2] == pytest.approx(0.02)
    aligned = align_batch(T, probes, cKDTree(cluster), 0.02, 10)
    # the near hypothesis comes within a few mm and degrees; the one without pairs stays put
    assert np.linalg.norm(aligned[1, :3, 3] - T_true[:3, 3]) < 0.003
    assert np.degrees(Rotation.from_matrix(aligned[1, :3, :3] @ T_true[:3, :3].T).magnitude()) < 2.0
    np.testing.assert_array_equal(aligned[2], T[2])
    assert prescore(aligned[1:2], probes[1:2], cprobe, cgrid, mgrid)[0] < pre[1]


def test_model_points_on_an_unclustered_fragment_are_left_out(rng):
    """A box whose right part the segmentation cut off: without the fragment the true pose
    loses those model points as outliers; with it they count neither way."""
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    pts, _ = sample_mesh_surface(box.vertices, box.faces, 30000, rng)
    T = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.6])
    seen = transform(T, pts)
    front = seen[seen[:, 2] < 0.551 + 0.0005]  # the face towards the camera
    cluster, fragment = front[front[:, 0] < 0.02], front[front[:, 0] >= 0.02]
    kw = {"pixel": 0.004, "occluders": None}
    plain = verify_visible(pts, T, cluster, 0.005, cKDTree(cluster), cKDTree(pts), **kw)
    neutral = verify_visible(pts, T, cluster, 0.005, cKDTree(cluster), cKDTree(pts), unclustered_tree=cKDTree(fragment),
                             **kw)
    assert plain.inlier_fraction < 0.85
    assert neutral.inlier_fraction > 0.97 and neutral.n_model < plain.n_model
    assert neutral.explained_fraction == plain.explained_fraction


def test_view_sweep_is_lazy_and_round_robin(rng):
    """Two trained objects: the first hypothesis needs one object's sweep only; iterating on
    gives each object's best in turn (descriptor order), then each one's second best."""
    from posekit.recognition.describe import describe
    from posekit.recognition.normals import estimate_normals
    from posekit.recognition.pipeline_config import RecognitionConfig, TrainingConfig
    from posekit.recognition.train import ModelSource, train_database
    from posekit.types.cloud import TriangleMesh

    bracket = trimesh.util.concatenate([trimesh.creation.box([0.12, 0.02, 0.06]),
                                        trimesh.creation.box([0.02, 0.08, 0.06]).apply_translation([0.05, 0.05, 0])])
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1)
    db = train_database([ModelSource(n, TriangleMesh(m.vertices, m.faces), units="m")
                         for n, m in (("bracket", bracket), ("cylinder", cyl))],
                        TrainingConfig(level=0, esf_samples=2000))
    v = int(np.flatnonzero(db.view_object == 0)[3])  # a training view of the bracket as the "cluster"
    cpts, _ = db.view_cloud(v)
    n, curv = estimate_normals(cpts, k=15)
    desc = describe(cpts, n, esf_samples=2000, rng=np.random.default_rng(0), which=("vfh",), curvature=curv)
    cfg = RecognitionConfig()
    R_s = axis_rotation(desc.centroid, desc.mean_normal, "view_ray")
    all_d = np.abs(db.desc_vfh - desc.vfh).sum(axis=1)
    query = ClusterQuery(points=cpts, tree=cKDTree(cpts), centroid=cpts.mean(axis=0), description=desc,
                         roll_histogram=desc.crh_view_ray, R_axis=R_s)
    sweep = SweepHypotheses(query, all_d, db, cfg, (0, 2))
    assert list(sweep.objects) == [0, 1]  # its own view is nearest: the bracket first
    it = iter(sweep)
    first = next(it)
    def n_hypotheses(j):
        views = db.view_object == j
        return int(roll_peaks(desc.crh_view_ray, db.crh_view_ray[views], max_peaks=cfg.pose.sweep_rolls,
                              peak_ratio=cfg.pose.roll_peak_ratio)[1].sum())

    assert first.object_index == 0 and sweep.n_scored == n_hypotheses(0)  # only the bracket swept so far
    rest = list(it)
    assert sweep.n_scored == n_hypotheses(0) + n_hypotheses(1)
    objects = [first.object_index] + [h.object_index for h in rest]
    k = cfg.icp.per_object_hypotheses
    assert objects == [0, 1] * k
    # the first hypothesis puts the view back where it was seen: within a few mm
    T_true = db.T_view_model[v]
    assert np.linalg.norm(first.T_camera_object[:3, 3] - T_true[:3, 3]) < 0.01


def test_view_sweep_refuses_a_zero_grid_cell():
    from posekit.config import load_config
    from posekit.errors import ConfigError
    from posekit.recognition.pipeline_config import RecognitionConfig

    cfg = load_config(RecognitionConfig, {"pose": {"prescore_cell": 0.0}})
    with pytest.raises(ConfigError, match="prescore_cell"):
        SweepHypotheses(None, np.zeros(0), None, cfg, (0, 1))


def test_finite_rows_and_the_voxel_grid_skip_invalid_points(rng):
    from posekit.recognition.filters import finite_rows, voxel_grid

    pts = rng.uniform(0, 0.1, (1000, 3))
    bad = rng.random((1000, 3)) < 0.05
    pts[bad] = rng.choice([np.nan, np.inf, -np.inf], bad.sum())
    np.testing.assert_array_equal(finite_rows(pts), np.isfinite(pts).all(axis=1))
    out, of = voxel_grid(pts, 0.01)
    ok = finite_rows(pts)
    assert (of[~ok] == -1).all() and (of[ok] >= 0).all() and np.isfinite(out).all()
    ref, _ = voxel_grid(pts[ok], 0.01)  # the same voxels as from the finite points alone
    np.testing.assert_array_equal(out, ref)
