"""Kümmerle relation score: known answers on a synthetic trajectory, and the figure."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.eval.relation_score import plot_worst_relations, score_relations
from posekit.types.laserlog import PoseRelations
from posekit.types.trajectory import Trajectory


def _case():
    t = np.arange(0.0, 100.0, 1.0)
    xy = np.c_[t * 0.1, np.zeros_like(t), np.zeros_like(t)]
    traj = Trajectory.from_xytheta(t, xy)
    # relations: 3 local (1 s apart) exact; 2 revisits (60 s apart), one 0.2 m off and one 0.9 m off
    t1 = np.array([0.0, 10.0, 20.0, 5.0, 30.0])
    t2 = np.array([1.0, 11.0, 21.0, 65.0, 90.0])
    dx = (t2 - t1) * 0.1
    dx[3] += 0.2
    dx[4] -= 0.9
    rel = PoseRelations(t1, t2, np.c_[dx, np.zeros(5), np.zeros(5)], np.zeros((5, 3)))
    return traj, rel


def test_split_means_and_share_over_threshold():
    traj, rel = _case()
    s = score_relations(traj, rel, window=20.0, threshold=0.5)
    assert s.all.count == 5 and s.local.count == 3 and s.revisit.count == 2
    assert s.all.trans_mean_m == pytest.approx((0.2 + 0.9) / 5, rel=1e-9)
    assert s.local.trans_mean_m == pytest.approx(0.0, abs=1e-12)
    assert s.revisit.trans_mean_m == pytest.approx(0.55, rel=1e-9)
    assert s.revisit.trans_std_m == pytest.approx(0.35, rel=1e-9)  # population std, as the paper
    assert s.over_threshold == 1 and s.all.share_over == pytest.approx(0.2)
    assert s.worst[0][:3] == pytest.approx((30.0, 90.0, 0.9))
    d = s.summary()
    assert d["revisit"]["count"] == 2 and d["over_threshold"] == 1
    assert "1 above 0.5 m (20.0 %)" in s.line()


def test_relations_outside_the_trajectory_are_skipped_and_counted():
    traj, rel = _case()
    rel = PoseRelations(np.r_[rel.t1, 500.0], np.r_[rel.t2, 501.0], np.r_[rel.translation, [[0.1, 0, 0]]],
                        np.r_[rel.rpy, [[0, 0, 0]]])
    s = score_relations(traj, rel)
    assert s.skipped == 1 and s.all.count == 5
    far = PoseRelations(np.array([500.0]), np.array([501.0]), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(DataError):
        score_relations(traj, far)
    with pytest.raises(DataError, match="threshold"):
        score_relations(traj, rel, threshold=0.0)


def test_figure_is_written(tmp_path):
    traj, rel = _case()
    s = score_relations(traj, rel)
    out = tmp_path / "worst.png"
    plot_worst_relations(out, traj, s, title="synthetic")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
