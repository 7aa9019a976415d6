"""Exact inverse kinematics of the thrust mechanism: strokes, Jacobian, velocities, accelerations.

Every input and output lives in the ring frame {A} (the paper's convention, Eq. 13-14):

* pose: position ``P`` of the shield origin and rotation ``R = ring_R_shield`` (or a quaternion);
* twist: ``v = dP/dt`` and angular velocity ``omega`` of {B} relative to {A}, expressed in {A};
* accel: ``a = d2P/dt2`` and ``alpha = d(omega)/dt``, expressed in {A}.

One function serves one pose and a whole trajectory: arrays carry an optional leading sample
dimension N (``P`` shape (3,) or (N, 3)).

How it is computed (both paths give the same numbers to rounding):

* one pose: everything that is linear in the hinge points is one small matrix product. The
  rows ``d = P + R B - A``, ``r = R B``, ``b = v + omega x r`` and
  ``e = a + alpha x r + omega x (omega x r)`` are ``K @ [B; 1; A]`` with K (44, 7) gathered from
  about 40 numbers of the pose; one elementwise product and one summing matrix then give every
  dot and cross product of them, and one division by q gives all per-cylinder results in a
  (10, n) block. About twenty numpy calls in all, so numpy's per-call overhead stays small.
* N poses: the same quantities, written out per component over (n, chunk) arrays (numpy's inner
  loops run along the poses), in chunks of poses small enough to stay in cache.

Feasibility is computed with every solution; the sway angles, group means and the list of
violations are computed when first read. The steering condition number uses the closed-form
eigenvalues of the 3x3 Gram matrix: relative accuracy about 1e-8 (worst near a double
eigenvalue), far finer than any condition limit.
"""

from dataclasses import dataclass
import functools
import math
from typing import Optional

import numpy as np

from .machine import RATE_TOLERANCE, STROKE_TOLERANCE_M
from .motion import extrapolate, extrapolate_one, Target
from .rotations import check_quaternion, matrix_from_quaternion, QUATERNION_NORM_TOLERANCE

__all__ = ['STROKE_TOLERANCE_M', 'RATE_TOLERANCE', 'ROTATION_TOLERANCE', 'IKSolution',
           'Violation', 'solve', 'solve_ahead', 'paper_stroke_accelerations', 'strokes',
           'tail_gaps', 'as_rotation', 'ring_from_shield', 'rotation_entries', 'LIMITS',
           'INPUT_LIMIT', 'MAX_INPUT_MAGNITUDE']


#: Limit names used in :class:`Violation` (besides :data:`INPUT_LIMIT`): the per-cylinder ones
#: in the order they are reported for a cylinder, then the mechanism-wide 'condition'.
LIMITS = ('stroke_min', 'stroke_max', 'speed', 'acceleration', 'ring_sway', 'shield_sway',
          'tail_gap', 'condition')
#: Limit name of a :class:`Violation` for an input that is non-finite or out of range.
INPUT_LIMIT = 'input'
#: Largest magnitude of any input component (m, m/s, rad/s, m/s^2, rad/s^2) that ``solve``
#: computes with: far beyond any real motion, and small enough that no product overflows. A
#: larger or non-finite component makes the pose infeasible with an :data:`INPUT_LIMIT`
#: violation; the other results may then be inf or NaN.
MAX_INPUT_MAGNITUDE = 1e50
# Input names, in the order of the rows of the batch path's pose array (after the rotation).
_INPUT_NAMES = ('position', 'velocity', 'angular_velocity', 'acceleration',
                'angular_acceleration')

# Rows of the per-cylinder result block, shape (..., _ROWS, n): u (3), R B x u (3), cos of the
# shield sway, q, stroke velocity, stroke acceleration, and the squared distances (m^2) of the
# cylinder's ring surface point from the shield axis at the ring's front face and at the tail
# station (the tail gap is R_s minus the root of the larger). u_x is the cos of the ring sway
# (when every shoe bears on a face normal to x; see Machine.ring_axes).
_ROWS = 12
_COS_RING, _COS_SHIELD, _LENGTH, _VELOCITY, _ACCELERATION = 0, 6, 7, 8, 9
_GAP_FACE, _GAP_TAIL = 10, 11
#: Poses per chunk in the batch path (temporaries of (n, chunk) floats stay in cache).
_CHUNK = 512
#: Largest accepted max |R^T R - I| of a rotation matrix given as input.
ROTATION_TOLERANCE = 1e-6
# Added to every q^2 (m^2): below one ulp of any real length, it keeps q > 0 when a ring and
# a shield point coincide, so no division by zero (the stroke is then -L, infeasible).
_TINY_Q2 = 1e-200
# The single-pose path takes inputs with sum of squares below this; larger ones (whose
# products could overflow) and non-finite ones go to the batch path, which handles them.
_SINGLE_MAX_SQUARES = MAX_INPUT_MAGNITUDE ** 2


@dataclass(frozen=True)
class Violation:
    """One broken limit: which cylinder (1-based, None for the whole mechanism), by how much.

    Attributes
    ----------
    limit : str
        One of :data:`LIMITS`, or :data:`INPUT_LIMIT` for an input that is non-finite or
        larger than :data:`MAX_INPUT_MAGNITUDE`.
    cylinder : int or None
        1-based cylinder; None for the mechanism (condition number, inputs).
    value, bound : float
        The value and the limit it breaks, in the limit's unit (m, m/s, m/s^2, deg, or
        dimensionless for the condition number). Below ``-limit``, bound is ``-limit``. For
        'tail_gap': the gap Delta r_i (m) and ``min_tail_gap_m``. For an input: its largest
        absolute component (NaN if any is NaN) and :data:`MAX_INPUT_MAGNITUDE`.
    sample : int or None
        Index of the pose in a batch (flattened); None for a single pose.
    quantity : str or None
        For an input violation, which input: 'position', 'orientation', 'velocity',
        'angular_velocity', 'acceleration' or 'angular_acceleration'.
    """

    limit: str
    cylinder: Optional[int]
    value: float
    bound: float
    sample: Optional[int] = None
    quantity: Optional[str] = None

    @property
    def excess(self):
        """How far ``value`` lies beyond ``bound`` (positive), in the limit's unit.

        inf when the value is not finite (NaN: undefined, e.g. from a NaN input; or infinite),
        since no finite margin would make it acceptable.
        """
        if not math.isfinite(self.value):
            return math.inf
        return abs(self.value - self.bound)

    def __str__(self):
        at = '' if self.sample is None else f' at sample {self.sample}'
        if self.limit == INPUT_LIMIT:
            what = ('is non-finite' if not math.isfinite(self.value)
                    else f'is out of range (|x| <= {self.bound:.6g})')
            return f'mechanism: input {self.quantity} {self.value:.6g} {what}{at}'
        unit = {'speed': 'm/s', 'acceleration': 'm/s^2', 'ring_sway': 'deg',
                'shield_sway': 'deg', 'tail_gap': 'm', 'condition': ''}.get(self.limit, 'm')
        who = 'mechanism' if self.cylinder is None else f'cylinder {self.cylinder}'
        return (f'{who}: {self.limit} {self.value:.6g} {unit} beyond {self.bound:.6g} {unit} '
                f'by {self.excess:.3g}{at}').replace('  ', ' ')


def _check_rotation_matrices(o):
    """Raise ValueError unless every (3, 3) in ``o`` is a rotation (orthonormal, det +1)."""
    if not np.all(np.isfinite(o)):
        raise ValueError('rotation matrix has non-finite entries')
    if o.size == 0:
        return
    # Screen as in rotation_entries: rows 0 and 1 orthonormal, row 2 their cross product.
    r0, r1, r2 = o[..., 0, :], o[..., 1, :], o[..., 2, :]
    residual = (np.square(np.sum(r0 * r0, axis=-1) - 1.0) + np.square(np.sum(r1 * r1, axis=-1)
                - 1.0) + np.square(np.sum(r0 * r1, axis=-1))
                + np.sum(np.square(np.cross(r0, r1) - r2), axis=-1))
    if np.all(residual <= 1e-16):
        return
    gram = np.swapaxes(o, -1, -2) @ o
    error = float(np.max(np.abs(gram - np.eye(3))))
    if not error <= ROTATION_TOLERANCE:
        raise ValueError(f'rotation matrix is not orthonormal: max |R^T R - I| = {error:.3g} > '
                         f'{ROTATION_TOLERANCE:g}')
    det = np.linalg.det(o)
    if np.any(det < 0):
        raise ValueError(f'rotation matrix is a reflection (det = {float(np.min(det)):.6g}), '
                         'not a rotation')


