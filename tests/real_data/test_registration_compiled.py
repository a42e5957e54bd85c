"""The optional compiled (numba) ICP engine gives the numpy engine's answers on real scans."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from posekit.config import load_config
from posekit.errors import DependencyError
from posekit.registration import IcpConfig, build_target, compiled, icp_2d, icp_3d
from posekit.registration.preprocess import estimate_normals
from posekit.registration.search_boxing import BoxingIndex

numba_missing = not compiled.available()
needs_numba = pytest.mark.skipif(numba_missing, reason="numba is not installed (optional extra 'fast'): "
                                                       "only the numpy engine exists")


@pytest.fixture(scope="module")
def intel_scans():
    """Points of the first 1,500 FLASER scans of intel.clf.bz2."""
    from conftest import intel_scan_points

    return intel_scan_points(1500)


def _assert_same(a, b, tol=1e-9):
    assert a.converged == b.converged and a.reason == b.reason
    assert a.iterations == b.iterations and a.n_pairs == b.n_pairs
    assert np.abs(a.T_target_source - b.T_target_source).max() < tol
    assert abs(a.fitness - b.fitness) < tol
    assert (a.covariance is None) == (b.covariance is None)
    if a.covariance is not None:
        assert np.abs(a.covariance - b.covariance).max() < tol * np.abs(a.covariance).max()
        assert np.abs(a.hessian - b.hessian).max() < tol * np.abs(a.hessian).max()
        assert a.degenerate == b.degenerate


VARIANTS = {
    "point_to_line": {},
    "point_to_point": {"metric": "point_to_point"},
    "median_distance_weights": {"rejection": {"kind": "median"}, "weighting": {"kind": "distance"}},
    "trimmed_huber": {"rejection": {"kind": "trimmed"}, "minimizer": {"kernel": "huber"}},
    "fixed_tukey_p2p": {"metric": "point_to_point", "rejection": {"kind": "fixed", "max_distance": 0.3},
                        "minimizer": {"kernel": "tukey"}},
    "adaptive_no_kernel": {"rejection": {"kind": "adaptive"}, "minimizer": {"kernel": "none"}},
}


@needs_numba
@pytest.mark.parametrize("name", list(VARIANTS))
def test_numba_and_numpy_engines_agree_on_consecutive_real_scans(intel_scans, name):
    """Same pose (1e-9), iterations, pairs, stop reason and covariance on 60 consecutive pairs."""
    d = {**VARIANTS[name], "search": {"backend": "boxing"}}
    fast = load_config(IcpConfig, {**d, "engine": "numba"})
    ref = load_config(IcpConfig, {**d, "engine": "numpy"})
    converged = 0
    for i in range(100, 1300, 20):
        a, b = intel_scans[i + 1], intel_scans[i]
        r_fast, r_ref = icp_2d(a, b, None, fast), icp_2d(a, b, None, ref)
        converged += r_ref.converged
        _assert_same(r_fast, r_ref)
    assert converged >= 55  # of 60: the comparison is mostly between converged results


@needs_numba
def test_numba_default_equals_numpy_default_kdtree(intel_scans):
    """The defaults of both engines (numba: boxing search, numpy: k-d tree) give one answer,
    also from a 0.3 m / 8° initial error and on the exact-recovery case."""
    fast, ref = IcpConfig(engine="numba"), IcpConfig(engine="numpy")
    T0 = np.array([[math.cos(0.14), -math.sin(0.14), 0.3], [math.sin(0.14), math.cos(0.14), -0.1], [0, 0, 1]])
    for i in range(200, 1400, 60):
        for init in (None, T0):
            _assert_same(icp_2d(intel_scans[i + 1], intel_scans[i], init, fast),
                         icp_2d(intel_scans[i + 1], intel_scans[i], init, ref))
    P = intel_scans[1250]
    src = (P - T0[:2, 2]) @ T0[:2, :2]
    r = icp_2d(src, P, None, fast)
    assert r and np.abs(r.T_target_source - T0).max() < 1e-9
    _assert_same(r, icp_2d(src, P, None, ref))


@needs_numba
def test_compiled_boxing_build_and_query_equal_numpy(intel_scans, rng):
    """The compiled two passes build the same B, I, L2; the compiled query the same neighbours."""
    pts = np.concatenate(intel_scans[300:315])
    for reach in (0.1, 0.8):
        a, b = BoxingIndex(pts, reach), BoxingIndex(pts, reach, compiled=True)
        assert np.array_equal(a.B, b.B) and np.array_equal(a.I, b.I)
        assert np.array_equal(a.L2, b.L2) and np.array_equal(a.order, b.order)
        q = np.concatenate([intel_scans[316], pts[:50], rng.uniform(-40, 40, (300, 2))])
        d_ref, i_ref = a.query(q)
        d_fast, i_fast = compiled.boxing_query_2d(b, q)
        assert np.array_equal(i_ref, i_fast)
        assert np.array_equal(np.isinf(d_ref), np.isinf(d_fast))
        found = np.isfinite(d_ref)
        assert np.abs(d_ref[found] - d_fast[found]).max() < 1e-12
        assert (i_fast == -1).any() and (i_fast >= 0).any()


@needs_numba
def test_compiled_normals_equal_numpy_including_isolated_points(intel_scans):
    """PCA normals from the boxing grid = the k-d tree ones, also for points whose neighbours
    lie outside their 3×3 boxes (a tiny box side forces the all-points fallback)."""
    pts = np.concatenate(intel_scans[500:505])
    n_ref, ok_ref = estimate_normals(pts, 5)
    for reach in (0.05, 0.8):
        idx = BoxingIndex(pts, reach, compiled=True)
        n_fast, ok_fast = compiled.normals_2d(pts, idx, 5)
        assert np.array_equal(ok_ref, ok_fast)
        assert np.abs(np.abs(n_ref) - np.abs(n_fast)).max() < 1e-9  # normal sign is arbitrary
    assert ok_ref.mean() > 0.5


@needs_numba
def test_numba_engine_flags_bad_input_like_numpy(intel_scans):
    """Too few pairs within reach / far initial guess: the same not-converged result and reason."""
    P = intel_scans[400]
    far = np.array([[1.0, 0, 30.0], [0, 1.0, 0], [0, 0, 1.0]])
    for eng in ("numba", "numpy"):
        cfg = IcpConfig(engine=eng, search=replace(IcpConfig().search, backend="boxing"))
        r = icp_2d(P, P, far, cfg)
        assert not r and r.reason.startswith("too few pairs")
    a = icp_2d(P, P, far, IcpConfig(engine="numba", search=replace(IcpConfig().search, backend="boxing")))
    b = icp_2d(P, P, far, IcpConfig(engine="numpy", search=replace(IcpConfig().search, backend="boxing")))
    assert a.reason == b.reason and a.fitness == b.fitness


@needs_numba
def test_numba_and_numpy_gicp_agree_on_the_real_lidar_pair(shared_data):
    """3D: compiled PCA normals and GICP normal equations give the numpy engine's pose."""
    from posekit.io.ply import read_ply_cloud

    src = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/source.ply")).xyz
    tgt = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/target.ply")).xyz
    res = {}
    for eng in ("numba", "numpy"):
        cfg = load_config(IcpConfig, {"engine": eng, "metric": "gicp", "preprocess": {"voxel_size": 0.25},
                                      "search": {"max_distance": 1.0}, "covariance": {"enabled": False}})
        res[eng] = icp_3d(src, tgt, None, cfg)
    _assert_same(res["numba"], res["numpy"])
    assert res["numpy"] and res["numpy"].iterations > 3


def test_engine_numba_without_numba_names_the_extra(monkeypatch):
    """engine='numba' when numba cannot be imported: DependencyError naming the 'fast' extra;
    engine='auto' then runs numpy."""
    state = {"tried": True, "module": None, "error": DependencyError("numba", "fast", "the compiled ICP engine")}
    monkeypatch.setattr(compiled, "_state", state)
    with pytest.raises(DependencyError, match="fast"):
        compiled.use_compiled("numba")
    assert compiled.use_compiled("auto") is False
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    room = np.column_stack([4 * np.cos(t), 2 * np.sin(t)])
    assert build_target(room).backend == "kdtree"
    assert icp_2d(room + [0.05, 0.0], room)
