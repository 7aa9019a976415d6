"""Statics of the thrust mechanism: the cylinders' wrench on the shield and the hold check.

Cylinder i pushes the shield at its shield point B_i (``P + R B_i`` in {A}) with the force
``f_i u_i``: ``u_i`` is the unit vector from the ring point toward the shield point, and
``f_i > 0`` pushes the shield forward. Summed, the forces are the wrench ``J^T f`` (the transpose
of the Jacobian of Eq. 19, 22, rows ``[u_i, R B_i x u_i]``): the force and the moment about the
shield origin B, both in {A} (:func:`shield_wrench`).

During a ring build the shield stands still while the cylinders behind a segment are released;
the others must hold it (the design contract, docs/statics.md). :func:`hold_check` decides
whether they can, with a linear program solved by HiGHS (``scipy.optimize.linprog``):

* the largest axial force the engaged cylinders can hold with no pitch or yaw moment, each force
  in [0, f_max] (``largest_force_n``; what limits it is ``binding``);
* a force distribution that holds the required force with the largest cylinder force as small
  as possible (min-max: ``forces``), which is that optimum scaled down.

scipy.optimize is imported on the first hold check (importing it takes about a second), not
with this module.
"""

from dataclasses import dataclass
import math
import numbers

import numpy as np

from .kinematics import solve

__all__ = ['HoldCheck', 'HoldSettings', 'hold_check', 'shield_wrench']

#: A cylinder whose optimal force is within this fraction of f_max of it is "at max force".
AT_MAX_TOLERANCE = 1e-7
#: A largest holdable force below this fraction of f_max is none: no moment balance exists.
NO_BALANCE_TOLERANCE = 1e-9
#: A required force this much (relative) above the largest holdable one still counts as held:
#: HiGHS meets its constraints to about 1e-9 of the scaled values.
FORCE_RTOL = 1e-9

# Columns of a Jacobian row [u, r x u]: the axial force (x of u) and the pitch and yaw moments
# (y and z of r x u) are constrained; lateral force (y, z of u) and roll moment (x of r x u)
# are not (the shield's skin on the ground takes them).
_AXIAL, _PITCH, _YAW = 0, 4, 5


def shield_wrench(jacobian, forces):
    """Force and moment that the cylinder forces exert on the shield: ``J^T f``.

    Parameters
    ----------
    jacobian : array-like, shape (n, 6) or (..., n, 6)
        Rows ``[u_i^T, (R B_i x u_i)^T]`` (Eq. 19, 22), as :attr:`IKSolution.jacobian
        <shield_ik_core.IKSolution.jacobian>` gives them: u_i in {A}, from ring point toward
        shield point; R B_i the shield point's offset from the shield origin, in {A} (m).
    forces : array-like, shape (n,) or (..., n)
        Axial cylinder forces f_i (N); positive pushes the shield forward (along u_i). Batch
        axes broadcast with the Jacobian's.

    Returns
    -------
    ndarray, shape (6,) or (..., 6)
        ``[F; M]``: the resultant force (N, in {A}) and its moment about the shield origin B
        (N m, in {A}); ``F[0]`` is the axial force along the ring axis, ``M[1]`` and ``M[2]``
        the pitch and yaw moments, ``M[0]`` the roll moment.

    Raises
    ------
    ValueError
        For a Jacobian whose last axis is not 6, forces that are not one per cylinder, or
        batch shapes that do not broadcast.

    Examples
    --------
    >>> import numpy as np
    >>> from shield_ik_core import default_machine, solve
    >>> m = default_machine()
    >>> sol = solve(m, m.retracted_position() + [1.0, 0, 0], [0, 0, 0, 1])
    >>> w = shield_wrench(sol.jacobian, np.full(27, 1e6))
    >>> round(float(w[0]) / 1e6, 6), bool(np.allclose(w[1:], 0, atol=1e-6))
    (27.0, True)
    """
    j = np.asarray(jacobian, dtype=float)
    f = np.asarray(forces, dtype=float)
    if j.ndim < 2 or j.shape[-1] != 6:
        raise ValueError(f'jacobian has shape {j.shape}: expected (n, 6) or (..., n, 6), rows '
                         '[u_i, R B_i x u_i]')
    n = j.shape[-2]
    if f.ndim < 1 or f.shape[-1] != n:
        raise ValueError(f'forces has shape {f.shape}: expected ({n},) or (..., {n}), one force '
                         'per cylinder (N)')
    try:
        np.broadcast_shapes(j.shape[:-2], f.shape[:-1])
    except ValueError:
        raise ValueError(f'the batch shapes of jacobian {j.shape} and forces {f.shape} do not '
                         'broadcast') from None
    return np.einsum('...ni,...n->...i', j, f)


