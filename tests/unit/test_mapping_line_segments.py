"""Line segments: IEPF split, total-least-squares fit, association, fitness, PSO alignment."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.mapping.line_map import LineMap, align_pose, fitness
from posekit.mapping.line_segments import (
    LineExtractionConfig,
    LineSegments,
    extract_segments,
    fit_line_tls,
    iepf_split,
)
from posekit.mapping.pso import PsoConfig, pso_minimize
from posekit.mapping.segment_association import AssociationConfig, associate_segments


def _room_scan(pose, rng, noise=0.005, half=(4.0, 3.0), n=360):
    """Ranges of a rectangular room [-hx, hx] x [-hy, hy] seen from pose (x, y, theta)."""
    x, y, th = pose
    angles = np.linspace(-np.pi, np.pi, n, endpoint=False)
    d = np.column_stack((np.cos(th + angles), np.sin(th + angles)))
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, (half[0] - x) / d[:, 0], (-half[0] - x) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (half[1] - y) / d[:, 1], (-half[1] - y) / d[:, 1])
    r = np.minimum(np.abs(tx), np.abs(ty)) + rng.normal(0, noise, n)
    return np.column_stack((r * np.cos(angles), r * np.sin(angles)))


def test_iepf_splits_an_l_shape_at_the_corner():
    leg1 = np.column_stack((np.linspace(0, 2, 21), np.zeros(21)))
    leg2 = np.column_stack((np.full(20, 2.0), np.linspace(0.1, 2, 20)))
    pts = np.vstack((leg1, leg2))
    assert iepf_split(pts, 0.01) == [(0, 20), (20, 40)]
    assert iepf_split(pts, 5.0) == [(0, 40)]  # threshold above the corner's distance: no split


def test_tls_fit_recovers_a_steep_line(rng):
    # x = 1 + 0.01 y (nearly vertical): y-on-x regression would fail, TLS does not
    y = np.linspace(-2, 2, 200)
    pts = np.column_stack((1 + 0.01 * y, y)) + rng.normal(0, 0.002, (200, 2))
    (a, b, c), rms = fit_line_tls(pts)
    assert np.hypot(a, b) == pytest.approx(1.0)
    normal = np.array([1.0, -0.01]) / np.hypot(1.0, 0.01)
    assert abs(abs(np.array([a, b]) @ normal) - 1) < 1e-4
    assert abs(c / a + 1.0) < 2e-3  # the line crosses y = 0 at x = 1
    assert rms == pytest.approx(0.002, rel=0.15)


def test_room_gives_its_four_walls(rng):
    pts = _room_scan((0.3, -0.2, 0.1), rng)
    assert len(extract_segments(pts)) == 5  # the wall behind is cut at the scan's start
    segs = extract_segments(pts, LineExtractionConfig(d_max=0.05), closed=True)
    assert len(segs) == 4
    # each wall line: |c| is the distance from the sensor to the wall
    dist = np.sort(np.abs(segs.lines[:, 2]))
    np.testing.assert_allclose(dist, np.sort([4 - 0.3, 4 + 0.3, 3 + 0.2, 3 - 0.2]), atol=0.01)
    assert np.all(segs.rms < 0.01) and np.all(segs.lengths > 4)


def test_gaps_and_min_points():
    a = np.column_stack((np.linspace(0, 1, 10), np.zeros(10)))
    b = np.column_stack((np.linspace(2, 3, 10), np.zeros(10)))  # collinear but 1 m away
    segs = extract_segments(np.vstack((a, b)), LineExtractionConfig(gap_max=0.3, min_length=0.5))
    assert len(segs) == 2
    assert extract_segments(a[:4]).endpoints.shape == (0, 2, 2)
    with pytest.raises(DataError, match=r"shape \(N, 2\)"):
        extract_segments(np.zeros((5, 3)))


def test_association_by_segment_distance():
    model = LineSegments.from_endpoints(np.array([[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[10, 0], [14, 0]]],
                                                 dtype=float))
    data = LineSegments.from_endpoints(np.array([
        [[1, 0.05], [3, 0.03]],    # wall 0, 4 cm off
        [[4.02, 1], [4.03, 2.5]],  # wall 1
        [[6, 0.0], [7, 0.0]],      # collinear with walls 0 and 2 but 2-3 m from both: new
        [[1, 0.5], [3, 0.5]],      # parallel but 50 cm away: new
        [[1, 0], [1.5, 1.0]],      # crosses wall 0 at 63 deg: new
    ], dtype=float))
    assoc = associate_segments(model, data, AssociationConfig(max_distance=0.15, max_gap=0.5))
    assert assoc.tolist() == [0, 1, -1, -1, -1]


def test_fitness_is_eq9():
    lines = np.array([[0.0, 1.0, 0.0], [2.0, 0.0, -8.0]])  # y = 0 and x = 4 (unnormalised: /sqrt(a^2+b^2))
    ends = np.array([[[0.0, 0.1], [1.0, -0.2]], [[3.9, 0.0], [4.3, 1.0]]])
    assert fitness(lines, ends, np.zeros(3)) == pytest.approx(0.1 + 0.2 + 0.1 + 0.3)
    # shifting the pose by +0.1 in y moves the first segment's end points to 0.2 and -0.1
    assert fitness(lines, ends, np.array([0.0, 0.1, 0.0])) == pytest.approx(0.2 + 0.1 + 0.1 + 0.3)


def test_pso_finds_a_quadratic_minimum_and_is_seeded():
    target = np.array([0.2, -0.1, 0.05])

    def cost(x):
        return np.sum((x - target) ** 2 * [1.0, 2.0, 10.0], axis=1)

    r1 = pso_minimize(cost, np.zeros(3), np.array([0.5, 0.5, 0.2]), rng=np.random.default_rng(5))
    r2 = pso_minimize(cost, np.zeros(3), np.array([0.5, 0.5, 0.2]), rng=np.random.default_rng(5))
    np.testing.assert_allclose(r1.x, target, atol=2e-3)
    np.testing.assert_array_equal(r1.x, r2.x)
    assert r1.initial_cost == pytest.approx(cost(np.zeros((1, 3)))[0]) and r1.improved
    assert np.all(np.diff(r1.history) <= 0)  # the best cost never increases
    # inertia 0 and no attraction: particles never move, the best stays the best initial sample
    frozen = pso_minimize(cost, np.zeros(3), np.ones(3), PsoConfig(inertia=0.0, c1=0.0, c2=0.0,
                                                                 iterations=5, patience=100))
    assert frozen.history[0] == frozen.history[-1]


def test_line_map_and_pso_alignment_remove_a_pose_error(rng, tmp_path):
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, 0.1], [1.0, -0.3, -0.2], [-0.8, 0.4, 0.3]])
    lmap = LineMap()
    for pose in poses:
        lmap.add_frame(extract_segments(_room_scan(pose, rng), closed=True), pose)
    assert len(lmap) == 4 and lmap.frames == 4 and np.all(lmap.observations == 4)
    # every global end point is a room corner (+-4, +-3) to within 10 cm
    ends = np.abs(lmap.endpoints.reshape(-1, 2))
    assert np.all(np.linalg.norm(ends - [4.0, 3.0], axis=1) < 0.1)
    # a new frame with a perturbed pose: the swarm recovers the true pose
    true_pose = np.array([0.7, 0.6, 0.25])
    segs = extract_segments(_room_scan(true_pose, rng), closed=True)
    start = true_pose + np.array([0.12, -0.09, 0.04])
    result = align_pose(lmap, segs, start, (0.3, 0.3, 0.1), rng=np.random.default_rng(1))
    before = np.hypot(*(start - true_pose)[:2])
    after = np.hypot(*(result.pose - true_pose)[:2])
    assert before > 0.14 and after < 0.01 and abs(result.pose[2] - true_pose[2]) < 0.003
    assert result.fitness < 0.1 * result.initial_fitness and result.associated == len(segs) >= 4
    lmap.write_json(tmp_path / "lines.json")
    back = LineMap.read_json_segments(tmp_path / "lines.json")
    np.testing.assert_allclose(back.endpoints, lmap.endpoints)
    assert json.loads((tmp_path / "lines.json").read_text())["frames"] == 4
    lmap.write_svg(tmp_path / "lines.svg", trajectory=poses)
    assert (tmp_path / "lines.svg").read_text().count("<line ") == 4
    lmap.write_png(tmp_path / "lines.png")
    assert (tmp_path / "lines.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_alignment_without_matches_says_so(rng):
    lmap = LineMap()
    lmap.add_frame(extract_segments(_room_scan((0, 0, 0), rng), closed=True), np.zeros(3))
    far = extract_segments(_room_scan((0, 0, 0), rng), closed=True)
    with pytest.raises(DataError, match="no segment of the frame matches"):
        align_pose(lmap, far, np.array([30.0, 30.0, 0.0]))


def test_ci_fused_start_then_pso(rng):
    from posekit.mapping.line_map import align_pose_ci

    lmap = LineMap()
    for pose in ([0.0, 0.0, 0.0], [0.5, 0.2, 0.1], [-0.4, -0.3, -0.1]):
        lmap.add_frame(extract_segments(_room_scan(pose, rng), closed=True), np.array(pose))
    true_pose = np.array([0.3, -0.4, 0.15])
    segs = extract_segments(_room_scan(true_pose, rng), closed=True)
    odom = true_pose + [0.15, 0.0, 0.02]   # good in y, poor in x
    icp = true_pose + [0.0, -0.12, -0.01]  # good in x, poor in y
    cov_odom = np.diag([0.15, 0.02, 0.02]) ** 2
    cov_icp = np.diag([0.02, 0.12, 0.01]) ** 2
    res = align_pose_ci(lmap, segs, odom, cov_odom, icp, cov_icp, rng=np.random.default_rng(3))
    # the CI start is already better than either input; the swarm then removes the rest
    start_err = np.hypot(*(res.initial_pose - true_pose)[:2])
    assert start_err < min(np.hypot(*(odom - true_pose)[:2]), np.hypot(*(icp - true_pose)[:2]))
    assert np.hypot(*(res.pose - true_pose)[:2]) < 0.01 and abs(res.pose[2] - true_pose[2]) < 0.003
