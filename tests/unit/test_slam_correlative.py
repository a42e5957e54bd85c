"""Branch-and-bound correlative matching: exact maximum (vs brute force) and large-offset recovery."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, se2_inverse, transform_points_2d, xytheta_from_se2
from posekit.slam.config import CorrelativeConfig
from posekit.slam.correlative import LikelihoodGrid, correlative_match


def _room(rng: np.random.Generator) -> np.ndarray:
    """Points on the walls of an L-shaped room with a pillar (m), plus 1 cm noise."""
    segs = [((0, 0), (8, 0)), ((8, 0), (8, 3)), ((8, 3), (3, 3)), ((3, 3), (3, 7)), ((3, 7), (0, 7)),
            ((0, 7), (0, 0)), ((5, 1), (5.6, 1)), ((5.6, 1), (5.6, 1.6)), ((5, 1.6), (5.6, 1.6))]
    pts = []
    for a, b in segs:
        a, b = np.array(a, float), np.array(b, float)
        n = int(np.linalg.norm(b - a) / 0.05) + 1
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    pts = np.concatenate(pts)
    return pts + rng.normal(0, 0.01, pts.shape)


def test_recovers_large_offset_without_a_good_guess(rng):
    submap = _room(rng)
    T_true = se2_from_xytheta([1.3, -0.9, 0.3])  # scan pose in the submap frame
    scan = transform_points_2d(se2_inverse(T_true), _room(rng)[::2])
    match = correlative_match(scan, submap, np.eye(3), window_xy=2.0, window_theta=0.45, min_score=0.3)
    assert match.found
    err = xytheta_from_se2(se2_inverse(T_true) @ match.T_submap_scan)
    # one cell (5 cm) and one angular step at most
    assert np.hypot(err[0], err[1]) <= 0.05
    assert abs(err[2]) <= 0.01
    assert match.score > 0.8


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_branch_and_bound_equals_brute_force(rng, engine):
    pytest.importorskip("numba") if engine == "numba" else None
    cfg = CorrelativeConfig(depth=3, max_points=60, engine=engine)
    submap = _room(rng)
    scan = transform_points_2d(se2_inverse(se2_from_xytheta([0.4, 0.2, 0.1])), _room(rng)[::3])
    grid = LikelihoodGrid(submap, resolution=cfg.resolution, sigma=cfg.sigma, margin=1.6, depth=cfg.depth)
    center = se2_from_xytheta([0.1, 0.0, 0.05])
    match = correlative_match(scan, grid, center, window_xy=0.5, window_theta=0.1, min_score=0.05, config=cfg)
    # brute force over the same discretisation
    pts = scan[np.hypot(*scan.T) <= cfg.max_range]
    pts = pts[np.linspace(0, len(pts) - 1, cfg.max_points).round().astype(int)]
    d = np.hypot(*pts.T).max()
    step = max(cfg.min_angular_step, np.arccos(1 - cfg.resolution**2 / (2 * d * d)))
    n = int(np.ceil(0.1 / step))
    w = int(np.ceil(0.5 / cfg.resolution))
    best = -1.0
    off = np.arange(-w, w + 1)
    dx, dy = (a.ravel() for a in np.meshgrid(off, off))
    for a in 0.05 + step * np.arange(-n, n + 1):
        c, s = np.cos(a), np.sin(a)
        cells = grid.cells(pts @ np.array([[c, s], [-s, c]]) + center[:2, 2])
        best = max(best, float(grid.score(0, cells, dx, dy).max()))
    assert match.score == pytest.approx(best, abs=1e-12)
    assert match.nodes_expanded < (2 * n + 1) * len(dx) / 3  # the bound pruned most of the work


def test_no_pose_above_min_score_is_reported_as_not_found(rng):
    submap = _room(rng)
    scan = _room(rng)[::4] - 4.0  # near the sensor, but searched for 30 m away from the submap
    match = correlative_match(scan, submap, se2_from_xytheta([30.0, 30.0, 0.0]), window_xy=0.5,
                              window_theta=0.1, min_score=0.5)
    assert not match and match.score == 0.0


def test_too_few_points_is_a_clear_error(rng):
    with pytest.raises(DataError, match="at least 3 scan points"):
        correlative_match(np.zeros((0, 2)), _room(rng), np.eye(3), window_xy=1, window_theta=0.1, min_score=0.5)


def test_likelihood_levels_equal_the_whole_array_computation(rng):
    # the grid computes its levels on a crop around the points; on the whole padded array (scipy's
    # exact distance transform, max over the 2^h x 2^h block of each cell) they are the same
    from scipy import ndimage

    pts = _room(rng)[::3]
    res, sigma, depth = 0.05, 0.05, 3
    grid = LikelihoodGrid(pts, resolution=res, sigma=sigma, margin=0.6, depth=depth)
    occupied = np.zeros(grid.shape, dtype=bool)
    c = grid.cells(pts)
    occupied[c[:, 1], c[:, 0]] = True
    base = np.exp(-0.5 * (ndimage.distance_transform_edt(~occupied) * res / sigma) ** 2)
    ny, nx = grid.shape
    for h in range(depth + 1):
        b = 1 << h
        padded = np.zeros((ny + b, nx + b))
        padded[:ny, :nx] = base
        want = np.max([padded[dy:dy + ny, dx:dx + nx] for dy in range(b) for dx in range(b)], axis=0)
        np.testing.assert_allclose(grid.levels[h].reshape(grid.shape), want, atol=1e-5)


def test_compiled_and_numpy_search_agree_on_real_scans():
    """The numba branch and bound finds the numpy loop's pose and score on real intel scans
    (submaps of 5 scans, each scan matched 1-2 m off its true place)."""
    pytest.importorskip("numba")
    from conftest import intel_scan_points

    scans = intel_scan_points(400)
    found = 0
    for k in range(40, 400, 45):
        submap = np.concatenate(scans[k - 4:k + 1])  # nearly in one frame: the robot moved little
        scan = scans[k]
        guess = se2_from_xytheta([1.2, -0.8, 0.2])
        out = [correlative_match(scan, submap, guess, window_xy=2.0, window_theta=0.3, min_score=0.5,
                                 config=CorrelativeConfig(engine=e)) for e in ("numpy", "numba")]
        assert out[0].found == out[1].found
        if out[0].found:
            found += 1
            np.testing.assert_allclose(out[1].T_submap_scan, out[0].T_submap_scan, atol=1e-12)
            assert out[1].score == pytest.approx(out[0].score, rel=1e-9)
            assert out[1].ambiguity == pytest.approx(out[0].ambiguity, rel=1e-9)
            assert out[1].nodes_expanded == out[0].nodes_expanded
    assert found >= 6