@dataclass(frozen=True)
class HoldSettings:
    """What a hold check requires, from the parameters.

    Made by :func:`~shield_ik_core.config.hold_settings_from_parameters`.

    The field names are :func:`hold_check`'s keywords: ``hold_check(machine, p, q, released,
    **dataclasses.asdict(settings))``.

    Attributes
    ----------
    hold_force_n : float
        ``ring_build.hold_force_n``: axial force the engaged cylinders must hold (N).
    max_force_n : float
        ``thrust.max_cylinder_force_n``: largest force of one cylinder (N).
    min_engaged : int
        ``ring_build.min_engaged``: fewest cylinders that must stay engaged.
    """

    hold_force_n: float
    max_force_n: float
    min_engaged: int


@dataclass(frozen=True, eq=False)
class HoldCheck:
    """Result of :func:`hold_check`: can the engaged cylinders hold the shield?

    Attributes
    ----------
    feasible : bool
        True if at least ``min_engaged`` cylinders stay engaged and they can hold
        ``required_force_n`` along the ring axis with no pitch or yaw moment, each force within
        [0, f_max].
    forces : ndarray, shape (n,), or None
        A force distribution that does (N, in cylinder order; 0 for the released cylinders),
        with the largest force as small as possible. None when infeasible.
    largest_force_n : float
        The largest axial force (N) the engaged cylinders can hold with no pitch or yaw moment.
    binding : str
        What limits ``largest_force_n``: the cylinders at max force in that optimum
        (``'cylinders 5-10, 19-24 at max force (thrust.max_cylinder_force_n = 1.33 MN)'``), or
        ``'no moment balance: ...'`` when only zero force is balanced, or
        ``'no cylinder engaged'``.
    engaged : tuple of int
        1-based numbers of the engaged cylinders, ascending.
    required_force_n : float
        The axial force that was to be held (N).
    reason : str
        '' when feasible; otherwise one sentence naming what fails, starting ``hold check:``.
    """

    feasible: bool
    forces: np.ndarray
    largest_force_n: float
    binding: str
    engaged: tuple
    required_force_n: float
    reason: str

    def to_dict(self, cylinder_names):
        """JSON-ready summary, forces by cylinder name.

        Parameters
        ----------
        cylinder_names : sequence of str
            The machine's cylinder names (:attr:`Machine.cylinder_names
            <shield_ik_core.Machine.cylinder_names>`), in cylinder order.

        Returns
        -------
        dict
            ``feasible``, ``largest_force_n``, ``required_force_n``, ``binding``, ``reason``,
            ``engaged`` and ``released`` (1-based numbers) and ``forces`` (``{name: N}``, or
            None when infeasible).
        """
        names = list(cylinder_names)
        engaged = set(self.engaged)
        return {
            'feasible': bool(self.feasible),
            'largest_force_n': float(self.largest_force_n),
            'required_force_n': float(self.required_force_n),
            'binding': self.binding,
            'reason': self.reason,
            'engaged': list(self.engaged),
            'released': [i for i in range(1, len(names) + 1) if i not in engaged],
            'forces': None if self.forces is None else dict(zip(names, self.forces.tolist())),
        }


def _cylinder_list(numbers_):
    """'1, 2, 27' or '5-11, 19-24' (runs of three or more as ranges)."""
    runs = []
    for k in numbers_:
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    parts = []
    for lo, hi in runs:
        if hi - lo >= 2:
            parts.append(f'{lo}-{hi}')
        else:
            parts.extend(str(k) for k in range(lo, hi + 1))
    return ', '.join(parts)


def _cylinders(numbers_):
    return ('cylinder ' if len(numbers_) == 1 else 'cylinders ') + _cylinder_list(numbers_)


