"""Scoring SLAM against the GMapping-corrected Intel log: ICP-verified relations, adjudicated
closures, the local check of loop closures, and scan poses between keyframes.

Real data: the first 2000 scans of ``intel.clf.bz2`` (16 loop closures) and
``intel-corrected.log.gz``.  The whole-log numbers are in ``bench/slam.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from posekit.eval.trajectory_metrics import relation_error
from posekit.geometry.se2 import se2_from_xytheta, xytheta_between, xytheta_compose, xytheta_from_se2
from posekit.slam import SlamConfig, SlamPipeline, run_slam
from posekit.slam.evaluate import (
    ReferencePoses,
    closure_truth,
    icp_verified_relations,
)
from posekit.slam.keyframes import Keyframe, scan_poses
from posekit.slam.loop_closure import ClosureResult

N_SCANS = 2000


@pytest.fixture(scope="module")
def intel():
    from conftest import intel_prefix

    inputs, ref = intel_prefix(N_SCANS)
    pipeline = SlamPipeline(SlamConfig())
    result = run_slam(inputs, SlamConfig(), pipeline=pipeline)
    return inputs, ref, pipeline, result


@pytest.mark.slow
def test_icp_verified_relations_expose_the_reference_noise(intel):
    inputs, ref, _, result = intel
    verified = icp_verified_relations(ref, inputs.scans)
    summary = verified.summary()
    # measured: 636 tried, 73 kept, 40 more dropped because ICP from a start 0.1 m / 0.03 rad
    # away ends elsewhere (the scans do not pin the pose down)
    assert summary["tried"] == len(ref.relations) and summary["kept"] >= 60, summary
    assert summary["ambiguous"] >= 20, summary
    loose = icp_verified_relations(ref, inputs.scans, basin_xy=0.0).summary()
    assert loose["ambiguous"] == 0 and loose["kept"] == summary["kept"] + summary["ambiguous"], loose
    # GMapping's relative poses are off the scans' ICP by 2.6 cm on average (measured 0.0264 m)
    assert 0.01 < summary["reference_shift_xy_mean"] < 0.05, summary
    on_gmapping = relation_error(result.trajectory(), ref.relations, max_difference=1e-6, missing="skip")
    on_verified = relation_error(result.trajectory(), verified.relations, max_difference=1e-6, missing="skip")
    # measured: 0.048 m on GMapping's relations, 0.0059 m on the ICP-verified ones
    assert on_verified.translation.mean < 0.015, on_verified.translation.mean
    assert on_verified.translation.mean < 0.3 * on_gmapping.translation.mean


def _perturbed_reference(ref: ReferencePoses, keys: np.ndarray, dtheta: float) -> ReferencePoses:
    poses = ref.poses_xytheta.copy()
    poses[keys, 2] += dtheta
    return replace(ref, poses_xytheta=poses)


def test_closures_are_adjudicated_against_a_wrong_reference(intel):
    inputs, ref, _, result = intel
    clean = closure_truth(result, ref, scans=inputs.scans)
    assert clean["accepted"] >= 10 and clean["precision"] == 1.0, clean  # measured: 16 closures, all correct
    # turn the reference keyframes nearest to every closure's new node by 0.1 rad: each closure now
    # disagrees with the reference, but the scans side with the closures
    kf_scan = np.array([k.scan_index for k in result.keyframes])
    news = sorted({a.new for a in result.loop_closures})
    nearest = np.unique([np.argmin(np.abs(ref.raw_index - kf_scan[n])) for n in news])
    bad = closure_truth(result, _perturbed_reference(ref, nearest, 0.1), scans=inputs.scans)
    assert bad["precision"] < 0.5, bad["precision"]
    assert bad["precision_adjudicated"] == 1.0 and not bad["wrong"], bad["wrong"]


def test_a_wrong_closure_stays_wrong_after_adjudication(intel):
    inputs, ref, _, result = intel
    good = result.loop_closures[len(result.loop_closures) // 2]
    T_bad = good.T_candidate_new @ se2_from_xytheta([0.25, -0.15, 0.12])
    fake = replace(good, T_candidate_new=T_bad)
    attempts = [fake if a is good else a for a in result.attempts]
    verdict = closure_truth(replace(result, attempts=attempts), ref, scans=inputs.scans)
    wrong = [(v["candidate"], v["new"]) for v in verdict["wrong"]]
    assert (good.candidate, good.new) in wrong and verdict["precision_adjudicated"] < 1.0


def test_local_check_rejects_a_closure_off_the_candidates_own_scans(intel):
    _, _, pipeline, result = intel
    closure = result.loop_closures[-1]
    j, new = closure.candidate, closure.new
    cfg = pipeline.config.loop
    src = pipeline._points_in(new, range(max(0, new - cfg.source_nodes), new + 1))
    ok = pipeline._local_check(j, new, src,
                               ClosureResult(accepted=True, reason="", T_candidate_new=closure.T_candidate_new))
    assert ok.accepted, ok.reason
    # 4 cm and 0.05 rad off: ICP against the candidate's own scans pulls it back, so it is rejected
    off = ClosureResult(accepted=True, reason="",
                        T_candidate_new=closure.T_candidate_new @ se2_from_xytheta([0.04, 0.0, 0.05]))
    rejected = pipeline._local_check(j, new, src, off)
    assert not rejected.accepted and rejected.reason.startswith("local check moved"), rejected.reason


def _keyframe(node: int, scan: int, pose) -> Keyframe:
    return Keyframe(node, scan, float(scan), np.asarray(pose, dtype=np.float64), np.zeros((0, 2)), 0.0)


def test_scan_poses_share_the_edge_correction_by_distance():
    # a straight 1 m edge in 4 equal steps; the back-end turned the edge by 0.04 rad and stretched it
    odo = np.array([[0.25 * k, 0.0, 0.0] for k in range(5)] + [[1.1, 0.0, 0.0]])
    keyframes = [_keyframe(0, 0, odo[0]), _keyframe(1, 4, odo[4])]
    opt = np.array([[0.0, 0.0, 0.0], [1.05, 0.02, 0.04]])
    scan_kf = np.array([0, 0, 0, 0, 1, 1])
    poses = scan_poses(odo, scan_kf, keyframes, opt)
    np.testing.assert_allclose(poses[0], opt[0], atol=1e-12)
    np.testing.assert_allclose(poses[4], opt[1], atol=1e-12)
    # halfway: half the correction, applied in the scan's frame
    R = np.linalg.inv(se2_from_xytheta(odo[4])) @ se2_from_xytheta(opt[1])
    from posekit.geometry.se2 import se2_exp, se2_log

    half = xytheta_from_se2(se2_from_xytheta(odo[2]) @ se2_exp(0.5 * se2_log(R)))
    np.testing.assert_allclose(poses[2], half, atol=1e-12)
    assert poses[1, 2] < poses[2, 2] < poses[3, 2] < opt[1, 2]
    # after the last keyframe: its pose and the odometry motion since
    np.testing.assert_allclose(poses[5], xytheta_compose(opt[1], xytheta_between(odo[4], odo[5])), atol=1e-12)
    rigid = scan_poses(odo, scan_kf, keyframes, opt, interpolate=False)
    np.testing.assert_allclose(rigid[2], odo[2], atol=1e-12)


def test_raw_scan_placement_sides_with_the_closure_only_where_the_scans_do(intel):
    from posekit.slam.closure_evidence import placement_verdict

    inputs, ref, _, result = intel
    good = result.loop_closures[len(result.loop_closures) // 2]
    kw = {"tol_xy": 0.3, "tol_theta": 0.05}
    fair = placement_verdict(result, ref, inputs.scans, good.candidate, good.new, **kw)
    assert fair["trajectory_follows_closure"] and not fair["reference_disputed"], fair
    # the reference turned by 0.1 rad at the closure's new place: its placement doubles the walls
    kb = int(np.argmin(np.abs(ref.raw_index - result.keyframes[good.new].scan_index)))
    turned = placement_verdict(result, _perturbed_reference(ref, np.array([kb]), 0.1), inputs.scans,
                               good.candidate, good.new, **kw)
    assert turned["reference_disputed"], turned
    assert turned["raw_overlap_slam"] > 2 * turned["raw_overlap_reference"], turned
    # a measurement the trajectory does not follow is not judged by that trajectory
    fake = replace(good, T_candidate_new=good.T_candidate_new @ se2_from_xytheta([0.25, -0.15, 0.12]))
    faked = replace(result, attempts=[fake if a is good else a for a in result.attempts])
    verdict = placement_verdict(faked, ref, inputs.scans, good.candidate, good.new, **kw)
    assert not verdict["trajectory_follows_closure"] and not verdict["reference_disputed"], verdict


def test_closure_figure_draws_one_row_per_closure(intel, tmp_path):
    from posekit.slam.closure_evidence import plot_closure_checks

    inputs, ref, _, result = intel
    rows = [{"candidate": a.candidate, "new": a.new, "error_xy": 0.0, "error_theta": 0.0}
            for a in result.loop_closures[:2]]
    assert plot_closure_checks(result, ref, inputs.scans, rows, tmp_path / "closures.png") == 2
    assert (tmp_path / "closures.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_closure_checks(result, ref, inputs.scans, [], tmp_path / "none.png") == 0
    assert not (tmp_path / "none.png").exists()


def test_pair_icp_judges_a_closure_where_the_keyframe_scans_pin_the_pose(intel):
    from posekit.slam.closure_evidence import pair_verdict

    inputs, _, _, result = intel
    kw = {"tol_xy": 0.3, "tol_theta": 0.05}
    verdicts = []
    for a in result.loop_closures:
        meas = xytheta_from_se2(a.T_candidate_new)
        turned = meas + np.array([0.0, 0.0, 0.1])  # a reference 0.1 rad off the closure
        verdicts.append((a, pair_verdict(result, inputs.scans, a.candidate, a.new, turned, **kw)))
    pinned = [(a, v) for a, v in verdicts if v["pair_icp_pinned"]]
    assert len(pinned) >= len(verdicts) // 2, [v for _, v in verdicts]  # measured: 13 of 16 (97 of 144 pairs)
    # where the scans pin the pose, it is within a few cm / mrad of the closure, so the closure stands
    assert all(v["reference_disputed"] for _, v in pinned)
    a = pinned[0][0]
    fake = replace(a, T_candidate_new=a.T_candidate_new @ se2_from_xytheta([0.25, -0.15, 0.12]))
    faked = replace(result, attempts=[fake if b is a else b for b in result.attempts])
    v = pair_verdict(faked, inputs.scans, a.candidate, a.new, xytheta_from_se2(a.T_candidate_new), **kw)
    assert not v["reference_disputed"], v


def test_score_slam_reports_verified_relations_and_draws_only_closures_off_the_reference(intel, tmp_path):
    from conftest import data_path

    from posekit.apps.slam_scoring import score_slam

    inputs, _, _, result = intel
    ev = score_slam(inputs, result, data_path("laser/radish_corrected/intel-corrected.log.gz"),
                    closures_figure=tmp_path / "closures.png")
    assert ev["verified_relations"]["kept"] >= 60 and ev["verified_trans_mean"] < 0.015, ev["verified_relations"]
    assert ev["verified_trans_mean"] < 0.3 * ev["trans_mean"]
    # every closure of this prefix agrees with the reference: no figure to draw
    assert ev["closures"]["precision"] == 1.0 and not (tmp_path / "closures.png").exists()
