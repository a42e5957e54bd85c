"""evo-style APE/RPE: known answers for every pose relation and alignment, and parity with evo itself."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posekit.errors import DataError
from posekit.eval.trajectory_compare import align_estimate, ape, rpe
from posekit.io.tum import read_tum
from posekit.types.trajectory import Trajectory

TRAJ = "images/slambook2_trajectories"


def _random_traj(rng, n=30) -> Trajectory:
    return Trajectory.from_positions_quat_xyzw(np.arange(n) * 0.1, np.cumsum(rng.normal(size=(n, 3)), axis=0),
                                               Rotation.random(n, random_state=rng).as_quat())


def _moved(traj: Trajectory, rotvec, t) -> Trajectory:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return traj.transformed(T)


def test_origin_alignment_undoes_a_rigid_motion(rng):
    ref = _random_traj(rng)
    est = _moved(ref, [0.3, -0.2, 1.0], [5.0, -2.0, 1.0])
    assert ape(ref, est).stats.rmse > 1.0
    for align in ("origin", "se3", "sim3"):
        result = ape(ref, est, align=align, pose_relation="full")
        assert result.stats.max == pytest.approx(0.0, abs=1e-9)
    aligned, alignment = align_estimate(ref, est, method="origin")
    np.testing.assert_allclose(aligned.poses[0], ref.poses[0], atol=1e-12)
    assert alignment.method == "origin" and alignment.scale == 1.0


def test_pose_relations_known_answers():
    """A constant error of 0.5 m along x and 30° about z at every pose."""
    n = 5
    ref = Trajectory.from_xytheta(np.arange(n, dtype=float), np.column_stack([np.arange(n), np.zeros(n), np.zeros(n)]))
    est = Trajectory.from_xytheta(ref.timestamps, np.column_stack([np.arange(n) + 0.5, np.zeros(n), np.full(n, np.pi / 6)]))
    assert ape(ref, est).errors == pytest.approx(np.full(n, 0.5))
    assert ape(ref, est, pose_relation="angle_deg").errors == pytest.approx(np.full(n, 30.0))
    assert ape(ref, est, pose_relation="angle_rad").errors == pytest.approx(np.full(n, np.pi / 6))
    # |R(30°) - I|_F = sqrt(2 (1 - cos)^2 + 2 sin^2) = 2 sqrt(1 - cos 30°)
    rot = 2 * np.sqrt(1 - np.cos(np.pi / 6))
    assert ape(ref, est, pose_relation="rot_part").errors == pytest.approx(np.full(n, rot))
    # E = P^-1 Q: translation R(-30°) (-0.5, 0) has norm 0.5, so |E - I|_F^2 = rot^2 + 0.25
    assert ape(ref, est, pose_relation="full").errors == pytest.approx(np.full(n, np.hypot(rot, 0.5)))
    assert ape(ref, est).unit == "m" and ape(ref, est, pose_relation="full").unit == ""
    # the same offset at every pose of a straight line: relative motions differ only by the frame
    rel = rpe(ref, est, delta=2)
    np.testing.assert_array_equal(rel.pairs, [[0, 2], [2, 4]])
    # P_i^-1 P_j moves 2 m along the rotated x axis, Q_i^-1 Q_j 2 m along x: error |R(-30°)(2,0) - (2,0)|
    assert rel.errors == pytest.approx(np.full(2, 2 * 2 * np.sin(np.pi / 12)))
    assert rpe(ref, est, pose_relation="angle_deg").errors == pytest.approx(np.zeros(n - 1), abs=1e-12)


def test_rpe_in_metres_and_seconds_and_all_pairs():
    n = 11
    ref = Trajectory.from_xytheta(np.arange(n) * 0.5, np.column_stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)]))
    np.testing.assert_array_equal(rpe(ref, ref, delta=0.3, delta_unit="m").pairs, [[0, 3], [3, 6], [6, 9]])
    np.testing.assert_array_equal(rpe(ref, ref, delta=2.0, delta_unit="s").pairs, [[0, 4], [4, 8]])
    assert len(rpe(ref, ref, delta=3, all_pairs=True).pairs) == n - 3


def test_bad_options(rng):
    ref = _random_traj(rng)
    with pytest.raises(DataError, match="alignment must be one of"):
        ape(ref, ref, align="affine")
    with pytest.raises(DataError, match="pose relation"):
        ape(ref, ref, pose_relation="speed")
    with pytest.raises(DataError, match="delta unit"):
        rpe(ref, ref, delta_unit="km")
    with pytest.raises(DataError, match="associate them"):
        ape(ref, ref[:3])
    with pytest.raises(DataError, match="no pose pairs"):
        rpe(ref, ref, delta=1e6, delta_unit="m")


RELATIONS = ("trans_part", "rot_part", "angle_deg", "angle_rad", "full")


@pytest.mark.parametrize("align", ["none", "origin", "se3", "sim3"])
def test_parity_with_evo_on_shared_trajectories(shared_data, align):
    """APE and RPE (1 frame, 1 m) of posekit equal evo's (installed: the ``peers`` extra) for every pose
    relation, on the shared TUM ground truth and estimate."""
    pytest.importorskip("evo", reason="evo (the peers extra) is not installed")
    from evo.core import metrics, sync
    from evo.tools import file_interface

    relations = {"trans_part": metrics.PoseRelation.translation_part,
                 "rot_part": metrics.PoseRelation.rotation_part,
                 "angle_deg": metrics.PoseRelation.rotation_angle_deg,
                 "angle_rad": metrics.PoseRelation.rotation_angle_rad,
                 "full": metrics.PoseRelation.full_transformation}
    gt_path, est_path = shared_data(f"{TRAJ}/groundtruth.txt"), shared_data(f"{TRAJ}/estimated.txt")
    ref, est = read_tum(gt_path).associate(read_tum(est_path), max_difference=0.02)
    evo_ref, evo_est = sync.associate_trajectories(file_interface.read_tum_trajectory_file(str(gt_path)),
                                                   file_interface.read_tum_trajectory_file(str(est_path)),
                                                   max_diff=0.02)
    if align == "origin":
        evo_est.align_origin(evo_ref)
    elif align != "none":
        evo_est.align(evo_ref, correct_scale=align == "sim3")
    for name, relation in relations.items():
        mine = ape(ref, est, pose_relation=name, align=align)
        theirs = metrics.APE(relation)
        theirs.process_data((evo_ref, evo_est))
        np.testing.assert_allclose(mine.errors, theirs.error, rtol=1e-6, atol=1e-9)
        assert mine.stats.rmse == pytest.approx(theirs.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
        for delta, unit, evo_unit in ((1, "f", metrics.Unit.frames), (1.0, "m", metrics.Unit.meters)):
            mine_r = rpe(ref, est, pose_relation=name, align=align, delta=delta, delta_unit=unit)
            theirs_r = metrics.RPE(relation, delta=delta, delta_unit=evo_unit)
            theirs_r.process_data((evo_ref, evo_est))
            np.testing.assert_array_equal(mine_r.pairs[:, 1], theirs_r.delta_ids)
            np.testing.assert_allclose(mine_r.errors, theirs_r.error, rtol=1e-6, atol=1e-9)


def test_trajectory_readers_get_progress_only_when_they_take_it(tmp_path):
    from posekit.apps.trajectory_files import _call

    seen: list = []

    def plain(path):
        seen.append(("plain", path))
        return 1

    def with_progress(path, *, progress=None):
        seen.append(("progress", progress))
        return 2

    def broken(path, progress=None):
        raise TypeError("bad progress value")  # a reader's own error is not swallowed

    marker = object()
    assert _call(plain, tmp_path, marker) == 1 and _call(with_progress, tmp_path, marker) == 2
    assert seen == [("plain", tmp_path), ("progress", marker)]
    with pytest.raises(TypeError, match="bad progress"):
        _call(broken, tmp_path, marker)