def _mn(value, other=None):
    """A force in MN with 3 significant digits, more if needed to tell it from ``other``."""
    for digits in range(3, 10):
        text = f'{value / 1e6:.{digits}g}'
        if other is None or text != f'{other / 1e6:.{digits}g}':
            break
    return f'{text} MN'


def _checked_released(released, n):
    """Sorted 1-based released numbers; ValueError naming bad, unknown or repeated ones."""
    if isinstance(released, (str, bytes)) or not hasattr(released, '__iter__'):
        raise ValueError(f'released = {released!r}: expected a sequence of 1-based cylinder '
                         f'numbers (1..{n})')
    items = list(released)
    bad = [x for x in items if isinstance(x, bool) or not isinstance(x, numbers.Integral)]
    if bad:
        raise ValueError(f'released: {", ".join(repr(x) for x in bad)} not a cylinder number: '
                         f'expected 1-based integers 1..{n}')
    items = [int(x) for x in items]
    unknown = sorted({x for x in items if not 1 <= x <= n})
    seen, repeated = set(), set()
    for x in items:
        (repeated if x in seen else seen).add(x)
    problems = []
    if unknown:
        problems.append(f'unknown cylinder number{"s" if len(unknown) > 1 else ""} '
                        f'{", ".join(map(str, unknown))} (the machine has cylinders 1..{n})')
    if repeated:
        problems.append(f'cylinder{"s" if len(repeated) > 1 else ""} '
                        f'{", ".join(map(str, sorted(repeated)))} given more than once')
    if problems:
        raise ValueError('released: ' + '; '.join(problems))
    return sorted(seen)


def _checked_number(name, value, low, strict):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or value < low or (strict and value == low):
        raise ValueError(f'{name} = {value!r}: expected a finite number '
                         f'{">" if strict else ">="} {low:g} (N)')
    return float(value)


def _linprog():
    from scipy.optimize import linprog     # ~1 s to import: on first use, not with the module
    return linprog


def _solved(result, what):
    if result.status != 0:
        raise RuntimeError(f'hold check: HiGHS failed on the {what} ({result.message})')
    return result.x


def _largest(axial, moments):
    """Maximise the axial force under the moment balance; x in units of f_max."""
    res = _linprog()(-axial, A_eq=moments, b_eq=np.zeros(2), bounds=(0.0, 1.0), method='highs')
    x = np.clip(_solved(res, 'largest holdable force'), 0.0, 1.0)
    return float(axial @ x), x