def _orientation_shape_error(shape):
    """ValueError for an orientation of the wrong shape, saying what was expected."""
    hint = ''
    if shape[-2:] == (4, 4):
        hint = ('; a 4x4 homogeneous transform is not an orientation: pass T[..., :3, 3] as the '
                'position and T[..., :3, :3] as the orientation')
    elif shape[-1:] == (3,):
        hint = ('; a 3-vector is not an orientation: convert Euler angles with '
                'matrix_from_euler_zyx, a rotation vector with rotation_exp')
    return ValueError(f'orientation has shape {shape}: expected a quaternion (x, y, z, w) of '
                      f'shape (4,) or (..., 4), or a rotation matrix of shape (3, 3) or '
                      f'(..., 3, 3){hint}')


def as_rotation(orientation, tolerance=QUATERNION_NORM_TOLERANCE):
    """Rotation matrix from a quaternion or a rotation matrix.

    Parameters
    ----------
    orientation : array-like, shape (..., 4) or (..., 3, 3)
        ``ring_R_shield`` as a quaternion in ROS order (x, y, z, w), or a rotation matrix.
    tolerance : float
        Largest accepted ``| |q| - 1 |`` of a quaternion (normalised within it).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The rotation matrix (the input itself when it is one).

    Raises
    ------
    ValueError
        For any other shape; for a matrix that is not orthonormal (max |R^T R - I| above
        :data:`ROTATION_TOLERANCE`), is a reflection (det < 0) or has non-finite entries.
    QuaternionError
        For a quaternion that is zero, non-finite or not unit within ``tolerance``.
    """
    o = np.asarray(orientation, dtype=float)
    if o.shape[-1:] == (4,):
        return matrix_from_quaternion(o, tolerance)
    if o.shape[-2:] == (3, 3):
        _check_rotation_matrices(o)
        return o
    raise _orientation_shape_error(o.shape)


def _rotations(o, position_batch, tolerance):
    """Rotation matrices (..., 3, 3) of the orientations ``o`` for the batch path.

    As :func:`as_rotation`, except that a non-finite orientation is not an error: it becomes a
    NaN matrix, and the pose is then infeasible (an input violation). An orientation of shape
    (..., 4, 4) is read as quaternions only when it has no more batch axes than the position,
    i.e. one quaternion per pose: otherwise it is most likely a homogeneous transform.
    """
    if o.shape[-1:] == (4,) and not (o.shape[-2:] == (4, 4) and o.ndim - 1 > len(position_batch)):
        finite = np.isfinite(o).all(axis=-1)
        if finite.all():
            return matrix_from_quaternion(o, tolerance)
        out = np.full(o.shape[:-1] + (3, 3), np.nan)
        if finite.any():
            out[finite] = matrix_from_quaternion(o[finite], tolerance)
        return out
    if o.shape[-2:] == (3, 3):
        finite = np.isfinite(o).all(axis=(-2, -1))
        _check_rotation_matrices(o if finite.all() else o[finite])
        return o
    raise _orientation_shape_error(o.shape)


def ring_from_shield(rotation, vector):
    """Express a shield-frame ({B}) vector in the ring frame.

    Parameters
    ----------
    rotation : array-like, shape (..., 3, 3)
        ``R = ring_R_shield``.
    vector : array-like, shape (..., 3)
        Components in {B} (any unit).

    Returns
    -------
    ndarray, shape (..., 3)
        ``R @ vector``: the same vector's components in {A}, same unit.
    """
    return np.einsum('...ij,...j->...i', np.asarray(rotation, float), np.asarray(vector, float))


_UNITS = {'position': 'm', 'velocity': 'm/s', 'angular_velocity': 'rad/s',
          'acceleration': 'm/s^2', 'angular_acceleration': 'rad/s^2'}


def _vec(value, name):
    """``value`` as a float array (..., 3); zeros (3,) when None."""
    if value is None:
        return np.zeros(3)
    arr = np.asarray(value, dtype=float)
    if arr.shape[-1:] != (3,):
        raise ValueError(f'{name} has shape {arr.shape}: expected (3,) or (..., 3), in '
                         f'{_UNITS[name]}')
    return arr


def _unpack(position, orientation, twist, function):
    """The arguments of ``function(machine, position, orientation, **twist)`` or of
    ``function(machine, target)``: (position, orientation, twist tuple)."""
    if orientation is not None:
        return position, orientation, twist
    if not isinstance(position, Target):
        raise TypeError(f'{function}() needs an orientation after the position, or a Target '
                        f'in place of both; got a {type(position).__name__} and no '
                        'orientation')
    if any(x is not None for x in twist):
        raise TypeError(f'{function}(machine, target) takes the twist and accel from the '
                        'Target; give either a Target or velocity=... with a position and '
                        'an orientation')
    t = position
    return (t.position, t.rotation, (t.velocity, t.angular_velocity, t.acceleration,
                                     t.angular_acceleration))


def _prepare(position, orientation, twist, tolerance=QUATERNION_NORM_TOLERANCE):
    """Checked float arrays for the batch path: position, rotation, v, omega, a, alpha.

    Raises ValueError naming the input, its shape and what was expected when a shape is wrong
    or the batch shapes do not broadcast to one; non-finite values pass (they give an
    infeasible pose).
    """
    position = np.asarray(position, dtype=float)
    if position.shape[-1:] != (3,):
        raise ValueError(f'position has shape {position.shape}: expected (3,) or (..., 3), '
                         'in m')
    rotation = _rotations(np.asarray(orientation, dtype=float), position.shape[:-1], tolerance)
    vectors = [_vec(x, name) for x, name in zip(twist, _INPUT_NAMES[1:])]
    try:
        np.broadcast_shapes(position.shape[:-1], rotation.shape[:-2],
                            *(x.shape[:-1] for x in vectors))
    except ValueError:
        given = [('position', position.shape), ('orientation', np.shape(orientation))] + [
            (name, np.shape(x)) for x, name in zip(twist, _INPUT_NAMES[1:]) if x is not None]
        raise ValueError('the inputs\' batch shapes do not broadcast to one: '
                         + ', '.join(f'{name} {shape}' for name, shape in given)
                         + '; expected one pose per sample of a common batch shape (N,), or '
                         'a single value for all') from None
    return (position, rotation, *vectors)


def _dot3(x, y):
    """Dot products over the component axis (-2) of two (..., 3, n) arrays, shape (..., n)."""
    return x[..., 0, :] * y[..., 0, :] + x[..., 1, :] * y[..., 1, :] + x[..., 2, :] * y[..., 2, :]


def strokes(machine, position, orientation=None):
    """Strokes only (Eq. 8): the cheapest inverse kinematics, for searches over many poses.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,) or (..., 3), or Target
        P, the shield origin in the ring frame {A} (m); or a :class:`~shield_ik_core.Target`
        (its twist and accel are not needed) with ``orientation`` omitted.
    orientation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ring_R_shield`` as a quaternion (x, y, z, w) or a rotation matrix; batch shapes
        broadcast as in :func:`solve`.

    Returns
    -------
    ndarray, shape (n,) or (..., n)
        Stroke l_i = |P + R B_i - A_i| - L_i of each cylinder (m); NaN for non-finite input.
    """
    position, orientation, _ = _unpack(position, orientation, (), 'strokes')
    position, rotation = _prepare(position, orientation, ())
    with np.errstate(over='ignore', invalid='ignore'):      # non-finite in, non-finite out
        d = (rotation @ machine.derived['shield_T']
             + (position[..., :, None] - machine.derived['ring_T']))
        return np.sqrt(_dot3(d, d) + _TINY_Q2) - machine.closed_lengths


