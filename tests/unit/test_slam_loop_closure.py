"""Loop-closure verification on real revisits of the Intel lab (GMapping-corrected Radish poses).

Pairs of keyframes of ``intel-corrected.log.gz`` taken more than 60 s apart whose corrected
poses are within 0.5 m / 15 deg are true revisits; pairs 4-8 m apart are false.  The submap is
built from the corrected poses of the candidate's neighbours, and the guess is perturbed by
about 1 m / 9 deg, so only a search that needs no good initial guess can succeed.
"""

from __future__ import annotations

import numpy as np
import pytest

from posekit.geometry.se2 import (
    se2_from_xytheta,
    se2_inverse,
    transform_points_2d,
    xytheta_between,
    xytheta_from_se2,
)
from posekit.io.carmen import read_carmen
from posekit.slam.config import CorrelativeConfig, LoopClosureConfig
from posekit.slam.loop_candidates import find_candidates, path_uncertainty, path_variances
from posekit.slam.loop_closure import verify_closure


@pytest.fixture(scope="module")
def corrected():
    from conftest import data_path

    log = read_carmen(data_path("laser/radish_corrected/intel-corrected.log.gz"))
    poses = np.stack([r.laser_pose_xytheta for r in log.scans])
    times = np.array([r.ipc_ts for r in log.scans])
    return log.scans, poses, times


def _pairs(poses, times, lo, hi, max_turn, count):
    out = []
    for j in range(5, len(poses) - 5, 7):
        d = np.hypot(*(poses[:, :2] - poses[j, :2]).T)
        turn = np.abs(np.angle(np.exp(1j * (poses[:, 2] - poses[j, 2]))))
        ok = np.flatnonzero((times - times[j] > 60.0) & (d >= lo) & (d <= hi) & (turn <= max_turn))
        ok = ok[ok < len(poses) - 1]
        if len(ok):
            out.append((j, int(ok[0])))
        if len(out) >= count:
            break
    return out


def _inputs(scans, poses, j, i):
    T_j = se2_from_xytheta(poses[j])
    sub = np.concatenate([transform_points_2d(se2_inverse(T_j) @ se2_from_xytheta(poses[k]), scans[k].scan.points())
                          for k in range(j - 4, j + 5)])
    src = np.concatenate([transform_points_2d(se2_inverse(se2_from_xytheta(poses[i])) @ se2_from_xytheta(poses[k]),
                                              scans[k].scan.points()) for k in (i - 1, i)])
    return sub, src, xytheta_between(poses[j], poses[i])


def test_true_revisits_are_found_from_a_bad_guess(corrected):
    scans, poses, times = corrected
    pairs = _pairs(poses, times, 0.0, 0.5, np.radians(15), 6)
    assert len(pairs) == 6
    accepted = 0
    for j, i in pairs:
        sub, src, truth = _inputs(scans, poses, j, i)
        guess = se2_from_xytheta(truth) @ se2_from_xytheta([0.8, -0.6, 0.15])
        res = verify_closure(src, sub, guess, window_xy=1.5, window_theta=0.3, loop=LoopClosureConfig(),
                             correlative=CorrelativeConfig())
        if res.accepted:
            accepted += 1
            err = xytheta_between(truth, xytheta_from_se2(res.T_candidate_new))
            # GMapping's own poses are good to a few cm; the closure must agree with them
            assert np.hypot(err[0], err[1]) < 0.08, (j, i, err)
            assert abs(err[2]) < np.radians(1.5), (j, i, err)
    assert accepted >= 5  # true revisits score 0.8-0.95 here (false ones below 0.5)


def test_false_revisits_are_rejected(corrected):
    scans, poses, times = corrected
    pairs = _pairs(poses, times, 4.0, 8.0, np.radians(30), 8)
    assert len(pairs) >= 6
    for j, i in pairs:
        sub, src, _ = _inputs(scans, poses, j, i)
        # the wrong claim: the new scan was taken right at the candidate's pose
        res = verify_closure(src, sub, np.eye(3), window_xy=1.0, window_theta=0.2, loop=LoopClosureConfig(),
                             correlative=CorrelativeConfig())
        # the true pose is 4-8 m away, outside the 1 m window: any accepted pose would be wrong
        assert not res.accepted, (j, i, res.score, res.fitness)
        assert np.isnan(res.score) or res.score < 0.6


def test_path_variance_is_the_cheapest_path():
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [0, 4]])
    var = np.array([1.0, 1.0, 1.0, 1.0, 0.5])
    d = path_variances(5, edges, var, 3)
    np.testing.assert_allclose(d, [1.5, 2.0, 1.0, 0.0, 1.0])


def test_path_uncertainty_grows_with_the_loop_length():
    # a chain 0-1-2-3-4 and a shortcut 0-4; from node 3, node 0 is reached through 4 (cheaper)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [0, 4]])
    v_xy = np.array([1.0, 1.0, 1.0, 1.0, 0.5])
    v_th = np.array([0.01, 0.01, 0.01, 0.01, 0.001])
    length = np.array([1.0, 1.0, 1.0, 1.0, 0.5])
    u = path_uncertainty(5, edges, v_xy, v_th, length, 3)
    # node 0 via 4: V_xy 1.5, V_theta 0.011, L 1.5 -> sigma^2 = 1.5 + 0.011 * 1.5^2 / 12
    np.testing.assert_allclose(u.sigma_xy[0], np.sqrt(1.5 + 0.011 * 1.5**2 / 12), rtol=1e-9)
    np.testing.assert_allclose(u.sigma_theta, np.sqrt([0.011, 0.02, 0.01, 0.0, 0.01]), atol=1e-5)
    assert u.sigma_xy[3] == pytest.approx(0.0, abs=1e-5)
    # a 100-m chain of 0.5-m edges with the default keyframe noise is searched metres wide
    n = 201
    chain = np.c_[np.arange(n - 1), np.arange(1, n)]
    u = path_uncertainty(n, chain, np.full(n - 1, 0.035**2), np.full(n - 1, 0.01**2), np.full(n - 1, 0.5), n - 1)
    assert 3.0 < u.sigma_xy[0] < 5.0 and u.sigma_theta[0] == pytest.approx(0.1 * np.sqrt(2), rel=1e-4)
    # unreachable nodes are infinitely uncertain
    u = path_uncertainty(3, np.array([[0, 1]]), np.ones(1), np.ones(1), np.ones(1), 0)
    assert np.isinf(u.sigma_xy[2]) and np.isinf(u.sigma_theta[2])


def test_candidates_come_from_uncertainty_and_distance():
    cfg = LoopClosureConfig(min_node_gap=3, min_path_length=1.0, search_radius=0.5, sigma_gate=3.0,
                            max_candidates=5, submap_nodes=0)
    poses = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [2.0, 1.9, 0], [0.0, 1.0, 0]], float)
    path = np.array([0, 1, 2, 3, 5, 7], float)
    var_small = np.full(6, 0.01)  # sigma 0.1 m: window 0.8 m
    c = find_candidates(5, poses, path, var_small, cfg)
    assert [x.node for x in c] == []  # node 0 is 1 m away: outside 0.5 + 3 * 0.1
    var_big = np.full(6, 0.1)  # sigma 0.316 m: window 1.45 m (node 1 at 1.41 m, node 2 at 2.24 m)
    c = find_candidates(5, poses, path, var_big, cfg)
    assert [x.node for x in c] == [0, 1]  # nearest first; nodes 3, 4 are too recent
    assert c[0].distance == pytest.approx(1.0)
