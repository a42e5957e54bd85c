"""The compiled pose-EKF kernels against the numpy reference, and the incremental voxel union of
the level maps against the 2-D ``np.unique`` it replaced (issue 24: the estimator's speed)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.errors import ConfigError
from posekit.geometry.euler import matrix_from_euler_zyx
from posekit.types.constants import GRAVITY
from posekit.uav.pose_ekf import PoseEkf, PoseEkfConfig
from posekit.uav.slam import voxel_union, voxel_union_reference

pytest.importorskip("numba", reason="the compiled EKF kernels need numba (a core dependency)")


def _imu_stream(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 7)`` IMU rows at 200 Hz: a slowly turning, tilted body with vibration-like noise."""
    t = np.arange(n) / 200.0
    gyro = np.column_stack([0.05 * np.sin(t), 0.04 * np.cos(0.7 * t), 0.3 + 0.1 * np.sin(0.3 * t)])
    accel = np.column_stack([0.4 * np.sin(2 * t), -0.3 * np.cos(t), GRAVITY + 0.2 * np.sin(0.5 * t)])
    noise = rng.normal(0.0, 0.5, size=(n, 3))
    return np.column_stack([t, gyro + 0.01 * noise, accel + noise])


def _fly(engine: str, imu: np.ndarray) -> tuple[PoseEkf, list[bool]]:
    """Scan-rate cycles: propagate 5 samples, the covariance, a laser and an altitude update."""
    ekf = PoseEkf(np.array([1.0, -2.0, 0.5]), matrix_from_euler_zyx(0.3, 0.02, -0.01),
                  b_g=np.array([1e-3, -2e-3, 5e-4]), config=PoseEkfConfig(engine=engine))  # type: ignore[arg-type]
    used = []
    t_imu = imu[0, 0] - 0.005
    for k in range(0, len(imu), 5):
        t_imu = ekf.propagate(imu[k:k + 5], t_imu)
        ekf.propagate_covariance()
        # every seventh laser pose is far off: the gate must reject it in both engines
        off = 3.0 if k % 35 == 0 and k else 0.0
        used.append(ekf.update_pose_2d(ekf.p[0] + 0.01 + off, ekf.p[1] - 0.01, ekf.yaw + 0.002,
                                       np.diag([1e-4, 1e-4, 1e-5])))
        ekf.update_altitude(ekf.p[2] + 0.005, 1e-4)
    return ekf, used


def test_compiled_ekf_agrees_with_numpy_reference():
    imu = _imu_stream(2000, np.random.default_rng(4))
    fast, used_fast = _fly("numba", imu)
    ref, used_ref = _fly("numpy", imu)
    assert used_fast == used_ref
    assert sum(used_ref) < len(used_ref)  # some updates were gated out
    assert ref.rejected_updates == fast.rejected_updates > 0
    np.testing.assert_allclose(fast.p, ref.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.v, ref.v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.R, ref.R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.b_a, ref.b_a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.b_g, ref.b_g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-15)


def test_compiled_strapdown_free_fall_known_answer():
    """At rest on the ground (specific force = +g up) nothing moves; in free fall (zero specific
    force) the body drops ½ g t² — exactly, for the constant-acceleration step of both engines."""
    n = 201
    t = np.arange(n) / 200.0
    for engine in ("numba", "numpy"):
        rest = np.column_stack([t, np.zeros((n, 3)), np.tile([0.0, 0.0, GRAVITY], (n, 1))])
        ekf = PoseEkf(np.zeros(3), np.eye(3), config=PoseEkfConfig(engine=engine))  # type: ignore[arg-type]
        ekf.propagate(rest, 0.0)
        np.testing.assert_allclose(ekf.p, 0.0, atol=1e-12)
        fall = np.column_stack([t, np.zeros((n, 3)), np.zeros((n, 3))])
        ekf = PoseEkf(np.zeros(3), np.eye(3), config=PoseEkfConfig(engine=engine))  # type: ignore[arg-type]
        ekf.propagate(fall, 0.0)
        assert ekf.p[2] == pytest.approx(-0.5 * GRAVITY * 1.0**2, abs=1e-9)
        assert ekf.mean_vertical_acceleration() == pytest.approx(-GRAVITY, abs=1e-12)


def test_ekf_engine_must_be_known():
    with pytest.raises(ConfigError, match="ekf.engine"):
        PoseEkf(np.zeros(3), np.eye(3), config=PoseEkfConfig(engine="fortran"))  # type: ignore[arg-type]


def test_voxel_union_matches_the_unique_rows_reference():
    rng = np.random.default_rng(7)
    voxel = 0.05
    old = voxel_union_reference(np.empty((0, 2)), rng.uniform(-3, 3, size=(4000, 2)), voxel)
    for _ in range(5):
        new = np.vstack([rng.uniform(-4, 4, size=(800, 2)), old[rng.integers(0, len(old), 50)] + 1e-4])
        ref = voxel_union_reference(old, new, voxel)
        got = voxel_union(old, new, voxel)
        np.testing.assert_array_equal(got, ref)
        old = got
    # one point per voxel, negative coordinates included
    keys = np.floor(old / voxel).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(old)
    np.testing.assert_array_equal(voxel_union(old, np.empty((0, 2)), voxel), old)
    np.testing.assert_array_equal(voxel_union(np.empty((0, 2)), old, voxel), old)