def _gap_distances2(tail, r00, r10, r20, px, py, pz):
    """Squared distances (m^2) of the ring surface points from the shield axis, shape (n, N).

    At the ring's front face (x_s = 0) and at the tail station (x_s = x of P - L R x), with
    ``w = Q - P`` and the axis ``a = R x``: ``|w|^2 - (w . a)^2``, where (as in the single-pose
    path) ``|w|^2 = w_x^2 + |P_yz|^2 + rho^2 - 2 P_yz . Q_yz`` and
    ``w . a = Q_yz . a_yz - P_yz . a_yz + w_x a_x``. The two products with Q_yz are one
    matrix product. Pose entries have shape (N,).
    """
    count = len(px)
    pose = np.empty((2, 2 * count))
    pose[0, :count], pose[1, :count] = -2.0 * py, -2.0 * pz
    pose[0, count:], pose[1, count:] = r10, r20
    products = tail['surface'].dot(pose)           # (n, 2N): -2 P_yz . Q_yz, Q_yz . a_yz
    lateral = py * py + pz * pz + tail['rho2']
    pa = py * r10 + pz * r20
    lr = tail['tail_length'] * r00
    face = products[:, count:] - (pa + px * r00)
    back = products[:, count:] - (pa + lr * r00)
    base = products[:, :count]
    return (base + (px * px + lateral)) - face * face, (base + (lr * lr + lateral)) - back * back


def _gaps_of_poses(tail, axes, positions):
    """Tail gaps (n, N) of N poses from their axes R x and positions (3, N), in chunks."""
    count = axes.shape[1]
    out = np.empty((tail['surface'].shape[0], count))
    with np.errstate(all='ignore'):                 # non-finite in, non-finite out
        for k0 in range(0, count, _CHUNK):
            sl = slice(k0, k0 + _CHUNK)
            out[:, sl] = _gaps_from_distances2(tail, *_gap_distances2(tail, *axes[:, sl],
                                                                      *positions[:, sl]))
    return out


def _gaps_from_distances2(tail, face2, tail2):
    """Delta r = R_s - the larger distance (m); NaN in, NaN out."""
    return tail['inner_radius'] - np.sqrt(np.maximum(np.maximum(face2, tail2), 0.0))


def tail_gaps(machine, position, orientation=None):
    """Tail gaps Delta r_i (the paper's Fig. 1) at one pose or many, in m.

    The radial gap between the shield's inner skin (a straight cylinder of radius R_s about the
    line through P along ``R x``) and the ring's outer surface (radius D_r/2 about the ring
    axis), at cylinder i's clock angle: the smaller of the gaps at the ring's front face
    (x = 0 in {A}) and at the station of the shield's tail end (the x in {A} of
    ``P - tail_length R x``). See docs/rings.md.

    Parameters
    ----------
    machine : Machine
        With :attr:`~shield_ik_core.Machine.tail_clearance`; without it every gap is NaN.
    position : array-like, shape (3,) or (..., 3), or Target
        P, the shield origin in {A} (m); or a :class:`~shield_ik_core.Target` with
        ``orientation`` omitted.
    orientation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ring_R_shield``, quaternion (x, y, z, w) or rotation matrix; batch shapes broadcast.

    Returns
    -------
    ndarray, shape (n,) or (..., n)
        Delta r_i (m): positive with clearance, negative where skin and ring would overlap;
        the same numbers as :attr:`IKSolution.tail_gaps`.

    Examples
    --------
    >>> from shield_ik_core import default_machine, tail_gaps
    >>> m = default_machine()
    >>> round(float(tail_gaps(m, m.retracted_position(), [0, 0, 0, 1])[0]), 6)   # centred
    0.07
    """
    position, orientation, _ = _unpack(position, orientation, (), 'tail_gaps')
    position, rotation = _prepare(position, orientation, ())
    shape = np.broadcast_shapes(position.shape[:-1], rotation.shape[:-2])
    tail = machine.derived['tail']
    if tail is None:
        return np.full(shape + (machine.cylinder_count,), np.nan)
    count = math.prod(shape)
    p = np.ascontiguousarray(np.broadcast_to(position, shape + (3,)).reshape(count, 3).T)
    a = np.ascontiguousarray(np.broadcast_to(rotation[..., :, 0], shape + (3,))
                             .reshape(count, 3).T)                             # R x
    gaps = _gaps_of_poses(tail, a, p)                                          # (n, count)
    return np.ascontiguousarray(gaps.T).reshape(shape + (machine.cylinder_count,))


# --------------------------------------------------------------------------- precomputed tables
# Single-pose parameter vector p (Python floats, in this order): R row-major (0-8),
# [omega]x R (9-17), ([alpha]x + [omega]x^2) R (18-26), P (27-29), v (30-32), a (33-35),
# P . R x_B (36), -R x_B (37-39), the constants 0, 1, -1 (40-42), then for the tail gap
# (a = R x_B, L the tail length, rho the ring's outer radius): -(P . a) (43),
# -(p_y a_y + p_z a_z + L a_x^2) (44), |P|^2 + rho^2 (45), L^2 a_x^2 + p_y^2 + p_z^2 + rho^2
# (46), -2 p_y (47), -2 p_z (48).
_P_ZERO, _P_ONE, _P_NEG = 40, 41, 42
# Rows of the base matrix Kb (18, 9) acting on the features [B; 1; A; Q_yz] (9, n), Q_yz the
# (y, z) of each cylinder's ring surface point. Without a gap limit the tables leave out the
# gap rows, the Q_yz features and the entries 43-48 (then not computed).
_D, _R, _B, _E, _ONE, _DX, _S0, _ST, _L0, _LT = 0, 3, 6, 9, 12, 13, 14, 15, 16, 17


def _base_matrix_index():
    """Kb as indices into p: d, r = R B, b, e (3 rows each), the constant 1, d . R x_B, and
    the tail-gap rows (w . a and |w|^2 with w = Q - P, at the face and at the tail station)."""
    z = _P_ZERO
    rows = []
    for i in range(3):      # d = R B + P - A
        rows.append([3 * i, 3 * i + 1, 3 * i + 2, 27 + i] + [_P_NEG if j == i else z
                                                            for j in range(3)] + [z, z])
    for i in range(3):      # r = R B
        rows.append([3 * i, 3 * i + 1, 3 * i + 2, z, z, z, z, z, z])
    for i in range(3):      # b = [omega]x R B + v: velocity of B_i
        rows.append([9 + 3 * i, 10 + 3 * i, 11 + 3 * i, 30 + i, z, z, z, z, z])
    for i in range(3):      # e = ([alpha]x + [omega]x^2) R B + a: acceleration of B_i
        rows.append([18 + 3 * i, 19 + 3 * i, 20 + 3 * i, 33 + i, z, z, z, z, z])
    rows.append([z, z, z, _P_ONE, z, z, z, z, z])
    # d . R x_B = B_x + P . R x_B - A . R x_B, since (R B) . (R x_B) = B . x_B.
    rows.append([_P_ONE, z, z, 36, 37, 38, 39, z, z])
    # w . a at the face (w_x = -p_x) and at the tail station (w_x = -L a_x): Q_yz . a_yz + c.
    rows.append([z, z, z, 43, z, z, z, 3, 6])
    rows.append([z, z, z, 44, z, z, z, 3, 6])
    # |w|^2 = (w_x^2 + |P_yz|^2 + rho^2) - 2 P_yz . Q_yz, since |Q_yz| = rho.
    rows.append([z, z, z, 45, z, z, z, 47, 48])
    rows.append([z, z, z, 46, z, z, z, 47, 48])
    return np.array(rows)


# Pairs of Kb rows whose elementwise products the summing matrix combines.
_LEFT = [_R + 1, _R + 2, _R + 0, _R + 2, _R + 0, _R + 1,                 # r x d, two halves
         _D, _D + 1, _D + 2, _D, _D + 1, _D + 2, _B, _B + 1, _B + 2,     # d.d, d.b, b.b
         _D, _D + 1, _D + 2, _D, _D + 1, _D + 2, _DX, _ONE,             # d.e, d, d . R x_B, 1
         _L0, _S0, _LT, _ST]                                            # |w|^2, (w . a)^2
_RIGHT = [_D + 2, _D + 0, _D + 1, _D + 1, _D + 2, _D + 0,
          _D, _D + 1, _D + 2, _B, _B + 1, _B + 2, _B, _B + 1, _B + 2,
          _E, _E + 1, _E + 2, _ONE, _ONE, _ONE, _ONE, _ONE,
          _ONE, _S0, _ONE, _ST]


