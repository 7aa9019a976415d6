"""The correction curve in the tunnel frame: from the measured shield pose and the DTA.

The shield's origin B follows ``Q(c) = D(c) + h(c) n(c) + v(c) z`` over the DTA's chainage c
(plan length): D the DTA point, n the horizontal unit normal to the RIGHT of the plan tangent,
z up, h and v the planned offsets (:mod:`.offset`, :mod:`.planes`). This is exactly the point
whose deviation (docs/alignment.md) is ``(c, h, v)``, so the DTA's own curves, clothoids and
vertical curves add exactly, and beyond the correction the shield follows the DTA.

The shield's axis is the curve's tangent at B; its roll about the axis is held at the measured
value (steering does not control roll): ``tunnel_R_shield = Rz(yaw) Ry(pitch) Rx(roll)`` with
yaw the plan heading of Q' and pitch ``-atan(Q'_z / |Q'_xy|)`` (docs/conventions.md: positive
pitch turns the nose down). The start is the measured pose itself: h, v from the deviation of
B, and the trends from the axis direction, ``h' = (1 + kappa h) (d . n) / (d . t)`` and
``v' = |Q'_xy| d_z / |d_xy| - grade`` (d the shield axis, t the plan tangent, kappa the plan
curvature), so that the curve's first pose is the measured one.

Derivatives along the curve are exact, by second-order Taylor arithmetic ("jets") in the
chainage: the offsets' derivatives come from the plan (curvature piecewise constant), the
DTA's from its element formulas (heading, curvature, grade, vertical curvature), the
derivatives of its curvatures from the elements too (a clothoid's is constant, a line's and an
arc's zero, a circular vertical curve's from its radius; they enter the angular acceleration
alone); only for a table without elements (a CSV DTA) are they central differences over
``CURVATURE_STEP_M``. At the advance speed V of B along the curve, ``dc/dt = V / |Q'|``:
velocity ``Q' dc/dt``, acceleration ``Q'' (dc/dt)^2 + Q' d2c/dt2``, angular velocity and
acceleration from the Z-Y-X angle rates (Eq. 28, 35).
"""

from dataclasses import dataclass
import math

import numpy as np

from ..rotations import (angular_acceleration_from_euler, angular_velocity_from_euler_rates,
                         euler_zyx_from_matrix, matrix_from_euler_zyx)
from .errors import SteeringError
from .offset import MIN_RADIUS
from .planes import plan_planes

__all__ = ['CorrectionCurve', 'CurveSamples', 'plan_correction', 'start_state', 'StartState',
           'CURVATURE_STEP_M', 'MAX_DEVIATION', 'GUIDANCE_JUMP']

MAX_DEVIATION = 'steering.max_deviation_m'
GUIDANCE_JUMP = 'steering.max_guidance_jump_m'

#: Step (m) of the central differences of the DTA's curvatures (their chainage derivatives).
CURVATURE_STEP_M = 0.01

#: Relative slack of the 3-D radius check (the budget is first-order; see plan_correction).
_RADIUS_SLACK = 1e-9


def _atan2_jet(y, x):
    """Jet (value, d, dd) of atan2(y, x) from the jets of y and x."""
    y0, y1, y2 = y
    x0, x1, x2 = x
    den = x0 * x0 + y0 * y0
    num = x0 * y1 - y0 * x1
    num1 = x0 * y2 - y0 * x2
    den1 = 2.0 * (x0 * x1 + y0 * y1)
    return np.arctan2(y0, x0), num / den, (num1 * den - num * den1) / (den * den)


def _norm_jet(*components):
    """Jet of sqrt(sum of squares) of the component jets."""
    w0 = sum(c[0] * c[0] for c in components)
    w1 = sum(2.0 * c[0] * c[1] for c in components)
    w2 = sum(2.0 * (c[1] * c[1] + c[0] * c[2]) for c in components)
    s = np.sqrt(w0)
    return s, w1 / (2.0 * s), w2 / (2.0 * s) - w1 * w1 / (4.0 * s ** 3)


@dataclass(frozen=True)
class _Dta:
    """The DTA at chainages, in the alignment's local frame (its origin subtracted)."""

    xy: np.ndarray          # (N, 2)
    z: np.ndarray
    heading: np.ndarray     # mathematical (rad)
    kappa: np.ndarray       # plan curvature (1/m, left positive)
    kappa1: np.ndarray      # d kappa / dc
    grade: np.ndarray       # dz/dc
    z2: np.ndarray          # d2z/dc2
    z3: np.ndarray          # d3z/dc3


