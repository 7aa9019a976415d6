"""Target motion helpers: rotation exponential/log, extrapolation, and twists from sampled poses.

Used by the node (extrapolating the latest target to each tick's time, deriving a twist from
successive poses) and by the CLI's batch mode (derivatives of a sampled trajectory). All vectors
are in the ring frame {A}.
"""

from dataclasses import dataclass

import math
import sys

import numpy as np

from .rotations import skew

__all__ = ['Target', 'rotation_exp', 'rotation_exp_one', 'rotation_log', 'extrapolate',
           'extrapolate_one', 'twist_from_poses', 'derivatives_from_samples']

_FLOAT_MAX = sys.float_info.max


@dataclass(frozen=True)
class Target:
    """A target motion at one instant: pose, twist and accel of {B} in {A} (SI units).

    Every field is an ndarray, shape (3,) (the rotation (3, 3)), expressed in the ring frame
    {A}; :func:`~shield_ik_core.solve` takes a Target as it is (``solve(machine, target)``).

    Attributes
    ----------
    position : ndarray, shape (3,)
        P, the shield origin in {A} (m).
    rotation : ndarray, shape (3, 3)
        ``R = ring_R_shield`` (a rotation matrix, not a quaternion).
    velocity, angular_velocity : ndarray, shape (3,)
        v = dP/dt (m/s) and omega (rad/s) of {B} relative to {A}, in {A}.
    acceleration, angular_acceleration : ndarray, shape (3,)
        a (m/s^2) and alpha = d(omega)/dt (rad/s^2), in {A}.
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray


def rotation_exp(rotation_vector):
    """Rodrigues' formula: the rotation matrix of a rotation vector.

    Parameters
    ----------
    rotation_vector : array-like, shape (3,) or (..., 3)
        theta = angle * unit axis (rad), in the frame the rotation acts in.

    Returns
    -------
    ndarray, shape (3, 3) or (..., 3, 3)
        ``Exp([theta]x)``. Never raises: a vector of any finite magnitude gives a rotation
        (the angle taken modulo 2 pi), a non-finite one a matrix of NaN.
    """
    th = np.asarray(rotation_vector, dtype=float)
    if th.shape == (3,):
        return rotation_exp_one(*th.tolist())
    with np.errstate(all='ignore'):             # non-finite vectors: NaN, set below
        angle = np.linalg.norm(th, axis=-1)[..., None, None]
        # Beyond ~1e154 the norm overflows: the angle from the vector scaled by its largest
        # component, and the unit axis in [x] (as in the one-vector path).
        huge = ~(angle <= _FLOAT_MAX) & np.isfinite(th).all(axis=-1)[..., None, None]
        if huge.any():
            scale = np.max(np.abs(th), axis=-1)[..., None]
            unit = th / np.where(scale > 0.0, scale, 1.0)
            big = (scale * np.linalg.norm(unit, axis=-1, keepdims=True))[..., None]
            angle = np.where(huge, big, angle)
            th = np.where(huge[..., 0], unit / np.linalg.norm(unit, axis=-1, keepdims=True), th)
        k = skew(th)
        small = angle < 1e-8
        safe = np.where(small, 1.0, angle)
        # Series for small angles keeps full precision (sin x / x, (1 - cos x) / x^2).
        a = np.where(small, 1.0 - angle ** 2 / 6.0, np.sin(safe) / safe)
        b = np.where(small, 0.5 - angle ** 2 / 24.0, (1.0 - np.cos(safe)) / safe ** 2)
        a = np.where(huge, np.sin(safe), a)
        b = np.where(huge, 1.0 - np.cos(safe), b)
        out = np.eye(3) + a * k + b * (k @ k)
    out[~np.isfinite(angle[..., 0, 0])] = np.nan
    return out


def rotation_exp_one(x, y, z):
    """:func:`rotation_exp` of one rotation vector given as three floats.

    In Python floats, cheaper than numpy's per-call cost: the node's per-tick extrapolation.

    Parameters
    ----------
    x, y, z : float
        The rotation vector theta = angle * unit axis (rad).

    Returns
    -------
    ndarray, shape (3, 3)
        The rotation matrix; all NaN for a non-finite vector.
    """
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-16:
        a, b = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0
    elif angle2 <= _FLOAT_MAX:
        angle = math.sqrt(angle2)
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
    else:
        # |theta| beyond ~1e154 (its square overflows), or non-finite: the unit axis form.
        angle = math.hypot(x, y, z)
        if not angle < math.inf:            # inf or NaN: math.sin would raise; no rotation
            return np.full((3, 3), math.nan)
        x, y, z = x / angle, y / angle, z / angle
        a, b = math.sin(angle), 1.0 - math.cos(angle)
    # I + a [x] + b [x]^2, with [x]^2 = x x^T - |x|^2 I.
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)]])


def rotation_log(rotation):
    """Rotation vector of a rotation matrix, the inverse of :func:`rotation_exp`.

    At an angle of pi the sign of the vector is arbitrary (both are the same rotation).

    Parameters
    ----------
    rotation : array-like, shape (..., 3, 3)
        A rotation matrix.

    Returns
    -------
    ndarray, shape (..., 3)
        theta = angle * unit axis (rad), with angle in [0, pi].
    """
    m = np.asarray(rotation, dtype=float)
    cos = (np.trace(m, axis1=-2, axis2=-1) - 1.0) / 2.0
    vee = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1]], axis=-1)
    sin = 0.5 * np.linalg.norm(vee, axis=-1)
    angle = np.arctan2(sin, cos)           # accurate at every angle, unlike arccos near 0 and pi
    small = angle < 1e-6
    # sin = 0 only at angle 0 (small) or exactly pi (replaced below): no division by zero.
    safe = np.where(small | (sin == 0.0), 1.0, sin)
    scale = np.where(small, 0.5 + angle ** 2 / 12.0, angle / (2.0 * safe))
    out = vee * scale[..., None]
    near_pi = cos < -0.9
    if np.any(near_pi):
        # vee ~ 2 sin(angle) k loses the axis near pi; take it from the symmetric part instead:
        # (R + R^T) / 2 - cos I = (1 - cos) k k^T.
        sym = 0.5 * (m + np.swapaxes(m, -1, -2)) - cos[..., None, None] * np.eye(3)
        col = np.argmax(np.diagonal(sym, axis1=-2, axis2=-1), axis=-1)
        axis = np.take_along_axis(sym, col[..., None, None], axis=-1)[..., 0]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.sum(axis * vee, axis=-1) < 0, -1.0, 1.0)
        out = np.where(near_pi[..., None], axis * (sign * angle)[..., None], out)
    return out


def extrapolate(target, dt):
    """The target ``dt`` seconds later, assuming constant linear and angular acceleration.

    Position: ``P + v dt + a dt^2 / 2``; velocity ``v + a dt``. Attitude: ``Exp(omega dt +
    alpha dt^2 / 2) R`` (second order in dt, exact for constant omega), ``omega + alpha dt``.
    The accelerations are held.

    Parameters
    ----------
    target : Target
        Pose, twist and accel in the ring frame {A} (SI units); fields of shape (3,) (the
        rotation (3, 3)), or (N, 3) and (N, 3, 3) for N targets.
    dt : float
        Time ahead (s), finite.

    Returns
    -------
    Target
        The extrapolated target, in {A}. Never raises and never warns: where the inputs are so
        large that a result overflows, that field is inf or NaN (the rotation all NaN when its
        increment is not finite), and :func:`~shield_ik_core.solve` reports the target as
        infeasible with an input violation.
    """
    p, v, a = target.position, target.velocity, target.acceleration
    w, alpha = target.angular_velocity, target.angular_acceleration
    if p.shape == v.shape == a.shape == w.shape == alpha.shape == (3,):
        position, rotation, velocity, angular_velocity, _, _ = extrapolate_one(target, dt)
        return Target(position=np.array(position), rotation=rotation,
                      velocity=np.array(velocity), angular_velocity=np.array(angular_velocity),
                      acceleration=a, angular_acceleration=alpha)
    half = 0.5 * dt * dt
    with np.errstate(all='ignore'):         # overflow gives inf or NaN, as above
        return Target(
            position=p + v * dt + a * half,
            rotation=rotation_exp(w * dt + alpha * half) @ target.rotation,
            velocity=v + a * dt,
            angular_velocity=w + alpha * dt,
            acceleration=a, angular_acceleration=alpha)


def extrapolate_one(target, dt):
    """:func:`extrapolate` of one target (fields of shape (3,)), in Python floats.

    The arithmetic :func:`extrapolate` itself wraps in arrays, for a caller that goes on in
    floats (:func:`~shield_ik_core.solve_ahead`, the node's per-tick solve): cheaper than
    numpy's per-call cost, and float arithmetic overflows to inf without a warning.

    Parameters
    ----------
    target : Target
        One target: every field of shape (3,) (the rotation (3, 3)).
    dt : float
        Time ahead (s), finite.

    Returns
    -------
    position, rotation, velocity, angular_velocity, acceleration, angular_acceleration
        Tuples of three floats; the rotation an ndarray (3, 3). The accelerations are the
        target's, held.
    """
    half = 0.5 * dt * dt
    (px, py, pz), (vx, vy, vz) = target.position.tolist(), target.velocity.tolist()
    (ax, ay, az), (wx, wy, wz) = target.acceleration.tolist(), target.angular_velocity.tolist()
    bx, by, bz = target.angular_acceleration.tolist()
    increment = rotation_exp_one(wx * dt + bx * half, wy * dt + by * half, wz * dt + bz * half)
    return ((px + vx * dt + ax * half, py + vy * dt + ay * half, pz + vz * dt + az * half),
            increment @ target.rotation,
            (vx + ax * dt, vy + ay * dt, vz + az * dt),
            (wx + bx * dt, wy + by * dt, wz + bz * dt),
            (ax, ay, az), (bx, by, bz))


def twist_from_poses(position0, rotation0, position1, rotation1, dt):
    """Backward difference of two poses ``dt`` apart: the twist in {A} at the second pose.

    ``omega = Log(R1 R0^T) / dt`` is the constant ring-frame angular velocity taking R0 to R1.

    Parameters
    ----------
    position0, position1 : array-like, shape (3,) or (..., 3)
        Shield origin in the ring frame {A} at the two instants (m).
    rotation0, rotation1 : array-like, shape (3, 3) or (..., 3, 3)
        ``ring_R_shield`` at the two instants.
    dt : float
        Time between them (s), > 0.

    Returns
    -------
    v : ndarray, shape (..., 3)
        (P1 - P0) / dt (m/s), in {A}.
    omega : ndarray, shape (..., 3)
        Angular velocity (rad/s), in {A}.

    Raises
    ------
    ValueError
        If ``dt`` is not positive.
    """
    if not dt > 0:
        raise ValueError(f'poses must be at increasing times, got dt = {dt!r} s')
    v = (np.asarray(position1, float) - np.asarray(position0, float)) / dt
    w = rotation_log(np.asarray(rotation1, float) @ np.swapaxes(np.asarray(rotation0, float),
                                                                -1, -2)) / dt
    return v, w


def derivatives_from_samples(times, positions, rotations):
    """Twist and accel of a sampled trajectory by finite differences (for files without them).

    Velocities: central differences of position and of the attitude increment
    (``Log(R_{k+1} R_{k-1}^T) / (t_{k+1} - t_{k-1})``), second-order one-sided at the ends.
    Accelerations directly from the samples: the three-point second difference inside, a
    four-point one-sided one at the two ends. Attitude: the second derivative at t_k of
    ``phi_j = Log(R_j R_k^T)`` (``phi_k = 0``), which is alpha_k since
    ``omega = phi' + phi x phi' / 2 + ...``. Everything is second-order accurate for uniform
    sampling; with only 3 samples the end accelerations are first order.

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s), strictly increasing, N >= 3.
    positions : array-like, shape (N, 3)
        Shield origin in the ring frame {A} (m).
    rotations : array-like, shape (N, 3, 3)
        ``ring_R_shield``.

    Returns
    -------
    v, omega, a, alpha : ndarray, shape (N, 3)
        Velocity (m/s), angular velocity (rad/s), acceleration (m/s^2) and angular acceleration
        (rad/s^2), all in {A}.

    Raises
    ------
    ValueError
        Fewer than 3 samples, or times that do not increase.
    """
    t = np.asarray(times, dtype=float)
    p = np.asarray(positions, dtype=float)
    r = np.asarray(rotations, dtype=float)
    if t.ndim != 1 or len(t) < 3:
        raise ValueError(f'need at least 3 samples to derive twist and accel, got {len(t)}')
    if not np.all(np.diff(t) > 0):
        raise ValueError('sample times must be strictly increasing')
    count = len(t)
    v = np.gradient(p, t, axis=0, edge_order=2)
    # Angular velocity: the rotation between neighbours, divided by their time gap.
    w = np.empty_like(p)
    w[1:-1] = rotation_log(r[2:] @ np.swapaxes(r[:-2], -1, -2)) / (t[2:] - t[:-2])[:, None]
    w[0] = _one_sided(rotation_log(r[1] @ r[0].T), rotation_log(r[2] @ r[0].T),
                      t[1] - t[0], t[2] - t[1])
    w[-1] = -_one_sided(rotation_log(r[-2] @ r[-1].T), rotation_log(r[-3] @ r[-1].T),
                        t[-1] - t[-2], t[-2] - t[-3])
    # Stencils (sample indices) for the second derivatives: neighbours inside, the first or
    # last four samples (three if that is all there is) at the ends.
    ends = min(count, 4)
    inner = np.arange(1, count - 1)[:, None] + [-1, 0, 1]               # (N - 2, 3)
    weights = _second_derivative_weights(t[inner] - t[1:-1, None])
    a = np.empty_like(p)
    alpha = np.empty_like(p)
    a[1:-1] = np.einsum('kj,kjc->kc', weights, p[inner])
    # phi at k +- 1 relative to R_k (phi_k = 0 drops out).
    after = rotation_log(r[2:] @ np.swapaxes(r[1:-1], -1, -2))
    before = rotation_log(r[:-2] @ np.swapaxes(r[1:-1], -1, -2))
    alpha[1:-1] = weights[:, 0, None] * before + weights[:, 2, None] * after
    for k, idx in ((0, np.arange(ends)), (count - 1, np.arange(count - ends, count))):
        wk = _second_derivative_weights((t[idx] - t[k])[None, :])[0]
        a[k] = wk @ p[idx]
        phi = rotation_log(r[idx] @ r[k].T)
        phi[idx == k] = 0.0
        alpha[k] = wk @ phi
    return v, w, a, alpha


def _second_derivative_weights(offsets):
    """Weights c_j with sum_j c_j f(tau_j) = f''(0), exact for polynomials of degree < M.

    offsets : (K, M) sample times tau_j relative to the point, M >= 3 distinct values.
    """
    offsets = np.asarray(offsets, float)
    m = offsets.shape[-1]
    # In units of the widest offset, so the Vandermonde system stays well conditioned:
    # sum_j c_j x_j^i = (d/dx)^2 x^i at 0 = 2 for i = 2, else 0.
    scale = np.max(np.abs(offsets), axis=-1, keepdims=True)
    x = offsets / scale
    powers = x[..., None, :] ** np.arange(m)[:, None]                    # (K, M, M)
    rhs = np.zeros(offsets.shape[:-1] + (m, 1))
    rhs[..., 2, 0] = 2.0
    return np.linalg.solve(powers, rhs)[..., 0] / scale ** 2


def _one_sided(f1, f2, h1, h2):
    """Second-order derivative at 0 of f with f(0) = 0, f(h1) = f1, f(h1 + h2) = f2."""
    h12 = h1 + h2
    return (f1 * h12 * h12 - f2 * h1 * h1) / (h1 * h12 * h2)