def _summing_matrix():
    """(12, 27): products -> [d, r x d, d . R x_B, q^2, d . b, |b|^2 + d . e, gap rows].

    The gap rows are the squared distances |w|^2 - (w . a)^2 of the ring surface point from
    the shield axis, at the face and at the tail station (not divided by q).
    """
    s = np.zeros((_ROWS, len(_LEFT)))
    s[0, 18], s[1, 19], s[2, 20] = 1, 1, 1
    for i in range(3):
        s[3 + i, i], s[3 + i, 3 + i] = 1, -1
    s[6, 21] = 1
    s[7, 6:9] = 1
    s[7, 22] = _TINY_Q2                 # q^2 + _TINY_Q2: no division by zero
    s[8, 9:12] = 1
    s[9, 12:18] = 1
    s[_GAP_FACE, 23], s[_GAP_FACE, 24] = 1, -1
    s[_GAP_TAIL, 25], s[_GAP_TAIL, 26] = 1, -1
    return s


def _tables(machine):
    """Per-machine arrays for the hot path, built once and kept with the machine."""
    der = machine.derived
    tables = der.get('kinematics')
    if tables is None:
        tables = der['kinematics'] = _build_tables(machine)
    return tables


def _build_tables(machine):
    der = machine.derived
    n = machine.cylinder_count
    closed = machine.closed_lengths
    # Bounds of the result block, written "lo <= value <= hi" so that NaN is a violation.
    lo = np.full((_ROWS, n), -np.inf)
    hi = np.full((_ROWS, n), np.inf)
    lo[_COS_RING] = lo[_COS_SHIELD] = der['cos_sway']
    lo[_LENGTH], hi[_LENGTH] = closed + der['stroke_lo'], closed + der['stroke_hi']
    # Rates get a relative rounding tolerance (RATE_TOLERANCE), like the strokes' 1 nm.
    vmax, amax = der['vmax'] * (1.0 + RATE_TOLERANCE), der['amax'] * (1.0 + RATE_TOLERANCE)
    lo[_VELOCITY], hi[_VELOCITY] = -vmax, vmax
    lo[_ACCELERATION], hi[_ACCELERATION] = -amax, amax
    tail = der['tail'] or {'surface_T': np.zeros((2, n)), 'surface': np.zeros((n, 2)),
                           'rho2': 0.0, 'tail_length': 0.0, 'inner_radius': math.nan,
                           'min_gap': None, 'max_distance2': math.inf}
    hi[_GAP_FACE] = hi[_GAP_TAIL] = tail['max_distance2']
    axes = der['ring_axes_T']
    if axes is not None:
        lo[_COS_RING] = -np.inf         # the ring sway is checked against each cylinder's axis
    # The gap rows are in the result block only when a gap limit needs them; otherwise
    # IKSolution.tail_gaps computes the gaps from the pose on first access.
    gap_limit = tail['min_gap'] is not None
    rows = _ROWS if gap_limit else _GAP_FACE
    products = len(_LEFT) if gap_limit else len(_LEFT) - 4
    features = [der['shield_T'], np.ones((1, n)), der['ring_T']]
    kb = _base_matrix_index()
    if gap_limit:
        features.append(tail['surface_T'])
    else:
        kb = kb[:, :7]
    left, right = _LEFT[:products], _RIGHT[:products]
    group_t = der['group_matrix_T']
    checked = (_COS_RING, _COS_SHIELD, _LENGTH, _VELOCITY, _ACCELERATION, _GAP_FACE,
               _GAP_TAIL)[:5 + 2 * gap_limit]
    return {
        'features': np.ascontiguousarray(np.vstack(features)),     # (9 or 7, n)
        'take': kb[left + right],                   # (54, 9) or (46, 7) indices into p
        'half': products,
        'rows': rows,                               # 12 or 10
        'steering_rows': np.array([_COS_RING, 4, 5]),     # u_x, (r x u)_y, (r x u)_z
        'sum': _summing_matrix()[:rows, :products],
        'lo': lo[:rows], 'hi': hi[:rows],
        # Bounds equal for all cylinders: the batch path checks min and max over cylinders.
        'uniform': all(np.all(lo[j] == lo[j, 0]) and np.all(hi[j] == hi[j, 0]) for j in checked),
        'closed': closed,
        # The setpoint block (3, n) is rows _LENGTH.._ACCELERATION minus this (x - 0 is x).
        'closed3': np.stack([closed, np.zeros(n), np.zeros(n)]),
        'group_T': group_t,
        'group_closed': closed @ group_t,
        'inv_length': 1.0 / der['steering_length'],
        'max_condition': machine.max_condition_number,
        'shield_T': der['shield_T'], 'ring_T': der['ring_T'],
        'tail': tail, 'rho2': tail['rho2'], 'tail_length': tail['tail_length'],
        'gap_limit': gap_limit,
        # Per-cylinder ring axes (3, n) or None (all x), and the sway limit's cosine.
        'ring_axes': axes, 'cos_sway': der['cos_sway'],
    }


