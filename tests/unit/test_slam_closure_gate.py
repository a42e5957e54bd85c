"""The online closure gate: innovation χ², the pose a waiting closure predicts, the agreement of
two closures, and the one least-squares solve that pulls a long loop into a max-mixture basin."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, se2_inverse, xytheta_from_se2
from posekit.graph.incremental import IncrementalOptimizer
from posekit.graph.robust import RobustOptions
from posekit.graph.solver import SolverOptions
from posekit.slam.closure_gate import PendingClosure, closure_disagreement, innovation_chi2, predicted_pose

INFO = np.diag([1 / 0.03**2, 1 / 0.03**2, 1 / 0.01**2])


def _T(x, y, th):
    return se2_from_xytheta(np.array([x, y, th], dtype=np.float64))


def test_innovation_chi2_is_the_mahalanobis_error_of_the_relative_pose():
    a, b = np.array([1.0, 2.0, 0.3]), np.array([3.0, 1.0, -0.2])
    exact = se2_inverse(_T(*a)) @ _T(*b)
    assert innovation_chi2(a, b, exact, INFO) == pytest.approx(0.0, abs=1e-18)
    # the measurement 6 cm off along the candidate's x: e = (0.06, 0, 0) in the measured frame
    meas = exact @ _T(-0.06, 0.0, 0.0)
    assert innovation_chi2(a, b, meas, INFO) == pytest.approx((0.06 / 0.03) ** 2, rel=1e-9)
    meas = exact @ _T(0.0, 0.0, 0.02)
    assert innovation_chi2(a, b, meas, INFO) == pytest.approx((0.02 / 0.01) ** 2, rel=1e-9)


def test_predicted_pose_and_agreement_of_two_closures_after_drift():
    # truth: old nodes 0, 1 at the origin and 1 m ahead; the robot returns as nodes 2 (on node 0)
    # and 3 (on node 1); the estimates of 2 and 3 have drifted by the same 1.5 m / 0.1 rad
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.1, 0.05, 0.02], [1.1, 0.05, 0.02]])
    drift = _T(1.5, -0.4, 0.1)
    est = truth.copy()
    est[2:] = xytheta_from_se2(drift @ se2_from_xytheta(truth[2:]))
    Z_a = se2_inverse(_T(*truth[0])) @ _T(*truth[2])
    Z_b = se2_inverse(_T(*truth[1])) @ _T(*truth[3])
    a = PendingClosure(candidate=0, new=2, T_candidate_new=Z_a, information=INFO, attempt=0,
                       chi2=innovation_chi2(est[0], est[2], Z_a, INFO))
    assert a.chi2 > 1000  # the max-mixture alone would take the null component
    np.testing.assert_allclose(predicted_pose(a, est, 3), truth[3], atol=1e-12)
    dxy, dth = closure_disagreement(a, 1, 3, Z_b, est)
    assert dxy == pytest.approx(0.0, abs=1e-12) and dth == pytest.approx(0.0, abs=1e-12)
    # a second closure that slid 0.2 m along the corridor disagrees by exactly that
    dxy, dth = closure_disagreement(a, 1, 3, Z_b @ _T(0.2, 0.0, 0.0), est)
    assert dxy == pytest.approx(0.2, rel=1e-9) and dth == pytest.approx(0.0, abs=1e-12)


def _loop_graph(mm: bool):
    """A square loop of 40 nodes whose odometry drifted; closures 0<-36 and 1<-37 close it."""
    inc = IncrementalOptimizer(2, SolverOptions(max_iterations=5, rel_tol=1e-6),
                               RobustOptions(method="max-mixture") if mm else None)
    n = 40
    step = _T(1.0, 0.0, np.pi / 2 / 10)
    truth = [np.eye(3)]
    for _ in range(n - 1):
        truth.append(truth[-1] @ step)
    bias = _T(0.0, 0.0, 0.006)  # each odometry edge turns 0.006 rad too far
    odo_info = np.diag([1 / 0.05**2, 1 / 0.05**2, 1 / 0.01**2])
    inc.add_node(0, np.eye(3))
    for k in range(1, n):
        inc.add_node(k)
        inc.add_edge(k - 1, k, step @ bias, odo_info, is_loop=False)
    inc.optimize()
    first = inc.num_edges
    for i, j in ((0, 36), (1, 37)):
        inc.add_edge(i, j, se2_inverse(truth[i]) @ truth[j], INFO, is_loop=True)
    return inc, truth, first


def test_unweighted_solve_pulls_a_long_loop_into_the_max_mixture_basin():
    inc, truth, first = _loop_graph(mm=True)
    before = inc.graph().poses[36]
    gap = np.hypot(*(before[:2, 2] - truth[36][:2, 2]))
    assert gap > 1.0  # the drifted end of the loop
    inc.optimize()
    # the kernel alone judges both closures at the drifted estimate: null component, no pull
    after_mm = inc.graph().poses[36]
    assert np.hypot(*(after_mm[:2, 2] - before[:2, 2])) < 0.05
    inc2, truth, first = _loop_graph(mm=True)
    inc2.optimize(unweighted=[first, first + 1], max_iterations=30)
    closed = inc2.graph().poses[36]
    assert np.hypot(*(closed[:2, 2] - truth[36][:2, 2])) < 0.2 * gap
    # from there the max-mixture keeps them: a normal robust solve stays put
    inc2.optimize()
    again = inc2.graph().poses[36]
    assert np.hypot(*(again[:2, 2] - closed[:2, 2])) < 0.02


def test_unweighted_index_out_of_range_is_an_error():
    inc, _, first = _loop_graph(mm=True)
    with pytest.raises(DataError, match="out of range"):
        inc.optimize(unweighted=[first + 5])
