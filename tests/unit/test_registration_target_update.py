"""build_target(previous=...) reuses the normals of unchanged neighbourhoods and gives a fresh build's answers.

The maps are random wall segments with isolated points **[SIMULATED]**: points are added and
removed between builds as keyframes do to a UAV level map; the incremental target must hold
the same normals, flags, k-th-neighbour distances and search answers as a target built from
scratch on the same points.
"""

from __future__ import annotations

import numpy as np
import pytest

import posekit.registration.target as target_mod
from posekit.registration import IcpConfig, build_target, compiled
from posekit.registration.config import PreprocessConfig, SearchConfig

needs_numba = pytest.mark.skipif(not compiled.available(),
                                 reason="numba is not installed (optional extra 'fast'): the reuse needs the compiled "
                                        "2D boxing normals")

CFG = IcpConfig(preprocess=PreprocessConfig(target_voxel_size=0.05, min_points=30),
                search=SearchConfig(backend="boxing", max_distance=0.25), engine="auto")


def _walls(rng: np.random.Generator, n_segments: int, per: int = 120, span: float = 12.0) -> np.ndarray:
    """``(n_segments · per, 2)`` noisy points on random segments 1–5 m long (m)."""
    out = []
    for _ in range(n_segments):
        a = rng.uniform(-span, span, 2)
        ang = rng.uniform(0.0, np.pi)
        s = rng.uniform(0.0, rng.uniform(1.0, 5.0), (per, 1))
        out.append(a + s * np.array([np.cos(ang), np.sin(ang)]) + rng.normal(0.0, 0.01, (per, 2)))
    return np.vstack(out)


def _step(rng: np.random.Generator, pts: np.ndarray, drop: float) -> np.ndarray:
    """Remove a random share ``drop`` (and one patch) of the points, add walls and isolated points."""
    keep = rng.random(len(pts)) > drop
    centre = rng.uniform(-10.0, 10.0, 2)
    keep &= np.hypot(*(pts - centre).T) > 0.6
    return np.vstack([pts[keep], _walls(rng, 2), rng.uniform(-15.0, 15.0, (4, 2))])


def _assert_same_as_fresh(t_inc, pts: np.ndarray, rng: np.random.Generator) -> None:
    fresh = build_target(pts, search="boxing", dim=2, config=CFG)
    assert np.array_equal(t_inc.points, fresh.points)
    assert t_inc._normals_ext is not None, "the normals were not carried over"
    assert np.array_equal(t_inc.normals, fresh.normals)
    assert np.array_equal(t_inc.normal_ok, fresh.normal_ok)
    assert np.array_equal(t_inc._kth_d2, fresh._kth_d2)
    q = rng.uniform(-14.0, 14.0, (500, 2))
    q = np.vstack([q, fresh.points[rng.integers(0, len(fresh), 500)] + rng.normal(0.0, 0.1, (500, 2))])
    for a, b in zip(t_inc.index.query(q), fresh.index.query(q)):
        assert np.array_equal(a, b)


@needs_numba
@pytest.mark.parametrize("drop", [0.0, 0.003, 0.05])
def test_incremental_target_equals_a_fresh_build(drop, monkeypatch):
    """Ten keyframe-like updates: same normals/flags/search answers as a fresh build, most
    normals reused (recomputed only near the changes)."""
    rng = np.random.default_rng(int(drop * 1000) + 3)
    recomputed = []
    rows_fn = target_mod.normals_2d_rows

    def counting(points, index, neighbors, rows):
        recomputed.append((len(rows), len(points)))
        return rows_fn(points, index, neighbors, rows)

    monkeypatch.setattr(target_mod, "normals_2d_rows", counting)
    pts = np.vstack([_walls(rng, 60), rng.uniform(-15.0, 15.0, (30, 2))])
    prev = build_target(pts, search="boxing", dim=2, config=CFG)
    assert prev.normals.shape == (len(prev), 2)  # the first build computes them all
    for _ in range(10):
        pts = _step(rng, pts, drop)
        prev = build_target(pts, search="boxing", dim=2, config=CFG, previous=prev)
        _assert_same_as_fresh(prev, pts, rng)
    incremental = recomputed[1::2]  # the counting wrapper also sees the fresh builds in _assert_same_as_fresh
    assert all(r < n for r, n in incremental)
    if drop <= 0.003:  # local changes: far less than half of the normals are recomputed
        assert sum(r for r, _ in incremental) < 0.3 * sum(n for _, n in incremental)


@needs_numba
def test_incremental_target_after_a_global_change_and_without_reusable_normals():
    """Every point moved (a loop closure): all recomputed, still equal; a previous target whose
    normals were never computed is not used (the new one computes them lazily)."""
    rng = np.random.default_rng(11)
    pts = _walls(rng, 40)
    prev = build_target(pts, search="boxing", dim=2, config=CFG)
    _ = prev.normals
    moved = pts + np.array([0.013, -0.007])
    t = build_target(moved, search="boxing", dim=2, config=CFG, previous=prev)
    _assert_same_as_fresh(t, moved, rng)
    lazy = build_target(pts, search="boxing", dim=2, config=CFG)  # normals not computed
    t2 = build_target(_step(rng, pts, 0.01), search="boxing", dim=2, config=CFG, previous=lazy)
    assert t2._normals_ext is None
    fresh = build_target(t2.points, search="boxing", dim=2, config=CFG)
    assert np.array_equal(t2.normals, fresh.normals) and np.array_equal(t2.normal_ok, fresh.normal_ok)


