"""The compiled Censi covariance of 2D point-to-line (range and isotropic noise) equals the numpy one.

The pairs are random points on random lines **[SIMULATED]**: the kernels must reproduce
:func:`posekit.registration.covariance.censi_covariance` for any pairs, shared target points
included, to rounding (1e-9 relative).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.registration import IcpConfig, compiled, icp_2d
from posekit.registration.covariance import censi_covariance

needs_numba = pytest.mark.skipif(not compiled.available(),
                                 reason="numba is not installed (optional extra 'fast'): only the numpy engine exists")


def _pairs(rng: np.random.Generator, k: int, n_targets: int):
    """Random point-to-line pairs near their lines (target points shared by several pairs):
    ``(p, p_source, R, q, n, j, w)``."""
    th = rng.uniform(-math.pi, math.pi)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    t = rng.normal(0.0, 2.0, 2)
    j = rng.integers(0, n_targets, k)
    q = rng.uniform(-10.0, 10.0, (n_targets, 2))[j]
    ang = rng.uniform(-math.pi, math.pi, n_targets)[j]
    n = np.column_stack([np.cos(ang), np.sin(ang)])
    tangent = np.column_stack([-n[:, 1], n[:, 0]])
    p = q + rng.uniform(-0.2, 0.2, (k, 1)) * tangent + rng.normal(0.0, 0.03, (k, 1)) * n
    p_source = (p - t) @ R
    w = rng.uniform(0.1, 1.0, k)
    return p, p_source, R, q, n, j, w


def _close(a: np.ndarray, b: np.ndarray, rel: float = 1e-9) -> bool:
    return bool(np.abs(a - b).max() <= rel * np.abs(b).max())


@needs_numba
@pytest.mark.parametrize("noise_model", ["isotropic", "range"])
def test_compiled_censi_line_equals_numpy(noise_model):
    """Covariance and Hessian of the kernels within 1e-9 (relative) of the numpy reference."""
    kern = compiled.kernels(required=True)
    rng = np.random.default_rng(24)
    for trial in range(30):
        k = int(rng.integers(5, 400))
        p, p_source, R, q, n, j, w = _pairs(rng, k, n_targets=max(3, k // int(rng.integers(1, 4))))
        cov_ref, H_ref = censi_covariance("point_to_line", p, p_source, R, q, n, j, w, 0.02, noise_model)
        cov, H = np.empty((3, 3)), np.empty((3, 3))
        if noise_model == "isotropic":
            good = kern.censi_line_isotropic_2d(p, R, q, n, j, w, 0.02, cov, H)
        else:
            good = kern.censi_line_range_2d(p, p_source, R, q, n, j, w, 0.02, cov, H)
        assert good, trial
        assert _close(H, H_ref), trial
        assert _close(cov, cov_ref), trial
        assert np.array_equal(cov, cov.T)


@needs_numba
def test_compiled_isotropic_censi_flags_a_singular_hessian():
    """All normals parallel: the pairs leave a translation free, the kernel reports it."""
    kern = compiled.kernels(required=True)
    k = 20
    p = np.column_stack([np.linspace(-1, 1, k), np.zeros(k)])
    n = np.tile([0.0, 1.0], (k, 1))
    j = np.arange(k)
    cov, H = np.zeros((3, 3)), np.zeros((3, 3))
    assert not kern.censi_line_isotropic_2d(p, np.eye(2), p.copy(), n, j, np.ones(k), 0.02, cov, H)


def _room_scan(pose, rng, sigma=0.01, n_beams=360):
    """A scan of a 10 m × 6 m room with a pillar from ``pose`` (x, y, θ), range noise σ."""
    walls = np.array([[[-5, -3], [5, -3]], [[5, -3], [5, 3]], [[5, 3], [-5, 3]], [[-5, 3], [-5, -3]],
                      [[1, 0.5], [2, 0.5]], [[2, 0.5], [2, 1.5]], [[2, 1.5], [1, 1.5]], [[1, 1.5], [1, 0.5]]],
                     dtype=float)
    x, y, th = pose
    ang = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    d = np.column_stack([np.cos(ang + th), np.sin(ang + th)])
    a, e = walls[:, 0], walls[:, 1] - walls[:, 0]
    ao = a[None] - np.array([x, y])
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[..., 0] * e[None, :, 1] - ao[..., 1] * e[None, :, 0]) / den
        s = (ao[..., 0] * d[:, None, 1] - ao[..., 1] * d[:, None, 0]) / den
    r = np.where((t > 0) & (s >= 0) & (s <= 1) & np.isfinite(t), t, np.inf).min(axis=1)
    ok = np.isfinite(r)
    r = r[ok] + rng.normal(0.0, sigma, ok.sum())
    return np.column_stack([r * np.cos(ang[ok]), r * np.sin(ang[ok])])


@needs_numba
@pytest.mark.parametrize("noise_model", ["isotropic", "range"])
def test_numba_and_numpy_icp_give_the_same_covariance(noise_model):
    """icp_2d on boxing: pose, fitness and covariance of both engines agree (1e-9), the isotropic
    noise model of the UAV scan-to-map match included (it ran the numpy covariance before)."""
    from posekit.config import load_config

    rng = np.random.default_rng(7)
    d = {"search": {"backend": "boxing", "max_distance": 0.3}, "minimizer": {"kernel": "cauchy", "kernel_scale": 0.05},
         "covariance": {"noise_model": noise_model, "sigma": 0.02, "degeneracy_ratio": 0.0},
         "rejection": {"kind": "none"}}
    fast = load_config(IcpConfig, {**d, "engine": "numba"})
    ref = load_config(IcpConfig, {**d, "engine": "numpy"})
    for trial in range(8):
        pose = rng.uniform([-2, -1.5, -0.5], [2, 1.5, 0.5])
        target = _room_scan(pose, rng)
        source = _room_scan(pose + rng.normal(0.0, [0.05, 0.05, 0.02]), rng)
        a, b = icp_2d(source, target, None, fast), icp_2d(source, target, None, ref)
        assert a.converged and b.converged, (a.reason, b.reason)
        assert a.iterations == b.iterations and a.n_pairs == b.n_pairs
        assert np.abs(a.T_target_source - b.T_target_source).max() < 1e-9
        assert a.covariance is not None and b.covariance is not None
        assert _close(a.covariance, b.covariance) and _close(a.hessian, b.hessian)


def _inflate_by_eigh(covariance, hessian, length, ratio, variance):
    """inflate_degenerate without its shortcut: the eigen-decomposition always."""
    s = np.ones(3)
    s[2:] = 1.0 / max(length, 1e-9)
    evals, evecs = np.linalg.eigh(hessian * s[:, None] * s[None, :])
    weak = evals < ratio * evals[-1]
    if not weak.any():
        return covariance, 0
    V = evecs[:, weak] * s[:, None]
    out = covariance + variance * V @ V.T
    return 0.5 * (out + out.T), int(weak.sum())


@pytest.mark.parametrize("ratio", [0.0, 0.02])
def test_inflate_shortcut_gives_the_eigen_decomposition_answer(ratio):
    """The determinant shortcut of inflate_degenerate (also taken with ratio 0, the UAV setting)
    returns what the eigen-decomposition returns, on well-conditioned, corridor-like and exactly
    singular Hessians."""
    from posekit.registration.covariance import inflate_degenerate

    rng = np.random.default_rng(3)
    for trial in range(300):
        A = rng.normal(size=(3, 3))
        scales = np.array([1.0, 10.0 ** rng.uniform(-12, 0), 10.0 ** rng.uniform(-3, 0)])
        if trial % 10 == 0:
            scales[1] = 0.0  # exactly rank-deficient
        Q, _ = np.linalg.qr(A)
        H = 1e4 * (Q * scales) @ Q.T
        cov = np.linalg.pinv(H) + 1e-8 * np.eye(3)
        got = inflate_degenerate(cov, H, 3.0, ratio, 0.0625)
        want = _inflate_by_eigh(cov, H, 3.0, ratio, 0.0625)
        assert got[1] == want[1], trial
        assert np.array_equal(got[0], want[0]), trial
