"""The thrust mechanism's geometry and limits: ring points, shield points, closed lengths, groups.

A :class:`Machine` is immutable and fully validated on construction; every bad value raises
:class:`ConfigError` naming the parameter, the value and what was expected.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .schema import ParameterError

__all__ = ['ConfigError', 'Machine', 'TailClearance', 'clock_angles_deg', 'uniform_points',
           'DEFAULT_GROUP_NAMES', 'MIN_CYLINDERS', 'STROKE_TOLERANCE_M', 'RATE_TOLERANCE',
           'LimitBounds', 'check_ring_diameter']

#: Fewest cylinders accepted: the steering Jacobian (advance, pitch, yaw) needs rank 3.
MIN_CYLINDERS = 3
#: Default pressure zones: 90-degree sectors centred on top, left, bottom and right.
DEFAULT_GROUP_NAMES = ('A', 'B', 'C', 'D')
#: Strokes within this much (m) of a stroke limit count as on it (rounding at the limits).
STROKE_TOLERANCE_M = 1e-9
#: Relative rounding tolerance of the speed and acceleration limits: a rate up to
#: ``limit * (1 + RATE_TOLERANCE)`` counts as on the limit (a rate derived from poses exactly at
#: the limit rounds to a few ulp above it).
RATE_TOLERANCE = 1e-9
#: Two hinge points closer than this (m) are the same point.
DUPLICATE_POINT_TOLERANCE_M = 1e-6
#: Largest accepted | |axis| - 1 | of a given ring axis (it is normalised within it).
AXIS_NORM_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class LimitBounds:
    """A machine's stroke, speed and acceleration limits with their rounding tolerances.

    The one place where the tolerances are applied: a value is within a limit when it lies in
    ``[stroke_lo, stroke_hi]`` or ``|value| <= speed_tol`` / ``accel_tol``; one within the
    tolerance but beyond the limit is on it (publishers clip it onto ``stroke_min`` ...
    ``max_accel``). Arrays have shape (n,); a disabled limit is +inf.
    """

    stroke_min: np.ndarray   # m
    stroke_max: np.ndarray
    stroke_lo: np.ndarray    # stroke_min - STROKE_TOLERANCE_M
    stroke_hi: np.ndarray    # stroke_max + STROKE_TOLERANCE_M
    max_speed: np.ndarray    # m/s
    max_accel: np.ndarray    # m/s^2
    speed_tol: np.ndarray    # max_speed * (1 + RATE_TOLERANCE)
    accel_tol: np.ndarray    # max_accel * (1 + RATE_TOLERANCE)

    @classmethod
    def of(cls, stroke_min, stroke_max, max_speed, max_accel):
        """Bounds from the limits (arrays of shape (n,), +inf where disabled)."""
        vmax = np.array(max_speed, dtype=float)
        amax = np.array(max_accel, dtype=float)
        return cls(stroke_min, stroke_max, stroke_min - STROKE_TOLERANCE_M,
                   stroke_max + STROKE_TOLERANCE_M, vmax, amax,
                   vmax * (1.0 + RATE_TOLERANCE), amax * (1.0 + RATE_TOLERANCE))


class ConfigError(ParameterError):
    """A machine description that cannot be built; names the parameter, value and expectation."""

    def __init__(self, parameter, value, expected):
        self.value = value
        self.expected = expected
        super().__init__(parameter, f'{parameter} = {_short(value)}: expected {expected}')


def _short(value):
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 80 else text[:77] + '...'


def clock_angles_deg(cylinder_count, first_cylinder_angle_deg=0.0, numbering='counterclockwise'):
    """Clock angle of each cylinder in degrees from 12 o'clock toward the left (+y).

    ``numbering`` is as seen looking in the advance direction: 'counterclockwise' runs from
    12 o'clock toward 9 o'clock (the +y side), 'clockwise' toward 3 o'clock.

    Parameters
    ----------
    cylinder_count : int
        n, spaced evenly.
    first_cylinder_angle_deg : float
        Clock angle of cylinder 1 (deg).
    numbering : {'counterclockwise', 'clockwise'}

    Returns
    -------
    ndarray, shape (n,)
        Angles in [0, 360) deg, in cylinder order.
    """
    sign = {'counterclockwise': 1.0, 'clockwise': -1.0}[numbering]
    return (first_cylinder_angle_deg
            + sign * 360.0 * np.arange(cylinder_count) / cylinder_count) % 360.0


def uniform_points(radius, angles_deg):
    """Points on a circle in the plane x = 0 (Eq. 4), at the given clock angles.

    Parameters
    ----------
    radius : float
        R0 (m).
    angles_deg : array-like, shape (n,)
        Clock angles beta from 12 o'clock (+z) toward the left (+y) (deg).

    Returns
    -------
    ndarray, shape (n, 3)
        ``(0, R0 sin beta, R0 cos beta)`` (m), in the frame of the circle ({A} or {B}).
    """
    beta = np.radians(angles_deg)
    return np.stack([np.zeros_like(beta), radius * np.sin(beta), radius * np.cos(beta)], axis=1)


def _has_bool(value):
    """True if a (nested) list, tuple or array holds a bool: True is not the number 1 here."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == bool or (value.dtype == object
                                       and any(_has_bool(x) for x in value.ravel()))
    if isinstance(value, (list, tuple)):
        return any(_has_bool(x) for x in value)
    return False


