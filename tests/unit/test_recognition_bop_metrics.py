"""BOP MSSD / MSPD with symmetries and their average recall: known answers, the LM-O eggbox."""

import json

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.geometry.so3 import so3_exp
from posekit.recognition.bop_metrics import (
    MSPD_THRESHOLDS_PX,
    MSSD_THRESHOLD_FRACTIONS,
    average_recall,
    mspd,
    mssd,
    symmetry_transforms,
)

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_known_answers_for_a_shift(rng):
    # a flat square at z = 1 m shifted 2 mm sideways: MSSD 2 mm, MSPD f * 2 mm / 1 m = 1.2 px
    sq = np.c_[rng.uniform(-0.05, 0.05, (500, 2)), np.zeros(500)]
    T_gt = _pose(np.eye(3), [0.0, 0.0, 1.0])
    T_est = _pose(np.eye(3), [0.002, 0.0, 1.0])
    assert mssd(sq, T_est, T_gt) == pytest.approx(0.002, abs=1e-12)
    assert mspd(sq, K, T_est, T_gt) == pytest.approx(1.2, abs=1e-9)
    assert mssd(sq, T_gt, T_gt) == 0.0
    # a turn about the square's normal by a: the farthest corner moves 2 r sin(a / 2)
    a = 0.1
    T_turn = _pose(so3_exp([0, 0, a]), [0.0, 0.0, 1.0])
    r = np.linalg.norm(sq[:, :2], axis=1).max()
    assert mssd(sq, T_turn, T_gt) == pytest.approx(2 * r * np.sin(a / 2), rel=1e-9)


def test_symmetries_remove_the_symmetric_error(rng):
    # a cylinder (continuous symmetry about z through an offset) turned about its axis: ~0
    h = rng.uniform(-0.05, 0.05, 2000)
    phi = rng.uniform(0, 2 * np.pi, 2000)
    offset_mm = np.array([0.0, 0.0, 7.0])
    cyl = np.c_[0.03 * np.cos(phi), 0.03 * np.sin(phi), h] + offset_mm * 1e-3
    info = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": offset_mm.tolist()}]}
    syms = symmetry_transforms(info)
    assert len(syms) == int(np.ceil(np.pi / 0.01))
    np.testing.assert_allclose(syms[0], np.eye(4))
    turn = np.eye(4)
    turn[:3, :3] = so3_exp([0, 0, 1.234])
    turn[:3, 3] = offset_mm * 1e-3 - turn[:3, :3] @ (offset_mm * 1e-3)
    T_gt = _pose(so3_exp([0.3, -0.2, 0.1]), [0.05, -0.02, 0.8])
    T_est = T_gt @ turn
    plain = mssd(cyl, T_est, T_gt)
    assert plain > 0.03                                # without symmetries: far off
    step = 2 * np.pi / len(syms)
    assert mssd(cyl, T_est, T_gt, syms) <= 0.03 * step / 2 + 1e-9   # within half a sampling step
    assert mspd(cyl, K, T_est, T_gt, syms) < 0.1


def test_lmo_eggbox_discrete_symmetry(shared_data):
    info = json.loads(shared_data("objects/lmo/models_eval/models_info.json").read_text())["10"]
    syms = symmetry_transforms(info)                   # identity + the 180° turn
    assert len(syms) == 2
    from posekit.io.ply import read_ply_cloud

    pts = read_ply_cloud(shared_data("objects/lmo/models_eval/obj_000010.ply")).xyz * 1e-3
    T_gt = _pose(so3_exp([0.2, 0.4, -0.1]), [0.0, 0.05, 0.9])
    T_est = T_gt @ syms[1]                               # the other, indistinguishable pose
    d = info["diameter"] * 1e-3
    assert mssd(pts, T_est, T_gt) > 0.5 * d             # as a plain pose: half a diameter or more off
    assert mssd(pts, T_est, T_gt, syms) < 1e-9
    assert mssd(pts, T_est, T_gt, syms) / d < MSSD_THRESHOLD_FRACTIONS[0]


def test_average_recall_and_bad_input():
    th = MSPD_THRESHOLDS_PX
    assert average_recall([0.0, 12.0, np.inf], th) == pytest.approx((10 + 8 + 0) / 30)
    assert average_recall([], th) == 0.0
    assert average_recall([50.0], th) == 0.0              # strictly below the largest threshold
    with pytest.raises(DataError):
        symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 0], "offset": [0, 0, 0]}]})
    with pytest.raises(DataError):
        symmetry_transforms({"symmetries_discrete": [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1]]})
    with pytest.raises(DataError, match="16 numbers"):
        symmetry_transforms({"symmetries_discrete": [[1, 0, 0, 1]]})
    with pytest.raises(DataError, match="'axis'"):
        symmetry_transforms({"symmetries_continuous": [{"offset": [0, 0, 0]}]})
    with pytest.raises(DataError):
        mspd(np.array([[0.0, 0.0, -1.0]]), K, np.eye(4), np.eye(4))


def test_every_continuous_symmetry_is_kept():
    step = np.pi / 2                                      # ceil(π / step) = 2 steps: 0 and π
    one = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1]}]}, max_sym_disc_step=step)
    two = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1]}, {"axis": [1, 0, 0]}]},
                              max_sym_disc_step=step)
    assert len(one) == 2 and len(two) == 3
    np.testing.assert_allclose(two[1][:3, :3], so3_exp(np.array([0.0, 0.0, np.pi])), atol=1e-12)
    np.testing.assert_allclose(two[2][:3, :3], so3_exp(np.array([np.pi, 0.0, 0.0])), atol=1e-12)


def test_vsd_known_answers(rng):
    from posekit.recognition.bop_metrics import VSD_FRACTIONS, render_model_depth, vsd, vsd_average_recall

    # a 10 cm square plate facing the camera at 1 m: est == gt -> 0; shifted by half its width
    # sideways (nothing measured there): union 1.5 plates, intersection 0.5, e = 1 / 1.5 = 2/3
    plate = np.c_[rng.uniform(-0.05, 0.05, (200000, 2)), np.zeros(200000)]
    T_gt = _pose(np.eye(3), [0.0, 0.0, 1.0])
    gt = render_model_depth(plate, T_gt, K, 640, 480)
    assert (gt > 0).sum() == pytest.approx(60 * 60, rel=0.05)     # 10 cm at f 600 px, 1 m: 60 px
    test = gt.copy()
    np.testing.assert_array_equal(vsd(test, gt, gt, K, 0.1414), np.zeros(len(VSD_FRACTIONS)))
    shifted = render_model_depth(plate, _pose(np.eye(3), [0.05, 0.0, 1.0]), K, 640, 480)
    e = vsd(test, shifted, gt, K, 0.1414)
    np.testing.assert_allclose(e, 2 / 3, atol=0.03)
    # 2 cm too far (the same 60 px silhouette at this pixel grid): bad where |Δ| >= τ·d (7 ... 71 mm)
    far = render_model_depth(plate, _pose(np.eye(3), [0.0, 0.0, 1.02]), K, 640, 480)
    e_far = vsd(test, far, gt, K, 0.1414, delta=0.03)
    assert e_far[0] > 0.9 and e_far[-1] == 0.0              # bad at τ = 5 % d (7 mm), fine at 50 %
    assert vsd_average_recall([np.zeros(10)]) == 1.0 and vsd_average_recall([np.ones(10)]) == 0.0
    assert np.all(vsd(np.zeros((480, 640)), np.zeros((480, 640)), np.zeros((480, 640)), K, 0.1) == 1.0)