def _second(state):
    # The alignment gives the profile's curvature z'' / (1 + z'^2)^(3/2).
    return state.vertical_curvature * (1.0 + state.grade ** 2) ** 1.5


def _element_rates(alignment, c, grade, second):
    """d kappa / dc and d3z/dc3 from the alignment's elements, or None for a table.

    A clothoid's curvature is linear in its length, (k1 - k0) / L; lines and arcs have 0. A
    parabola's z'' is constant; a circle of radius R has z'' = (1 + z'^2)^(3/2) / R (signed),
    so z''' = 3 z' z''^2 / (1 + z'^2).
    """
    elements = getattr(alignment, 'plan_elements', ())
    segments = getattr(alignment, 'profile_segments', ())
    if not elements or not segments:
        return None
    starts = np.array([e.start_chainage for e in elements])
    rate = np.array([(e.end_curvature - e.start_curvature) / e.length if e.length > 0 else 0.0
                     for e in elements])
    kappa1 = rate[np.clip(np.searchsorted(starts, c, side='right') - 1, 0, len(starts) - 1)]
    seg_starts = np.array([g.start for g in segments])
    circle = np.array([g.kind == 'circle' for g in segments])
    on_circle = circle[np.clip(np.searchsorted(seg_starts, c, side='right') - 1, 0,
                               len(seg_starts) - 1)]
    z3 = np.where(on_circle, 3.0 * grade * second ** 2 / (1.0 + grade ** 2), 0.0)
    return kappa1, z3


def _dta(alignment, c):
    c = np.asarray(c, dtype=float)
    n = len(c)
    local = alignment.position(c, local=True)
    state = alignment.state(c)
    second = _second(state)
    rates = _element_rates(alignment, c, state.grade, second)
    if rates is None:
        # A table (no elements): central differences of the curvatures.
        h = CURVATURE_STEP_M
        lo = np.maximum(c - h, alignment.start)
        hi = np.minimum(c + h, alignment.end)
        both = alignment.state(np.concatenate([lo, hi]))
        span = hi - lo
        rates = ((both.curvature[n:] - both.curvature[:n]) / span,
                 (_second(both)[n:] - _second(both)[:n]) / span)
    return _Dta(local[:, :2], local[:, 2], state.heading, state.curvature, rates[0],
                state.grade, second, rates[1])


@dataclass(frozen=True)
class CurveSamples:
    """The shield on the correction curve at some chainages, in the tunnel frame.

    Positions are relative to the alignment's local origin (``origin``: add it for tunnel
    coordinates, :attr:`tunnel_positions`); everything else is frame-independent of it.

    Attributes
    ----------
    chainage : ndarray, shape (N,)
        Chainage of B's foot of perpendicular on the DTA (m).
    horizontal_m, vertical_m : ndarray, shape (N,)
        Planned offsets of B from the DTA (m; right, up).
    trend_horizontal, trend_vertical : ndarray, shape (N,)
        Their chainage derivatives (m/m).
    position : ndarray, shape (N, 3)
        B in the local tunnel frame (m).
    rotation : ndarray, shape (N, 3, 3)
        ``tunnel_R_shield``.
    velocity, angular_velocity, acceleration, angular_acceleration : ndarray, shape (N, 3)
        The motion at the advance speed, in the tunnel frame (m/s, rad/s, m/s^2, rad/s^2).
    curvature : ndarray, shape (N,)
        Absolute 3-D curvature of B's path (1/m).
    chainage_rate : ndarray, shape (N,)
        dc/dt (m/s).
    origin : ndarray, shape (3,)
        The alignment's local origin in the tunnel frame (m).
    """

    chainage: np.ndarray
    horizontal_m: np.ndarray
    vertical_m: np.ndarray
    trend_horizontal: np.ndarray
    trend_vertical: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray
    curvature: np.ndarray
    chainage_rate: np.ndarray
    origin: np.ndarray

    @property
    def tunnel_positions(self):
        """B in the tunnel frame (survey coordinates, m), shape (N, 3)."""
        return self.position + self.origin