def _numeric_array(name, value, expected):
    """``value`` as a float array; ConfigError for strings, bools and other non-numbers."""
    if isinstance(value, (str, bytes, dict)) or _has_bool(value):
        raise ConfigError(name, value, expected)
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ConfigError(name, value, expected) from None
    if raw.dtype.kind not in 'iuf':
        raise ConfigError(name, value, expected)
    return raw.astype(float)


def _finite_array(name, value, shape_desc, ndim_shape):
    arr = _numeric_array(name, value, f'a numeric array of {shape_desc}')
    if arr.shape != ndim_shape:
        raise ConfigError(name, value, f'{shape_desc}, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ConfigError(name, value, 'finite numbers (no NaN or inf)')
    return arr


def _finite_scalar(name, value, condition=None, expected=None):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(name, value, expected or 'a number')
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(name, value, expected or 'a finite number')
    if condition is not None and not condition(value):
        raise ConfigError(name, value, expected)
    return value


def _check_distinct(name, points):
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    gaps[np.diag_indices(len(points))] = np.inf
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    if gaps[i, j] < DUPLICATE_POINT_TOLERANCE_M:
        raise ConfigError(name, points[i], f'distinct points, but cylinders {min(i, j) + 1} and '
                          f'{max(i, j) + 1} share this point')


def _optional_limit(name, value, unit, n):
    """Per-cylinder limit from a scalar or n values; 0 or None disables it (stored as +inf).

    Returns None or an array of shape (1,) (one value for all cylinders) or (n,).
    """
    if value is None:
        return None
    expected = f'a non-negative limit in {unit} (0 disables it), one number or {n} values'
    arr = np.atleast_1d(_numeric_array(name, value, expected))
    if arr.shape not in ((1,), (n,)):
        raise ConfigError(name, value, f'{expected}, got shape {np.shape(value)}')
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ConfigError(name, value, expected)
    return np.where(arr == 0.0, np.inf, arr)


def _shoe_radius(ring_points):
    """Largest distance of a ring point from the ring axis (m): the radius of the shoe circle."""
    points = np.asarray(ring_points, float)
    return float(np.max(np.hypot(points[:, 1], points[:, 2])))


def check_ring_diameter(diameter_m, ring_points):
    """Refuse a ring outer diameter that does not enclose the circle of shoes.

    Parameters
    ----------
    diameter_m : float
        ``ring.outer_diameter_m`` (m).
    ring_points : array-like, shape (n, 3)
        A_i in the ring frame (m).

    Raises
    ------
    ConfigError
        Naming ``ring.outer_diameter_m`` unless it is larger than twice the largest shoe radius.
    """
    circle = 2.0 * _shoe_radius(ring_points)
    if not diameter_m > circle:
        raise ConfigError('ring.outer_diameter_m', diameter_m, 'a diameter larger than the '
                          f'circle of shoes (2 x the largest shoe radius = {circle:.6g} m)')


@dataclass(frozen=True)
class TailClearance:
    """What the tail gap (the paper's Delta r_i, its Fig. 1) needs: shield skin and ring surface.

    The shield is a straight cylinder of inner radius ``R_s = D/2 - shell thickness`` about its
    axis (the line through P along ``R x``); the rings are a cylinder of radius ``D_r/2`` about
    the ring axis x of {A}. The gap at clock angle beta is ``R_s`` minus the distance of the ring
    surface point ``(x_s, D_r/2 sin beta, D_r/2 cos beta)`` from the shield axis, at the ring's
    front face (x_s = 0) and at the station of the shield's tail end, the smaller of the two
    (docs/rings.md).

    Parameters
    ----------
    shield_diameter_m : float
        D, outer diameter of the shield (``geometry.shield_diameter_m``, m).
    shell_thickness_m : float
        Thickness of the shield skin at the tail (``geometry.shell_thickness_m``, m).
    tail_length_m : float
        Distance from the shield origin B back to the tail end along the shield axis
        (``geometry.tail_length_m``, m); 0 puts the tail end at B.
    ring_outer_diameter_m : float
        D_r, outer diameter of the segment rings (``ring.outer_diameter_m``, m).
    min_gap_m : float or None
        Smallest accepted gap (``limits.min_tail_gap_m``, m); None or 0 disables the limit
        (the gaps are still computed).
    front_length_m : float or None
        L_BC, distance from the cutterhead centre forward of B (``geometry.front_length_m``,
        m). Not used by the gap; kept so that the shield's length is described in one place.

    Raises
    ------
    ConfigError
        Naming the parameter, for a non-finite or non-physical value: the ring must fit inside
        the skin, and ``min_gap_m`` must be below the nominal gap ``R_s - D_r/2``.
    """

    shield_diameter_m: float
    shell_thickness_m: float
    tail_length_m: float
    ring_outer_diameter_m: float
    min_gap_m: float = None
    front_length_m: float = None

    def __post_init__(self):
        diameter = _finite_scalar('geometry.shield_diameter_m', self.shield_diameter_m,
                                  lambda d: d > 0, 'a positive diameter in m')
        shell = _finite_scalar('geometry.shell_thickness_m', self.shell_thickness_m,
                               lambda t: 0 <= t < diameter / 2,
                               f'a thickness in [0, D/2 = {diameter / 2:g}) m')
        tail = _finite_scalar('geometry.tail_length_m', self.tail_length_m, lambda x: x >= 0,
                              'a non-negative length in m')
        ring = _finite_scalar('ring.outer_diameter_m', self.ring_outer_diameter_m,
                              lambda d: d > 0, 'a positive diameter in m')
        inner = diameter / 2 - shell
        if not ring / 2 < inner:
            raise ConfigError('ring.outer_diameter_m', ring, 'a ring that fits inside the '
                              f'shield skin: less than 2 R_s = D - 2 x shell = {2 * inner:.6g} m')
        gap = self.min_gap_m
        if gap is not None:
            nominal = inner - ring / 2
            gap = _finite_scalar('limits.min_tail_gap_m', gap, lambda g: 0 <= g < nominal,
                                 f'a gap in m in [0, {nominal:.6g}) (below the nominal gap '
                                 'R_s - D_r/2; 0 disables the limit)') or None
        front = self.front_length_m
        if front is not None:
            front = _finite_scalar('geometry.front_length_m', front, lambda x: x >= 0,
                                   'a non-negative length in m')
        for name, value in (('shield_diameter_m', diameter), ('shell_thickness_m', shell),
                            ('tail_length_m', tail), ('ring_outer_diameter_m', ring),
                            ('min_gap_m', gap), ('front_length_m', front)):
            object.__setattr__(self, name, value)

    @property
    def shield_inner_radius_m(self):
        """R_s = D/2 - shell thickness (m)."""
        return self.shield_diameter_m / 2 - self.shell_thickness_m

    @property
    def ring_outer_radius_m(self):
        """D_r / 2 (m)."""
        return self.ring_outer_diameter_m / 2

    @property
    def nominal_gap_m(self):
        """The gap with the shield axis on the ring axis, R_s - D_r/2 (m)."""
        return self.shield_inner_radius_m - self.ring_outer_radius_m


@dataclass(frozen=True, eq=False)
class Machine:
    """Geometry and limits of an n-cylinder thrust mechanism.

    Parameters
    ----------
    ring_points : array-like, shape (n, 3)
        A_i, cylinder shoe centres on the segment ring, in the ring frame {A} (m).
    shield_points : array-like, shape (n, 3)
        B_i, front hinge centres on the backplane, in the shield frame {B} (m).
    closed_lengths : float or array-like, shape (n,)
        L_i, hinge-to-hinge distance at zero stroke (m), the paper's L (Eq. 7-8).
    stroke_min, stroke_max : float or array-like, shape (n,)
        Stroke range (m).
    max_speed : float or array-like or None
        Largest |stroke velocity| (m/s); None or 0 means no limit.
    max_accel : float or array-like or None
        Largest |stroke acceleration| (m/s^2); None or 0 means no limit.
    max_sway_angle_deg : float or None
        Largest angle between the cylinder axis and the ring axis at A_i, and between the cylinder
        axis and the shield axis at B_i (deg); None or 0 means no limit.
    max_condition_number : float or None
        Largest condition number of the steering Jacobian (see :mod:`.kinematics`).
    groups : dict of str to sequence of int, optional
        Pressure zones as 1-based cylinder numbers. Default: four 90-degree sectors.
    tail_clearance : TailClearance, optional
        Shield skin and ring surface for the tail gaps (``IKSolution.tail_gaps``) and their
        limit. Without it the gaps are NaN and never a violation.
    ring_axes : array-like, shape (n, 3), optional
        Unit normal of the ring face each shoe bears on, in {A}: the axis the ring sway at A_i
        is measured from. Default (None): the ring axis x for every cylinder. Set by
        :func:`~shield_ik_core.rings.attached_machine` for shoes on the next ring.

    Attributes
    ----------
    derived : dict
        What the hot paths of the kinematics read, computed once from the parameters: ring
        and shield points as (3, n) (``ring_T``, ``shield_T``), the stroke, speed and accel
        bounds, the sway limit's cosine, the group matrix, ``steering_length`` (m), the ring
        axes (3, n) or None (``ring_axes_T``) and the tail-gap data or None (``tail``). Not
        to be modified: the machine is immutable.
    """

    ring_points: np.ndarray
    shield_points: np.ndarray
    closed_lengths: np.ndarray
    stroke_min: np.ndarray
    stroke_max: np.ndarray
    max_speed: np.ndarray = None
    max_accel: np.ndarray = None
    max_sway_angle_deg: float = None
    max_condition_number: float = None
    groups: dict = None
    tail_clearance: TailClearance = None
    ring_axes: np.ndarray = None
    # Derived, hot-path layouts (components in rows, cylinders in columns).
    derived: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        try:
            n = len(self.ring_points)
        except TypeError:
            raise ConfigError('geometry.ring_points_m', self.ring_points,
                              'a list of (x, y, z) points') from None
        if n < MIN_CYLINDERS:
            raise ConfigError('geometry.cylinder_count', n, f'at least {MIN_CYLINDERS} cylinders')
        ring = _finite_array('geometry.ring_points_m', self.ring_points, f'shape ({n}, 3)', (n, 3))
        shield = _finite_array('geometry.shield_points_m', self.shield_points,
                               f'shape ({n}, 3) like the ring points', (n, 3))
        _check_distinct('geometry.ring_points_m', ring)
        _check_distinct('geometry.shield_points_m', shield)

        def per_cylinder(name, value):
            if np.ndim(value) == 0:
                return np.full(n, _finite_scalar(name, value))
            return _finite_array(name, value, f'{n} values, one per cylinder', (n,))

        # The parameter the user gave: one length for all, or one per cylinder.
        closed_name = ('geometry.closed_length_m' if np.ndim(self.closed_lengths) == 0
                       else 'geometry.closed_lengths_m')
        closed = per_cylinder(closed_name, self.closed_lengths)
        if np.any(closed <= 0):
            raise ConfigError(closed_name, self.closed_lengths, 'a positive length in m')
        smin = per_cylinder('limits.stroke_min_m', self.stroke_min)
        smax = per_cylinder('limits.stroke_max_m', self.stroke_max)
        if np.any(smin >= smax):
            raise ConfigError('limits.stroke_max_m', self.stroke_max, 'a value greater than '
                              f'limits.stroke_min_m = {_short(self.stroke_min)}')
        if np.any(closed + smin <= 0):
            raise ConfigError('limits.stroke_min_m', self.stroke_min, 'closed_length + '
                              'stroke_min > 0 (a cylinder cannot be shorter than 0)')
        vmax = _optional_limit('limits.max_speed_m_s', self.max_speed, 'm/s', n)
        amax = _optional_limit('limits.max_accel_m_s2', self.max_accel, 'm/s^2', n)
        sway = self.max_sway_angle_deg
        if sway is not None:
            sway = _finite_scalar('limits.max_sway_angle_deg', sway, lambda s: 0 <= s < 90,
                                  'an angle in [0, 90) deg (0 disables the limit)') or None
        cond = self.max_condition_number
        if cond is not None:
            cond = _finite_scalar('limits.max_condition_number', cond, lambda c: c == 0 or c >= 1,
                                  'a condition number >= 1 (0 disables the check)') or None
        groups = _build_groups(self.groups, ring)
        tail = self.tail_clearance
        if tail is not None:
            if not isinstance(tail, TailClearance):
                raise ConfigError('tail_clearance', tail, 'a TailClearance or None')
            check_ring_diameter(tail.ring_outer_diameter_m, ring)
        axes = self.ring_axes
        if axes is not None:
            axes = _finite_array('ring_axes', axes, f'shape ({n}, 3), one unit axis per '
                                 'cylinder', (n, 3))
            norms = np.linalg.norm(axes, axis=1)
            if np.any(np.abs(norms - 1.0) > AXIS_NORM_TOLERANCE) or np.any(axes[:, 0] <= 0):
                raise ConfigError('ring_axes', axes, 'unit vectors (within '
                                  f'{AXIS_NORM_TOLERANCE:g}) with a positive x component')
            axes = axes / norms[:, None]

        set_ = object.__setattr__
        for name, value in (('ring_points', ring), ('shield_points', shield),
                            ('closed_lengths', closed), ('stroke_min', smin),
                            ('stroke_max', smax), ('max_speed', vmax), ('max_accel', amax),
                            ('max_sway_angle_deg', sway), ('max_condition_number', cond),
                            ('groups', groups), ('ring_axes', axes)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            set_(self, name, value)
        group_matrix = np.zeros((len(groups), n))
        for g, members in enumerate(groups.values()):
            group_matrix[g, np.asarray(members) - 1] = 1.0 / len(members)
        inf = np.full(n, np.inf)
        set_(self, 'derived', {
            'ring_T': np.ascontiguousarray(ring.T),
            'shield_T': np.ascontiguousarray(shield.T),
            'stroke_lo': smin - STROKE_TOLERANCE_M,
            'stroke_hi': smax + STROKE_TOLERANCE_M,
            'vmax': inf if vmax is None else np.broadcast_to(vmax, (n,)).copy(),
            'amax': inf if amax is None else np.broadcast_to(amax, (n,)).copy(),
            # cos of the sway limit; -2 never trips, so "no limit" costs no branch.
            'cos_sway': -2.0 if sway is None else math.cos(math.radians(sway)),
            'group_matrix_T': np.ascontiguousarray(group_matrix.T),
            # Characteristic length that makes the pitch/yaw Jacobian columns dimensionless.
            'steering_length': float(np.mean(np.linalg.norm(shield[:, 1:], axis=1))) or 1.0,
            'ring_axes_T': None if axes is None else np.ascontiguousarray(axes.T),
            'tail': None if tail is None else _tail_tables(tail, ring),
        })

    # ------------------------------------------------------------------ constructors
    @classmethod
    def uniform(cls, cylinder_count, ring_radius, closed_length, stroke_min, stroke_max, *,
                shield_radius=None, first_cylinder_angle_deg=0.0, numbering='counterclockwise',
                **limits):
        """Uniform layout (Eq. 4): A_i and B_i on circles in the planes x = 0 of their frames.

        Cylinder 1 sits at ``first_cylinder_angle_deg`` from 12 o'clock; numbering runs
        'counterclockwise' (toward +y, the left) or 'clockwise' as seen looking forward.
        """
        if isinstance(cylinder_count, bool) or not isinstance(cylinder_count, (int, np.integer)) \
                or cylinder_count < MIN_CYLINDERS:
            raise ConfigError('geometry.cylinder_count', cylinder_count,
                              f'an integer >= {MIN_CYLINDERS}')
        ring_radius = _finite_scalar('geometry.ring_radius_m', ring_radius, lambda r: r > 0,
                                     'a positive radius in m')
        shield_radius = ring_radius if shield_radius is None else _finite_scalar(
            'geometry.shield_radius_m', shield_radius, lambda r: r > 0, 'a positive radius in m')
        first = _finite_scalar('geometry.first_cylinder_angle_deg', first_cylinder_angle_deg)
        if numbering not in ('counterclockwise', 'clockwise'):
            raise ConfigError('geometry.numbering', numbering,
                              "'counterclockwise' or 'clockwise' (as seen looking forward)")
        n = int(cylinder_count)
        # Checked here so that an error names the uniform layout's parameter.
        if np.ndim(closed_length) == 0:
            lengths = _finite_scalar('geometry.closed_length_m', closed_length)
        else:
            lengths = _finite_array('geometry.closed_length_m', closed_length,
                                    f'one length or {n} values, one per cylinder', (n,))
        if np.any(np.asarray(lengths) <= 0):
            raise ConfigError('geometry.closed_length_m', closed_length, 'a positive length in m')
        angles = clock_angles_deg(n, first, numbering)
        return cls(uniform_points(ring_radius, angles), uniform_points(shield_radius, angles),
                   closed_length, stroke_min, stroke_max, **limits)

    # ------------------------------------------------------------------ properties
    @property
    def cylinder_count(self):
        """Number of cylinders n."""
        return len(self.ring_points)

    @property
    def cylinder_names(self):
        """ROS joint names ``cylinder_01`` ... in cylinder order."""
        width = max(2, len(str(self.cylinder_count)))
        return [f'cylinder_{i + 1:0{width}d}' for i in range(self.cylinder_count)]

    @property
    def group_names(self):
        """Names of the pressure zones, in order."""
        return list(self.groups)

    @property
    def clock_angles_deg(self):
        """Clock angle of each ring point, degrees from 12 o'clock toward the left (+y)."""
        return np.degrees(np.arctan2(self.ring_points[:, 1], self.ring_points[:, 2])) % 360.0

    @property
    def limit_bounds(self):
        """The limits with their rounding tolerances (:class:`LimitBounds`)."""
        d = self.derived
        return LimitBounds.of(self.stroke_min, self.stroke_max, d['vmax'], d['amax'])

    def retracted_position(self):
        """Shield origin P with zero attitude where every stroke >= stroke_min, one equal (m).

        With zero attitude each stroke grows with the axial position x (while the shield point
        is ahead of its ring point), so the answer is the smallest x at which every cylinder
        has reached its stroke_min: the largest of the per-cylinder x. For layouts whose ring
        and shield points differ only along x and whose cylinders are alike (the uniform
        layout), every stroke is then at stroke_min.
        """
        lateral = self.shield_points[:, 1:] - self.ring_points[:, 1:]
        axial = np.sqrt(np.maximum((self.closed_lengths + self.stroke_min) ** 2
                                   - np.sum(lateral ** 2, axis=1), 0.0))
        x = float(np.max(self.ring_points[:, 0] + axial - self.shield_points[:, 0]))
        return np.array([x, 0.0, 0.0])

    def renumbered(self, order):
        """The same machine with cylinders taken in ``order`` (0-based indices into this one)."""
        order = np.asarray(order)
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        groups = {g: sorted(int(inverse[m - 1]) + 1 for m in members)
                  for g, members in self.groups.items()}
        args = self.constructor_arguments()
        for name in ('ring_points', 'shield_points', 'closed_lengths', 'stroke_min',
                     'stroke_max', 'max_speed', 'max_accel', 'ring_axes'):
            if args[name] is not None:
                args[name] = args[name][order]
        args['groups'] = groups
        return Machine(**args)

    def constructor_arguments(self):
        """Keyword arguments that rebuild this machine: ``Machine(**m.constructor_arguments())``.

        Per-cylinder limits come back as arrays (n,) with 0 for "no limit", as the constructor
        takes them; change some and build a variant (e.g. other ring points).

        Returns
        -------
        dict
            Every constructor parameter by name (copies, writable).
        """
        n = len(self.ring_points)

        def limit(arr):
            # Stored as (1,) or (n,) with +inf for "no limit"; the constructor takes 0.
            if arr is None:
                return None
            arr = np.broadcast_to(arr, (n,))
            return np.where(np.isinf(arr), 0.0, arr)
        return dict(ring_points=self.ring_points.copy(), shield_points=self.shield_points.copy(),
                    closed_lengths=self.closed_lengths.copy(), stroke_min=self.stroke_min.copy(),
                    stroke_max=self.stroke_max.copy(), max_speed=limit(self.max_speed),
                    max_accel=limit(self.max_accel), max_sway_angle_deg=self.max_sway_angle_deg,
                    max_condition_number=self.max_condition_number,
                    groups={g: list(m) for g, m in self.groups.items()},
                    tail_clearance=self.tail_clearance,
                    ring_axes=None if self.ring_axes is None else self.ring_axes.copy())


def _tail_tables(tail, ring):
    """What the kinematics read for the tail gaps, from a TailClearance and the ring points.

    The surface point of cylinder i is on the ring's outer circle at the clock angle of its
    ring point A_i: ``(D_r/2) (sin beta_i, cos beta_i)`` as (y, z), shape (2, n).
    """
    lateral = ring[:, 1:]
    radius = np.hypot(lateral[:, 0], lateral[:, 1])
    if np.any(radius < DUPLICATE_POINT_TOLERANCE_M):
        i = int(np.argmin(radius))
        raise ConfigError('geometry.ring_points_m', ring[i], 'ring points off the ring axis '
                          f'(cylinder {i + 1} has no clock angle for its tail gap)')
    rho = tail.ring_outer_radius_m
    inner = tail.shield_inner_radius_m
    gap = tail.min_gap_m
    return {
        'surface_T': np.ascontiguousarray((rho * lateral / radius[:, None]).T),
        'surface': np.ascontiguousarray(rho * lateral / radius[:, None]),     # (n, 2)
        'rho2': rho * rho,
        'tail_length': tail.tail_length_m,
        'inner_radius': inner,
        'min_gap': gap,
        # gap >= min_gap - tolerance  <=>  distance^2 <= (R_s - min_gap + tolerance)^2
        'max_distance2': (math.inf if gap is None
                          else (inner - gap + STROKE_TOLERANCE_M) ** 2),
    }


def _members(name, members, n):
    """1-based cylinder numbers of a group: integers (integral floats allowed), no bools."""
    where = f'groups.{name}'
    expected = 'a list of 1-based cylinder numbers (integers)'
    if isinstance(members, np.ndarray) and members.ndim == 1:
        members = members.tolist()
    if not isinstance(members, (list, tuple)):
        raise ConfigError(where, members, expected)
    out = []
    for m in members:
        if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, float, np.integer,
                                                                 np.floating)):
            raise ConfigError(where, members, f'{expected}, but found {m!r}')
        if not (math.isfinite(m) and float(m).is_integer()):
            raise ConfigError(where, members, f'{expected}, but found {m!r}')
        out.append(int(m))
    return out