def test_previous_is_ignored_where_it_does_not_apply():
    """The numpy engine or a k-d tree target: ``previous`` changes nothing."""
    rng = np.random.default_rng(5)
    pts = _walls(rng, 20)
    new_pts = _step(rng, pts, 0.01)
    for cfg, search, vox in ((IcpConfig(engine="numpy", preprocess=CFG.preprocess, search=CFG.search), "boxing", None),
                             (CFG, "kdtree", None), (CFG, "kdtree", 0.0)):
        prev = build_target(pts, search=search, dim=2, config=cfg, voxel_size=vox)
        _ = prev.normals
        t = build_target(new_pts, search=search, dim=2, config=cfg, voxel_size=vox, previous=prev)
        assert t._normals_ext is None
        fresh = build_target(new_pts, search=search, dim=2, config=cfg, voxel_size=vox)
        assert np.array_equal(t.normals, fresh.normals) and np.array_equal(t.normal_ok, fresh.normal_ok)


@needs_numba
def test_incremental_target_without_a_grid_follows_moving_points():
    """No voxel grid (a map of running means): between builds some points move a little, some
    go, new ones are appended; the points are paired by their exact coordinates, and the target
    equals a fresh build with only the normals near a change recomputed."""
    rng = np.random.default_rng(21)
    recomputed = []
    rows_fn = target_mod.normals_2d_rows

    def counting(points, index, neighbors, rows):
        recomputed.append((len(rows), len(points)))
        return rows_fn(points, index, neighbors, rows)

    pts = np.vstack([_walls(rng, 60), rng.uniform(-15.0, 15.0, (30, 2))])
    prev = build_target(pts, search="boxing", dim=2, config=CFG, voxel_size=0.0)
    _ = prev.normals
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(target_mod, "normals_2d_rows", counting)
        for _ in range(8):
            moved = rng.choice(len(pts), 40, replace=False)  # a keyframe's returns move some means
            pts = pts.copy()
            pts[moved] += rng.normal(0.0, 0.003, (40, 2))
            pts = np.vstack([pts[rng.random(len(pts)) > 0.002], _walls(rng, 1, per=40)])
            prev = build_target(pts, search="boxing", dim=2, config=CFG, voxel_size=0.0, previous=prev)
            assert prev._normals_ext is not None, "the normals were not carried over"
            fresh = build_target(pts, search="boxing", dim=2, config=CFG, voxel_size=0.0)
            assert np.array_equal(prev.points, pts)
            assert np.array_equal(prev.normals, fresh.normals) and np.array_equal(prev.normal_ok, fresh.normal_ok)
            assert np.array_equal(prev._kth_d2, fresh._kth_d2)
    incremental = recomputed[::2]  # every other call is a fresh build computing all its normals
    assert sum(r for r, _ in incremental) < 0.3 * sum(n for _, n in incremental)


def test_exact_row_matching_pairs_identical_points_in_any_order():
    """match_exact_rows pairs bit-identical rows, -1 elsewhere (a moved point finds none)."""
    rng = np.random.default_rng(4)
    old = rng.uniform(-5.0, 5.0, (300, 2))
    new = np.vstack([old[rng.permutation(300)[:250]], rng.uniform(-5.0, 5.0, (20, 2))])
    new[:10] += 1e-12
    m = target_mod.match_exact_rows(old, new)
    assert (m[:10] == -1).all() and (m[250:] == -1).all()
    assert (m[10:250] >= 0).all() and np.array_equal(old[m[10:250]], new[10:250])
    assert (target_mod.match_exact_rows(np.empty((0, 2)), new) == -1).all()


@needs_numba
def test_normals_of_selected_rows_equal_the_full_computation():
    """normals_2d_rows on any subset gives the rows of normals_2d bit for bit; k-th distances
    are those of a brute-force k-nearest search."""
    rng = np.random.default_rng(2)
    t = build_target(np.vstack([_walls(rng, 30), rng.uniform(-15, 15, (20, 2))]), search="boxing", dim=2,
                     config=CFG)
    full_n, full_ok = compiled.normals_2d(t.points, t.index, 5)
    rows = np.sort(rng.choice(len(t), 300, replace=False))
    n, ok, kth = compiled.normals_2d_rows(t.points, t.index, 5, rows)
    assert np.array_equal(n, full_n[rows]) and np.array_equal(ok, full_ok[rows])
    d2 = ((t.points[rows, None, :] - t.points[None, :, :]) ** 2).sum(axis=2)
    np.testing.assert_allclose(kth, np.sort(d2, axis=1)[:, 4], rtol=1e-12)


@needs_numba
def test_voxel_sorted_matching_pairs_exact_points_only():
    """match_voxel_sorted pairs identical points of two voxel-sorted clouds, -1 elsewhere."""
    rng = np.random.default_rng(9)
    old = build_target(_walls(rng, 20), search="boxing", dim=2, config=CFG).points
    keep = rng.random(len(old)) > 0.1
    moved = old.copy()
    moved[::7] += 0.001  # same voxel mostly, different coordinates
    new = build_target(np.vstack([moved[keep], _walls(rng, 3)]), search="boxing", dim=2, config=CFG).points
    m = compiled.match_voxel_sorted(old, new, 0.05)
    hit = m >= 0
    assert np.array_equal(old[m[hit]], new[hit])
    exact = {tuple(p) for p in old}
    assert hit.sum() == sum(tuple(p) in exact for p in new)
