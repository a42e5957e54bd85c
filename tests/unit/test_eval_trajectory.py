"""Trajectory metrics: known answers, a cross-check against evo on real files, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import (
    ErrorStats,
    absolute_trajectory_error,
    align_trajectory,
    delta_pairs,
    relation_error,
    relative_pose_error,
    umeyama_alignment,
)
from posekit.io.tum import read_tum
from posekit.types.trajectory import Trajectory


def _random_traj(rng, n=40) -> Trajectory:
    return Trajectory.from_positions_quat_xyzw(np.arange(n) * 0.1, np.cumsum(rng.normal(size=(n, 3)), axis=0),
                                               Rotation.random(n, random_state=rng).as_quat())


def _se3(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


# ---------------------------------------------------------------------------------- ATE


def test_ate_of_a_moved_copy(rng):
    ref = _random_traj(rng)
    T = _se3([0.3, -0.2, 1.1], [1.0, -2.0, 0.5])
    est = ref.transformed(T)
    result = absolute_trajectory_error(ref, est, align="se3")
    assert result.translation.rmse < 1e-12 and result.rotation.max < 1e-7
    # the alignment found is the inverse of the applied motion
    np.testing.assert_allclose(result.alignment.matrix, np.linalg.inv(T), atol=1e-12)
    # without alignment the error of pose i is |p_i - (R p_i + t)|
    expected = np.linalg.norm(ref.positions - (ref.positions @ T[:3, :3].T + T[:3, 3]), axis=1)
    raw = absolute_trajectory_error(ref, est, align="none")
    np.testing.assert_allclose(raw.translation_errors, expected, atol=1e-12)
    assert raw.translation.rmse == pytest.approx(np.sqrt(np.mean(expected ** 2)), rel=1e-12)
    np.testing.assert_allclose(raw.rotation_errors, np.linalg.norm([0.3, -0.2, 1.1]), atol=1e-12)
    # the inputs are not modified
    assert np.array_equal(est.poses, ref.transformed(T).poses)


def test_ate_pure_translation_known_value(rng):
    ref = _random_traj(rng, 10)
    est = ref.transformed(_se3([0, 0, 0], [1.0, 2.0, 2.0]))
    stats = absolute_trajectory_error(ref, est, align="none").translation
    assert (stats.rmse, stats.mean, stats.min, stats.max, stats.std) == pytest.approx((3.0, 3.0, 3.0, 3.0, 0.0))
    assert stats.sse == pytest.approx(90.0) and stats.n == 10


def test_sim3_recovers_scale(rng):
    ref = _random_traj(rng)
    T = _se3([0.1, 0.5, -0.4], [3.0, 1.0, -1.0])
    poses = np.array(ref.poses)
    poses[:, :3, 3] *= 0.5  # monocular-style scale
    est = Trajectory(ref.timestamps, poses).transformed(T)
    sim = absolute_trajectory_error(ref, est, align="sim3")
    assert sim.alignment.scale == pytest.approx(2.0, rel=1e-12)
    assert sim.translation.rmse < 1e-10
    assert absolute_trajectory_error(ref, est, align="se3").translation.rmse > 0.5


def test_se2_alignment_of_planar_motion(rng):
    ref = _random_traj(rng)
    T = _se3([0, 0, 2.5], [4.0, -1.0, 0.0])  # yaw and xy shift only
    est = ref.transformed(T)
    result = absolute_trajectory_error(ref, est, align="se2")
    assert result.translation.rmse < 1e-12
    np.testing.assert_allclose(result.alignment.rotation, T[:3, :3].T, atol=1e-12)
    # a z offset is not corrected by the planar alignment: it stays as the error
    est_z = ref.transformed(_se3([0, 0, 2.5], [4.0, -1.0, 0.7]))
    np.testing.assert_allclose(absolute_trajectory_error(ref, est_z, align="se2").translation_errors, 0.7,
                               atol=1e-12)
    # SE(2) trajectories: planar Umeyama
    xyt = np.column_stack([np.cumsum(rng.normal(size=(20, 2)), axis=0), rng.uniform(-3, 3, 20)])
    ref2 = Trajectory.from_xytheta(np.arange(20.0), xyt)
    M = np.array([[np.cos(1.0), -np.sin(1.0), 2.0], [np.sin(1.0), np.cos(1.0), 3.0], [0, 0, 1]])
    res2 = absolute_trajectory_error(ref2, ref2.transformed(M), align="se3")
    assert res2.translation.rmse < 1e-12 and res2.rotation.max < 1e-12


def test_n_align_uses_only_the_first_poses(rng):
    ref = _random_traj(rng)
    est_poses = np.array(ref.poses)
    est_poses[20:, :3, 3] += [0.0, 0.0, 1.0]  # the second half jumps up by 1 m
    est = Trajectory(ref.timestamps, est_poses)
    result = absolute_trajectory_error(ref, est, align="se3", n_align=20)
    np.testing.assert_allclose(result.translation_errors[:20], 0.0, atol=1e-12)
    np.testing.assert_allclose(result.translation_errors[20:], 1.0, atol=1e-12)


def test_umeyama_matches_scipy_kabsch_and_avoids_reflections(rng):
    src = rng.normal(size=(30, 3))
    R_true = Rotation.random(random_state=rng).as_matrix()
    dst = src @ R_true.T + [1, 2, 3] + rng.normal(scale=0.01, size=(30, 3))
    R, t, s = umeyama_alignment(src, dst)
    R_scipy, _ = Rotation.align_vectors(dst - dst.mean(0), src - src.mean(0))
    np.testing.assert_allclose(R, R_scipy.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(t, dst.mean(0) - R @ src.mean(0), atol=1e-12)
    np.testing.assert_allclose(t, [1, 2, 3], atol=0.02)
    assert s == 1.0
    # a mirrored target: the best *proper* rotation is returned
    mirrored = src * [1, 1, -1]
    R, _, _ = umeyama_alignment(src, mirrored)
    assert np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.1, 10.0))
def test_umeyama_recovers_random_similarities(seed, scale):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(12, 3))
    R_true = Rotation.random(random_state=rng).as_matrix()
    t_true = rng.normal(size=3) * 5
    R, t, s = umeyama_alignment(src, scale * src @ R_true.T + t_true, with_scale=True)
    np.testing.assert_allclose(R, R_true, atol=1e-9)
    np.testing.assert_allclose(t, t_true, atol=1e-8)
    assert s == pytest.approx(scale, rel=1e-10)


# ---------------------------------------------------------------------------------- RPE


def test_rpe_on_constructed_translation_drift():
    n = 11
    t = np.arange(n, dtype=float)
    ref = Trajectory.from_xytheta(t, np.column_stack([t, np.zeros(n), np.zeros(n)]))
    est = Trajectory.from_xytheta(t, np.column_stack([1.1 * t, np.zeros(n), np.zeros(n)]))  # 10 % too far
    r1 = relative_pose_error(ref, est, delta=1)
    np.testing.assert_allclose(r1.translation_errors, 0.1, atol=1e-12)
    assert len(r1.pairs) == 10 and r1.rotation.max == 0.0
    r3 = relative_pose_error(ref, est, delta=3)
    np.testing.assert_array_equal(r3.pairs, [[0, 3], [3, 6], [6, 9]])
    np.testing.assert_allclose(r3.translation_errors, 0.3, atol=1e-12)
    assert len(relative_pose_error(ref, est, delta=3, all_pairs=True).pairs) == 8
    # deltas in metres along the reference and in seconds
    rm = relative_pose_error(ref, est, delta=2.0, delta_unit="meters")
    np.testing.assert_array_equal(rm.pairs, [[0, 2], [2, 4], [4, 6], [6, 8], [8, 10]])
    np.testing.assert_allclose(rm.translation_errors, 0.2, atol=1e-12)
    rs = relative_pose_error(ref, est, delta=5.0, delta_unit="seconds")
    np.testing.assert_array_equal(rs.pairs, [[0, 5], [5, 10]])


def test_rpe_on_constructed_heading_drift():
    n = 21
    t = np.arange(n, dtype=float)
    ref = Trajectory.from_xytheta(t, np.column_stack([np.zeros(n), np.zeros(n), 0.05 * t]))
    est = Trajectory.from_xytheta(t, np.column_stack([np.zeros(n), np.zeros(n), 0.06 * t]))  # gyro drift
    r = relative_pose_error(ref, est, delta=4)
    np.testing.assert_allclose(r.rotation_errors, 0.04, atol=1e-12)
    np.testing.assert_allclose(r.translation_errors, 0.0, atol=1e-12)
    # same on the lifted SE(3) trajectories
    r3 = relative_pose_error(ref.as_se3(), est.as_se3(), delta=4)
    np.testing.assert_allclose(r3.rotation_errors, 0.04, atol=1e-12)


def test_rpe_is_invariant_to_a_global_motion(rng):
    ref = _random_traj(rng)
    est = ref.transformed(_se3([1.0, 2.0, 0.5], [10, -3, 2]))
    r = relative_pose_error(ref, est, delta=2, all_pairs=True)
    assert r.translation.max < 1e-11 and r.rotation.max < 1e-7


# -------------------------------------------------------------------- Kümmerle relations


def test_relation_metric_known_answer():
    n = 10
    t = np.arange(n) * 0.5 + 100.0
    xyt = np.column_stack([np.cos(t), np.sin(t), t + np.pi / 2])
    truth = Trajectory.from_xytheta(t, xyt)
    relations = [(t[i], t[i + 1], np.linalg.inv(truth.poses[i]) @ truth.poses[i + 1]) for i in range(n - 1)]
    perfect = relation_error(truth, relations)
    assert perfect.translation.max < 1e-12 and perfect.rotation.max < 1e-12
    # move pose 4 by 0.1 m in world x: exactly the relations (3, 4) and (4, 5) see 0.1 m
    moved = xyt.copy()
    moved[4, 0] += 0.1
    result = relation_error(Trajectory.from_xytheta(t, moved), relations)
    expected = np.zeros(n - 1)
    expected[[3, 4]] = 0.1
    np.testing.assert_allclose(result.translation_errors, expected, atol=1e-12)
    assert result.translation.mean == pytest.approx(0.2 / 9)
    assert result.translation_squared.mean == pytest.approx(0.02 / 9)
    np.testing.assert_allclose(result.rotation_errors, 0.0, atol=1e-12)
    # a 0.02 rad heading error on pose 7 shows in relations (6, 7) and (7, 8)
    turned = xyt.copy()
    turned[7, 2] += 0.02
    rot = relation_error(Trajectory.from_xytheta(t, turned), relations).rotation_errors
    np.testing.assert_allclose(rot[[6, 7]], 0.02, atol=1e-12)
    # planar relations against the lifted trajectory give the same numbers
    lifted = relation_error(Trajectory.from_xytheta(t, moved).as_se3(), relations)
    np.testing.assert_allclose(lifted.translation_errors, expected, atol=1e-12)


def test_relation_metric_accepts_pose_relations():
    from posekit.types.laserlog import PoseRelations

    n = 6
    t = np.arange(n) * 1.0
    xyt = np.column_stack([np.cumsum(np.full(n, 0.5)), np.zeros(n), 0.1 * t])
    truth = Trajectory.from_xytheta(t, xyt)
    rel_xyt = [np.linalg.inv(truth.poses[i]) @ truth.poses[i + 1] for i in range(n - 1)]
    planar = PoseRelations(t1=t[:-1], t2=t[1:],
                           translation=[[T[0, 2], T[1, 2], 0.0] for T in rel_xyt],
                           rpy=[[0.0, 0.0, np.arctan2(T[1, 0], T[0, 0])] for T in rel_xyt])
    assert relation_error(truth, planar).translation.max < 1e-12
    # a 3-D relation set: R = Rz(yaw) Ry(pitch) Rx(roll), checked against scipy's extrinsic "xyz"
    traj3 = Trajectory(t[:2], np.stack([np.eye(4), _se3(Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_rotvec(),
                                                        [1.0, 2.0, 0.5])]))
    spatial = PoseRelations(t1=[0.0], t2=[1.0], translation=[[1.0, 2.0, 0.5]], rpy=[[0.1, -0.2, 0.3]])
    result = relation_error(traj3, spatial)
    assert result.translation.max < 1e-12 and result.rotation.max < 1e-12


def test_relation_metric_missing_times():
    t = np.arange(5.0)
    traj = Trajectory.from_xytheta(t, np.zeros((5, 3)))
    relations = [(0.0, 1.0, np.eye(3)), (1.0, 7.0, np.eye(3))]
    with pytest.raises(DataError, match="1 of 2 relations have no trajectory pose"):
        relation_error(traj, relations)
    result = relation_error(traj, relations, missing="skip")
    np.testing.assert_array_equal(result.used, [0])
    np.testing.assert_array_equal(result.skipped, [1])


# -------------------------------------------------------------- real data vs evo 1.38.1


def test_real_files_match_evo(shared_data):
    """Golden values computed with evo 1.38.1 on the same files:

    ref, est = sync.associate_trajectories(read_tum(groundtruth.txt), read_tum(estimated.txt), max_diff=0.02)
    APE translation_part / rotation_angle_rad with est.align(ref[, correct_scale]); RPE delta 1 frame;
    RPE delta 1 m (evo takes pairs from the estimate by default).
    """
    gt = read_tum(shared_data("images/slambook2_trajectories/groundtruth.txt"))
    est = read_tum(shared_data("images/slambook2_trajectories/estimated.txt"))
    ref, est = gt.associate(est, max_difference=0.02)
    assert len(ref) == 612
    none = absolute_trajectory_error(ref, est, align="none")
    assert none.translation.rmse == pytest.approx(0.02310051498117494, rel=1e-9)
    assert none.rotation.rmse == pytest.approx(2.207100249836775, rel=1e-9)
    assert absolute_trajectory_error(ref, est, align="se3").translation.rmse == pytest.approx(
        0.023089992645133277, rel=1e-9)
    sim = absolute_trajectory_error(ref, est, align="sim3")
    assert sim.translation.rmse == pytest.approx(0.022619154069786235, rel=1e-9)
    assert sim.alignment.scale == pytest.approx(0.9952427674787945, rel=1e-9)
    rpe = relative_pose_error(ref, est, delta=1)
    assert len(rpe.pairs) == 611
    assert rpe.translation.rmse == pytest.approx(0.031004442396732373, rel=1e-9)
    assert rpe.rotation.rmse == pytest.approx(0.050631492767598346, rel=1e-9)
    rpe_m = relative_pose_error(ref, est, delta=1.0, delta_unit="meters", pairs_from="estimate")
    assert len(rpe_m.pairs) == 11
    assert rpe_m.translation.rmse == pytest.approx(1.0732404535757754, rel=1e-9)
    # the relation metric with ground-truth relations between consecutive frames is the RPE (delta 1)
    relations = [(est.timestamps[i], est.timestamps[i + 1], np.linalg.inv(ref.poses[i]) @ ref.poses[i + 1])
                 for i in range(len(est) - 1)]
    rel = relation_error(est, relations)
    np.testing.assert_allclose(rel.translation_errors, rpe.translation_errors, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rel.rotation_errors, rpe.rotation_errors, rtol=1e-9, atol=1e-15)


# ------------------------------------------------------------------------------ bad input


def test_bad_metric_input(rng):
    ref = _random_traj(rng, 10)
    with pytest.raises(DataError, match="associate them first"):
        absolute_trajectory_error(ref, ref[:5])
    with pytest.raises(DataError, match="alignment method"):
        absolute_trajectory_error(ref, ref, align="affine")
    with pytest.raises(DataError, match="no pose pairs"):
        relative_pose_error(ref, ref, delta=1000.0, delta_unit="meters")
    with pytest.raises(DataError, match="positive integer"):
        relative_pose_error(ref, ref, delta=1.5)
    with pytest.raises(DataError, match="n_align"):
        align_trajectory(ref, ref, n_align=0)
    with pytest.raises(DataError, match="coincide"):
        umeyama_alignment(np.zeros((4, 3)), rng.normal(size=(4, 3)), with_scale=True)
    with pytest.raises(DataError, match="no errors"):
        ErrorStats.from_errors([])


def test_delta_pairs_in_frames_and_seconds():
    traj = Trajectory.from_positions_quat_xyzw(np.arange(7) * 0.5, np.zeros((7, 3)), np.tile([0, 0, 0, 1.0], (7, 1)))
    np.testing.assert_array_equal(delta_pairs(traj, 2, "frames", False), [[0, 2], [2, 4], [4, 6]])
    assert len(delta_pairs(traj, 2, "frames", True)) == 5
    pairs = delta_pairs(traj, 1.0, "seconds", True)
    np.testing.assert_allclose(traj.timestamps[pairs[:, 1]] - traj.timestamps[pairs[:, 0]], 1.0)
