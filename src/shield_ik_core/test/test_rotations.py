"""Quaternions, Z-Y-X Euler angles (Eq. 2), Euler-rate maps T0, T0^-1, dT0/dt (Eq. 28-36)."""

import re

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import (axis_angle_matrix, central_first, euler_product_derivatives,
                            omega_alpha_from_rotation_derivatives, rot_x, rot_y, rot_z, vee)
from shield_ik_core.rotations import (angular_acceleration_from_euler,
                                      angular_velocity_from_euler_rates, check_quaternion,
                                      euler_accelerations_from_angular, euler_rate_matrix,
                                      euler_rate_matrix_derivative,
                                      euler_rates_from_angular_velocity, euler_zyx_from_matrix,
                                      GimbalLockError, inverse_euler_rate_matrix,
                                      matrix_from_euler_zyx, matrix_from_quaternion,
                                      quaternion_from_matrix, QuaternionError, skew)

ANGLE = st.floats(-1.4, 1.4)
RATE = st.floats(-2.0, 2.0)


def euler_path(e0, de, dde):
    """Angles e(t) = e0 + de t + dde t^2 / 2 with their derivatives."""
    e0, de, dde = (np.asarray(x, float) for x in (e0, de, dde))
    return (lambda t: e0 + de * t + 0.5 * dde * t * t, lambda t: de + dde * t, lambda t: dde)


def r_of(e):
    return matrix_from_euler_zyx(e[0], e[1], e[2])


def test_matrix_from_euler_is_rz_ry_rx():
    e = (0.3, -0.7, 1.1)
    np.testing.assert_allclose(r_of(e), rot_z(1.1) @ rot_y(-0.7) @ rot_x(0.3), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)))
def test_euler_round_trip_through_matrix(e):
    back = euler_zyx_from_matrix(r_of(e))
    np.testing.assert_allclose(r_of(back), r_of(e), atol=1e-12)
    np.testing.assert_allclose(back, e, atol=1e-9)


def test_euler_from_matrix_at_gimbal_lock_gives_same_rotation():
    rot = r_of((0.4, np.pi / 2, 0.1))
    back = euler_zyx_from_matrix(rot)
    assert back[0] == 0.0
    np.testing.assert_allclose(r_of(back), rot, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(ANGLE, ANGLE, ANGLE), de=st.tuples(RATE, RATE, RATE))