def hold_check(machine, position, orientation, released, hold_force_n, max_force_n,
               min_engaged=0):
    """Can the cylinders that stay engaged hold the shield while ``released`` are retracted?

    The engaged cylinders must together push ``hold_force_n`` along the ring axis (x of the
    wrench ``J^T f`` in {A}, :func:`shield_wrench`) with zero pitch and yaw moment about the
    shield origin (y and z of the moment), each force in [0, ``max_force_n``]; released
    cylinders carry none. Lateral force and roll moment are left free: the shield's skin on the
    ground takes them. The Jacobian is the pose's own (the cylinders are not exactly parallel).
    At least ``min_engaged`` cylinders must stay engaged.

    One linear program (HiGHS), in units of ``max_force_n`` and with moments divided by the
    mean shield-point radius: maximise the axial force under the moment balance. Its optimum
    x* gives ``largest_force_n`` and ``binding`` (the cylinders at max force in x*). The
    force distribution is the min-max one: the largest cylinder force as small as possible
    while holding the required force H with the balance. The constraints being homogeneous,
    that is x* scaled by H / ``largest_force_n`` (any distribution with largest force t,
    divided by t, is a candidate of the first program, so t >= f_max H / largest), hence no
    second program: the load is spread as evenly as the balance allows, all forces equal
    when the layout is symmetric, and no cylinder nearer its limit than it must be.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,)
        P, the shield origin in {A} (m): the pose the shield holds.
    orientation : array-like, shape (4,) or (3, 3)
        ``ring_R_shield`` as a quaternion (x, y, z, w) or a rotation matrix.
    released : iterable of int
        1-based numbers of the cylinders released (not bearing on the ring).
    hold_force_n : float
        Axial force the engaged cylinders must hold, N (``ring_build.hold_force_n``), >= 0.
    max_force_n : float
        Largest force of one cylinder, N (``thrust.max_cylinder_force_n``), > 0.
    min_engaged : int
        Fewest cylinders that must stay engaged (``ring_build.min_engaged``); 0: no minimum.

    Returns
    -------
    HoldCheck
        ``feasible``, ``forces`` (N, or None), ``largest_force_n``, ``binding``, ``engaged``,
        ``required_force_n`` and ``reason`` ('' when feasible).

    Raises
    ------
    ValueError
        For ``released`` with a non-integer, unknown (outside 1..n) or repeated number (the
        message names them); a negative or non-finite force, a non-positive ``max_force_n``,
        a negative ``min_engaged``; a pose that is not one finite pose.

    Examples
    --------
    >>> from shield_ik_core import default_machine
    >>> m = default_machine()
    >>> p = m.retracted_position() + [1.5, 0, 0]
    >>> check = hold_check(m, p, [0, 0, 0, 1], [1, 2, 27], 6.76e6, 1.33e6, min_engaged=12)
    >>> check.feasible, len(check.engaged), round(check.largest_force_n / 1e6, 1)
    (True, 24, 27.9)
    >>> print(check.binding)
    cylinders 3-12, 17-26 at max force (thrust.max_cylinder_force_n = 1.33 MN)
    """
    n = machine.cylinder_count
    out = _checked_released(released, n)
    required = _checked_number('hold_force_n', hold_force_n, 0.0, strict=False)
    f_max = _checked_number('max_force_n', max_force_n, 0.0, strict=True)
    if isinstance(min_engaged, bool) or not isinstance(min_engaged, numbers.Integral) \
            or min_engaged < 0:
        raise ValueError(f'min_engaged = {min_engaged!r}: expected an integer >= 0')
    if np.shape(position) != (3,):
        raise ValueError(f'position has shape {np.shape(position)}: expected (3,), one pose (m)')
    jacobian = solve(machine, position, orientation).jacobian
    if jacobian.shape != (n, 6) or not np.all(np.isfinite(jacobian)):
        raise ValueError('hold check needs one finite pose: the position and orientation give '
                         'a non-finite Jacobian')

    released_set = set(out)
    engaged = tuple(i for i in range(1, n + 1) if i not in released_set)
    index = np.array(engaged, dtype=int) - 1
    rows = jacobian[index]
    axial = rows[:, _AXIAL]
    moments = rows[:, [_PITCH, _YAW]].T / machine.derived['steering_length']

    if not engaged:
        largest, binding = 0.0, 'no cylinder engaged'
    else:
        largest_scaled, x_max = _largest(axial, moments)
        if largest_scaled < NO_BALANCE_TOLERANCE:
            largest = 0.0
            binding = ('no moment balance: the engaged cylinders cannot push without pitch '
                       'or yaw moment (as when all are on one side of the shield axis)')
        else:
            largest = f_max * largest_scaled
            at_max = [engaged[k] for k in np.flatnonzero(x_max >= 1.0 - AT_MAX_TOLERANCE)]
            who = (f'every engaged cylinder ({len(engaged)})' if len(at_max) == len(engaged)
                   else _cylinders(at_max))
            binding = f'{who} at max force (thrust.max_cylinder_force_n = {_mn(f_max)})'

    failures = []
    if len(engaged) < min_engaged:
        failures.append(f'only {len(engaged)} engaged, ring_build.min_engaged = {min_engaged}')
    holds = required <= largest * (1.0 + FORCE_RTOL)
    if not holds:
        if largest == 0.0:
            failures.append(f'{binding}; {_mn(required)} required (ring_build.hold_force_n)')
        else:
            failures.append(f'engaged cylinders can hold at most {_mn(largest, required)} '
                            'along the ring axis without pitch/yaw moment, '
                            f'{_mn(required, largest)} required (ring_build.hold_force_n); '
                            f'{binding}')
    forces = None
    if holds and not failures:
        forces = np.zeros(n)
        if required > 0.0:
            # The min-max distribution is the largest-force optimum scaled down (see above).
            scale = min(required / largest, 1.0)
            forces[index] = np.clip(f_max * scale * x_max, 0.0, f_max)
        forces.setflags(write=False)
    reason = '' if not failures else 'hold check: ' + '; '.join(failures)
    return HoldCheck(feasible=not failures, forces=forces, largest_force_n=largest,
                     binding=binding, engaged=engaged, required_force_n=required, reason=reason)