def _shield_on_curve(dta, h, v, roll, speed):
    """Poses and motion of B on Q = D + h n + v z (module docstring), all (N, ...)."""
    h0, h1, h2 = h
    v0, v1, v2 = v
    th, k, k1 = dta.heading, dta.kappa, dta.kappa1
    zero = np.zeros_like(th)
    cos, sin = np.cos(th), np.sin(th)
    # A = 1 + kappa h: the plan speed of the parallel curve along the tangent.
    a_jet = (1.0 + k * h0, k1 * h0 + k * h1, 2.0 * k1 * h1 + k * h2)
    delta = _atan2_jet((-h1, -h2, zero), a_jet)
    yaw = (th + delta[0], k + delta[1], k1 + delta[2])
    plan_speed = _norm_jet(a_jet, (h1, h2, zero))
    rise = (dta.grade + v1, dta.z2 + v2, dta.z3)
    pitch_neg = _atan2_jet(rise, plan_speed)
    pitch = tuple(-p for p in pitch_neg)
    speed_c = _norm_jet(plan_speed, rise)       # |Q'|

    position = np.stack([dta.xy[:, 0] + h0 * sin, dta.xy[:, 1] - h0 * cos, dta.z + v0], -1)
    along, normal = a_jet[0], h1                # Q'_xy = A t + h' n, n = (sin, -cos)
    d1 = np.stack([along * cos + normal * sin, along * sin - normal * cos, rise[0]], -1)
    along2 = k1 * h0 + 2.0 * k * h1             # Q''_xy = (k' h + 2 k h') t + (h'' - k A) n
    normal2 = h2 - k * a_jet[0]
    d2 = np.stack([along2 * cos + normal2 * sin, along2 * sin - normal2 * cos, rise[1]], -1)

    rate = speed / speed_c[0]                   # dc/dt
    rate_dot = -speed * speed_c[1] / speed_c[0] ** 2 * rate
    euler = np.stack([np.full_like(th, roll), pitch[0], yaw[0]], -1)
    euler_rates = np.stack([zero, pitch[1] * rate, yaw[1] * rate], -1)
    euler_acc = np.stack([zero, pitch[2] * rate ** 2 + pitch[1] * rate_dot,
                          yaw[2] * rate ** 2 + yaw[1] * rate_dot], -1)
    curvature = (np.linalg.norm(np.cross(d1, d2), axis=-1) / speed_c[0] ** 3)
    return dict(position=position, rotation=matrix_from_euler_zyx(roll, pitch[0], yaw[0]),
                velocity=d1 * rate[:, None],
                acceleration=d2 * (rate ** 2)[:, None] + d1 * rate_dot[:, None],
                angular_velocity=angular_velocity_from_euler_rates(euler, euler_rates),
                angular_acceleration=angular_acceleration_from_euler(euler, euler_rates,
                                                                     euler_acc),
                curvature=curvature, chainage_rate=rate)


@dataclass(frozen=True)
class StartState:
    """The measured shield pose in DTA-relative terms (:func:`start_state`).

    Attributes
    ----------
    chainage : float
        Chainage of B's foot of perpendicular (m).
    horizontal_m, vertical_m : float
        B's offsets from the DTA (m; positive right, up).
    trend_horizontal, trend_vertical : float
        The offsets' chainage derivatives along the shield axis (m/m).
    roll : float
        Z-Y-X roll of ``tunnel_R_shield`` (rad), held along the plan.
    """

    chainage: float
    horizontal_m: float
    vertical_m: float
    trend_horizontal: float
    trend_vertical: float
    roll: float


def start_state(alignment, position, rotation):
    """The shield pose (B in ``tunnel``) as offsets and trends relative to the DTA at B.

    Parameters
    ----------
    alignment : Alignment
        The DTA (:mod:`shield_ik_core.alignment`).
    position : array-like, shape (3,)
        B in the tunnel frame (survey coordinates, m).
    rotation : array-like, shape (3, 3)
        ``tunnel_R_shield``; its first column is the shield axis.

    Returns
    -------
    StartState
        The trends are those of the shield axis (the curve's tangent at B), not the guidance
        display's (front - rear) / length, which also holds the DTA's curvature under the
        shield's length.
    """
    p = np.asarray(position, dtype=float)
    r = np.asarray(rotation, dtype=float)
    c, h, v = alignment.deviation(p)
    state = alignment.state(c)
    th, k, grade = float(state.heading), float(state.curvature), float(state.grade)
    t = np.array([math.cos(th), math.sin(th)])
    n = np.array([math.sin(th), -math.cos(th)])
    d = r[:, 0]
    along = float(d[:2] @ t)
    if along <= 0.0:
        raise SteeringError(MAX_DEVIATION, f'{MAX_DEVIATION}: the shield axis points '
                            f'{"across" if along == 0.0 else "against"} the DTA at chainage '
                            f'{c:.3f} (heading {math.degrees(math.atan2(d[1], d[0])):.1f} deg '
                            f'from east, DTA {math.degrees(th):.1f} deg)', chainage=c)
    a = 1.0 + k * h
    trend_h = a * float(d[:2] @ n) / along
    trend_v = math.hypot(a, trend_h) * float(d[2]) / math.hypot(d[0], d[1]) - grade
    roll = float(euler_zyx_from_matrix(r)[0])
    return StartState(float(c), float(h), float(v), trend_h, trend_v, roll)


