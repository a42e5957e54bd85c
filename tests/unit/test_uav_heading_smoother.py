"""The keyframe heading smoother (posekit.uav.heading_smoother): the exact fixed-interval answer."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.uav.heading_smoother import HeadingRecord


def _forward(u, q, z, r, m0, p0, offset=0.0):
    """A scalar Kalman filter over a heading random walk (increments ``u``, variances ``q``),
    measured by ``z`` (NaN: none) with variances ``r``; its record, headings shifted by ``offset``."""
    n = len(z)
    rec = HeadingRecord(n)
    m, p = m0, p0

    def wrap(a):
        return (a + offset + np.pi) % (2 * np.pi) - np.pi

    for j in range(n):
        if j:
            m, p = m + u[j - 1], p + q[j - 1]
        prior = (m, p)
        if np.isfinite(z[j]):
            g = p / (p + r[j])
            m, p = m + g * (z[j] - m), p * (1 - g)
        rec.store(j, (wrap(prior[0]), prior[1]), (wrap(m), p),
                  (wrap(z[j]), r[j]) if np.isfinite(z[j]) else None)
    return rec


def _batch(u, q, z, r, m0, p0, last):
    """The least-squares headings of scans 0..last from every measurement up to ``last``."""
    n = last + 1
    A = np.zeros((n, n))
    b = np.zeros(n)
    A[0, 0] += 1 / p0
    b[0] += m0 / p0
    for j in range(n - 1):  # psi[j+1] - psi[j] = u[j], variance q[j]
        w = 1 / q[j]
        A[j, j] += w
        A[j + 1, j + 1] += w
        A[j, j + 1] -= w
        A[j + 1, j] -= w
        b[j] -= w * u[j]
        b[j + 1] += w * u[j]
    for j in range(n):
        if np.isfinite(z[j]):
            A[j, j] += 1 / r[j]
            b[j] += z[j] / r[j]
    return np.linalg.solve(A, b)


@pytest.fixture()
def flight():
    rng = np.random.default_rng(4)
    n = 60
    u = rng.normal(0.0, 0.02, n - 1)  # the IMU's increments (rad)
    q = rng.uniform(0.5, 2.0, n - 1) * 1e-8
    truth = np.cumsum(np.r_[0.3, u + rng.normal(0.0, 1e-4, n - 1)])
    r = rng.uniform(0.5, 2.0, n) * 1e-6
    z = truth + rng.normal(0.0, 1e-3, n)
    z[rng.random(n) < 0.3] = np.nan  # scans whose match did not reach the filter
    return u, q, z, r


@pytest.mark.parametrize(("k", "last"), [(10, 26), (30, 59), (0, 16), (45, 46)])
def test_the_smoothed_heading_is_the_least_squares_heading_of_every_match_up_to_last(flight, k, last):
    u, q, z, r = flight
    rec = _forward(u, q, z, r, m0=0.3, p0=1e-6)
    want = _batch(u, q, z, r, 0.3, 1e-6, last)[k]
    assert rec.smoothed(k, last) == pytest.approx(want, abs=1e-10)
    # the refinement is real: it differs from the filter's own heading by far more than the tolerance
    if any(np.isfinite(z[k + 1:last + 1])):
        assert abs(rec.smoothed(k, last) - rec.post[k]) > 1e-6


def test_headings_across_the_wrap_are_refined_the_same(flight):
    u, q, z, r = flight
    plain = _forward(u, q, z, r, m0=0.3, p0=1e-6)
    wrapped = _forward(u, q, z, r, m0=0.3, p0=1e-6, offset=np.pi - 0.35)  # crosses +π/−π
    for k in (5, 20, 40):
        got = wrapped.smoothed(k, k + 16) - (np.pi - 0.35)
        assert np.angle(np.exp(1j * (got - plain.smoothed(k, k + 16)))) == pytest.approx(0.0, abs=1e-10)


def test_without_matches_after_it_a_keyframe_keeps_the_filter_heading(flight):
    u, q, z, r = flight
    z = z.copy()
    z[21:] = np.nan
    rec = _forward(u, q, z, r, m0=0.3, p0=1e-6)
    assert rec.smoothed(20, 40) == rec.post[20]
    assert rec.backward(20, 40) == (0.0, np.inf)
    assert rec.smoothed(20, 20) == rec.post[20]  # no scans after it yet


def test_a_flight_with_waiting_keyframes_puts_each_at_its_refined_heading(monkeypatch):
    from posekit.apps.uav_mission import MissionSettings, simulate_mission
    from posekit.cli.common import parse_set_items
    from posekit.config import override
    from posekit.uav import heading_smoother
    from posekit.uav.evaluate import evaluate_flight
    from posekit.uav.pipeline import EstimatorConfig, run_estimator

    log, _ = simulate_mission(MissionSettings(world="office", seed=1, duration=20.0))
    assert log.ground_truth is not None
    base = override(EstimatorConfig(), parse_set_items(["loop_closure.enabled=false"]))
    refined: dict[int, float] = {}
    smoothed = heading_smoother.HeadingRecord.smoothed

    def spy(self, k, last):
        refined[k] = smoothed(self, k, last)
        assert last - k >= 8 or last == len(self.post) - 1  # it waited, unless the flight ended
        return refined[k]

    monkeypatch.setattr(heading_smoother.HeadingRecord, "smoothed", spy)
    lagged = run_estimator(log, override(base, parse_set_items(["keyframe_lag=8"])))
    monkeypatch.undo()
    at_once = run_estimator(log, base)
    d = lagged.diagnostics
    flagged = np.flatnonzero(d["keyframe"])
    keys = [pose for level in lagged.scan_map.levels for pose, _ in level.keyframes]
    # every keyframe but each level's first waited and entered the map at its refined heading
    assert len(keys) == len(flagged) and len(refined) >= len(flagged) - len(lagged.scan_map.levels)
    waited = [k for k in flagged if k in refined]
    got = {round(float(pose[2]), 12) for pose in keys}
    assert all(round(refined[k], 12) in got for k in waited)
    turn = np.degrees(np.abs(np.angle(np.exp(1j * (np.array([refined[k] for k in waited]) - d["yaw"][waited])))))
    assert 1e-4 < turn.mean() < 0.05 and turn.max() < 0.5  # a refinement of hundredths of a degree
    # as many keyframes as without waiting, and as good a flight
    assert abs(len(flagged) - int(at_once.diagnostics["keyframe"].sum())) <= 0.05 * len(flagged)
    assert evaluate_flight(lagged, log.ground_truth).horizontal_ate_rmse < 0.03


@pytest.mark.parametrize("bad", ["-1", "2.5"])
def test_a_keyframe_lag_that_is_not_a_whole_number_of_scans_is_refused(bad):
    from posekit.cli.common import parse_set_items
    from posekit.config import override
    from posekit.errors import ConfigError
    from posekit.uav.pipeline import EstimatorConfig

    with pytest.raises(ConfigError, match="keyframe_lag"):
        override(EstimatorConfig(), parse_set_items([f"keyframe_lag={bad}"]))
