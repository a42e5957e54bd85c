"""Neighbour search backends: boxing (Chetverikov 1991) and k-d tree against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.registration.search_boxing import BoxingIndex
from posekit.registration.search_brute import BruteForceIndex
from posekit.registration.search_kdtree import KdTreeIndex


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("reach", [0.2, 1.0, 4.0])
def test_boxing_and_kdtree_equal_brute_force(rng, dim, reach):
    target = rng.uniform(-5, 5, (400, dim))
    queries = rng.uniform(-8, 8, (700, dim))  # many outside the grid too
    d_ref, i_ref = BruteForceIndex(target, reach).query(queries)
    assert 0 < np.isfinite(d_ref).sum() < len(queries) or reach == 4.0
    for index in (BoxingIndex(target, reach), KdTreeIndex(target, reach)):
        d, i = index.query(queries)
        np.testing.assert_array_equal(i, i_ref)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12)
        assert np.all((i == -1) == ~np.isfinite(d))


def test_boxing_structure_follows_the_design(rng):
    """B counts the points of each box, I indexes each box's first point in L2, L2 is box by box."""
    pts = rng.uniform(0, 10, (300, 2))
    box = BoxingIndex(pts, 1.0)
    assert box.B.sum() == len(pts)
    # I is the exclusive prefix sum of B in row-major order (pass 1, step 3)
    np.testing.assert_array_equal(box.I.ravel(), np.cumsum(box.B.ravel()) - box.B.ravel())
    # every point of box (m, n) sits in L2[I[m,n] : I[m,n] + B[m,n]] (pass 2)
    mn = np.floor((box.L2 - box.origin) / box.box_size).astype(int)
    for k in range(0, 300, 7):
        m, n = mn[k]
        assert box.I[m, n] <= k < box.I[m, n] + box.B[m, n]
    np.testing.assert_array_equal(box.L2, pts[box.order])
    # inside a box, scan order is kept (the sequential pass 2 would do the same)
    first = box.I[mn[0][0], mn[0][1]]
    members = box.order[first:first + box.B[mn[0][0], mn[0][1]]]
    assert np.all(np.diff(members) > 0)
    # padding: two empty boxes on every side
    assert box.B[:2].sum() == box.B[-2:].sum() == box.B[:, :2].sum() == box.B[:, -2:].sum() == 0


def test_boxing_grows_boxes_for_huge_extent():
    pts = np.array([[0.0, 0.0], [1e5, 0.0], [1e5, 1.0]])
    box = BoxingIndex(pts, 0.5, max_boxes=100)
    assert box.box_size >= 1e3 and max(box.shape) <= 104
    _, i = box.query(np.array([[1e5, 0.4], [50.0, 0.0]]))
    assert i[0] in (1, 2) and i[1] == -1


def test_boxing_on_a_real_scan_matches_kdtree(shared_data):
    from posekit.io.carmen import stream_carmen
    from posekit.types.laserlog import ScanRecord

    scans = []
    for rec in stream_carmen(shared_data("laser/intel.clf.bz2")):
        if isinstance(rec, ScanRecord):
            scans.append(rec.scan.points())
            if len(scans) == 2:
                break
    a, b = scans
    for reach in (0.1, 0.5, 2.0):
        d1, i1 = BoxingIndex(a, reach).query(b)
        d2, i2 = KdTreeIndex(a, reach).query(b)
        # ties between equidistant points may pick different indices; distances must agree
        np.testing.assert_allclose(d1, d2)
        assert np.mean(i1 == i2) > 0.99
