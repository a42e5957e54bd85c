"""Geometry: group axioms, exp/log round trips, quaternion and Euler conversions (Hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from posekit.geometry.euler import (
    euler_zxy_from_matrix,
    euler_zyx_from_matrix,
    matrix_from_euler_zxy,
    matrix_from_euler_zyx,
    rotation_x,
    rotation_y,
    rotation_z,
)
from posekit.geometry.quaternion import (
    canonical_quaternion_wxyz,
    matrix_from_quaternion_wxyz,
    matrix_from_quaternion_xyzw,
    quaternion_multiply_wxyz,
    quaternion_slerp_wxyz,
    quaternion_wxyz_from_matrix,
    quaternion_wxyz_from_rotvec,
    quaternion_wxyz_from_xyzw,
    quaternion_xyzw_from_matrix,
    quaternion_xyzw_from_wxyz,
    rotvec_from_quaternion_wxyz,
)
from posekit.geometry.se2 import (
    se2_adjoint,
    se2_exp,
    se2_from_xytheta,
    se2_interpolate,
    se2_inverse,
    se2_log,
    transform_points_2d,
    xytheta_between,
    xytheta_compose,
    xytheta_from_se2,
    xytheta_inverse,
)
from posekit.geometry.se3 import (
    boxminus_tq_wxyz,
    boxplus_tq_wxyz,
    se3_adjoint,
    se3_exp,
    se3_from_rotation_translation,
    se3_interpolate,
    se3_inverse,
    se3_log,
    transform_points,
)
from posekit.geometry.so2 import angle_from_so2, so2_from_angle, wrap_angle
from posekit.geometry.so3 import (
    is_rotation_matrix,
    project_to_so3,
    so3_exp,
    so3_hat,
    so3_left_jacobian,
    so3_left_jacobian_inverse,
    so3_log,
    so3_right_jacobian,
    so3_right_jacobian_inverse,
    so3_vee,
)

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
angles = st.floats(-3.1, 3.1, allow_nan=False)
vec3 = arrays(np.float64, 3, elements=finite)
# rotation vectors with angle strictly below pi (log is unique there)
rotvecs = arrays(np.float64, 3, elements=st.floats(-1.8, 1.8, allow_nan=False)).filter(
    lambda v: np.linalg.norm(v) < np.pi - 1e-3)
xyts = st.tuples(finite, finite, angles).map(np.array)


def test_wrap_angle_known_values():
    np.testing.assert_allclose(wrap_angle([0.0, np.pi, -np.pi, 3 * np.pi / 2, 7.0]),
                               [0.0, -np.pi, -np.pi, -np.pi / 2, 7.0 - 2 * np.pi])


@given(angles)
def test_so2_round_trip(theta):
    assert angle_from_so2(so2_from_angle(theta)) == pytest.approx(theta, abs=1e-12)


@given(xyts, xyts, xyts)
def test_se2_group_axioms(a, b, c):
    A, B, C = se2_from_xytheta(a), se2_from_xytheta(b), se2_from_xytheta(c)
    np.testing.assert_allclose((A @ B) @ C, A @ (B @ C), atol=1e-9)
    np.testing.assert_allclose(A @ se2_inverse(A), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(se2_from_xytheta(xytheta_compose(a, b)), A @ B, atol=1e-9)
    np.testing.assert_allclose(se2_from_xytheta(xytheta_inverse(a)), se2_inverse(A), atol=1e-9)
    np.testing.assert_allclose(se2_from_xytheta(xytheta_between(a, b)), se2_inverse(A) @ B, atol=1e-9)


@given(st.tuples(finite, finite, angles).map(np.array))
def test_se2_exp_log_round_trip(xi):
    np.testing.assert_allclose(se2_log(se2_exp(xi)), xi, atol=1e-8)
    T = se2_exp(xi)
    np.testing.assert_allclose(se2_exp(se2_log(T)), T, atol=1e-9)


def test_se2_exp_known_answer():
    # a quarter circle of radius 1: forward speed 1 * pi/2, turn pi/2 -> ends at (1, 1, pi/2)
    np.testing.assert_allclose(xytheta_from_se2(se2_exp([np.pi / 2, 0.0, np.pi / 2])), [1, 1, np.pi / 2], atol=1e-12)


@given(xyts, st.tuples(finite, finite, st.floats(-1, 1)).map(np.array))
def test_se2_adjoint(a, xi):
    T = se2_from_xytheta(a)
    np.testing.assert_allclose(T @ se2_exp(xi), se2_exp(se2_adjoint(T) @ xi) @ T, atol=1e-8)


def test_se2_interpolate_and_batch():
    T0, T1 = se2_from_xytheta([0, 0, 0]), se2_from_xytheta([2, 0, 0.5])
    np.testing.assert_allclose(se2_interpolate(T0, T1, 0.0), T0, atol=1e-12)
    np.testing.assert_allclose(se2_interpolate(T0, T1, 1.0), T1, atol=1e-12)
    mid = xytheta_from_se2(se2_interpolate(T0, T1, 0.5))
    assert mid[2] == pytest.approx(0.25)
    batch = np.array([[1.0, 2.0, 0.3], [-1.0, 0.5, -2.0]])
    np.testing.assert_allclose(xytheta_from_se2(se2_from_xytheta(batch)), batch, atol=1e-12)
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    np.testing.assert_allclose(transform_points_2d(se2_from_xytheta([1, 1, np.pi / 2]), pts), [[1, 2], [-1, 1]],
                               atol=1e-12)


@given(rotvecs)
def test_so3_exp_log_round_trip(phi):
    R = so3_exp(phi)
    assert is_rotation_matrix(R)
    np.testing.assert_allclose(so3_log(R), phi, atol=1e-8)
    np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)


def test_so3_log_near_pi_and_zero():
    for axis in (np.array([1.0, 0, 0]), np.array([0.0, 1, 1]) / np.sqrt(2), np.array([0.3, -0.4, 0.866])):
        axis = axis / np.linalg.norm(axis)
        for angle in (np.pi, np.pi - 1e-7, np.pi - 1e-4, 1e-9, 0.0):
            R = so3_exp(axis * angle)
            phi = so3_log(R)
            np.testing.assert_allclose(so3_exp(phi), R, atol=1e-9)
            assert np.linalg.norm(phi) == pytest.approx(angle, abs=1e-7)


@given(rotvecs, arrays(np.float64, 3, elements=st.floats(-1, 1)))
def test_so3_jacobians(phi, d):
    d = d * 1e-6
    # exp(phi + d) ≈ exp(J_l d) exp(phi) ≈ exp(phi) exp(J_r d)
    np.testing.assert_allclose(so3_exp(phi + d), so3_exp(so3_left_jacobian(phi) @ d) @ so3_exp(phi), atol=1e-10)
    np.testing.assert_allclose(so3_exp(phi + d), so3_exp(phi) @ so3_exp(so3_right_jacobian(phi) @ d), atol=1e-10)
    np.testing.assert_allclose(so3_left_jacobian(phi) @ so3_left_jacobian_inverse(phi), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(so3_right_jacobian(phi) @ so3_right_jacobian_inverse(phi), np.eye(3), atol=1e-9)


@given(vec3)
def test_hat_vee(v):
    np.testing.assert_allclose(so3_vee(so3_hat(v)), v)
    np.testing.assert_allclose(so3_hat(v) @ np.array([1.0, 2.0, 3.0]), np.cross(v, [1.0, 2.0, 3.0]), atol=1e-12)


def test_project_to_so3(rng):
    R = so3_exp(rng.normal(size=3))
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    P = project_to_so3(noisy)
    assert is_rotation_matrix(P)
    assert np.abs(P - R).max() < 5e-3
    reflection = np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(project_to_so3(reflection)) == pytest.approx(1.0)


@given(vec3, rotvecs, vec3, rotvecs, vec3, rotvecs)
@settings(max_examples=50)
def test_se3_group_axioms(t1, p1, t2, p2, t3, p3):
    A = se3_from_rotation_translation(so3_exp(p1), t1)
    B = se3_from_rotation_translation(so3_exp(p2), t2)
    C = se3_from_rotation_translation(so3_exp(p3), t3)
    np.testing.assert_allclose((A @ B) @ C, A @ (B @ C), atol=1e-8)
    np.testing.assert_allclose(A @ se3_inverse(A), np.eye(4), atol=1e-12)


@given(vec3, rotvecs)
def test_se3_exp_log_round_trip(rho, phi):
    xi = np.concatenate([rho, phi])
    np.testing.assert_allclose(se3_log(se3_exp(xi)), xi, atol=1e-7)


@given(vec3, rotvecs, arrays(np.float64, 6, elements=st.floats(-1, 1)))
def test_se3_adjoint(t, phi, xi):
    T = se3_from_rotation_translation(so3_exp(phi), t)
    np.testing.assert_allclose(T @ se3_exp(xi) @ se3_inverse(T), se3_exp(se3_adjoint(T) @ xi), atol=1e-8)


def test_se3_interpolate_and_points():
    T0 = np.eye(4)
    T1 = se3_exp([1.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])
    half = se3_interpolate(T0, T1, 0.5)
    np.testing.assert_allclose(so3_log(half[:3, :3]), [0, 0, np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(se3_interpolate(T0, T1, 1.0), T1, atol=1e-12)
    T = se3_from_rotation_translation(rotation_z(np.pi / 2), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(transform_points(T, [[1.0, 0.0, 0.0]]), [[1.0, 1.0, 0.0]], atol=1e-12)


@given(rotvecs)
def test_quaternion_matrix_round_trips(phi):
    R = so3_exp(phi)
    q_wxyz = quaternion_wxyz_from_matrix(R)
    assert q_wxyz[0] >= 0
    np.testing.assert_allclose(matrix_from_quaternion_wxyz(q_wxyz), R, atol=1e-12)
    q_xyzw = quaternion_xyzw_from_matrix(R)
    np.testing.assert_allclose(matrix_from_quaternion_xyzw(q_xyzw), R, atol=1e-12)
    # scipy uses xyzw: agree with it up to sign
    ref = Rotation.from_matrix(R).as_quat()
    assert min(np.abs(ref - q_xyzw).max(), np.abs(ref + q_xyzw).max()) < 1e-10
    np.testing.assert_allclose(quaternion_xyzw_from_wxyz(quaternion_wxyz_from_xyzw(q_xyzw)), q_xyzw)
    np.testing.assert_allclose(rotvec_from_quaternion_wxyz(quaternion_wxyz_from_rotvec(phi)), phi, atol=1e-9)
    np.testing.assert_allclose(matrix_from_quaternion_wxyz(quaternion_wxyz_from_rotvec(phi)), R, atol=1e-12)


def test_quaternion_known_values_and_sign():
    # 90 deg about z: wxyz = [cos 45, 0, 0, sin 45]
    q = quaternion_wxyz_from_matrix(rotation_z(np.pi / 2))
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(canonical_quaternion_wxyz([-1.0, 0, 0, 0]), [1.0, 0, 0, 0])
    np.testing.assert_allclose(canonical_quaternion_wxyz([0.0, -1.0, 0, 0]), [0.0, 1.0, 0, 0])
    # 180 deg rotations (w = 0) survive the round trip
    for R in (rotation_x(np.pi), rotation_y(np.pi), rotation_z(np.pi)):
        np.testing.assert_allclose(matrix_from_quaternion_wxyz(quaternion_wxyz_from_matrix(R)), R, atol=1e-12)
    with pytest.raises(ValueError):
        matrix_from_quaternion_wxyz([0.0, 0.0, 0.0, 0.0])


@given(rotvecs, rotvecs)
def test_quaternion_product_matches_matrices(p1, p2):
    qa, qb = quaternion_wxyz_from_rotvec(p1), quaternion_wxyz_from_rotvec(p2)
    np.testing.assert_allclose(matrix_from_quaternion_wxyz(quaternion_multiply_wxyz(qa, qb)),
                               so3_exp(p1) @ so3_exp(p2), atol=1e-10)


def test_slerp_midpoint():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = quaternion_wxyz_from_rotvec([0, 0, 1.0])
    np.testing.assert_allclose(rotvec_from_quaternion_wxyz(quaternion_slerp_wxyz(q0, q1, 0.5)), [0, 0, 0.5],
                               atol=1e-12)
    # shorter arc: -q1 is the same rotation
    np.testing.assert_allclose(rotvec_from_quaternion_wxyz(quaternion_slerp_wxyz(q0, -q1, 0.5)), [0, 0, 0.5],
                               atol=1e-12)


@given(vec3, rotvecs, vec3, rotvecs)
def test_boxplus_boxminus_inverse(t1, p1, t2, p2):
    q1, q2 = quaternion_wxyz_from_rotvec(p1), quaternion_wxyz_from_rotvec(p2)
    d = boxminus_tq_wxyz(t1, q1, t2, q2)
    t, q = boxplus_tq_wxyz(t2, q2, d)
    np.testing.assert_allclose(t, t1, atol=1e-9)
    np.testing.assert_allclose(matrix_from_quaternion_wxyz(q), matrix_from_quaternion_wxyz(q1), atol=1e-9)
    # sign of the quaternion does not matter
    np.testing.assert_allclose(boxminus_tq_wxyz(t1, -q1, t2, q2), d, atol=1e-9)


def test_boxminus_matches_design_formula():
    # (t1, q1) ⊟ (t2, q2) = (t1 - t2, log(q2^-1 q1)): q2 = 30 deg about z, q1 = 50 deg about z -> 20 deg
    q1 = quaternion_wxyz_from_rotvec([0, 0, np.radians(50)])
    q2 = quaternion_wxyz_from_rotvec([0, 0, np.radians(30)])
    np.testing.assert_allclose(boxminus_tq_wxyz([1, 2, 3], q1, [0.5, 0, 1], q2), [0.5, 2, 2, 0, 0, np.radians(20)],
                               atol=1e-12)


small_angles = st.floats(-1.5, 1.5, allow_nan=False)


@given(small_angles, small_angles, angles)
def test_euler_zyx_round_trip(roll, pitch, yaw):
    R = matrix_from_euler_zyx(roll, pitch, yaw)
    np.testing.assert_allclose(np.array(euler_zyx_from_matrix(R)), [roll, pitch, yaw], atol=1e-9)
    # scipy's intrinsic 'ZYX' is the same convention
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-12)


@given(small_angles, small_angles, angles)
def test_euler_zxy_round_trip(roll, pitch, yaw):
    R = matrix_from_euler_zxy(roll, pitch, yaw)
    np.testing.assert_allclose(np.array(euler_zxy_from_matrix(R)), [roll, pitch, yaw], atol=1e-9)
    ref = Rotation.from_euler("ZXY", [yaw, roll, pitch]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-12)
    # Penn MEAM 620 form of the last row
    np.testing.assert_allclose(R[2], [-np.cos(roll) * np.sin(pitch), np.sin(roll), np.cos(roll) * np.cos(pitch)],
                               atol=1e-12)


def test_euler_conventions_differ_and_singularities():
    a = matrix_from_euler_zyx(0.3, 0.4, 0.5)
    b = matrix_from_euler_zxy(0.3, 0.4, 0.5)
    assert np.abs(a - b).max() > 0.05
    # gimbal lock: pitch = 90 deg in zyx; the extraction still reproduces R
    R = matrix_from_euler_zyx(0.2, np.pi / 2, 0.7)
    np.testing.assert_allclose(matrix_from_euler_zyx(*euler_zyx_from_matrix(R)), R, atol=1e-9)
    R = matrix_from_euler_zxy(np.pi / 2, 0.2, 0.7)
    np.testing.assert_allclose(matrix_from_euler_zxy(*euler_zxy_from_matrix(R)), R, atol=1e-9)


def test_batched_shapes():
    phis = np.random.default_rng(1).normal(size=(5, 7, 3))
    Rs = so3_exp(phis)
    assert Rs.shape == (5, 7, 3, 3)
    np.testing.assert_allclose(so3_exp(so3_log(Rs)), Rs, atol=1e-9)
    q = quaternion_wxyz_from_matrix(Rs)
    assert q.shape == (5, 7, 4)
    np.testing.assert_allclose(matrix_from_quaternion_wxyz(q), Rs, atol=1e-12)
    roll, pitch, yaw = euler_zyx_from_matrix(Rs)
    np.testing.assert_allclose(matrix_from_euler_zyx(roll, pitch, yaw), Rs, atol=1e-9)
