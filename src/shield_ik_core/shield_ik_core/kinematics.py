"""Exact inverse kinematics of the thrust mechanism: strokes, Jacobian, velocities, accelerations.

Every input and output lives in the ring frame {A} (the paper's convention, Eq. 13-14):

* pose: position ``P`` of the shield origin and rotation ``R = ring_R_shield`` (or a quaternion);
* twist: ``v = dP/dt`` and angular velocity ``omega`` of {B} relative to {A}, expressed in {A};
* accel: ``a = d2P/dt2`` and ``alpha = d(omega)/dt``, expressed in {A}.

One function serves one pose and a whole trajectory: arrays carry an optional leading sample
dimension N (``P`` shape (3,) or (N, 3)). Internally, vectors are laid out as (..., 3, n) so that
every step is one numpy operation over all cylinders (and all samples).
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from .machine import STROKE_TOLERANCE_M
from .rotations import matrix_from_quaternion, QUATERNION_NORM_TOLERANCE

__all__ = ['STROKE_TOLERANCE_M', 'IKSolution', 'Violation', 'solve', 'paper_stroke_accelerations', 'strokes',
           'as_rotation', 'ring_from_shield', 'LIMITS']


#: Limit names used in :class:`Violation`.
LIMITS = ('stroke_min', 'stroke_max', 'speed', 'acceleration', 'ring_sway', 'shield_sway',
          'condition')


@dataclass(frozen=True)
class Violation:
    """One broken limit: which cylinder (1-based, None for the whole mechanism), by how much."""

    limit: str
    cylinder: int
    value: float
    bound: float
    sample: int = None

    @property
    def excess(self):
        """How far ``value`` lies beyond ``bound`` (positive), in the limit's unit."""
        return abs(self.value - self.bound)

    def __str__(self):
        unit = {'speed': 'm/s', 'acceleration': 'm/s^2', 'ring_sway': 'deg',
                'shield_sway': 'deg', 'condition': ''}.get(self.limit, 'm')
        who = 'mechanism' if self.cylinder is None else f'cylinder {self.cylinder}'
        at = '' if self.sample is None else f' at sample {self.sample}'
        return (f'{who}: {self.limit} {self.value:.6g} {unit} beyond {self.bound:.6g} {unit} '
                f'by {self.excess:.3g}{at}').replace('  ', ' ')


def as_rotation(orientation, tolerance=QUATERNION_NORM_TOLERANCE):
    """Rotation matrix from a matrix (..., 3, 3) or a quaternion (..., 4) in ROS order."""
    o = np.asarray(orientation, dtype=float)
    if o.shape[-1:] == (4,):
        return matrix_from_quaternion(o, tolerance)
    if o.shape[-2:] == (3, 3):
        if not np.all(np.isfinite(o)):
            raise ValueError('rotation matrix has non-finite entries')
        return o
    raise ValueError(f'orientation must be a quaternion (..., 4) or a matrix (..., 3, 3), '
                     f'got shape {o.shape}')


def ring_from_shield(rotation, vector):
    """Express a shield-frame ({B}) vector in the ring frame: ``R @ vector``, shape (..., 3)."""
    return np.einsum('...ij,...j->...i', np.asarray(rotation, float), np.asarray(vector, float))


def _vec(value, batch, name):
    if value is None:
        return np.zeros(batch + (3,))
    arr = np.asarray(value, dtype=float)
    if arr.shape[-1:] != (3,):
        raise ValueError(f'{name} must have shape (..., 3), got {arr.shape}')
    return arr


def _dot3(x, y):
    """Sum over the component axis (-2) of two (..., 3, n) arrays."""
    return x[..., 0, :] * y[..., 0, :] + x[..., 1, :] * y[..., 1, :] + x[..., 2, :] * y[..., 2, :]


