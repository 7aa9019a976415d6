"""Reference target trajectories: the paper's Eq. 37 run and a harder steering manoeuvre.

Each returns a :class:`Trajectory` of mutually consistent pose, twist and accel samples in the
ring frame {A}, built from Z-Y-X Euler angles and their analytic derivatives through the
Euler-rate maps (Eq. 28, 35), so that omega and alpha are exact, not finite differences.
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from .config import default_machine
from .motion import derivatives_from_samples, Target
from .rotations import (angular_acceleration_from_euler, angular_velocity_from_euler_rates,
                        euler_zyx_from_matrix, matrix_from_euler_zyx)

__all__ = ['Trajectory', 'from_euler', 'trajectory_from_samples', 'paper_trajectory',
           'steering_manoeuvre', 'PAPER_DURATION_S', 'PAPER_ATTITUDE_DEG']

#: Duration of the paper's run (Sec. 4.2 (f)).
PAPER_DURATION_S = 50.0
#: ASSUMED final attitude of the Eq. 37 run: the axis turns toward the chord of the path,
#: atan(0.025 / 1.5) up (negative pitch) and to the left (positive yaw). Fig. 6 is not in the text.
PAPER_ATTITUDE_DEG = math.degrees(math.atan2(0.025, 1.5))


@dataclass(frozen=True)
class Trajectory:
    """Samples of a target motion in the ring frame {A}, SI units.

    Attributes
    ----------
    times : ndarray, shape (N,)
        Sample times (s), increasing.
    positions : ndarray, shape (N, 3)
        Absolute shield-origin positions P in {A} (m), the start pose included.
    rotations : ndarray, shape (N, 3, 3)
        ``ring_R_shield``.
    velocities, angular_velocities : ndarray, shape (N, 3)
        v (m/s) and omega (rad/s) in {A}.
    accelerations, angular_accelerations : ndarray, shape (N, 3)
        a (m/s^2) and alpha (rad/s^2) in {A}.
    euler : ndarray, shape (N, 3)
        Z-Y-X angles (roll, pitch, yaw) in rad, for plotting.
    """

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    accelerations: np.ndarray
    angular_accelerations: np.ndarray
    euler: np.ndarray

    def solve(self, machine):
        """Inverse kinematics at every sample (one vectorised call).

        Parameters
        ----------
        machine : Machine

        Returns
        -------
        IKSolution
            Arrays of shape (N, n): one row per sample.
        """
        from .kinematics import solve
        return solve(machine, self.positions, self.rotations, velocity=self.velocities,
                     angular_velocity=self.angular_velocities, acceleration=self.accelerations,
                     angular_acceleration=self.angular_accelerations)

    def target(self, k):
        """The sample ``k`` as a :class:`~shield_ik_core.Target` (what the node holds).

        Parameters
        ----------
        k : int
            Sample index.

        Returns
        -------
        Target
            Pose, twist and accel of sample k in {A}: arrays (3,), the rotation (3, 3).
        """
        return Target(self.positions[k], self.rotations[k], self.velocities[k],
                      self.angular_velocities[k], self.accelerations[k],
                      self.angular_accelerations[k])


@functools.lru_cache(maxsize=1)
def _default_retracted_position():
    return tuple(default_machine().retracted_position().tolist())


def _start(start_position, machine, function):
    """The start position (3,): given, the machine's retracted one, or the default machine's."""
    if start_position is not None:
        if machine is not None:
            raise TypeError(f'{function}() takes start_position or machine, not both')
        return np.asarray(start_position, float)
    if machine is not None:
        return machine.retracted_position()
    return np.array(_default_retracted_position())


def from_euler(times, start_position, position, velocity, acceleration, euler, euler_rates,
               euler_accels):
    """Trajectory from relative position and Euler-angle profiles with their derivatives.

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s).
    start_position : array-like, shape (3,)
        Added to ``position`` (m, ring frame {A}).
    position, velocity, acceleration : array-like, shape (N, 3)
        Position relative to the start (m) and its first two derivatives (m/s, m/s^2), in {A}.
    euler, euler_rates, euler_accels : array-like, shape (N, 3)
        Z-Y-X angles (roll, pitch, yaw) (rad) and their first two time derivatives (rad/s,
        rad/s^2), mapped to omega and alpha by Eq. 28 and 35.

    Returns
    -------
    Trajectory
    """
    euler = np.asarray(euler, float)
    return Trajectory(
        times=np.asarray(times, float),
        positions=np.asarray(start_position, float) + np.asarray(position, float),
        rotations=matrix_from_euler_zyx(euler[:, 0], euler[:, 1], euler[:, 2]),
        velocities=np.asarray(velocity, float),
        angular_velocities=angular_velocity_from_euler_rates(euler, euler_rates),
        accelerations=np.asarray(acceleration, float),
        angular_accelerations=angular_acceleration_from_euler(euler, euler_rates, euler_accels),
        euler=euler)


def trajectory_from_samples(times, positions, rotations, twist=None, accel=None):
    """Trajectory of sampled poses, with the missing twist and accel derived from the poses.

    The one rule every tool uses for a file without twist or accel columns (``shield-ik
    batch``, ``fake_guidance``): what is given is kept; what is missing comes from
    :func:`~shield_ik_core.derivatives_from_samples`, second-order finite differences of the
    poses. Accelerations are derived from the poses even when the twist is given, so that they
    are the same whether or not a file carries its twist.

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s), strictly increasing; N >= 3 when something must be derived.
    positions : array-like, shape (N, 3)
        Shield origin in the ring frame {A} (m).
    rotations : array-like, shape (N, 3, 3)
        ``ring_R_shield``.
    twist : array-like, shape (N, 6), optional
        ``(v, omega)`` in {A} (m/s, rad/s).
    accel : array-like, shape (N, 6), optional
        ``(a, alpha)`` in {A} (m/s^2, rad/s^2).

    Returns
    -------
    Trajectory
        ``euler`` from the rotations (:func:`~shield_ik_core.euler_zyx_from_matrix`).

    Raises
    ------
    ValueError
        From :func:`~shield_ik_core.derivatives_from_samples`: fewer than 3 samples, or
        times that do not increase, when something must be derived.
    """
    times = np.asarray(times, float)
    positions = np.asarray(positions, float)
    rotations = np.asarray(rotations, float)
    if twist is None or accel is None:
        v, w, a, alpha = derivatives_from_samples(times, positions, rotations)
        if twist is not None:
            v, w = np.asarray(twist, float)[:, :3], np.asarray(twist, float)[:, 3:]
    else:
        twist, accel = np.asarray(twist, float), np.asarray(accel, float)
        v, w, a, alpha = twist[:, :3], twist[:, 3:], accel[:, :3], accel[:, 3:]
    return Trajectory(times, positions, rotations, v, w, a, alpha,
                      euler_zyx_from_matrix(rotations))


def paper_trajectory(times, start_position=None,
                     attitude_deg=(0.0, -PAPER_ATTITUDE_DEG, PAPER_ATTITUDE_DEG), *, machine=None):
    """The paper's validation run (Eq. 37) with the stated attitude assumption.

    Position relative to the start: ``x = 1.5 sin(pi t / 100)``, ``y = z = 0.025 sin(pi t /
    100)`` (m). Attitude (ASSUMPTION): ``(roll, pitch, yaw) = attitude_deg * sin(pi t / 100)``,
    by default 0, -0.955 and +0.955 deg at 50 s: the machine axis turns up and to the left in
    proportion to the advance. The paper's run is 0 <= t <= 50 s (:data:`PAPER_DURATION_S`).

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s).
    start_position : array-like, shape (3,), optional
        Shield origin at t = 0 in the ring frame {A} (m). Default: the retracted position of
        ``machine``, or of :func:`~shield_ik_core.default_machine` (the paper's machine), where
        the run is feasible at every sample.
    attitude_deg : (float, float, float)
        (roll, pitch, yaw) at t = 50 s (deg).
    machine : Machine, optional, keyword-only
        Start at its retracted position; not together with ``start_position``.

    Returns
    -------
    Trajectory
        Exact twist and accel (Eq. 28, 35), all in {A}.
    """
    start_position = _start(start_position, machine, 'paper_trajectory')
    t = np.asarray(times, dtype=float)
    w = math.pi / 100.0
    s, c = np.sin(w * t), np.cos(w * t)
    profile = np.array([1.5, 0.025, 0.025])
    att = np.radians(np.asarray(attitude_deg, float))
    return from_euler(t, start_position, s[:, None] * profile, w * c[:, None] * profile,
                      -w * w * s[:, None] * profile, s[:, None] * att, w * c[:, None] * att,
                      -w * w * s[:, None] * att)


def steering_manoeuvre(times, start_position=None, advance_m_s=0.02, pitch_amplitude_deg=1.5,
                       yaw_amplitude_deg=1.5, period_s=30.0, *, machine=None):
    """A harder run: steady advance with pitch and yaw weaving at visible rates.

    Meant for 0 <= t <= 60 s from 0.5 m of stroke (``start_position`` + 0.5 m along x); with the
    defaults it stays inside the default machine's stroke, speed and acceleration limits.

    ``x = advance t``, ``pitch = A_p sin(2 pi t / T)``, ``yaw = A_y sin(4 pi t / T)``,
    ``roll = 0.2 deg sin(2 pi t / T)``, and the small lateral drift the attitude implies
    (``y = 0.02 (1 - cos(2 pi t / T))``, ``z = -0.01 sin(4 pi t / T)`` m).

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s).
    start_position : array-like, shape (3,), optional
        Retracted position the run starts 0.5 m ahead of, in the ring frame {A} (m). Default:
        that of ``machine``, or of :func:`~shield_ik_core.default_machine`.
    advance_m_s : float
        Advance speed along x (m/s).
    pitch_amplitude_deg, yaw_amplitude_deg : float
        Amplitudes A_p, A_y (deg).
    period_s : float
        T (s).
    machine : Machine, optional, keyword-only
        Start from its retracted position; not together with ``start_position``.

    Returns
    -------
    Trajectory
        Exact twist and accel (Eq. 28, 35), all in {A}.
    """
    start_position = _start(start_position, machine, 'steering_manoeuvre')
    t = np.asarray(times, dtype=float)
    w1 = 2.0 * math.pi / period_s
    w2 = 2.0 * w1
    zeros = np.zeros_like(t)
    pos = np.stack([advance_m_s * t, 0.02 * (1 - np.cos(w1 * t)), -0.01 * np.sin(w2 * t)], 1)
    vel = np.stack([np.full_like(t, advance_m_s), 0.02 * w1 * np.sin(w1 * t),
                    -0.01 * w2 * np.cos(w2 * t)], 1)
    acc = np.stack([zeros, 0.02 * w1 ** 2 * np.cos(w1 * t), 0.01 * w2 ** 2 * np.sin(w2 * t)], 1)
    ar, ap, ay = (math.radians(x) for x in (0.2, pitch_amplitude_deg, yaw_amplitude_deg))
    eul = np.stack([ar * np.sin(w1 * t), ap * np.sin(w1 * t), ay * np.sin(w2 * t)], 1)
    rates = np.stack([ar * w1 * np.cos(w1 * t), ap * w1 * np.cos(w1 * t),
                      ay * w2 * np.cos(w2 * t)], 1)
    accs = np.stack([-ar * w1 ** 2 * np.sin(w1 * t), -ap * w1 ** 2 * np.sin(w1 * t),
                     -ay * w2 ** 2 * np.sin(w2 * t)], 1)
    start = start_position + np.array([0.5, 0.0, 0.0])
    return from_euler(t, start, pos, vel, acc, eul, rates, accs)
