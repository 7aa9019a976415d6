"""Rotations: quaternions (ROS order), Z-Y-X Euler angles and the paper's Euler-rate maps.

Conventions (see docs/conventions.md):

* ``R = ring_R_shield`` rotates shield-frame vectors into the ring frame (active, right-handed).
* Quaternions are in ROS order ``(x, y, z, w)``.
* Euler angles are the paper's Z-Y-X angles (Eq. 2): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
  Arrays of Euler angles are ordered ``(roll, pitch, yaw)`` = the paper's ``(psi, theta, phi)``.
* Angular velocity ``omega`` and acceleration ``alpha`` are expressed in the ring frame {A}.

All functions accept a leading batch dimension where the docstring says ``shape (..., k)``.
"""

import math

import numpy as np

__all__ = [
    'GimbalLockError',
    'QuaternionError',
    'check_quaternion',
    'matrix_from_quaternion',
    'quaternion_from_matrix',
    'matrix_from_euler_zyx',
    'euler_zyx_from_matrix',
    'euler_rate_matrix',
    'inverse_euler_rate_matrix',
    'euler_rate_matrix_derivative',
    'angular_velocity_from_euler_rates',
    'euler_rates_from_angular_velocity',
    'angular_acceleration_from_euler',
    'euler_accelerations_from_angular',
    'skew',
]

#: A quaternion whose norm differs from 1 by at most this much is normalised silently.
QUATERNION_NORM_TOLERANCE = 1e-3

#: |cos(pitch)| below this is treated as gimbal lock by the Euler-rate maps.
GIMBAL_LOCK_COS_TOLERANCE = 1e-9


class QuaternionError(ValueError):
    """A quaternion that is zero, non-finite or too far from unit norm to be a rotation."""


class GimbalLockError(ValueError):
    """The Z-Y-X Euler-rate map is singular: cos(pitch) = 0 (Eq. 31 divides by it)."""


def check_quaternion(quaternion, tolerance=QUATERNION_NORM_TOLERANCE):
    """Return the unit quaternion ``(x, y, z, w)``, normalising one that is nearly unit.

    Parameters
    ----------
    quaternion : array-like, shape (..., 4)
        ROS order ``(x, y, z, w)``.
    tolerance : float
        Largest accepted ``| |q| - 1 |``.

    Returns
    -------
    ndarray, shape (..., 4)
        ``q / |q|``, in the same order (x, y, z, w).

    Raises
    ------
    QuaternionError
        If any entry is non-finite, the norm is zero, or ``| |q| - 1 | > tolerance``.
    """
    q = np.asarray(quaternion, dtype=float)
    if q.shape[-1:] != (4,):
        raise QuaternionError(f'quaternion must have shape (..., 4) in (x, y, z, w) order, '
                              f'got shape {q.shape}')
    if not np.all(np.isfinite(q)):
        raise QuaternionError(f'quaternion has non-finite entries: {q.tolist()}')
    norm = np.linalg.norm(q, axis=-1)
    if np.any(norm == 0.0):
        raise QuaternionError('quaternion is zero; a rotation needs |q| = 1')
    error = np.abs(norm - 1.0)
    if np.any(error > tolerance):
        worst = float(np.atleast_1d(norm)[np.argmax(np.atleast_1d(error))])
        shown, limit = _distinct(abs(worst - 1.0), float(tolerance))
        raise QuaternionError(f'quaternion norm {_digits(worst, len(shown) + 3)} is not 1 '
                              f'(|norm - 1| = {shown} > tolerance {limit})')
    return q / norm[..., None]


def _distinct(a, b):
    """``a`` and ``b`` as short strings with enough digits that they differ (if they do)."""
    for digits in range(3, 18):
        x, y = f'{a:.{digits}g}', f'{b:.{digits}g}'
        if x != y:
            return x, y
    return repr(a), repr(b)


def _digits(value, digits):
    """``value`` with at least 6 and at most 17 significant digits."""
    return f'{value:.{min(max(digits, 6), 17)}g}'