def _skew(w):
    """[w]x for w shape (..., 3) -> (..., 3, 3), Eq. 26."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def strokes(machine, position, orientation):
    """Strokes only (Eq. 8), shape (n,) or (N, n) (m)."""
    rotation = as_rotation(orientation)
    d = (rotation @ machine._derived['shield_T']
         + (np.asarray(position, float)[..., :, None] - machine._derived['ring_T']))
    return np.sqrt(_dot3(d, d)) - machine.closed_lengths


@dataclass(eq=False)
class IKSolution:
    """Inverse kinematics at one pose (arrays (n, ...)) or N poses (arrays (N, n, ...)).

    Attributes
    ----------
    strokes, velocities, accelerations : ndarray, shape (..., n)
        Stroke l_i (m, Eq. 8), stroke velocity (m/s, Eq. 20) and exact stroke acceleration
        (m/s^2, see :func:`solve`).
    jacobian : ndarray, shape (..., n, 6)
        Rows ``[u_i^T, (R B_i x u_i)^T]`` (Eq. 19, 22), acting on ``[v; omega]``.
    unit_vectors : ndarray, shape (..., n, 3)
        u_i, from ring point toward shield point, in {A}.
    lengths : ndarray, shape (..., n)
        Hinge-to-hinge distance q_i = L_i + l_i (m).
    ring_sway_deg, shield_sway_deg : ndarray, shape (..., n)
        Angle of u_i to the ring axis at A_i, and to the shield axis at B_i (deg).
    group_mean_strokes, group_mean_velocities : ndarray, shape (..., G)
        Means over each pressure zone, in ``group_names`` order.
    steering_condition : ndarray, shape (...)
        Condition number of the steering Jacobian (advance, pitch and yaw columns, the pitch and
        yaw ones divided by the mean shield-point radius so the number is dimensionless).
    feasible : bool or ndarray of bool, shape (N,)
        True where no limit is broken. Details in :attr:`violations`.
    """

    machine: object
    strokes: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    jacobian: np.ndarray
    unit_vectors: np.ndarray
    lengths: np.ndarray
    ring_sway_deg: np.ndarray
    shield_sway_deg: np.ndarray
    group_mean_strokes: np.ndarray
    group_mean_velocities: np.ndarray
    steering_condition: np.ndarray
    feasible: object
    _cos_ring: np.ndarray = None
    _cos_shield: np.ndarray = None

    @property
    def group_names(self):
        """Names of the columns of the group means."""
        return self.machine.group_names

    @functools.cached_property
    def violations(self):
        """Every broken limit as a list of :class:`Violation`, in cylinder order."""
        return _violations(self)

    def to_dict(self):
        """JSON-ready summary of a single-pose solution (lists in cylinder order)."""
        return {
            'cylinder_names': self.machine.cylinder_names,
            'strokes': self.strokes.tolist(),
            'velocities': self.velocities.tolist(),
            'accelerations': self.accelerations.tolist(),
            'lengths': self.lengths.tolist(),
            'ring_sway_deg': self.ring_sway_deg.tolist(),
            'shield_sway_deg': self.shield_sway_deg.tolist(),
            'groups': {name: {'members': self.machine.groups[name],
                              'mean_stroke': float(self.group_mean_strokes[..., g]),
                              'mean_velocity': float(self.group_mean_velocities[..., g])}
                       for g, name in enumerate(self.group_names)},
            'steering_condition': float(self.steering_condition),
            'feasible': bool(self.feasible),
            'violations': [{'limit': v.limit, 'cylinder': v.cylinder, 'value': v.value,
                            'bound': v.bound, 'excess': v.excess, 'text': str(v)}
                           for v in self.violations],
        }


def _kinematics(machine, position, rotation, v, w, a, alpha):
    """The shared core: returns a dict of (..., 3, n) and (..., n) arrays."""
    der = machine._derived
    r = rotation @ der['shield_T']                                 # R B_i, (..., 3, n)
    d = r + (position[..., :, None] - der['ring_T'])               # Eq. 5-7: P + R B_i - A_i
    q = np.sqrt(_dot3(d, d))                                       # |d_i| = L + l_i (Eq. 8, 10)
    u = d / q[..., None, :]                                        # unit vectors (Eq. 7)
    # r x u, one row per component (Eq. 19).
    rxu = np.stack([r[..., 1, :] * u[..., 2, :] - r[..., 2, :] * u[..., 1, :],
                    r[..., 2, :] * u[..., 0, :] - r[..., 0, :] * u[..., 2, :],
                    r[..., 0, :] * u[..., 1, :] - r[..., 1, :] * u[..., 0, :]], axis=-2)
    jt = np.concatenate([u, rxu], axis=-2)                         # J^T, (..., 6, n) (Eq. 22)
    xdot = np.concatenate([v, w], axis=-1)
    ldot = (xdot[..., None, :] @ jt)[..., 0, :]                    # Eq. 20
    # Exact acceleration (DESIGN.md): with b_i = v + omega x r_i the velocity of B_i,
    # q lddot = |b|^2 - ldot^2 + d . (a + alpha x r + omega x (omega x r)).
    sw = _skew(w)
    b = sw @ r + v[..., :, None]
    acc_matrix = _skew(alpha) + sw @ sw
    acc = acc_matrix @ r + a[..., :, None]
    lddot = (_dot3(b, b) - ldot * ldot + _dot3(d, acc)) / q
    return r, d, q, u, rxu, jt, ldot, lddot


def solve(machine, position, orientation, velocity=None, angular_velocity=None,
          acceleration=None, angular_acceleration=None, *,
          quaternion_tolerance=QUATERNION_NORM_TOLERANCE):
    """Inverse kinematics at one pose or along a trajectory, all in the ring frame {A}.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,) or (N, 3)
        P, the shield origin in {A} (m).
    orientation : array-like, shape (..., 4) or (..., 3, 3)
        ``ring_R_shield`` as a quaternion (x, y, z, w) or a rotation matrix.
    velocity, angular_velocity : array-like, shape (..., 3), optional
        v (m/s) and omega (rad/s) in {A}; zero when omitted.
    acceleration, angular_acceleration : array-like, shape (..., 3), optional
        a (m/s^2) and alpha (rad/s^2) in {A}; zero when omitted.

    Returns
    -------
    IKSolution

    Notes
    -----
    Stroke accelerations use the exact form, with ``d_i = P + R B_i - A_i``, ``q_i = |d_i|`` and
    ``r_i = R B_i``::

        lddot_i = (|v + omega x r_i|^2 - ldot_i^2 + d_i . (a + alpha x r_i
                   + omega x (omega x r_i))) / q_i

    which is d/dt of Eq. 20 including the swing of u_i. The paper's Eq. 32/34 form is
    :func:`paper_stroke_accelerations`.

    Examples
    --------
    >>> from shield_ik_core import default_machine, solve
    >>> m = default_machine()
    >>> s = solve(m, m.retracted_position() + [0.5, 0, 0], [0, 0, 0, 1], velocity=[0.05, 0, 0])
    >>> round(float(s.strokes[0]), 6), round(float(s.velocities[0]), 6), bool(s.feasible)
    (0.5, 0.05, True)
    """
    position = np.asarray(position, dtype=float)
    if position.shape[-1:] != (3,):
        raise ValueError(f'position must have shape (..., 3), got {position.shape}')
    rotation = as_rotation(orientation, quaternion_tolerance)
    batch = position.shape[:-1]
    v = _vec(velocity, batch, 'velocity')
    w = _vec(angular_velocity, batch, 'angular_velocity')
    a = _vec(acceleration, batch, 'acceleration')
    alpha = _vec(angular_acceleration, batch, 'angular_acceleration')
    r, d, q, u, rxu, jt, ldot, lddot = _kinematics(machine, position, rotation, v, w, a, alpha)

    der = machine._derived
    l = q - machine.closed_lengths
    cos_ring = u[..., 0, :]                                        # u . x_A
    cos_shield = _dot3(rotation[..., :, 0:1], u)                   # u . (R x_B)
    # Steering Jacobian: the advance, pitch and yaw columns (lateral shift and roll are
    # constrained by the soil, not by the cylinders, and are near-singular by design).
    length = der['steering_length']
    js = np.stack([u[..., 0, :], rxu[..., 1, :] / length, rxu[..., 2, :] / length], axis=-2)
    eig = np.linalg.eigvalsh(js @ np.swapaxes(js, -1, -2))
    with np.errstate(divide='ignore', invalid='ignore'):
        condition = np.sqrt(eig[..., 2] / eig[..., 0])
    condition = np.where(eig[..., 0] > 0, condition, np.inf)
    # Written as "all within" so that NaN anywhere counts as a violation.
    cos_sway = der['cos_sway']
    ok = ((l >= der['stroke_lo']) & (l <= der['stroke_hi'])
          & (np.abs(ldot) <= der['vmax']) & (np.abs(lddot) <= der['amax'])
          & (cos_ring >= cos_sway) & (cos_shield >= cos_sway))
    max_cond = machine.max_condition_number
    feasible = np.all(ok, axis=-1) & ((condition <= max_cond) if max_cond else np.isfinite(condition))
    if feasible.ndim == 0:
        feasible = bool(feasible)
    gmt = der['group_matrix_T']
    return IKSolution(
        machine=machine, strokes=l, velocities=ldot, accelerations=lddot,
        jacobian=np.swapaxes(jt, -1, -2), unit_vectors=np.swapaxes(u, -1, -2), lengths=q,
        ring_sway_deg=np.degrees(np.arccos(np.clip(cos_ring, -1.0, 1.0))),
        shield_sway_deg=np.degrees(np.arccos(np.clip(cos_shield, -1.0, 1.0))),
        group_mean_strokes=l @ gmt, group_mean_velocities=ldot @ gmt,
        steering_condition=condition, feasible=feasible,
        _cos_ring=cos_ring, _cos_shield=cos_shield)


def paper_stroke_accelerations(machine, position, orientation, velocity=None,
                               angular_velocity=None, acceleration=None,
                               angular_acceleration=None):
    """The paper's stroke accelerations, Eq. 32 with its Eq. 34 Jacobian rate, for comparison.

    Eq. 34 differentiates J as if u_i rotated with the shield (du_i/dt = omega x u_i), which drops
    the cylinder's own swing. It equals the exact form only when that holds, e.g. for pure
    advance along parallel cylinders. Shapes as in :func:`solve`.
    """
    position = np.asarray(position, dtype=float)
    rotation = as_rotation(orientation)
    batch = position.shape[:-1]
    v = _vec(velocity, batch, 'velocity')
    w = _vec(angular_velocity, batch, 'angular_velocity')
    a = _vec(acceleration, batch, 'acceleration')
    alpha = _vec(angular_acceleration, batch, 'angular_acceleration')
    _, _, _, u, rxu, jt, _, _ = _kinematics(machine, position, rotation, v, w, a, alpha)
    sw = _skew(w)
    jdot_t = np.concatenate([sw @ u, sw @ rxu], axis=-2)           # Eq. 34, transposed
    xdot = np.concatenate([v, w], axis=-1)
    xddot = np.concatenate([a, alpha], axis=-1)
    return (xdot[..., None, :] @ jdot_t)[..., 0, :] + (xddot[..., None, :] @ jt)[..., 0, :]


def _violations(sol):
    """Build the list of violations (slow path, only called when someone asks)."""
    m = sol.machine
    der = m._derived
    l = np.atleast_2d(sol.strokes)
    single = np.ndim(sol.strokes) == 1
    rows = {
        'stroke_min': (l, m.stroke_min, lambda x, b: x >= der['stroke_lo']),
        'stroke_max': (l, m.stroke_max, lambda x, b: x <= der['stroke_hi']),
        'speed': (np.atleast_2d(sol.velocities), der['vmax'], lambda x, b: np.abs(x) <= b),
        'acceleration': (np.atleast_2d(sol.accelerations), der['amax'],
                         lambda x, b: np.abs(x) <= b),
    }
    out = []
    sway = m.max_sway_angle_deg
    if sway is not None:
        rows['ring_sway'] = (np.atleast_2d(sol.ring_sway_deg), sway,
                             lambda x, b: np.atleast_2d(sol._cos_ring) >= der['cos_sway'])
        rows['shield_sway'] = (np.atleast_2d(sol.shield_sway_deg), sway,
                               lambda x, b: np.atleast_2d(sol._cos_shield) >= der['cos_sway'])
    masks = {}
    for limit, (values, bound, within) in rows.items():
        masks[limit] = (values, np.broadcast_to(bound, values.shape), ~within(values, bound))
    for k in range(l.shape[0]):
        for i in range(l.shape[1]):
            for limit, (values, bound, bad) in masks.items():
                if bad[k, i]:
                    value = float(values[k, i])
                    b = float(bound[k, i])
                    if limit in ('speed', 'acceleration') and value < 0:
                        b = -b
                    out.append(Violation(limit, i + 1, value, b, None if single else k))
        cond = float(np.atleast_1d(sol.steering_condition)[k])
        limit_c = m.max_condition_number
        if not math.isfinite(cond) or (limit_c and cond > limit_c):
            out.append(Violation('condition', None, cond, limit_c or math.inf,
                                 None if single else k))
    return out
