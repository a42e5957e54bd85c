"""VFH, ESF and CRH on shapes with known answers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posekit.errors import DataError
from posekit.recognition._pair import pair_features
from posekit.recognition.crh import crh, roll_hypotheses, rotation_to_z, rotation_z
from posekit.recognition.esf import esf
from posekit.recognition.normals import estimate_normals
from posekit.recognition.vfh import vfh


def _plane(rng, z, n=400):
    xy = rng.uniform(-0.05, 0.05, size=(n, 2))
    return np.column_stack([xy, np.full(n, z)]), np.tile([0.0, 0.0, -1.0], (n, 1))


def test_pair_features_known_answer():
    # p2 straight "above" p1 along x, both normals +z: f1 = 0, f2 = 0, f3 = 0, f4 = |d|
    f1, f2, f3, f4, ok = pair_features(np.zeros(3), np.array([0, 0, 1.0]), np.array([[0.3, 0, 0]]),
                                       np.array([[0, 0, 1.0]]))
    assert ok[0] and f4[0] == pytest.approx(0.3) and abs(f1[0]) < 1e-12 and abs(f2[0]) < 1e-12
    assert abs(f3[0]) < 1e-12
    # n2 tilted by 30° about the pair's v axis -> f1 = ±30°
    n2 = np.array([[np.sin(np.pi / 6), 0, np.cos(np.pi / 6)]])
    f1, f2, _, _, _ = pair_features(np.zeros(3), np.array([0, 0, 1.0]), np.array([[0.3, 0, 0]]), n2)
    assert abs(abs(f1[0]) - np.pi / 6) < 1e-12 and abs(f2[0]) < 1e-12


def test_vfh_plane_viewpoint_bin_is_distance_independent(rng):
    # PCL's w = 1 bug puts this plane in bins 96/109/121/126 at 0.6/1/2/4 m; the fix: always 127
    for z in (0.6, 1.0, 2.0, 4.0):
        p, n = _plane(rng, z)
        h = vfh(p, n)
        assert h.shape == (308,)
        vp = h[180:]
        assert vp[127] == pytest.approx(100.0, abs=1e-9)
        # all normals equal the mean normal: f1 = f3 = 0-ish and f2 = 0 -> single middle bins
        assert h[45:90].max() == pytest.approx(100.0)
        assert np.argmax(h[45:90]) == 22  # floor(45 * (0 + 1) / 2)
        for block in range(4):
            assert h[45 * block:45 * (block + 1)].sum() == pytest.approx(100.0)


def test_vfh_sphere_blocks_and_size(rng):
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cap = d[d[:, 2] < -0.2] * 0.05 + [0, 0, 1.0]  # the visible cap of a 5 cm sphere
    n, _ = estimate_normals(cap, k=15)
    h = vfh(cap, n)
    # every point is within 5 cm of the centroid: size bins (cm) 0..5 only
    assert h[135:180][6:].sum() == 0 and h[135:180].sum() == pytest.approx(100.0)
    # the viewpoint block: normals face the camera: cos > 0 -> bins 64..127
    assert h[180:244].sum() == 0
    # scaled sphere: normalised distances make VFH scale-invariant in that block
    h2 = vfh((cap - [0, 0, 1]) * 2 + [0, 0, 1], n, normalize_distances=True)
    h1 = vfh(cap, n, normalize_distances=True)
    assert np.abs(h1[135:180] - h2[135:180]).sum() < 1e-9
    with pytest.raises(DataError):
        vfh(cap[:1], n[:1])


def _box(rng, size, n=4000):
    p = rng.uniform(-0.5, 0.5, size=(n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.sign(p[np.arange(n), ax]) * 0.5
    return p * size


def test_esf_seeded_rotation_invariant_and_discriminative(rng):
    box = _box(rng, np.array([0.2, 0.1, 0.05]))
    d = rng.normal(size=(4000, 3))
    sphere = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.1
    a = esf(box, rng=np.random.default_rng(1))
    assert a.shape == (640,) and a.sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(a, esf(box, rng=np.random.default_rng(1)))  # reproducible
    R = Rotation.from_euler("xyz", [0.4, 1.1, -0.7]).as_matrix()
    rot = esf(box @ R.T + [1, 2, 3], rng=np.random.default_rng(2))
    other = esf(sphere, rng=np.random.default_rng(1))
    d_rot, d_other = np.abs(a - rot).sum(), np.abs(a - other).sum()
    assert d_rot < 0.25 * d_other, (d_rot, d_other)
    # scale invariance (distances binned relative to the largest)
    scaled = esf(box * 3, rng=np.random.default_rng(2))
    assert np.abs(a - scaled).sum() < 0.25 * d_other
    with pytest.raises(DataError):
        esf(np.zeros((5, 3)))


def test_crh_shifts_by_roll_and_roll_is_recovered(rng):
    # an asymmetric set of normals around the view axis (the ray to a centroid at (0.1, 0, 1))
    c = np.array([0.1, 0.0, 1.0])
    R = rotation_to_z(c)
    assert np.allclose(R @ (c / np.linalg.norm(c)), [0, 0, 1])
    base = np.array([[np.cos(a), np.sin(a), -1.5] for a in (0.2, 0.25, 1.4, 2.9, 4.0)])
    base = np.repeat(base, [5, 3, 2, 4, 1], axis=0)
    n_axis = base / np.linalg.norm(base, axis=1, keepdims=True)  # normals in the axis frame
    h0 = crh(n_axis @ R, R)  # back to the camera frame, then CRH
    assert h0.sum() == pytest.approx(1.0)
    for roll_deg in (0, 12, 40, 92, 180, 272):
        roll = np.radians(roll_deg)
        n_rolled = (n_axis @ rotation_z(roll).T) @ R
        h = crh(n_rolled, R)
        if roll_deg % 4 == 0:
            np.testing.assert_allclose(h, np.roll(h0, roll_deg // 4), atol=1e-12)
        est = np.degrees(roll_hypotheses(h, h0)[0])
        err = (est - roll_deg + 180) % 360 - 180
        assert abs(err) <= 4.0, (roll_deg, est)


def test_cvfh_one_histogram_per_smooth_region(rng):
    from posekit.recognition.cvfh import cvfh, smooth_regions

    # the three faces of a 10 cm cube at its corner nearest the camera: three smooth regions
    faces = []
    for ax in range(3):
        p = rng.uniform(0, 0.1, size=(600, 3))
        p[:, ax] = 0.0
        faces.append(p)
    pts = np.vstack(faces) + [0.2, 0.2, 0.5]  # every face is seen from the outside by the camera
    n, curv = estimate_normals(pts, k=12)
    regions = smooth_regions(pts, n, curv, tolerance=0.015, min_points=50)
    assert len(regions) == 3 and min(len(r) for r in regions) > 400
    d = cvfh(pts, n, curv, tolerance=0.015, min_points=50)
    assert d.shape == (3, 308)
    assert np.abs(d[0] - d[1]).sum() > 1.0  # regions see the object from different frames
    # no smooth region (all curvature above threshold): one plain VFH
    one = cvfh(pts, n, np.ones(len(pts)), tolerance=0.015)
    assert one.shape == (1, 308)