@dataclass(frozen=True)
class CorrectionCurve:
    """The planned shield path from a measured pose back onto the DTA (module docstring).

    Attributes
    ----------
    alignment : Alignment
    start : StartState
    planes : PlanePlans
        The horizontal and vertical offset plans and their curvature budgets.
    settings : SteeringSettings
    samples : CurveSamples
        The curve over the horizon at ``samples_per_ring`` per ring width from the start
        (checked against the radius limit; :func:`~.pushes.plan_pushes` splits these).
    """

    alignment: object
    start: StartState
    planes: object
    settings: object
    samples: CurveSamples

    @property
    def start_chainage(self):
        """Chainage of B at the start (m)."""
        return self.start.chainage

    @property
    def length_m(self):
        """Chainage advanced until both planes are on the DTA (m)."""
        return self.planes.length_m

    @property
    def rings(self):
        """Ring widths until both planes are on the DTA."""
        return self.planes.rings

    @property
    def tolerance_reached_m(self):
        """Chainage advanced after which both offsets stay within the tolerance (m)."""
        return max(self.planes.horizontal.tolerance_reached_m,
                   self.planes.vertical.tolerance_reached_m)

    def offsets(self, chainage):
        """Planned (h, h', h'') and (v, v', v'') at chainages.

        Parameters
        ----------
        chainage : array-like
            Chainages (m) from the start on.

        Returns
        -------
        horizontal, vertical : tuple of ndarray
            Each (offset m, trend m/m, curvature 1/m).
        """
        s = np.asarray(chainage, dtype=float) - self.start.chainage
        return self.planes.horizontal.evaluate(s), self.planes.vertical.evaluate(s)

    def sample(self, chainage):
        """The shield on the curve at chainages (pose, twist and accel in the tunnel frame).

        Parameters
        ----------
        chainage : array-like, shape (N,)
            Chainages (m) within the alignment, from the start on.

        Returns
        -------
        CurveSamples
        """
        c = np.atleast_1d(np.asarray(chainage, dtype=float))
        h, v = self.offsets(c)
        dta = _dta(self.alignment, c)
        out = _shield_on_curve(dta, h, v, self.start.roll, self.settings.advance_speed_m_s)
        return CurveSamples(c, h[0], v[0], h[1], v[1],
                            origin=np.asarray(self.alignment.origin, dtype=float).copy(), **out)