def matrix_from_quaternion(quaternion, tolerance=QUATERNION_NORM_TOLERANCE):
    """Rotation matrix of a quaternion in ROS order.

    Parameters
    ----------
    quaternion : array-like, shape (..., 4)
        ``(x, y, z, w)`` of ``ring_R_shield`` (or of any active rotation).
    tolerance : float
        Largest accepted ``| |q| - 1 |``; within it the quaternion is normalised.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The rotation matrix R, so that a vector v of {B} is ``R @ v`` in {A}.

    Raises
    ------
    QuaternionError
        As :func:`check_quaternion`.
    """
    x, y, z, w = np.moveaxis(check_quaternion(quaternion, tolerance), -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack([
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def quaternion_from_matrix(rotation):
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix.

    Uses the numerically stable branch (largest diagonal term) per matrix.

    Parameters
    ----------
    rotation : array-like, shape (..., 3, 3)
        A rotation matrix (not checked).

    Returns
    -------
    ndarray, shape (..., 4)
        ROS order ``(x, y, z, w)``, unit norm, ``w >= 0`` (q and -q are the same rotation).

    Raises
    ------
    ValueError
        For a shape other than (..., 3, 3).
    """
    m = np.asarray(rotation, dtype=float)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f'rotation must have shape (..., 3, 3), got {m.shape}')
    batch = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    q = np.empty((m.shape[0], 4))
    for k, r in enumerate(m):
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r.tolist()
        tr = m00 + m11 + m22
        if tr > 0:
            s = 2.0 * math.sqrt(tr + 1.0)
            q[k] = [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, s / 4]
        elif m00 > m11 and m00 > m22:
            s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
            q[k] = [s / 4, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
        elif m11 > m22:
            s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
            q[k] = [(m01 + m10) / s, s / 4, (m12 + m21) / s, (m02 - m20) / s]
        else:
            s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
            q[k] = [(m02 + m20) / s, (m12 + m21) / s, s / 4, (m10 - m01) / s]
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(batch + (4,))


def matrix_from_euler_zyx(roll, pitch, yaw):
    """The paper's Z-Y-X rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (Eq. 2).

    Parameters
    ----------
    roll, pitch, yaw : array-like, broadcastable shapes
        Angles (rad). Positive pitch turns the nose down, positive yaw turns it left.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``ring_R_shield``, with ``...`` the broadcast shape of the angles.
    """
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                             for a in (roll, pitch, yaw)))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    m = np.stack([
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    ], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def euler_zyx_from_matrix(rotation):
    """Z-Y-X angles of a rotation matrix, the inverse of :func:`matrix_from_euler_zyx`.

    Pitch is in [-pi/2, pi/2]. At gimbal lock (cos(pitch) = 0) roll is set to 0 and the whole
    rotation about z is given to yaw.

    Parameters
    ----------
    rotation : array-like, shape (..., 3, 3)
        ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``(roll, pitch, yaw)`` (rad).
    """
    m = np.asarray(rotation, dtype=float)
    pitch = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    yaw = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    locked = np.hypot(m[..., 0, 0], m[..., 1, 0]) < GIMBAL_LOCK_COS_TOLERANCE
    if np.any(locked):
        roll = np.where(locked, 0.0, roll)
        yaw = np.where(locked, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), yaw)
    return np.stack([roll, pitch, yaw], axis=-1)


def _split_angles(euler):
    e = np.asarray(euler, dtype=float)
    if e.shape[-1:] != (3,):
        raise ValueError('Euler angles must have shape (..., 3) as (roll, pitch, yaw), '
                         f'got {e.shape}')
    return e[..., 0], e[..., 1], e[..., 2]


def euler_rate_matrix(euler):
    """T0 of Eq. 29: ``omega = T0 @ (roll_rate, pitch_rate, yaw_rate)``.

    Only pitch and yaw enter; T0 exists everywhere but is singular at cos(pitch) = 0.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        T0, mapping Euler-angle rates (rad/s) to the ring-frame angular velocity omega (rad/s).
    """
    _, pitch, yaw = _split_angles(euler)
    cp, sp, cy, sy = np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(cp), np.ones_like(cp)
    m = np.stack([cy * cp, -sy, zero,
                  sy * cp, cy, zero,
                  -sp, zero, one], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def _check_gimbal(pitch):
    cp = np.cos(pitch)
    if np.any(np.abs(cp) < GIMBAL_LOCK_COS_TOLERANCE):
        bad = float(np.atleast_1d(pitch)[np.argmin(np.abs(np.atleast_1d(cp)))])
        raise GimbalLockError(f'Euler-rate map is singular at pitch = {math.degrees(bad):.6g} deg '
                              f'(cos(pitch) = 0, gimbal lock of the Z-Y-X angles)')
    return cp


def inverse_euler_rate_matrix(euler):
    """T0^-1 of Eq. 31: ``(roll_rate, pitch_rate, yaw_rate) = T0^-1 @ omega``.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        T0^-1, mapping the ring-frame omega (rad/s) to Euler-angle rates (rad/s).

    Raises
    ------
    GimbalLockError
        If cos(pitch) = 0.
    """
    _, pitch, yaw = _split_angles(euler)
    cp = _check_gimbal(pitch)
    sp, cy, sy = np.sin(pitch), np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(cp), np.ones_like(cp)
    tp = sp / cp
    m = np.stack([cy / cp, sy / cp, zero,
                  -sy, cy, zero,
                  cy * tp, sy * tp, one], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def euler_rate_matrix_derivative(euler, euler_rates):
    """dT0/dt of Eq. 36, from the angles and their rates.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.
    euler_rates : array-like, shape (..., 3)
        Their time derivatives (roll_rate, pitch_rate, yaw_rate) (rad/s).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        dT0/dt (1/s).
    """
    _, pitch, yaw = _split_angles(euler)
    _, dpitch, dyaw = _split_angles(euler_rates)
    cp, sp, cy, sy = np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    zero = np.zeros_like(cp * dpitch)
    m = np.stack([-dyaw * sy * cp - dpitch * cy * sp, -dyaw * cy, zero,
                  dyaw * cy * cp - dpitch * sy * sp, -dyaw * sy, zero,
                  -dpitch * cp, zero, zero], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def angular_velocity_from_euler_rates(euler, euler_rates):
    """Eq. 28: the ring-frame angular velocity from Z-Y-X angles and their rates.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.
    euler_rates : array-like, shape (..., 3)
        Their time derivatives (roll_rate, pitch_rate, yaw_rate) (rad/s).

    Returns
    -------
    ndarray, shape (..., 3)
        omega = T0 @ rates (rad/s), in {A}. Not the vector of Euler rates itself.
    """
    return np.einsum('...ij,...j->...i', euler_rate_matrix(euler), np.asarray(euler_rates, float))


def euler_rates_from_angular_velocity(euler, omega):
    """Eq. 30: Z-Y-X angle rates from the ring-frame angular velocity.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.
    omega : array-like, shape (..., 3)
        Angular velocity of {B} relative to {A}, in {A} (rad/s).

    Returns
    -------
    ndarray, shape (..., 3)
        ``(roll_rate, pitch_rate, yaw_rate)`` = T0^-1 @ omega (rad/s).

    Raises
    ------
    GimbalLockError
        At cos(pitch) = 0.
    """
    return np.einsum('...ij,...j->...i', inverse_euler_rate_matrix(euler),
                     np.asarray(omega, float))


def angular_acceleration_from_euler(euler, euler_rates, euler_accelerations):
    """Eq. 35: ring-frame ``alpha = dT0/dt @ rates + T0 @ accelerations``.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.
    euler_rates : array-like, shape (..., 3)
        Their time derivatives (roll_rate, pitch_rate, yaw_rate) (rad/s).
    euler_accelerations : array-like, shape (..., 3)
        Second derivatives of (roll, pitch, yaw) (rad/s^2).

    Returns
    -------
    ndarray, shape (..., 3)
        alpha = d(omega)/dt in {A} (rad/s^2).
    """
    rates = np.asarray(euler_rates, float)
    return (np.einsum('...ij,...j->...i', euler_rate_matrix_derivative(euler, rates), rates)
            + np.einsum('...ij,...j->...i', euler_rate_matrix(euler),
                        np.asarray(euler_accelerations, float)))


def euler_accelerations_from_angular(euler, euler_rates, alpha):
    """Eq. 35 solved for the Euler accelerations: ``T0^-1 (alpha - dT0/dt @ rates)``.

    Parameters
    ----------
    euler : array-like, shape (..., 3)
        Z-Y-X angles (roll, pitch, yaw) (rad); only pitch and yaw enter.
    euler_rates : array-like, shape (..., 3)
        Their time derivatives (roll_rate, pitch_rate, yaw_rate) (rad/s).
    alpha : array-like, shape (..., 3)
        Angular acceleration in {A} (rad/s^2).

    Returns
    -------
    ndarray, shape (..., 3)
        Second derivatives of (roll, pitch, yaw) (rad/s^2).

    Raises
    ------
    GimbalLockError
        At cos(pitch) = 0.
    """
    rates = np.asarray(euler_rates, float)
    rhs = np.asarray(alpha, float) - np.einsum(
        '...ij,...j->...i', euler_rate_matrix_derivative(euler, rates), rates)
    return np.einsum('...ij,...j->...i', inverse_euler_rate_matrix(euler), rhs)


def skew(vector):
    """The cross-product matrix ``[w]x`` of Eq. 26: ``skew(w) @ v = w x v``.

    Parameters
    ----------
    vector : array-like, shape (..., 3)
        w, any unit.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The skew-symmetric matrix of each vector.
    """
    w = np.asarray(vector, dtype=float)
    # Filled in place: cheaper than stacking nine arrays (rotation_exp runs every node tick).
    m = np.zeros(w.shape[:-1] + (3, 3))
    m[..., 0, 1], m[..., 0, 2], m[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    m[..., 1, 0], m[..., 2, 0], m[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return m