# --------------------------------------------------------------------------- result object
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
        Angle of u_i to the ring axis at A_i (each cylinder's own ring axis, see
        ``Machine.ring_axes``), and to the shield axis at B_i (deg); computed on first access.
    tail_gaps : ndarray, shape (..., n)
        Tail gap Delta r_i (m, see :func:`tail_gaps`); NaN without
        ``Machine.tail_clearance``. Computed on first access; its limit is checked with the
        solution.
    group_mean_strokes, group_mean_velocities : ndarray, shape (..., G)
        Means over each pressure zone, in ``group_names`` order.
    steering_condition : float or ndarray, shape (N,)
        Condition number of the steering Jacobian (advance, pitch and yaw columns, the pitch and
        yaw ones divided by the mean shield-point radius so the number is dimensionless).
    feasible : bool or ndarray of bool, shape (N,)
        True where no limit is broken. Details in :attr:`violations`.
    """

    machine: object
    strokes: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    steering_condition: object
    feasible: object
    _rows: np.ndarray = None        # the result block (..., 12 or 10, n)
    _shield_axis: object = None     # R x_B, shape (..., 3)
    _inputs: np.ndarray = None      # the batch path's inputs (24, N) when some are out of range
    _position: object = None        # P, shape (..., 3): for the tail gaps when not in _rows
    _gap_rows: bool = True          # the gap rows of _rows hold the squared distances
    _setpoint: np.ndarray = None    # (3, n) strokes, velocities, accelerations (one pose)

    @property
    def setpoint(self):
        """Strokes, velocities and accelerations stacked, shape (..., 3, n).

        One array for whole-setpoint checks (the node's guard and stream). For one pose the
        three attributes are its rows; for a batch it is stacked on first access.
        """
        if self._setpoint is None:
            self._setpoint = np.stack((self.strokes, self.velocities, self.accelerations),
                                      axis=-2)
        return self._setpoint

    @property
    def group_names(self):
        """Names of the columns of the group means."""
        return self.machine.group_names

    # Sway angles from |u - axis| = 2 sin(angle / 2) (and atan2 at the ring): arccos of a cosine
    # near 1 would lose half the digits. The limit itself is checked on the cosine.
    @functools.cached_property
    def ring_sway_deg(self):
        """Angle between u_i and the ring axis at A_i (deg), shape (..., n).

        The ring axis is x_A, or cylinder i's row of ``Machine.ring_axes`` when the machine
        has them (shoes on the next ring).
        """
        u = self._rows
        axes = self.machine.derived['ring_axes_T']
        if axes is None:
            return np.degrees(np.arctan2(np.hypot(u[..., 1, :], u[..., 2, :]), u[..., 0, :]))
        u = u[..., 0:3, :]
        cross = np.cross(u, axes, axis=-2)          # |u x a| and u . a: atan2 keeps the digits
        with np.errstate(invalid='ignore'):         # NaN in, NaN out
            return np.degrees(np.arctan2(np.sqrt(np.sum(cross * cross, axis=-2)),
                                         np.sum(u * axes, axis=-2)))

    @functools.cached_property
    def tail_gaps(self):
        """Tail gap Delta r_i (m), shape (..., n); NaN without tail clearance data."""
        tail = self.machine.derived['tail']
        if tail is None:
            return np.full(np.shape(self.strokes), np.nan)
        if not self._gap_rows:      # a batch without the gap limit: computed now, from the poses
            gaps = _gaps_of_poses(tail, np.reshape(self._shield_axis, (-1, 3)).T,
                                  np.reshape(self._position, (-1, 3)).T)
            return np.ascontiguousarray(gaps.T).reshape(np.shape(self.strokes))
        rows = self._rows
        with np.errstate(invalid='ignore'):         # NaN in, NaN out
            return _gaps_from_distances2(tail, rows[..., _GAP_FACE, :], rows[..., _GAP_TAIL, :])

    @functools.cached_property
    def shield_sway_deg(self):
        """Angle between u_i and the shield axis R x_B at B_i (deg), shape (..., n)."""
        gap = self._rows[..., 0:3, :] - np.asarray(self._shield_axis, float)[..., :, None]
        chord = np.sqrt(np.sum(gap * gap, axis=-2))
        return np.degrees(2.0 * np.arcsin(np.minimum(0.5 * chord, 1.0)))

    # Views into the result block, which holds J^T, q and the rest (see _ROWS).
    @functools.cached_property
    def jacobian(self):
        """Rows ``[u_i^T, (R B_i x u_i)^T]`` (Eq. 19, 22), shape (..., n, 6)."""
        return np.swapaxes(self._rows[..., 0:6, :], -1, -2)

    @functools.cached_property
    def unit_vectors(self):
        """u_i in {A}, shape (..., n, 3)."""
        return np.swapaxes(self._rows[..., 0:3, :], -1, -2)

    @functools.cached_property
    def lengths(self):
        """Hinge-to-hinge distance q_i (m), shape (..., n)."""
        return self._rows[..., _LENGTH, :]

    @functools.cached_property
    def _group_means(self):
        rows = self._rows[..., _LENGTH:_VELOCITY + 1, :]
        group_t = _tables(self.machine)['group_T']
        if self.feasible is True:           # one feasible pose: finite, no warning to silence
            return rows @ group_t
        with np.errstate(invalid='ignore', over='ignore'):     # NaN in, NaN out (infeasible)
            return rows @ group_t

    @functools.cached_property
    def group_mean_strokes(self):
        """Mean stroke of each pressure zone (m), shape (..., G); computed on first access."""
        return self._group_means[..., 0, :] - _tables(self.machine)['group_closed']

    @functools.cached_property
    def group_mean_velocities(self):
        """Mean stroke velocity of each pressure zone (m/s), shape (..., G)."""
        return self._group_means[..., 1, :]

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
            'tail_gaps': self.tail_gaps.tolist(),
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


def _result(machine, tables, rows, condition, feasible, shield_axis, inputs, position,
            gap_rows):
    """Wrap a result block (..., 12 or 10, n) in an :class:`IKSolution` (views, no copies)."""
    return IKSolution(
        machine, rows[..., _LENGTH, :] - tables['closed'], rows[..., _VELOCITY, :],
        rows[..., _ACCELERATION, :], condition, feasible, rows, shield_axis, inputs, position,
        gap_rows)


# --------------------------------------------------------------------------- condition number
_THIRD_TURN = 2.0 * math.pi / 3.0


def _condition_scalar(a, b, c, d, e, f):
    """sqrt(lambda_max / lambda_min) of the symmetric [[a, d, e], [d, b, f], [e, f, c]].

    Closed-form eigenvalues (trigonometric solution of the characteristic cubic); inf when the
    matrix is singular, NaN when an entry is NaN.
    """
    q = (a + b + c) / 3.0
    aq, bq, cq = a - q, b - q, c - q
    p2 = (aq * aq + bq * bq + cq * cq + 2.0 * (d * d + e * e + f * f)) / 6.0
    p = math.sqrt(p2) if p2 > 0.0 else 0.0
    # p^3 underflows for p2 below ~1e-200 (e.g. every hinge at the origin): then, as for
    # p2 = 0, the three eigenvalues equal q to within rounding.
    if not p2 * p > 0.0:
        if p2 != p2:
            return math.nan
        return 1.0 if q > 0.0 else math.inf
    det = aq * (bq * cq - f * f) - d * (d * cq - f * e) + e * (d * f - bq * e)
    r = det / (2.0 * p2 * p)
    phi = math.acos(max(-1.0, min(1.0, r))) / 3.0
    high = q + 2.0 * p * math.cos(phi)
    low = q + 2.0 * p * math.cos(phi + _THIRD_TURN)
    return math.sqrt(high / low) if low > 0.0 else math.inf


def _condition_batch(a, b, c, d, e, f):
    """Vectorised :func:`_condition_scalar`, entries shape (N,)."""
    q = (a + b + c) / 3.0
    aq, bq, cq = a - q, b - q, c - q
    p2 = (aq * aq + bq * bq + cq * cq + 2.0 * (d * d + e * e + f * f)) / 6.0
    p = np.sqrt(p2)
    spread = p2 * p > 0.0                   # False also where p^3 underflows (as above)
    safe = np.where(spread, p2 * p, 1.0)
    det = aq * (bq * cq - f * f) - d * (d * cq - f * e) + e * (d * f - bq * e)
    phi = np.arccos(np.clip(det / (2.0 * safe), -1.0, 1.0)) / 3.0
    high = q + 2.0 * p * np.cos(phi)
    low = q + 2.0 * p * np.cos(phi + _THIRD_TURN)
    cond = np.sqrt(high / np.where(low > 0.0, low, 1.0))
    cond = np.where(low > 0.0, cond, np.inf)
    cond = np.where(spread, cond, np.where(q > 0.0, 1.0, np.inf))
    return np.where(np.isnan(p2), np.nan, cond)


def _condition_ok(condition, max_condition):
    # Without a limit only a singular (inf) or undefined (NaN) steering Jacobian is refused.
    return condition <= max_condition if max_condition else np.isfinite(condition)


# --------------------------------------------------------------------------- solve
def _single(machine, tables, p, rot, v, w, a, alpha):
    """One pose from Python floats (see the module docstring); None for non-finite or huge ones.

    The batch path then solves the pose: it silences the floating-point warnings that such
    inputs raise and reports the result as infeasible.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    px, py, pz = p
    vx, vy, vz = v
    wx, wy, wz = w
    bx, by, bz = a
    ax, ay, az = alpha
    ww = wx * wx + wy * wy + wz * wz
    # Non-finite or huge inputs (|x| > 1e50, products could overflow): the batch path.
    if not (px * px + py * py + pz * pz + vx * vx + vy * vy + vz * vz + ww + bx * bx + by * by
            + bz * bz + ax * ax + ay * ay + az * az) < _SINGLE_MAX_SQUARES:
        return None
    # M = [alpha]x + [omega]x^2 = [alpha]x + omega omega^T - |omega|^2 I.
    m00, m11, m22 = wx * wx - ww, wy * wy - ww, wz * wz - ww
    wxy, wxz, wyz = wx * wy, wx * wz, wy * wz
    m01, m10 = wxy - az, wxy + az
    m02, m20 = wxz + ay, wxz - ay
    m12, m21 = wyz - ax, wyz + ax
    pa = px * r00 + py * r10 + pz * r20
    params = [
        r00, r01, r02, r10, r11, r12, r20, r21, r22,
        wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,     # [omega]x R
        wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
        wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02,
        m00 * r00 + m01 * r10 + m02 * r20, m00 * r01 + m01 * r11 + m02 * r21,   # M R
        m00 * r02 + m01 * r12 + m02 * r22,
        m10 * r00 + m11 * r10 + m12 * r20, m10 * r01 + m11 * r11 + m12 * r21,
        m10 * r02 + m11 * r12 + m12 * r22,
        m20 * r00 + m21 * r10 + m22 * r20, m20 * r01 + m21 * r11 + m22 * r21,
        m20 * r02 + m21 * r12 + m22 * r22,
        px, py, pz, vx, vy, vz, bx, by, bz,
        pa, -r00, -r10, -r20,
        0.0, 1.0, -1.0]
    gap_limit = tables['gap_limit']
    if gap_limit:       # the tail gap's entries of p (a = R x_B, L the tail length), see above
        lat2 = py * py + pz * pz + tables['rho2']
        lr = tables['tail_length'] * r00
        params += (-pa, -(pa - px * r00 + lr * r00), px * px + lat2, lr * lr + lat2, -2.0 * py,
                   -2.0 * pz)
    k = np.fromiter(params, float, len(params)).take(tables['take'])
    # ndarray.dot: the same BLAS call as @ with less per-call overhead.
    y = k.dot(tables['features'])                  # Eq. 5-7 and the hinge velocities, (54, n)
    half = tables['half']
    rows = tables['sum'].dot(y[:half] * y[half:])  # dot and cross products, (12 or 10, n)
    q = np.sqrt(rows[_LENGTH])                     # q_i = L + l_i (Eq. 8, 10), > 0
    if gap_limit:                                  # u, r x u (Eq. 19), cos, q, l' (Eq. 20)
        rows[:_GAP_FACE] /= q                      # (not the gaps' squared distances)
    else:
        rows /= q
    # Exact acceleration (docs/conventions.md): l'' = (|b|^2 + d . e - l'^2) / q.
    ldot = rows[_VELOCITY]
    rows[_ACCELERATION] -= ldot * ldot / q
    # "lo <= rows <= hi" so that NaN is a violation; count_nonzero is the cheapest all().
    # The gap rows are squared distances, within (R_s - min gap)^2 (docs/rings.md).
    within = (rows >= tables['lo']) & (rows <= tables['hi'])
    within = bool(np.count_nonzero(within) == within.size)
    axes = tables['ring_axes']
    if axes is not None:            # shoes on another ring (attached_machine): sway to its axis
        cos_ring = rows[0] * axes[0] + rows[1] * axes[1] + rows[2] * axes[2]
        within = within and bool(np.count_nonzero(cos_ring >= tables['cos_sway'])
                                 == len(cos_ring))
    s = rows.take(tables['steering_rows'], axis=0)
    (g00, g01, g02), (_, g11, g12), (_, _, g22) = s.dot(s.T).tolist()
    il = tables['inv_length']
    condition = _condition_scalar(g00, g11 * il * il, g22 * il * il, g01 * il, g02 * il,
                                  g12 * il * il)
    max_condition = tables['max_condition']
    feasible = within and (condition <= max_condition if max_condition
                           else condition < math.inf)
    setpoint = rows[_LENGTH:_ACCELERATION + 1] - tables['closed3']
    strokes, velocities, accelerations = setpoint
    return IKSolution(machine, strokes, velocities, accelerations, condition, feasible, rows,
                      (r00, r10, r20), None, (px, py, pz), gap_limit, setpoint)


def _batch(machine, tables, position, rotation, v, w, a, alpha):
    """N poses (inputs broadcast to a common batch shape); component arithmetic in chunks.

    Inside a chunk, arrays are laid out (n, chunk) so that numpy's inner loops run along the
    poses (long and contiguous) rather than along the 27 cylinders.
    """
    shape = np.broadcast_shapes(position.shape[:-1], rotation.shape[:-2], v.shape[:-1],
                                w.shape[:-1], a.shape[:-1], alpha.shape[:-1])
    count = math.prod(shape)
    if count == 0:
        raise ValueError(f'no poses: the inputs broadcast to the empty batch shape {shape}')
    n = machine.cylinder_count
    # Per-pose inputs as rows (24, count): R row-major, P, v, omega, a, alpha.
    pose = np.empty((24, count))
    pose[0:9] = np.broadcast_to(rotation, shape + (3, 3)).reshape(count, 9).T
    for k, x in enumerate((position, v, w, a, alpha)):
        pose[9 + 3 * k:12 + 3 * k] = np.broadcast_to(x, shape + (3,)).reshape(count, 3).T
    bx, by, bz = (x[:, None] for x in tables['shield_T'])
    ax_, ay_, az_ = (x[:, None] for x in tables['ring_T'])
    # Checked rows: the two sway cosines (lower bound), q, l', l'' (both bounds), the gap
    # rows' squared distances (upper bound). The other rows are finite whenever these are. With
    # bounds equal for all cylinders (the usual case) the check is on the min and max over the
    # cylinders, which propagate NaN.
    lo_all, hi_all = tables['lo'], tables['hi']
    uniform = tables['uniform']
    # The gap rows only with an active gap limit; otherwise tail_gaps computes them on access.
    tail = tables['tail'] if tables['gap_limit'] else None
    axes = tables['ring_axes']
    lo, hi = lo_all[_COS_SHIELD:, :, None], hi_all[_LENGTH:, :, None]
    cos_ring_lo = lo_all[_COS_RING][:, None]
    # Result block laid out (rows, n, count); `rows` below is a (count, rows, n) view of it.
    block_all = np.empty((tables['rows'], n, count))
    cyl_ok = np.empty(count, dtype=bool)
    gram = np.empty((6, count))
    with np.errstate(all='ignore'):     # NaN inputs give NaN results, reported as infeasible
        for k0 in range(0, count, _CHUNK):
            sl = slice(k0, k0 + _CHUNK)
            (r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz, v0, v1, v2, w0, w1, w2,
             a0, a1, a2, al0, al1, al2) = pose[:, sl]
            block = block_all[:, :, sl]
            r0 = r00 * bx + r01 * by + r02 * bz                         # r = R B, (n, chunk)
            r1 = r10 * bx + r11 * by + r12 * bz
            r2 = r20 * bx + r21 * by + r22 * bz
            d0 = r0 + (px - ax_)                                        # Eq. 5-7
            d1 = r1 + (py - ay_)
            d2 = r2 + (pz - az_)
            c0 = w1 * r2 - w2 * r1                                      # omega x r
            c1 = w2 * r0 - w0 * r2
            c2 = w0 * r1 - w1 * r0
            b0, b1, b2 = c0 + v0, c1 + v1, c2 + v2                      # velocity of B_i
            # e = a + alpha x r + omega x (omega x r): acceleration of B_i.
            e0 = al1 * r2 - al2 * r1 + (w1 * c2 - w2 * c1) + a0
            e1 = al2 * r0 - al0 * r2 + (w2 * c0 - w0 * c2) + a1
            e2 = al0 * r1 - al1 * r0 + (w0 * c1 - w1 * c0) + a2
            q = np.sqrt(d0 * d0 + d1 * d1 + (d2 * d2 + _TINY_Q2), out=block[_LENGTH])
            inv = 1.0 / q
            np.multiply(d0, inv, out=block[0])
            np.multiply(d1, inv, out=block[1])
            np.multiply(d2, inv, out=block[2])
            np.multiply(r1 * d2 - r2 * d1, inv, out=block[3])           # (r x d) / q, Eq. 19
            np.multiply(r2 * d0 - r0 * d2, inv, out=block[4])
            np.multiply(r0 * d1 - r1 * d0, inv, out=block[5])
            np.multiply(d0 * r00 + d1 * r10 + d2 * r20, inv, out=block[_COS_SHIELD])
            ldot = np.multiply(d0 * b0 + d1 * b1 + d2 * b2, inv, out=block[_VELOCITY])
            np.multiply(b0 * b0 + b1 * b1 + b2 * b2 + (d0 * e0 + d1 * e1 + d2 * e2)
                        - ldot * ldot, inv, out=block[_ACCELERATION])
            if tail is not None:        # only with a gap limit (see _build_tables)
                block[_GAP_FACE], block[_GAP_TAIL] = _gap_distances2(tail, r00, r10, r20, px,
                                                                     py, pz)
            if uniform:
                low = np.minimum.reduce(block[_COS_SHIELD:], axis=1)       # (6 or 4, chunk)
                high = np.maximum.reduce(block[_LENGTH:], axis=1)          # (5 or 3, chunk)
                ok = np.minimum.reduce(block[_COS_RING], axis=0) >= lo_all[_COS_RING, 0]
                ok &= (low >= lo[:, 0]).all(axis=0)
                ok &= (high <= hi[:, 0]).all(axis=0)
                cyl_ok[sl] = ok
            else:
                within = block[_COS_SHIELD:] >= lo
                within[1:] &= block[_LENGTH:] <= hi
                within[0] &= block[_COS_RING] >= cos_ring_lo
                cyl_ok[sl] = within.all(axis=(0, 1))
            if axes is not None:        # shoes on another ring: sway to each one's axis
                cos_ring = (block[0] * axes[0][:, None] + block[1] * axes[1][:, None]
                            + block[2] * axes[2][:, None])
                cyl_ok[sl] &= (cos_ring >= tables['cos_sway']).all(axis=0)
            ux, sy, sz = block[0], block[4], block[5]
            for g, (x, y) in enumerate(((ux, ux), (sy, sy), (sz, sz), (ux, sy), (ux, sz),
                                        (sy, sz))):
                np.add.reduce(x * y, axis=0, out=gram[g, sl])
        il = tables['inv_length']
        gram *= np.array([1.0, il * il, il * il, il, il, il * il])[:, None]
        condition = _condition_batch(*gram)
        feasible = cyl_ok & _condition_ok(condition, tables['max_condition'])
        # Inputs out of range (or NaN) make the pose infeasible whatever the limits say.
        in_range = ((np.abs(pose[9:]) <= MAX_INPUT_MAGNITUDE).all(axis=0)
                    & np.isfinite(pose[:9]).all(axis=0))
    inputs = None
    if not in_range.all():
        feasible &= in_range
        inputs = pose
    rows = block_all.transpose(2, 0, 1).reshape(shape + (tables['rows'], n))
    condition, feasible = condition.reshape(shape), feasible.reshape(shape)
    if feasible.ndim == 0:
        condition, feasible = float(condition), bool(feasible)
    return _result(machine, tables, rows, condition, feasible,
                   pose[[0, 3, 6]].T.reshape(shape + (3,)), inputs,
                   pose[9:12].T.reshape(shape + (3,)), tables['gap_limit'])


_ZERO3 = (0.0, 0.0, 0.0)
_FLOAT = np.dtype(float)


def rotation_entries(orientation, tolerance):
    """Row-major entries of one rotation matrix, by a cheap screen: the one-pose fast path.

    Parameters
    ----------
    orientation : ndarray of float
        ``ring_R_shield`` as one quaternion (x, y, z, w), shape (4,), or one matrix (3, 3).
    tolerance : float
        Largest accepted ``| |q| - 1 |`` (a quaternion within it is normalised).

    Returns
    -------
    list of float or None
        The nine entries of R, row by row; None for any other shape (a batch) and for
        non-finite entries (the batch path reports those as an input violation).

    Raises
    ------
    ValueError
        For a matrix that is not a rotation (checked as in :func:`as_rotation`).
    QuaternionError
        For a quaternion that is zero or not unit within ``tolerance``.
    """
    if orientation.shape == (4,):
        x, y, z, w = orientation.tolist()
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not abs(norm - 1.0) <= tolerance:     # also NaN: let the checker say what is wrong
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
                    and math.isfinite(w)):
                return None
            x, y, z, w = check_quaternion(orientation, tolerance).tolist()
        else:
            x, y, z, w = x / norm, y / norm, z / norm, w / norm
        xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        return [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
                2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
                2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)]
    if orientation.shape == (3, 3):
        rot = orientation.ravel().tolist()
        a, b, c, d, e, f, g, h, i = rot
        # Cheap screen: rows 0 and 1 orthonormal and row 2 their cross product is exactly
        # "R in SO(3)"; a sum of squared residuals <= 1e-16 keeps max |R^T R - I| well below
        # ROTATION_TOLERANCE. Anything else (or NaN) gets the exact check, which may raise.
        n0, n1 = a * a + b * b + c * c - 1.0, d * d + e * e + f * f - 1.0
        d01 = a * d + b * e + c * f
        x0, x1, x2 = b * f - c * e - g, c * d - a * f - h, a * e - b * d - i
        if not (n0 * n0 + n1 * n1 + d01 * d01 + x0 * x0 + x1 * x1 + x2 * x2) <= 1e-16:
            if not np.isfinite(orientation).all():
                return None
            _check_rotation_matrices(orientation)
        return rot
    return None


