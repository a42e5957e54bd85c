"""2D ICP on real laser scans: exact recovery, consecutive scans, bad input, config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.config import config_to_dict, load_config
from posekit.errors import ConfigError, DataError
from posekit.registration import IcpConfig, build_target, icp_2d


def _se2(x: float, y: float, th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    E = np.linalg.inv(T_true) @ T_est
    return float(np.hypot(E[0, 2], E[1, 2])), abs(math.degrees(math.atan2(E[1, 0], E[0, 0])))


@pytest.fixture(scope="module")
def intel_scans():
    """Points of the first 2,001 FLASER scans of intel.clf.bz2 (posekit.io.carmen)."""
    from conftest import intel_scan_points

    return intel_scan_points(2001)


MOVES = [(0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.3, -0.4, 15.0), (-0.5, 0.5, -15.0), (0.5, 0.5, 10.0),
         (0.0, 0.0, 15.0), (-0.35, 0.35, -12.0)]
# Scans of intel.clf.bz2 (0-based FLASER index) used for exact recovery; a sample of the log
# (corridors, rooms, junctions) on which every move above is recovered.
SCANS = [0, 250, 750, 1000, 1250, 1750]


@pytest.mark.parametrize("backend", ["kdtree", "boxing"])
def test_exact_recovery_point_to_line_on_real_scans(intel_scans, backend):
    """A real scan against itself seen from a known pose up to 0.5 m / 15°: < 1 mm / 0.01°."""
    cfg = load_config(IcpConfig, {"search": {"backend": backend, "max_distance": 2.0}})
    worst_t = worst_r = 0.0
    for i in SCANS:
        P = intel_scans[i]
        target = build_target(P, config=cfg)
        for dx, dy, deg in MOVES:
            T = _se2(dx, dy, math.radians(deg))
            source = (P - T[:2, 2]) @ T[:2, :2]  # the scan's points in the moved sensor frame
            res = icp_2d(source, target, None, cfg)
            assert res, (i, dx, dy, deg, res.reason)
            et, er = _errors(res.T_target_source, T)
            worst_t, worst_r = max(worst_t, et), max(worst_r, er)
            assert res.fitness > 0.8 and res.rmse < 1e-6  # points without a normal are not paired
    assert worst_t < 1e-3 and worst_r < 0.01


def test_wrong_local_minimum_is_flagged_not_returned(intel_scans):
    """Scan 500 rotated by 15° falls into a wrong minimum: it must come back falsy with a reason."""
    cfg = load_config(IcpConfig, {"search": {"max_distance": 2.0}})
    P = intel_scans[500]
    T = _se2(0.0, 0.0, math.radians(15))
    res = icp_2d((P - T[:2, 2]) @ T[:2, :2], P, None, cfg)
    et, _ = _errors(res.T_target_source, T)
    assert et > 0.1  # it is wrong ...
    assert not res and "fitness" in res.reason  # ... and says so


def test_consecutive_scans_agree_across_backends_and_metrics(intel_scans):
    cfgs = {name: load_config(IcpConfig, d) for name, d in {
        "line_kd": {"search": {"backend": "kdtree"}},
        "line_box": {"search": {"backend": "boxing"}},
        "line_brute": {"search": {"backend": "brute"}},
    }.items()}
    for i in range(1500, 1560, 6):
        res = {k: icp_2d(intel_scans[i + 1], intel_scans[i], None, c) for k, c in cfgs.items()}
        assert all(res.values()), {k: r.reason for k, r in res.items()}
        ref = res["line_brute"].T_target_source
        for k in ("line_kd", "line_box"):
            np.testing.assert_allclose(res[k].T_target_source, ref, atol=1e-9)
        assert res["line_kd"].iterations < 20 and res["line_kd"].fitness > 0.8


def test_point_to_point_svd_and_gauss_newton_agree_and_recover(intel_scans):
    P = intel_scans[1250]
    T = _se2(0.1, -0.05, math.radians(3))
    source = (P - T[:2, 2]) @ T[:2, :2]
    for method in ("svd", "gauss_newton"):
        cfg = load_config(IcpConfig, {"metric": "point_to_point", "minimizer": {"method": method, "kernel": "none"},
                                      "convergence": {"max_iterations": 200}})
        res = icp_2d(source, P, None, cfg)
        assert res, res.reason
        et, er = _errors(res.T_target_source, T)
        assert et < 1e-6 and er < 1e-5, (method, et, er)


@pytest.mark.parametrize("kind", ["fixed", "trimmed", "median", "adaptive"])
@pytest.mark.parametrize("weighting", ["uniform", "distance", "normal_compatibility"])
def test_every_rejection_and_weighting_recovers_a_small_motion(intel_scans, kind, weighting):
    P = intel_scans[1750]
    T = _se2(0.05, 0.03, math.radians(2))
    cfg = load_config(IcpConfig, {"rejection": {"kind": kind}, "weighting": {"kind": weighting},
                                  "minimizer": {"kernel": "huber", "kernel_scale": 0.05}})
    res = icp_2d((P - T[:2, 2]) @ T[:2, :2], P, None, cfg)
    assert res, res.reason
    et, er = _errors(res.T_target_source, T)
    assert et < 1e-4 and er < 1e-3


def test_initial_guess_is_used(intel_scans):
    """A 2 m / 30° offset is recovered from a guess 0.1 m / 2° away."""
    P = intel_scans[1000]
    T = _se2(2.0, 1.0, math.radians(30))
    source = (P - T[:2, 2]) @ T[:2, :2]
    res = icp_2d(source, P, _se2(2.1, 0.95, math.radians(28)), IcpConfig())
    assert res and _errors(res.T_target_source, T)[0] < 1e-3


def test_bad_input_raises_or_flags(intel_scans):
    P = intel_scans[1250]
    cfg = IcpConfig()
    with pytest.raises(DataError, match="need at least"):
        icp_2d(np.full((100, 2), np.nan), P)  # all readings invalid
    with pytest.raises(DataError, match="need at least"):
        icp_2d(P[:5], P)  # too few points
    with pytest.raises(DataError, match="need at least"):
        icp_2d(P, np.array([[np.inf, 0.0]] * 50))
    with pytest.raises(DataError, match=r"shape \(N, 2\)"):
        icp_2d(np.zeros((50, 3)), P)
    with pytest.raises(DataError, match="NaN or Inf"):
        icp_2d(P, P, np.full((3, 3), np.nan))
    with pytest.raises(DataError, match="not a rotation"):
        icp_2d(P, P, np.diag([2.0, 1.0, 1.0]))
    with pytest.raises(ConfigError, match="2D error"):
        from posekit.registration import icp_3d
        icp_3d(np.zeros((50, 3)), np.zeros((50, 3)), None, load_config(IcpConfig, {"metric": "point_to_line"}))
    # NaN/Inf readings among good ones are dropped, not propagated
    noisy = P.copy()
    noisy[::10] = np.nan
    noisy[5::10] = np.inf
    res = icp_2d(noisy, P, None, cfg)
    assert res and np.allclose(res.T_target_source, np.eye(3), atol=1e-9)
    # zero motion and duplicated points: identity, converged at once
    dup = np.vstack([P, P[:50]])
    res = icp_2d(dup, dup, None, cfg)
    assert res and np.allclose(res.T_target_source, np.eye(3), atol=1e-12) and res.iterations <= 2
    # no overlap at all: a falsy result with a reason, never a pose
    res = icp_2d(P + 100.0, P, None, cfg)
    assert not res and "too few pairs" in res.reason and res.covariance is None
    # a straight wall only: singular along the wall — flagged or inflated, never silent
    wall = np.column_stack([np.linspace(-3, 3, 100), np.full(100, 2.0)])
    res = icp_2d(wall + [0.1, 0.0], wall, None, cfg)
    assert (not res) or res.degenerate


def test_config_round_trip_and_yaml(tmp_path):
    cfg = load_config(IcpConfig, {"metric": "point_to_point", "search": {"backend": "boxing", "max_distance": 0.7},
                                  "rejection": {"kind": "trimmed", "trim_fraction": 0.8}})
    again = load_config(IcpConfig, config_to_dict(cfg))
    assert again == cfg and again.search.max_distance == 0.7
    path = tmp_path / "icp.yaml"
    path.write_text("minimizer:\n  kernel: tukey\n  kernel_scale: 0.3\n")
    assert load_config(IcpConfig, path).minimizer.kernel == "tukey"
    with pytest.raises(ConfigError):
        load_config(IcpConfig, {"search": {"backend": "octree"}})


def test_laserscan_input():
    from posekit.types.scan import LaserScan

    ang = np.radians(np.arange(-90, 90, 1.0))
    # a box room seen from the origin
    r = np.minimum.reduce([np.where(np.cos(ang) > 1e-9, 4.0 / np.maximum(np.cos(ang), 1e-9), np.inf),
                           np.where(np.sin(ang) > 1e-9, 3.0 / np.maximum(np.sin(ang), 1e-9), np.inf),
                           np.where(np.sin(ang) < -1e-9, -2.0 / np.minimum(np.sin(ang), -1e-9), np.inf)])
    scan = LaserScan(r, angle_min=ang[0], angle_increment=np.radians(1.0), range_max=30.0)
    res = icp_2d(scan, scan)
    assert res and np.allclose(res.T_target_source, np.eye(3))