def test_t0_maps_euler_rates_to_finite_difference_omega(e, de):
    ang, _, _ = euler_path(e, de, (0, 0, 0))
    h = 1e-5
    rot = r_of(ang(0.0))
    omega_fd = vee((r_of(ang(h)) - r_of(ang(-h))) / (2 * h) @ rot.T)
    np.testing.assert_allclose(euler_rate_matrix(ang(0.0)) @ np.asarray(de), omega_fd,
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(angular_velocity_from_euler_rates(ang(0.0), de), omega_fd,
                               rtol=0, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(ANGLE, ANGLE, ANGLE), w=st.tuples(RATE, RATE, RATE))
def test_inverse_t0_inverts_t0(e, w):
    t0 = euler_rate_matrix(e)
    np.testing.assert_allclose(inverse_euler_rate_matrix(e) @ t0, np.eye(3), atol=1e-9)
    rates = euler_rates_from_angular_velocity(e, w)
    np.testing.assert_allclose(t0 @ rates, w, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(ANGLE, ANGLE, ANGLE), de=st.tuples(RATE, RATE, RATE),
       dde=st.tuples(RATE, RATE, RATE))
def test_t0_derivative_matches_finite_difference_of_t0(e, de, dde):
    ang, rate, _ = euler_path(e, de, dde)
    fd = central_first(lambda t: euler_rate_matrix(ang(t)), 0.0, 1e-3)
    np.testing.assert_allclose(euler_rate_matrix_derivative(ang(0.0), rate(0.0)), fd,
                               rtol=0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(ANGLE, ANGLE, ANGLE), de=st.tuples(RATE, RATE, RATE),
       dde=st.tuples(RATE, RATE, RATE))
def test_eq35_alpha_matches_finite_difference_of_omega(e, de, dde):
    ang, rate, acc = euler_path(e, de, dde)

    def omega(t):   # from the product rule on Rz Ry Rx, independent of T0
        rot, drot, _ = euler_product_derivatives(ang(t), rate(t), acc(t))
        return vee(drot @ rot.T)

    alpha_fd = central_first(omega, 0.0, 1e-3)
    alpha = angular_acceleration_from_euler(ang(0.0), rate(0.0), acc(0.0))
    np.testing.assert_allclose(alpha, alpha_fd, rtol=0, atol=1e-8)
    _, alpha_exact = omega_alpha_from_rotation_derivatives(
        *euler_product_derivatives(ang(0.0), rate(0.0), acc(0.0)))
    np.testing.assert_allclose(alpha, alpha_exact, rtol=0, atol=1e-12)
    np.testing.assert_allclose(euler_accelerations_from_angular(ang(0.0), rate(0.0), alpha),
                               acc(0.0), rtol=0, atol=1e-9)


def test_euler_rate_maps_accept_batches():
    e = np.array([[0.1, 0.2, 0.3], [-0.4, 0.5, -0.6]])
    batch = euler_rate_matrix(e)
    assert batch.shape == (2, 3, 3)
    np.testing.assert_allclose(batch[1], euler_rate_matrix(e[1]))
    np.testing.assert_allclose(inverse_euler_rate_matrix(e) @ batch, np.broadcast_to(
        np.eye(3), (2, 3, 3)), atol=1e-12)


@pytest.mark.parametrize('pitch', [np.pi / 2, -np.pi / 2])
def test_inverse_euler_rate_map_raises_gimbal_lock_error(pitch):
    with pytest.raises(GimbalLockError, match='pitch'):
        inverse_euler_rate_matrix([0.1, pitch, 0.2])
    with pytest.raises(GimbalLockError):
        euler_rates_from_angular_velocity([0.0, pitch, 0.0], [0.0, 0.0, 0.1])
    with pytest.raises(GimbalLockError):
        euler_accelerations_from_angular([0.0, pitch, 0.0], [0, 0, 0], [0.0, 0.0, 0.1])
    assert issubclass(GimbalLockError, ValueError)


def test_gimbal_lock_in_one_sample_of_a_batch_raises():
    with pytest.raises(GimbalLockError):
        inverse_euler_rate_matrix([[0.0, 0.1, 0.0], [0.0, np.pi / 2, 0.0]])


@settings(max_examples=40, deadline=None)
@given(axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       angle=st.floats(-3.1, 3.1))
def test_quaternion_is_axis_angle_and_round_trips(axis, angle):
    axis = np.asarray(axis)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    unit = axis / np.linalg.norm(axis)
    q = np.append(unit * np.sin(angle / 2), np.cos(angle / 2))   # (x, y, z, w)
    rot = matrix_from_quaternion(q)
    np.testing.assert_allclose(rot, axis_angle_matrix(unit, angle), atol=1e-12)
    back = quaternion_from_matrix(rot)
    assert back[3] >= 0
    np.testing.assert_allclose(back, q * np.sign(q[3] or 1.0), atol=1e-12)


def test_quaternion_conversion_handles_every_branch_and_batches():
    # Half-turns about x, y, z exercise the non-trace branches of quaternion_from_matrix.
    qs = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0.5, 0.5, 0.5, 0.5],
                   [0, 0, 0, 1]], float)
    rots = matrix_from_quaternion(qs)
    assert rots.shape == (5, 3, 3)
    np.testing.assert_allclose(rots[0], rot_x(np.pi), atol=1e-15)
    np.testing.assert_allclose(rots[1], rot_y(np.pi), atol=1e-15)
    np.testing.assert_allclose(rots[2], rot_z(np.pi), atol=1e-15)
    np.testing.assert_allclose(matrix_from_quaternion(quaternion_from_matrix(rots)), rots,
                               atol=1e-14)


def test_check_quaternion_normalises_nearly_unit_quaternion():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q *= (1 + 5e-4) / np.linalg.norm(q)
    unit = check_quaternion(q)
    assert abs(np.linalg.norm(unit) - 1.0) < 1e-15
    np.testing.assert_allclose(unit, q / np.linalg.norm(q), rtol=1e-15)
    rot = matrix_from_quaternion(q)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-14)


@pytest.mark.parametrize('q, message', [
    ([0.0, 0.0, 0.0, 0.0], 'zero'),
    ([np.nan, 0.0, 0.0, 1.0], 'non-finite'),
    ([0.0, 0.0, np.inf, 1.0], 'non-finite'),
    ([0.0, 0.0, 0.0, 1.5], 'norm 1.5 is not 1'),
    ([0.0, 0.0, 0.0], r'shape \(\.\.\., 4\)'),
])
def test_check_quaternion_refuses_with_clear_message(q, message):
    with pytest.raises(QuaternionError, match=message):
        check_quaternion(q)
    with pytest.raises(QuaternionError, match=message):
        matrix_from_quaternion(q)


def test_skew_is_cross_product():
    w, x = np.array([0.3, -1.2, 2.0]), np.array([-0.5, 0.7, 0.1])
    np.testing.assert_allclose(skew(w) @ x, np.cross(w, x), atol=1e-15)


@pytest.mark.parametrize('norm', [1.0010000001, 1.0 + 1.001e-3, 1.0 - 1.0000001e-3, 2.0])
def test_quaternion_refusal_shows_numbers_that_differ_from_the_tolerance(norm):
    with pytest.raises(QuaternionError) as info:
        check_quaternion([0.0, 0.0, 0.0, norm])
    message = str(info.value)
    error, tolerance = re.search(r'\|norm - 1\| = (\S+) > tolerance (\S+)\)', message).groups()
    assert error != tolerance
    assert float(error) > float(tolerance) == 1e-3
    assert float(error) == pytest.approx(abs(norm - 1.0), rel=1e-6)