def solve(machine, position, orientation=None, *, velocity=None, angular_velocity=None,
          acceleration=None, angular_acceleration=None,
          quaternion_tolerance=QUATERNION_NORM_TOLERANCE):
    """Inverse kinematics at one pose or along a trajectory, all in the ring frame {A}.

    Call it as ``solve(machine, position, orientation, velocity=..., ...)`` or
    ``solve(machine, target)`` with a :class:`~shield_ik_core.Target`. The twist and accel are
    keyword-only, so that no two 3-vectors can be swapped unnoticed.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,) or (..., 3), or Target
        P, the shield origin in {A} (m). Or a :class:`~shield_ik_core.Target` (position,
        rotation, twist and accel in {A}), with ``orientation`` and the keywords omitted.
    orientation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ring_R_shield`` as a quaternion (x, y, z, w) or a rotation matrix. A 4x4 homogeneous
        transform or a 3-vector is refused with a ValueError.
    velocity, angular_velocity : array-like, shape (3,) or (..., 3), optional
        v (m/s) and omega (rad/s) of {B} relative to {A}, expressed in {A}; zero when omitted.
        Keyword-only, like the rest.
    acceleration, angular_acceleration : array-like, shape (3,) or (..., 3), optional
        a (m/s^2) and alpha (rad/s^2) in {A}; zero when omitted.
    quaternion_tolerance : float
        Largest accepted ``| |q| - 1 |`` (a quaternion within it is normalised).

    Returns
    -------
    IKSolution
        Arrays of shape (n,) etc. for one pose, (..., n) for a batch. The batch shape is the
        broadcast of the inputs' batch shapes (e.g. one position with N orientations).

    Raises
    ------
    ValueError
        Only for malformed input: a wrongly shaped argument or batch shapes that do not
        broadcast (the message names each shape and what was expected), a finite quaternion
        that is not unit within ``quaternion_tolerance`` (:class:`QuaternionError`) or a
        finite matrix that is not a rotation.
    TypeError
        For a Target together with an orientation or twist keywords, or neither.

    Notes
    -----
    Stroke accelerations use the exact form, with ``d_i = P + R B_i - A_i``, ``q_i = |d_i|`` and
    ``r_i = R B_i``::

        lddot_i = (|v + omega x r_i|^2 - ldot_i^2 + d_i . (a + alpha x r_i
                   + omega x (omega x r_i))) / q_i

    which is d/dt of Eq. 20 including the swing of u_i. The paper's Eq. 32/34 form is
    :func:`paper_stroke_accelerations`.

    Never raises for finite or non-finite values of any magnitude: a pose with a NaN or
    infinite input, or a component above :data:`MAX_INPUT_MAGNITUDE`, is infeasible with an
    :data:`INPUT_LIMIT` violation naming the input (its other results may be inf or NaN).

    Examples
    --------
    >>> from shield_ik_core import default_machine, solve
    >>> m = default_machine()
    >>> s = solve(m, m.retracted_position() + [0.5, 0, 0], [0, 0, 0, 1], velocity=[0.05, 0, 0])
    >>> round(float(s.strokes[0]), 6), round(float(s.velocities[0]), 6), bool(s.feasible)
    (0.5, 0.05, True)
    """
    tables = _tables(machine)
    if orientation is None and type(position) is Target and velocity is None \
            and angular_velocity is None and acceleration is None \
            and angular_acceleration is None:
        t = position            # the node's per-tick form: inlined, no call to _unpack
        position, orientation = t.position, t.rotation
        twist = (t.velocity, t.angular_velocity, t.acceleration, t.angular_acceleration)
    else:
        twist = (velocity, angular_velocity, acceleration, angular_acceleration)
        position, orientation, twist = _unpack(position, orientation, twist, 'solve')
    position = np.asarray(position, dtype=float)
    if position.shape == (3,):
        rot = rotation_entries(np.asarray(orientation, dtype=float), quaternion_tolerance)
        if rot is not None:
            single = []
            for x in twist:
                if x is None:
                    single.append(_ZERO3)
                    continue
                x = np.asarray(x, dtype=float)
                if x.shape != (3,):
                    break               # a batch of twists: the batch path broadcasts it
                single.append(x.tolist())
            else:
                sol = _single(machine, tables, position.tolist(), rot, *single)
                if sol is not None:
                    return sol
    return _batch(machine, tables, *_prepare(position, orientation, twist, quaternion_tolerance))


