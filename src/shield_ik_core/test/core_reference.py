"""Independent references for the core tests: hand-written rotations, analytic paths, stencils.

Nothing here calls the library's rotation or kinematics code, so a test that compares the library
with these helpers compares two independent computations.
"""

import io
import sys

import numpy as np


def rot_x(angle):
    """Elementary rotation about x (rad), written out by hand."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle):
    """Elementary rotation about y (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle):
    """Elementary rotation about z (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hat(w):
    """Cross-product matrix of a 3-vector."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(m):
    """Inverse of :func:`hat` for the skew part of ``m``."""
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


E_X, E_Y, E_Z = np.eye(3)


def motion(v=None, w=None, a=None, alpha=None):
    """Keyword arguments of ``solve`` for a twist (v, omega) and accel (a, alpha), in order."""
    return {'velocity': v, 'angular_velocity': w, 'acceleration': a, 'angular_acceleration': alpha}


def euler_product_derivatives(e, de, dde):
    """R = Rz(yaw) Ry(pitch) Rx(roll) and its first two time derivatives by the product rule.

    Each factor F = exp(theta [k]x) has dF/dt = theta' [k]x F and
    d2F/dt2 = (theta'' [k]x + theta'^2 [k]x^2) F. No Euler-rate map is involved.
    """
    roll, pitch, yaw = e
    factors = []
    for angle, rate, accel, axis, rot in ((yaw, de[2], dde[2], E_Z, rot_z),
                                          (pitch, de[1], dde[1], E_Y, rot_y),
                                          (roll, de[0], dde[0], E_X, rot_x)):
        k = hat(axis)
        f = rot(angle)
        factors.append((f, rate * k @ f, (accel * k + rate * rate * k @ k) @ f))
    (a, da, dda), (b, db, ddb), (c, dc, ddc) = factors
    rot = a @ b @ c
    drot = da @ b @ c + a @ db @ c + a @ b @ dc
    ddrot = (dda @ b @ c + a @ ddb @ c + a @ b @ ddc
             + 2.0 * (da @ db @ c + da @ b @ dc + a @ db @ dc))
    return rot, drot, ddrot


def omega_alpha_from_rotation_derivatives(rot, drot, ddrot):
    """Ring-frame omega = vee(dR R^T) (Eq. 14) and alpha = vee(ddR R^T + dR dR^T)."""
    return vee(drot @ rot.T), vee(ddrot @ rot.T + drot @ drot.T)


class SmoothPath:
    """P(t) and Euler angles e(t) as sums of sinusoids, with exact derivatives.

    ``x(t) = c0 + c1 t + sum_j A_j sin(f_j t + phi_j)`` per component.
    """

    def __init__(self, rng, position0, position_scale, angle_scale, linear_speed):
        self.p0 = np.asarray(position0, float)
        self.p1 = linear_speed * rng.uniform(-1.0, 1.0, 3)
        self.pa = position_scale * rng.uniform(-1.0, 1.0, (2, 3))
        self.pf = rng.uniform(0.5, 2.0, (2, 3))
        self.pp = rng.uniform(0.0, 2 * np.pi, (2, 3))
        self.e0 = angle_scale * rng.uniform(-1.0, 1.0, 3)
        self.ea = angle_scale * rng.uniform(-1.0, 1.0, (2, 3))
        self.ef = rng.uniform(0.5, 2.0, (2, 3))
        self.ep = rng.uniform(0.0, 2 * np.pi, (2, 3))

    @staticmethod
    def _eval(t, c0, c1, amp, freq, phase):
        arg = freq * t + phase
        value = c0 + c1 * t + np.sum(amp * np.sin(arg), axis=0)
        rate = c1 + np.sum(amp * freq * np.cos(arg), axis=0)
        accel = -np.sum(amp * freq ** 2 * np.sin(arg), axis=0)
        return value, rate, accel

    def position(self, t):
        """(P, v, a) at time t (m, m/s, m/s^2)."""
        return self._eval(t, self.p0, self.p1, self.pa, self.pf, self.pp)

    def euler(self, t):
        """(e, de/dt, d2e/dt2) as (roll, pitch, yaw) arrays (rad, rad/s, rad/s^2)."""
        return self._eval(t, self.e0, 0.0, self.ea, self.ef, self.ep)

    def rotation(self, t):
        """R(t) from the hand-written elementary rotations."""
        e = self.euler(t)[0]
        return rot_z(e[2]) @ rot_y(e[1]) @ rot_x(e[0])

    def twist_accel(self, t):
        """(P, R, v, omega, a, alpha) at t, omega and alpha from the product rule (Eq. 14)."""
        p, v, a = self.position(t)
        rot, drot, ddrot = euler_product_derivatives(*self.euler(t))
        w, alpha = omega_alpha_from_rotation_derivatives(rot, drot, ddrot)
        return p, rot, v, w, a, alpha


def central_first(f, t, h):
    """Fourth-order central difference of f at t."""
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


def central_second(f, t, h):
    """Fourth-order central second difference of f at t."""
    return ((-f(t - 2 * h) + 16 * f(t - h) - 30 * f(t) + 16 * f(t + h) - f(t + 2 * h))
            / (12 * h * h))


def axis_angle_matrix(axis, angle):
    """Rodrigues' formula written out, for a unit axis."""
    k = hat(np.asarray(axis, float) / np.linalg.norm(axis))
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def stroke_reference(ring_points, shield_points, closed_lengths, position, rotation):
    """Eq. 8 one cylinder at a time with plain Python vectors: |P + R B_i - A_i| - L_i."""
    out = []
    for a, b, length in zip(ring_points, shield_points, closed_lengths):
        d = np.asarray(position) + np.asarray(rotation) @ b - a
        out.append(float(np.sqrt(d @ d)) - length)
    return np.array(out)


def uneven_layout(seed=7, n=9):
    """An irregular explicit layout: uneven clock angles, different radii, axial offsets.

    Returns ``(ring_points, shield_points, closed_lengths)``, shapes (n, 3), (n, 3), (n,).
    """
    rng = np.random.default_rng(seed)
    beta = 2 * np.pi * np.arange(n) / n + rng.uniform(-0.2, 0.2, n)
    ring = np.stack([rng.uniform(-0.1, 0.1, n), 2.5 * np.sin(beta), 2.5 * np.cos(beta)], 1)
    shield = np.stack([rng.uniform(-0.1, 0.1, n), 2.3 * np.sin(beta + 0.05),
                       2.3 * np.cos(beta + 0.05)], 1)
    return ring, shield, rng.uniform(2.0, 2.6, n)


def run_cli(argv):
    """Run the ``shield-ik`` CLI in-process; returns (exit code, stdout, stderr)."""
    from shield_ik_core.cli import main
    out, err = io.StringIO(), io.StringIO()
    old = sys.stderr
    sys.stderr = err
    try:
        code = main(argv, out)
    finally:
        sys.stderr = old
    return code, out.getvalue(), err.getvalue()