def plan_correction(alignment, position, rotation, settings, *, horizon_rings=20,
                    samples_per_ring=10, allow_overshoot=False, previous=None):
    """Plan the correction curve from a measured shield pose back onto the DTA.

    Parameters
    ----------
    alignment : Alignment
        The DTA (:mod:`shield_ik_core.alignment`).
    position : array-like, shape (3,)
        B in the tunnel frame (survey coordinates, m).
    rotation : array-like, shape (3, 3)
        ``tunnel_R_shield``.
    settings : SteeringSettings
    horizon_rings : int
        Ring widths ahead over which the curve is sampled and the DTA's curvature taken for
        the budget; lengthened to the correction's (plus one ring) if that is longer. The
        samples stop at the alignment's end.
    samples_per_ring : int
        Samples per ring width (>= 1).
    allow_overshoot : bool
        As :func:`~.offset.plan_offset`.
    previous : CorrectionCurve, optional
        The running plan: the new fix must lie within ``steering.max_guidance_jump_m`` of it
        (plan and profile offset at the fix's chainage).

    Returns
    -------
    CorrectionCurve

    Raises
    ------
    SteeringError
        ``steering.max_deviation_m`` for a start farther off the DTA (or an axis pointing
        against it); ``steering.max_guidance_jump_m`` for a jump against ``previous``;
        ``steering.min_radius_m`` when the DTA leaves no curvature or the 3-D check fails;
        or as :func:`~.offset.plan_offset` (an overshoot the limits cannot avoid).

    Notes
    -----
    The curvature budget is first-order (:mod:`.planes`): ``sqrt((c_h + k_h)^2 + (c_v +
    k_v)^2) = 1 / R_min`` with the DTA's largest curvatures c along the horizon, each taken as
    ``c / (1 - c |e0|)`` (a parallel curve at the start offset e0 inside the bend). The exact
    3-D curvature of the sampled curve is checked; where the terms still neglected (relative
    size about ``c |e|`` for offsets beyond the start's, below 1 % within the deviation limit)
    exceed it, the budget is scaled down by the excess and the planes replanned.
    """
    start = start_state(alignment, position, rotation)
    for name, value in (('horizontal', start.horizontal_m), ('vertical', start.vertical_m)):
        if abs(value) > settings.max_deviation_m:
            raise SteeringError(
                MAX_DEVIATION, f'{MAX_DEVIATION} = {settings.max_deviation_m:g}: the shield is '
                f'{1000.0 * value:.1f} mm off the DTA ({name}) at chainage {start.chainage:.3f}',
                chainage=start.chainage)
    if previous is not None:
        (h, _, _), (v, _, _) = previous.offsets(start.chainage)
        jump = max(abs(start.horizontal_m - float(h)), abs(start.vertical_m - float(v)))
        if jump > settings.max_guidance_jump_m:
            raise SteeringError(
                GUIDANCE_JUMP, f'{GUIDANCE_JUMP} = {settings.max_guidance_jump_m:g}: the fix at '
                f'chainage {start.chainage:.3f} is {1000.0 * jump:.1f} mm from the running plan '
                f'(plan {1000.0 * (start.horizontal_m - float(h)):+.1f} mm, profile '
                f'{1000.0 * (start.vertical_m - float(v)):+.1f} mm)', chainage=start.chainage)
    w = settings.ring_width_m
    if int(samples_per_ring) != samples_per_ring or samples_per_ring < 1:
        raise ValueError(f'samples_per_ring = {samples_per_ring!r}: expected an integer >= 1')
    step = w / samples_per_ring
    rings = max(int(horizon_rings), 1)
    scale = 1.0
    dta = grid = None
    for _ in range(8):
        if dta is None:
            grid = start.chainage + step * np.arange(rings * samples_per_ring + 1)
            grid = grid[grid <= alignment.end + 1e-9]
            dta = _dta(alignment, grid)
            vertical = np.abs(dta.z2) / (1.0 + dta.grade ** 2) ** 1.5
            # A curve parallel to the DTA at offset e on the inside of a bend of curvature c
            # bends with c / (1 - c |e|): the start offset's share, taken up front.
            c_h, c_v = float(np.max(np.abs(dta.kappa))), float(np.max(vertical))
            dta_curvature = (c_h / (1.0 - min(c_h * abs(start.horizontal_m), 0.5)),
                             c_v / (1.0 - min(c_v * abs(start.vertical_m), 0.5)))
        planes = _plan(start, settings, dta_curvature, scale, allow_overshoot)
        needed = int(math.ceil(planes.length_m / w)) + 1
        if needed > rings and grid[-1] < alignment.end - 1e-9:
            rings, dta = needed, None           # the DTA's curvature over the whole correction
            continue
        h, v = planes.horizontal.evaluate(grid - start.chainage), \
            planes.vertical.evaluate(grid - start.chainage)
        out = _shield_on_curve(dta, h, v, start.roll, settings.advance_speed_m_s)
        worst = float(np.max(out['curvature']))
        if worst <= settings.max_curvature * (1.0 + _RADIUS_SLACK):
            samples = CurveSamples(grid, h[0], v[0], h[1], v[1],
                                   origin=np.asarray(alignment.origin, dtype=float).copy(), **out)
            return CorrectionCurve(alignment, start, planes, settings, samples)
        scale *= settings.max_curvature / worst * (1.0 - 1e-6)
    raise SteeringError(MIN_RADIUS, f'{MIN_RADIUS} = {settings.min_radius_m:g}: the curve still '
                        f'bends with radius {1.0 / worst:.1f} m after scaling the budget',
                        chainage=start.chainage)


def _plan(start, settings, dta_curvature, scale, allow_overshoot):
    from dataclasses import replace

    scaled = settings if scale == 1.0 else replace(
        settings, min_radius_m=settings.min_radius_m / scale)
    return plan_planes((start.horizontal_m, start.trend_horizontal),
                       (start.vertical_m, start.trend_vertical), scaled, dta_curvature,
                       allow_overshoot=allow_overshoot)