def solve_ahead(machine, target, dt):
    """``solve(machine, extrapolate(target, dt))`` in one call: the node's per-tick solve.

    The target held from guidance, extrapolated ``dt`` ahead (constant linear and angular
    acceleration, :func:`~shield_ik_core.extrapolate`) and solved, in Python floats where the
    two calls would build arrays for each other. Bit for bit the same result as the two calls,
    on which it falls back for anything but one target of float (3,) fields.

    Parameters
    ----------
    machine : Machine
    target : Target
        Pose, twist and accel in the ring frame {A}.
    dt : float
        Time ahead (s), finite.

    Returns
    -------
    IKSolution
    """
    p, v, a = target.position, target.velocity, target.acceleration
    w, alpha = target.angular_velocity, target.angular_acceleration
    if type(p) is type(v) is type(a) is type(w) is type(alpha) is np.ndarray \
            and p.shape == v.shape == a.shape == w.shape == alpha.shape == (3,) \
            and p.dtype == v.dtype == a.dtype == w.dtype == alpha.dtype == _FLOAT:
        position, rotation, velocity, angular_velocity, acceleration, angular_acceleration = \
            extrapolate_one(target, dt)                     # extrapolate's own arithmetic
        rot = rotation_entries(rotation, QUATERNION_NORM_TOLERANCE)
        if rot is not None:
            sol = _single(machine, _tables(machine), position, rot, velocity, angular_velocity,
                          acceleration, angular_acceleration)
            if sol is not None:
                return sol
    return solve(machine, extrapolate(target, dt))