def _build_groups(groups, ring):
    """Validate pressure zones; default: four 90-degree sectors (top, left, bottom, right)."""
    n = len(ring)
    if groups is not None and not isinstance(groups, dict):
        raise ConfigError('groups', groups, 'a mapping of group name to 1-based cylinder numbers')
    if groups is not None:
        for name in groups:
            if not isinstance(name, str) or not name:
                raise ConfigError('groups.names', list(groups), 'non-empty group names')
        groups = {name: _members(name, members, n) for name, members in groups.items()}
    if groups is None or all(len(m) == 0 for m in groups.values()):
        names = list(groups) if groups else list(DEFAULT_GROUP_NAMES)
        if len(names) != 4:
            raise ConfigError('groups.names', names,
                              'four names for the default sectors (top, left, bottom, right), '
                              'or member lists for every group')
        angles = np.degrees(np.arctan2(ring[:, 1], ring[:, 2]))
        sector = np.floor(((angles + 45.0) % 360.0) / 90.0).astype(int)
        result = {name: [int(i) + 1 for i in np.flatnonzero(sector == k)]
                  for k, name in enumerate(names)}
        empty = [name for name, members in result.items() if not members]
        if empty:
            raise ConfigError(f'groups.{empty[0]}', [], 'at least one cylinder in the sector')
        return result
    result = {}
    owner = {}
    for name, members in groups.items():
        if not members:
            raise ConfigError(f'groups.{name}', members,
                              'at least one cylinder (all groups explicit, or none)')
        for m in members:
            if not 1 <= m <= n:
                raise ConfigError(f'groups.{name}', members,
                                  f'cylinder numbers 1..{n}, but {m} does not exist')
            if m in owner:
                raise ConfigError(f'groups.{name}', members,
                                  f'each cylinder in one group, but {m} is also in {owner[m]}')
            owner[m] = name
        result[name] = sorted(members)
    return result