def paper_stroke_accelerations(machine, position, orientation=None, *, velocity=None,
                               angular_velocity=None, acceleration=None,
                               angular_acceleration=None):
    """The paper's stroke accelerations, Eq. 32 with its Eq. 34 Jacobian rate, for comparison.

    Eq. 34 differentiates J as if u_i rotated with the shield (du_i/dt = omega x u_i), which drops
    the cylinder's own swing. It equals the exact form only when that holds, e.g. for pure
    advance along parallel cylinders.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,) or (..., 3), or Target
        P in the ring frame {A} (m), or a :class:`~shield_ik_core.Target` with the other
        arguments omitted.
    orientation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ring_R_shield``, quaternion (x, y, z, w) or rotation matrix.
    velocity, angular_velocity, acceleration, angular_acceleration : array-like, optional
        v (m/s), omega (rad/s), a (m/s^2), alpha (rad/s^2) in {A}, shape (3,) or (..., 3);
        zero when omitted. Keyword-only.

    Returns
    -------
    ndarray, shape (n,) or (..., n)
        ``J' [v; omega] + J [a; alpha]`` per cylinder (m/s^2).

    Raises
    ------
    ValueError
        As :func:`solve`.
    """
    twist = (velocity, angular_velocity, acceleration, angular_acceleration)
    position, orientation, twist = _unpack(position, orientation, twist,
                                           'paper_stroke_accelerations')
    position, rotation, v, w, a, alpha = _prepare(position, orientation, twist)
    sol = _batch(machine, _tables(machine), position, rotation, v, w, a, alpha)
    u, rxu = sol.jacobian[..., 0:3], sol.jacobian[..., 3:6]      # (..., n, 3)
    v, w, a, alpha = (x[..., None, :] for x in (v, w, a, alpha))
    # Eq. 34: dJ/dt rows [(omega x u)^T, (omega x (r x u))^T]; Eq. 32: J' xdot + J xddot.
    with np.errstate(all='ignore'):                 # non-finite in, non-finite out
        jdot_xdot = (np.sum(np.cross(w, u) * v, axis=-1)
                     + np.sum(np.cross(w, rxu) * w, axis=-1))
        return jdot_xdot + np.sum(u * a, axis=-1) + np.sum(rxu * alpha, axis=-1)


def _input_violations(sol, single):
    """One :data:`INPUT_LIMIT` violation per input out of range, per sample."""
    inputs = sol._inputs
    out = []
    rotation_bad = ~np.isfinite(inputs[:9]).all(axis=0)
    largest = np.abs(inputs[9:]).reshape(5, 3, -1).max(axis=1)    # NaN if any is NaN
    bad = ~(largest <= MAX_INPUT_MAGNITUDE)                         # (5, N)
    for k in np.flatnonzero(rotation_bad | bad.any(axis=0)).tolist():
        sample = None if single else k
        if rotation_bad[k]:
            entries = inputs[:9, k]
            value = float(entries[~np.isfinite(entries)][0])
            out.append(Violation(INPUT_LIMIT, None, value, MAX_INPUT_MAGNITUDE, sample,
                                 'orientation'))
        for j in np.flatnonzero(bad[:, k]).tolist():
            out.append(Violation(INPUT_LIMIT, None, float(largest[j, k]), MAX_INPUT_MAGNITUDE,
                                 sample, _INPUT_NAMES[j]))
    return out


def _violations(sol):
    """Build the list of violations from the result block (slow path, only when asked).

    Ordered by sample; in each, the input violations first, then by cylinder (the
    mechanism-wide condition last), then :data:`LIMITS`.
    """
    m = sol.machine
    tables = _tables(m)
    n = m.cylinder_count
    single = np.ndim(sol.strokes) == 1
    rows = sol._rows.reshape((-1, tables['rows'], n))
    count = rows.shape[0]
    lo_ok = rows >= tables['lo']          # the comparisons behind `feasible`
    hi_ok = rows <= tables['hi']
    strokes = sol.strokes.reshape(count, n)
    der = m.derived
    # Per limit: broken (count, n), value (count, n), bound (n,) or scalar. Without a limit
    # the bound is inf: only a NaN value is reported.
    checks = {'stroke_min': (~lo_ok[:, _LENGTH], strokes, m.stroke_min),
              'stroke_max': (~hi_ok[:, _LENGTH], strokes, m.stroke_max)}
    for row, bound, name in ((_VELOCITY, der['vmax'], 'speed'),
                             (_ACCELERATION, der['amax'], 'acceleration')):
        checks[name] = (~(lo_ok[:, row] & hi_ok[:, row]), rows[:, row], bound)
    if m.max_sway_angle_deg is not None:
        axes = tables['ring_axes']
        ring_ok = lo_ok[:, _COS_RING] if axes is None else (
            _dot3(rows[:, 0:3], axes) >= tables['cos_sway'])
        for ok, name in ((ring_ok, 'ring_sway'), (lo_ok[:, _COS_SHIELD], 'shield_sway')):
            broken = ~ok
            # The angles are only computed when some sway limit is broken.
            values = getattr(sol, name + '_deg').reshape(count, n) if broken.any() else strokes
            checks[name] = (broken, values, m.max_sway_angle_deg)
    if tables['gap_limit']:
        broken = ~(hi_ok[:, _GAP_FACE] & hi_ok[:, _GAP_TAIL])
        values = sol.tail_gaps.reshape(count, n) if broken.any() else strokes
        checks['tail_gap'] = (broken, values, der['tail']['min_gap'])
    elif der['tail'] is not None:       # no limit: only an undefined (NaN) gap is reported
        values = sol.tail_gaps.reshape(count, n)
        checks['tail_gap'] = (np.isnan(values), values, -math.inf)
    conditions = np.atleast_1d(sol.steering_condition).ravel()
    limit_c = m.max_condition_number
    with np.errstate(invalid='ignore'):
        cond_broken = ~np.isfinite(conditions) | ((conditions > limit_c) if limit_c else False)
    # broken[k, i, j]: sample k, cylinder i (n = the mechanism), limit j; np.nonzero walks it
    # in exactly the order of the list.
    broken = np.zeros((count, n + 1, len(LIMITS)), dtype=bool)
    for name, (mask, _, _) in checks.items():
        broken[:, :n, LIMITS.index(name)] = mask
    broken[:, n, len(LIMITS) - 1] = cond_broken
    ks, cs, js = np.nonzero(broken)
    values = np.empty(len(ks))
    bounds = np.empty(len(ks))
    for name, (_, vals, bound) in checks.items():
        sel = js == LIMITS.index(name)
        if sel.any():
            k, c = ks[sel], cs[sel]
            values[sel] = vals[k, c]
            bounds[sel] = np.broadcast_to(bound, (n,))[c]
    sel = js == len(LIMITS) - 1
    values[sel] = conditions[ks[sel]]
    bounds[sel] = limit_c or math.inf
    # Speed and acceleration below -limit are reported against -limit.
    signed = ((js == LIMITS.index('speed')) | (js == LIMITS.index('acceleration'))) & (values < 0)
    bounds[signed] = -bounds[signed]
    cylinders = [None if c == n else c + 1 for c in cs.tolist()]
    samples = [None] * len(ks) if single else ks.tolist()
    found = [Violation(LIMITS[j], c, v, b, k) for j, c, v, b, k in zip(
        js.tolist(), cylinders, values.tolist(), bounds.tolist(), samples)]
    if sol._inputs is None:
        return found
    # Stable sort: each sample's input violations stay ahead of its limit violations.
    return sorted(_input_violations(sol, single) + found, key=lambda v: v.sample or 0)
