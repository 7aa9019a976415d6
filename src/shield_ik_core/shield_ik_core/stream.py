"""A motion-safe setpoint stream: the setpoint generator between the IK and the hydraulic layer.

:class:`SetpointGenerator` turns a stream of target setpoints (strokes, stroke velocities, stroke
accelerations, each shape (n,), SI units; usually exact IK solutions) into the stream a machine
may execute. Between any two consecutive outputs, for every cylinder (tolerances in
:func:`consistency_tolerances` and :data:`STEP_TOLERANCE_M`):

- ``|stroke step| <= max_speed dt`` and ``|velocity step| <= max_accel dt``;
- ``|velocity| <= max_speed``, ``|acceleration| <= max_accel``, strokes in [stroke_min,
  stroke_max];
- the velocities and accelerations describe the strokes: each output is a knot of a C2
  piecewise-cubic trajectory whose acceleration is linear within a tick, so
  ``v1 - v0 = (a0 + a1) dt / 2`` and ``x1 - x0 = (v0 + v1) dt / 2 + (a0 - a1) dt^2 / 12``;
  the trapezoid rule for strokes therefore holds to ``max_accel dt^2 / 6``.

While the target moves within the limits and the generator is on it, the output *is* the target
(mode TRACKING, the identity). Otherwise (a jump, a start from measured strokes, a recovery, a
target faster than the limits) the generator moves toward the target in near-minimal time, every
cylinder on one common time scaling, and rejoins exact tracking without overshoot (mode
TRANSITION). :meth:`SetpointGenerator.stop` brings every cylinder to standstill within
max_accel, all stopping at the same tick (STOPPING), then holds (STOPPED). Limits may change at
run time (:meth:`SetpointGenerator.set_limits`) without a velocity jump: at once when the stream
is within the new ones, otherwise once it has braked onto them under the limits in force.

The transition plan (docs/stream.md): in error coordinates ``e = x - x_target(t)`` (the target
extrapolated with its velocity and acceleration), each cylinder follows three phases with common
switching ticks shared by all cylinders: n1 ticks of constant error acceleration p_i, n2 ticks of
cruise, n3 ticks of constant error acceleration q_i, then the target. For given (n1, n2, n3) the
per-cylinder p_i, q_i and cruise velocity c_i follow in closed form (linear in the cylinder's
error state), so the motion is one common time scaling; from rest, or from a jump while tracking,
it is a straight line in stroke space. The generator picks the feasible (n1, n2, n3) with the
fewest ticks, by a vectorised closed-form search, on every tick (re-planning against the newest
target). Pure numpy, no Python loop over cylinders.
"""

from dataclasses import dataclass
import enum
import math
from typing import NamedTuple

import numpy as np

__all__ = ['SetpointGenerator', 'StreamLimits', 'StreamMode', 'StreamSample',
           'STEP_TOLERANCE_M', 'STEP_TOLERANCE_M_S', 'TIME_SCALE_MARGIN',
           'VELOCITY_CONSISTENCY_FRACTION', 'consistency_tolerances', 'stream_violations',
           'time_scale']

#: Rounding tolerance on a stroke step (m) and on the stroke range: ``|x1 - x0| <= max_speed dt
#: + STEP_TOLERANCE_M``.
STEP_TOLERANCE_M = 1e-9
#: Rounding tolerance on a velocity step (m/s): ``|v1 - v0| <= max_accel dt + STEP_TOLERANCE_M_S``;
#: also the absolute part of the velocity-consistency tolerance.
STEP_TOLERANCE_M_S = 1e-9
#: The velocity step agrees with the trapezoid of the accelerations to this fraction of the
#: largest velocity step, ``max_accel dt`` (the generator's own steps agree to rounding; a target
#: is tracked as it is only while it agrees to this).
VELOCITY_CONSISTENCY_FRACTION = 0.01
#: Relative rounding tolerance on the speed and acceleration limits (as the core's RATE_TOLERANCE).
_RATE_TOL = 1e-9
#: A plan may reach the limits to this relative tolerance: re-solving a plan near its end
#: divides small differences of strokes, which rounds at about 1e-16 m / error. The knot is then
#: clipped onto the limits exactly (docs/stream.md).
_PLAN_TOL = 1e-6
#: Rounding of a re-solved plan's knot accelerations, in ulps of the strokes over dt^2 (_warm).
_ROUNDING_ULPS = 8.0
#: :func:`time_scale` brings a motion onto this fraction of the limits. Both users (the
#: generator's transition, the node's scale_speed) hand the generator a scaled target whose
#: strokes run ahead of the stream, which the plan follows with the room V - k v beside it:
#: so the margin is a trade, not a rounding guard. On a mildly too fast target the stream runs
#: at about margin x V (at 1.01 V: 0.978 V with 0.95, 0.953 V with 0.9); a faster one uses up
#: the room and falls back to the target at rest, which brakes (at 1.2 V: 0.65 V with 0.95,
#: 0.71 V with 0.9). A rounding margin only (1 - 1e-9, the node's former) leaves no room:
#: 0.5 V at 1.01 V. 0.95 also keeps a scaled knot viable (A dt / 2 < 0.05 V) and is the
#: margin of the figures in docs/stream.md (bench/bench_time_scale.py).
TIME_SCALE_MARGIN = 0.95
#: Fallback plan: the target's velocity scaled to at most this fraction of max_speed, zero accel.
_FALLBACK_SPEED_FRACTION = 0.8
#: A plan without a final phase is accepted if it ends this close to the target (m).
_END_RESIDUAL_M = 1e-12
_COARSE = 12          # geometric grid of phase-1 lengths, first pass
#: Near a stroke end every knot can still stop in the range if the next tick is this many times
#: as long as this one (a missed tick; three times as long is not covered, docs/stream.md).
#: Judged with this tick's dt alone, a plan braking onto the end or a tracked knot was tight,
#: and a tick two or three periods long left no knot within max_accel: the stream reached the
#: end at speed and jumped to up to 270 x max_accel to stay in range.
_LATE_TICKS = 2.0
#: Fractions of the way from the braking knot to the wanted one tried near a stroke end (_advance).
_CREEP = np.array([0.5, 0.2, 0.05, 0.01, 0.0])[:, None]
#: ndarray.max() without its Python wrapper (the same reduction, NaN propagates): the tick's path.
_max = np.maximum.reduce
_FINE = 8             # second pass, between the neighbours of the best


class StreamMode(enum.Enum):
    """What the generator is doing; ``mode.value`` is the text for people."""

    TRACKING = 'tracking: the output is the target'
    TRANSITION = 'transition: moving toward the target within the limits'
    STOPPING = 'stopping: decelerating to standstill within max_accel'
    STOPPED = 'stopped: holding at standstill'


@dataclass(frozen=True, eq=False, init=False)
class StreamSample:
    """One output of the generator.

    Attributes
    ----------
    strokes, velocities, accelerations : ndarray, shape (n,)
        The setpoint (m, m/s, m/s^2). The generator's own arrays are not shared: a caller may keep
        or modify them.
    mode : StreamMode
        The mode this sample was made in.
    remaining_s : float
        TRANSITION: the planned time until the output rejoins the target (s); STOPPING: until
        standstill; 0 in TRACKING and STOPPED.
    target_scale : float
        1, or the time-scaling factor k < 1 applied to a target faster than the limits
        (velocities times k, accelerations times k^2) in the plan of this tick.
    setpoint : ndarray, shape (3, n)
        The same setpoint as one read-only block whose rows are ``strokes``, ``velocities`` and
        ``accelerations`` (for whole-setpoint checks); None for a sample made by hand.
    """

    strokes: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    mode: StreamMode
    remaining_s: float = 0.0
    target_scale: float = 1.0
    setpoint: np.ndarray = None

    def __init__(self, strokes, velocities, accelerations, mode, remaining_s=0.0,
                 target_scale=1.0, setpoint=None):
        # One dict update, not the frozen dataclass's object.__setattr__ per field (a sample
        # per tick).
        self.__dict__.update(strokes=strokes, velocities=velocities, accelerations=accelerations,
                             mode=mode, remaining_s=remaining_s, target_scale=target_scale,
                             setpoint=setpoint)


def consistency_tolerances(dt, max_accel):
    """The tolerances of the consistency rules for one tick of ``dt`` seconds.

    Parameters
    ----------
    dt : float
        The tick (s).
    max_accel : float or array-like, shape (n,)
        Acceleration limit (m/s^2).

    Returns
    -------
    stroke_tol : ndarray
        ``|x1 - x0 - (v0 + v1) dt / 2| <= stroke_tol`` (m): ``max_accel dt^2 / 6 + 1e-9``, the
        largest defect of the trapezoid rule on the generator's piecewise-cubic stream.
    velocity_tol : ndarray
        ``|v1 - v0 - (a0 + a1) dt / 2| <= velocity_tol`` (m/s): ``0.01 max_accel dt + 1e-9``.
    """
    amax = np.asarray(max_accel, dtype=float)
    return (amax * dt * dt / 6.0 + STEP_TOLERANCE_M,
            VELOCITY_CONSISTENCY_FRACTION * amax * dt + STEP_TOLERANCE_M_S)


def stream_violations(times, strokes, velocities, accelerations, max_speed, max_accel,
                      stroke_min, stroke_max, limit=10):
    """Every broken stream rule in a recorded stream, as text (empty list: the stream is safe).

    Checks each sample (finite, within the limits) and each consecutive pair (step bounds and
    the consistency rules, with ``dt`` the difference of the times).

    Parameters
    ----------
    times : array-like, shape (N,)
        Sample times (s), strictly increasing.
    strokes, velocities, accelerations : array-like, shape (N, n)
        The stream (m, m/s, m/s^2).
    max_speed, max_accel, stroke_min, stroke_max : float or array-like, shape (n,)
        The limits.
    limit : int
        At most this many messages (then one line saying how many more).

    Returns
    -------
    list of str
        One line per broken rule: ``'sample 12 -> 13, cylinder 4: stroke step 1.2e-3 m > ...'``.
    """
    t = np.asarray(times, dtype=float)
    x, v, a = (np.atleast_2d(np.asarray(z, dtype=float)) for z in
               (strokes, velocities, accelerations))
    vmax = np.broadcast_to(np.asarray(max_speed, float), x.shape[1:])
    amax = np.broadcast_to(np.asarray(max_accel, float), x.shape[1:])
    lo = np.broadcast_to(np.asarray(stroke_min, float), x.shape[1:])
    hi = np.broadcast_to(np.asarray(stroke_max, float), x.shape[1:])
    out = []

    def report(mask, text):
        for k, i in zip(*np.nonzero(mask)):
            out.append(text(k, i))

    with np.errstate(invalid='ignore', over='ignore'):
        bad = ~(np.isfinite(x) & np.isfinite(v) & np.isfinite(a))
        report(bad, lambda k, i: f'sample {k}, cylinder {i + 1}: not finite')
        report(~((x >= lo - STEP_TOLERANCE_M) & (x <= hi + STEP_TOLERANCE_M)) & ~bad,
               lambda k, i: f'sample {k}, cylinder {i + 1}: stroke {x[k, i]:.9g} m outside '
                            f'[{lo[i]:g}, {hi[i]:g}]')
        report(np.abs(v) > vmax * (1 + _RATE_TOL),
               lambda k, i: f'sample {k}, cylinder {i + 1}: |velocity| {abs(v[k, i]):.9g} '
                            f'm/s > {vmax[i]:g}')
        report(np.abs(a) > amax * (1 + _RATE_TOL),
               lambda k, i: f'sample {k}, cylinder {i + 1}: |acceleration| {abs(a[k, i]):.9g} '
                            f'm/s^2 > {amax[i]:g}')
        dt = np.diff(t)[:, None]
        if np.any(~(dt > 0)):
            k = int(np.argmax(~(dt[:, 0] > 0)))
            out.append(f'sample {k} -> {k + 1}: time does not increase')
            dt = np.where(dt > 0, dt, np.nan)
        dx, dv = np.diff(x, axis=0), np.diff(v, axis=0)
        xtol, vtol = consistency_tolerances(dt, amax)
        checks = [
            (np.abs(dx) - vmax * dt, STEP_TOLERANCE_M, 'stroke step', 'm'),
            (np.abs(dv) - amax * dt, STEP_TOLERANCE_M_S, 'velocity step', 'm/s'),
            (np.abs(dx - (v[:-1] + v[1:]) * dt / 2) - xtol, 0.0,
             'stroke step - (v0 + v1) dt / 2', 'm'),
            (np.abs(dv - (a[:-1] + a[1:]) * dt / 2) - vtol, 0.0,
             'velocity step - (a0 + a1) dt / 2', 'm/s'),
        ]
        for excess, tol, name, unit in checks:
            report(excess > tol, lambda k, i, e=excess, n=name, u=unit:
                   f'sample {k} -> {k + 1}, cylinder {i + 1}: {n} beyond its bound by '
                   f'{e[k, i]:.3g} {u}')
    if len(out) > limit:
        out = out[:limit] + [f'and {len(out) - limit} more']
    return out


def time_scale(velocities, accelerations, max_speed, max_accel):
    """The time-scaling factor k that slows a motion onto the limits: the core's only one.

    Playing a motion 1/k times as long scales its velocities by k and its accelerations by k^2
    (the strokes' too, for a pose whose twist is scaled by k and its derivative by k^2). This is
    the largest ``k <= 1`` with ``k |v_i| <= m max_speed_i`` and ``k^2 |a_i| <= m max_accel_i``
    for every i, ``m = TIME_SCALE_MARGIN``: one factor for all cylinders. The generator's
    transition toward a target faster than the limits and the node's scale_speed both use this
    function, so both scale onto the same fraction of the limits.

    Parameters
    ----------
    velocities, accelerations : array-like, shape (n,)
        The motion's stroke velocities (m/s) and accelerations (m/s^2), finite.
    max_speed, max_accel : float or array-like, shape (n,)
        The limits (m/s, m/s^2), finite and > 0.

    Returns
    -------
    float
        k in (0, 1]: 1 when the motion is within the margin already (or at rest).

    Raises
    ------
    ValueError
        For a non-finite rate or a limit that is not finite and > 0 (named), or shapes that do
        not broadcast.

    Examples
    --------
    >>> round(time_scale([0.3, -0.15], [0.0, 0.0], 0.1, 0.02), 6)      # 0.95 * 0.1 / 0.3
    0.316667
    """
    v = np.abs(np.asarray(velocities, dtype=float))
    a = np.abs(np.asarray(accelerations, dtype=float))
    vmax = np.asarray(max_speed, dtype=float)
    amax = np.asarray(max_accel, dtype=float)
    for name, value in (('velocities', v), ('accelerations', a)):
        bad = ~np.isfinite(np.atleast_1d(value))
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f'{name}[{i}] = {float(np.atleast_1d(value)[i])!r}: expected a '
                             'finite number')
    for name, value in (('max_speed', vmax), ('max_accel', amax)):
        if not np.all(np.isfinite(value) & (value > 0)):
            raise ValueError(f'{name} = {value.tolist()}: expected finite values > 0')
    # k <= m V / |v| and k <= sqrt(m A / |a|): 1 / k is the largest of 1, |v| / (m V) and
    # sqrt(|a| / (m A)) (a cylinder at rest gives 0, no bound).
    rv = float(np.max(v / vmax)) / TIME_SCALE_MARGIN
    ra = float(np.max(a / amax)) / TIME_SCALE_MARGIN
    return 1.0 / max(1.0, rv, math.sqrt(ra))


def _vector(name, value, n):
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f'{name}: expected a scalar or shape ({n},), got shape {arr.shape}')
    return arr


def _frozen(arr):
    arr.flags.writeable = False
    return arr


def _stop_point(dt, x, v, a, amax, tick=None, amax_dt=None):
    """Where each cylinder comes to rest from knot (x, v, a), braking alone at ``amax``.

    ``tick`` (:class:`_Tick` of this dt) and ``amax_dt`` (``amax * dt``) are the hot path's
    cached constants, optional. The result is only compared with the stroke range: it equals
    the plain knot-model sum but for the sign of a zero.
    """
    t = _Tick(dt) if tick is None else tick
    h = v + t.half_dt * a
    m1 = np.ceil(np.abs(h) / (amax * t.dt if amax_dt is None else amax_dt) - t.eps)
    # Braking knot d = -h / (m1 dt); at m1 = 0 its weight below is exactly 0, which makes
    # the where(m1 > 0, d, 0) of the plain sum unnecessary (d is finite there).
    d = h / (np.maximum(m1, t.one) * t.neg_dt)
    ticks = m1 + t.one
    # Knots: a, then m1 knots of d, then 0 (the knot-model sum of docs/stream.md).
    return x + v * (ticks * t.dt) + t.dt2 * (a * (t.half * (ticks - t.third))
                                             + d * (m1 * ticks - (t.half * m1) * ticks))


def _stops_in(dt, x, v, a, amax, lo, hi, tick=None, amax_dt=None):
    """Mask of the cylinders of knot (x, v, a) that stop within [lo, hi] braking at ``amax``,
    whether the next tick is ``dt`` long or ``_LATE_TICKS`` times as long (see there)."""
    xs = _stop_point(dt, x, v, a, amax, tick, amax_dt)
    late = _LATE_TICKS * dt
    # The way a longer tick adds toward either end before the braking knot: its velocity and
    # its acceleration toward that end (at rest, none: the stream still reaches the end).
    up = np.maximum(v, 0.0) + np.maximum(a, 0.0) * late
    down = np.minimum(v, 0.0) + np.minimum(a, 0.0) * late
    return (xs + down * late >= lo) & (xs + up * late <= hi)


class _Tick:
    """The hot path's scalars for one dt, as 0-d arrays.

    numpy converts a Python float operand on every call (about 0.25 us of a 0.45 us ufunc on
    (27,)); a 0-d float64 array of the same value costs nothing extra and gives the same bits.
    """

    __slots__ = ('key', 'dt', 'neg_dt', 'half_dt', 'half_dt2', 'dt2', 'dt2_3', 'dt2_6', 'k6',
                 'half', 'one', 'zero', 'eps', 'third', 'amax_dt', 'xv', 'x1', 'v1', 'rows',
                 'views', 'expect_limit', 'accel_limit', 'search')

    def __init__(self, dt):
        self.search = None       # the full search's _Search, made on its first use
        c = np.array
        self.dt, self.neg_dt, self.half_dt = c(dt), c(-dt), c(0.5 * dt)
        self.half_dt2 = c(0.5 * dt * dt)
        self.dt2, self.dt2_3, self.dt2_6 = c(dt * dt), c(dt * dt / 3.0), c(dt * dt / 6.0)
        self.k6 = c(6.0 / (dt * dt))
        self.half, self.one, self.zero = c(0.5), c(1.0), c(0.0)
        self.eps, self.third = c(1e-9), c(1.0 / 3.0)


class _Search:
    """The full search's constants for one dt and the working limits, kept on their :class:`_Tick`.

    0-d scalars (see :class:`_Tick`), the limits' rows stacked so that one ufunc call serves
    several, and scratch for :meth:`SetpointGenerator._evaluate`.
    """

    __slots__ = ('dt8', 'four', 'neg_one', 'neg_zero', 'tol', 'inf', 'two', 'room_min',
                 'amax2', 'speeds', 'rates', 'qpos', 'accels', 'signs', 'flips', 'kw', 'ka',
                 'limits', 'coarse', 'scratch')

    def __init__(self, gen, dt):
        c = np.array
        vmax, amax = gen._vmax, gen._amax
        # 8 mu dt as mu (8 dt): the same product, a power of 2 scales exactly.
        self.dt8, self.four, self.tol, self.inf = c(8.0 * dt), c(4.0), c(1.0 - 1e-12), c(math.inf)
        self.neg_one, self.neg_zero, self.two = c(-1.0), c(-0.0), c(2.0)
        self.room_min, self.amax2 = 1e-3 * vmax, 2.0 * amax
        self.speeds = np.stack([-vmax, vmax])                # minus the drift: vlo, vhi
        lo_rate = dt * amax                                  # a target without acceleration
        self.rates = np.stack([-lo_rate, lo_rate])[:, None]  # (2, 1, n), see _Errors
        self.qpos = 1.0 / lo_rate
        self.accels = np.stack([amax, amax])
        self.signs, self.flips = c([[1.0], [-1.0]]), c([[-1.0], [1.0]])
        # Rows of pd0, base, pd1: kw w0 + ka al0 (and e0 on the first).
        self.kw = c([[0.5 * dt], [1.0], [0.5 * dt]])
        self.ka = c([[dt * dt / 12.0], [0.5 * dt], [dt * dt / 4.0]])
        # _evaluate's bounds of |value| rows, then of -x_end and x_end: (rows, 1, n).
        vtol, atol = vmax * (1 + _PLAN_TOL), amax * (1 + _PLAN_TOL)
        self.limits = {True: np.stack([atol, atol, vtol, vtol, vtol, -gen._lo, gen._hi])[:, None],
                       False: np.stack([atol, atol, vtol, -gen._lo, gen._hi])[:, None]}
        self.coarse = {}         # grid size -> the coarse pass's n1 (K, 1), n1 dt and its square
        self.scratch = {}        # (K, accel) -> _evaluate's rows (rows, K, n)


class _Errors:
    """One tick's error state against the target model, and the plan's per-cylinder constants.

    The target model is ``x_t(tau) = xt + vt (tau - dt) + at (tau - dt)^2 / 2``, tau the time
    since the current knot (knot 0); the new knot is at tau = dt, where the model is the target.
    The bounds on the cruise error velocity c for phase-1 length n1 are ``offsets + n1 rates``
    row by row: with a target acceleration, rows base - n1 lo_rate, base + n1 hi_rate
    (|p + at| <= A) and vlo - n1 vslope, vhi - n1 vslope (|v| <= V at the cruise's start);
    without, the first two rows with offset base, and vlo, vhi (``speeds``) constant.
    """

    __slots__ = ('dt', 'xt', 'vt', 'at', 'accel', 'moving', 'e0', 'w0', 'vt0', 'vc0', 'pd0',
                 'base', 'pd1', 'speeds', 'rates', 'offsets', 'q', 'h', 'tick', 'srch')

    def __init__(self, gen, dt, xt, vt, at, accel):
        self.tick = t = gen._ticked(dt)
        s = t.search
        if s is None:
            s = t.search = _Search(gen, dt)
        self.srch = s
        self.dt, self.xt, self.vt, self.at = dt, xt, vt, at
        self.accel = accel
        self.moving = accel or bool(vt.any())
        x, v, a = gen._x, gen._v, gen._a
        self.e0 = e0 = x - (xt - t.dt * vt + t.half_dt2 * at)
        if accel:
            vt0, al0 = vt - t.dt * at, a - at
        else:
            vt0, al0 = vt, a
        self.vt0 = vt0
        self.w0 = w0 = v - vt0
        # pd(n1) = e0 + w0 dt (n1 + 1) / 2 + al0 dt^2 (3 n1 + 1) / 12 = pd0 + n1 pd1, and the
        # error velocity half a tick on (the knot model's "viability" velocity), base.
        z = np.multiply(s.kw, w0)
        z[0] += e0
        z += s.ka * al0
        self.pd0, self.base, self.pd1 = z
        # The state's velocity half a tick on (turning-point check).
        self.h = v + t.half_dt * a
        # Cruise velocity bounds at tau = (n1 + 1/2) dt: vlo - n1 vslope <= c <= vhi - n1 vslope.
        if accel:
            self.vc0 = drift = vt0 + t.half_dt * at
            n = len(x)
            off = self.offsets = np.empty((4, 1, n))
            off[0:2, 0] = self.base
            np.subtract(s.speeds, drift, out=off[2:4, 0])
            # lo_rate = dt (A + at), hi_rate = dt (A - at); vslope = dt at.
            pair = np.multiply(s.signs, at)
            pair += s.accels
            pair *= t.dt
            rates = self.rates = np.empty((4, 1, n))
            np.multiply(pair, s.flips, out=rates[0:2, 0])
            np.multiply(t.neg_dt, at, out=rates[2, 0])
            rates[3] = rates[2]
            # Phase 3: n3 >= u |pd| qpos (pd >= 0, q > 0) or u |pd| qneg; q = (qneg, qpos).
            self.q = 1.0 / pair
        else:
            self.vc0 = vt
            self.speeds = s.speeds - vt
            self.rates, self.q = s.rates, s.qpos


class StreamLimits(NamedTuple):
    """A generator's limits, each a read-only ndarray of shape (n,).

    Attributes
    ----------
    max_speed, max_accel : ndarray
        Stroke speed (m/s) and acceleration (m/s^2) limits.
    stroke_min, stroke_max : ndarray
        Stroke range (m).
    """

    max_speed: np.ndarray
    max_accel: np.ndarray
    stroke_min: np.ndarray
    stroke_max: np.ndarray


class SetpointGenerator:
    """Time-synchronised, limit-safe setpoint stream toward a moving target (see the module doc).

    Parameters
    ----------
    max_speed, max_accel : float or array-like, shape (n,)
        Stroke speed (m/s) and acceleration (m/s^2) limits, > 0 and finite.
    stroke_min, stroke_max : float or array-like, shape (n,)
        Stroke range (m), ``stroke_min < stroke_max``.
    n : int, optional
        Number of cylinders, needed only when every limit is a scalar.

    Attributes
    ----------
    strokes, velocities, accelerations : ndarray, shape (n,)
        The last output (read-only; None before :meth:`reset`).
    mode : StreamMode
        The mode of the last output.
    n : int
        Number of cylinders.
    max_speed, max_accel, stroke_min, stroke_max : ndarray, shape (n,)
        The limits in force (read-only), as :attr:`limits`.
    limits, new_limits : StreamLimits
        The limits in force, and the limits last given (the pending ones while
        :attr:`limits_pending`, else the limits in force).
    limits_pending : bool
        True while the stream still runs on earlier limits (:meth:`set_limits`).

    Notes
    -----
    Call :meth:`reset` first (measured strokes, bumpless start), then every tick either
    :meth:`step` (a target) or :meth:`stop` (no usable target); :meth:`set_limits` at any time.
    Every array the generator returns is read-only and never modified afterwards (no copy is
    needed to keep it). Not thread-safe.

    Examples
    --------
    >>> gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=3)
    >>> gen.reset([0.5, 0.5, 0.5]).mode is StreamMode.STOPPED
    True
    >>> s = gen.step(0.01, [0.6, 0.6, 0.6], [0.0] * 3, [0.0] * 3)
    >>> s.mode is StreamMode.TRANSITION and bool(s.strokes[0] < 0.6)
    True
    """

    # The search's constants, shared (read-only). Class attributes also keep an instance at
    # most 30 attributes, CPython's limit for key-sharing instance dicts, whose attribute
    # loads are faster (about 0.6 us of a 24 us tracking tick with 35).
    # Phase-1 lengths for the coarse search: about 25 % apart, 1 .. 1e7 ticks.
    _grid = _frozen(np.unique(np.round(1.25 ** np.arange(73))))
    _coarse_index = {}                                       # cache: grid size -> indices
    _unit = _frozen(np.linspace(0.0, 1.0, _FINE)[:, None])
    _small = _frozen(np.array([[1, 0, 0]], dtype=float))    # already on the target

    def __init__(self, max_speed, max_accel, stroke_min, stroke_max, n=None):
        sizes = {np.size(v) for v in (max_speed, max_accel, stroke_min, stroke_max)
                 if np.ndim(v) > 0}
        if n is None:
            if len(sizes) != 1:
                raise ValueError('n: give the number of cylinders, or limits of one shape (n,) '
                                 f'(got sizes {sorted(sizes) or "all scalar"})')
            n = sizes.pop()
        n = int(n)
        if n < 1:
            raise ValueError(f'n = {n}: expected at least 1 cylinder')
        self.n = n
        limits = self._validated(max_speed, max_accel, stroke_min, stroke_max)
        self._x = self._v = self._a = None
        self._block = None       # the last output (3, n); _x, _v, _a are its rows
        self._mode = StreamMode.STOPPED
        self._plan = None        # the remainder (n1, n2, n3) of the last tick's plan
        self._plan_dt = None     # its tick
        self._expect = None      # its next knot's error acceleration (n,)
        self._new = None         # the pending limits (set_limits), or None
        self._buf = np.empty((8, n))
        self._inv = np.empty((8, n))
        self._inv_dt = None      # the dt of _inv: the last tick's (s)
        self._dt = None          # the last tick's, kept when _inv is invalidated
        self._use(limits, limits)

    def _validated(self, max_speed, max_accel, stroke_min, stroke_max):
        limits = StreamLimits(*(_frozen(_vector(name, value, self.n)) for name, value in (
            ('max_speed', max_speed), ('max_accel', max_accel), ('stroke_min', stroke_min),
            ('stroke_max', stroke_max))))
        for name in ('max_speed', 'max_accel'):
            value = getattr(limits, name)
            if not np.all(np.isfinite(value) & (value > 0)):
                raise ValueError(f'{name} = {value.tolist()}: expected finite values > 0')
        lo, hi = limits.stroke_min, limits.stroke_max
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise ValueError(f'stroke_min = {lo.tolist()}, stroke_max = {hi.tolist()}: '
                             'expected finite values with stroke_min < stroke_max')
        return limits

    def _use(self, force, work):
        """Put ``force`` in force and work (judge targets, plan, brake) with ``work``.

        ``work`` is ``force`` but while new limits are pending; then it is the part of both:
        the smaller speed and acceleration limits, the overlap of the stroke ranges. Every
        knot obeys the limits in force: :meth:`_advance` keeps the strokes in their range and
        clips onto their speed; everything else uses the working limits.
        """
        self._lim = force
        self._f_neg_vmax = _frozen(-force.max_speed)
        self._vmax, self._amax, self._lo, self._hi = work
        self._neg_speed = self._f_neg_vmax if work is force else _frozen(-work.max_speed)
        self._neg_accel = _frozen(-work.max_accel)
        # Clips of whole blocks: the tracking output's three rows (the working limits), a
        # knot's strokes and velocities (the limits in force), (3, n) and (2, n) bounds.
        self._clips = (_frozen(np.stack([work.stroke_min, self._neg_speed, self._neg_accel])),
                       _frozen(np.stack([work.stroke_max, work.max_speed, work.max_accel])),
                       _frozen(np.stack([force.stroke_min, self._f_neg_vmax])),
                       _frozen(np.stack([force.stroke_max, force.max_speed])))
        self._mid = (work.stroke_min + work.stroke_max) / 2
        self._half = (work.stroke_max - work.stroke_min) / 2
        self._inv_speed = 1.0 / (work.max_speed * (1 + _PLAN_TOL))
        self._inv_accel = 1.0 / (work.max_accel * (1 + _PLAN_TOL))
        self._accel_min = float(work.max_accel.min())
        self._dt = self._last_dt()
        self._inv_dt = None      # the tracking bounds and the safe margins follow the limits
        self._safe = None
        self._plan = None        # a plan for other limits is no optimal remainder (warm start)

    # ------------------------------------------------------------------ state
    @property
    def strokes(self):
        return self._x

    @property
    def velocities(self):
        return self._v

    @property
    def accelerations(self):
        return self._a

    @property
    def mode(self):
        return self._mode

    @property
    def max_speed(self):
        return self._lim.max_speed

    @property
    def max_accel(self):
        return self._lim.max_accel

    @property
    def stroke_min(self):
        return self._lim.stroke_min

    @property
    def stroke_max(self):
        return self._lim.stroke_max

    @property
    def limits(self):
        return self._lim

    @property
    def new_limits(self):
        return self._lim if self._new is None else self._new

    @property
    def limits_pending(self):
        return self._new is not None

    def _set(self, x, v, a, mode, remaining=0.0, scale=1.0):
        return self._set_block(np.array((x, v, a)), mode, remaining, scale)

    def _set_block(self, block, mode, remaining=0.0, scale=1.0):
        """Make a new (3, n) block (shared with nothing) the output; read-only from now on."""
        block.flags.writeable = False
        self._block = block
        self._x, self._v, self._a = x, v, a = block
        self._mode = mode
        return StreamSample(x, v, a, mode, remaining, scale, block)

    # ------------------------------------------------------------------ public API
    def set_limits(self, max_speed, max_accel, stroke_min=None, stroke_max=None):
        """New limits, taking effect without a velocity or acceleration jump.

        If the last output is within the new limits they are in force at once. Otherwise the
        stream goes on under the limits in force (:attr:`limits_pending` is True) and brakes
        toward the new ones, each cylinder beyond the new speed limit at the smaller of the
        two max_accel, until an output is within them; they are in force from that output
        on. Meanwhile targets are judged by the new limits (and those in force): one beyond
        them is a transition toward them (time-scaled, or aimed at the new stroke range).

        "Within" means ``|v| <= max_speed``, ``|a| <= max_accel``, the strokes in the range,
        and, for the last tick's dt, ``|v + a dt / 2| <= max_speed`` (coasting keeps every
        rule) and a stop point in the range at max_accel. Moving with no tick yet (a reset
        with velocities), the end of the first tick decides. Before the first :meth:`reset`
        the limits are in force at once, and raised ones (none lower, no range narrower) are
        within as a rule. The limits in force change only here, in :meth:`reset` and at the
        end of :meth:`step` or :meth:`stop`: each step obeys the limits in force before the
        call, its output those after it.

        Parameters
        ----------
        max_speed, max_accel : float or array-like, shape (n,)
            Stroke speed (m/s) and acceleration (m/s^2) limits, > 0 and finite.
        stroke_min, stroke_max : float or array-like, shape (n,), optional
            Stroke range (m), ``stroke_min < stroke_max``; None keeps the range last given.
            While the strokes are outside the new range the limits stay pending; the new range
            must overlap the range in force (else the strokes could not move into it).

        Raises
        ------
        ValueError
            For a limit of the wrong shape or value, or a range that does not overlap the
            range in force (named); a refused call changes nothing. A call while limits are
            pending replaces them (the newest wins).
        """
        newest = self.new_limits
        new = self._validated(max_speed, max_accel,
                              newest.stroke_min if stroke_min is None else stroke_min,
                              newest.stroke_max if stroke_max is None else stroke_max)
        force = self._lim
        if self._new is None and all(np.array_equal(a, b) for a, b in zip(new, force)):
            return                                   # unchanged: keep the plan (warm start)
        if self._x is None:
            self._new = None                         # nothing moves yet
            self._use(new, new)
            return
        lo = np.maximum(force.stroke_min, new.stroke_min)
        hi = np.minimum(force.stroke_max, new.stroke_max)
        apart = ~(lo < hi)
        if apart.any():
            i = int(np.argmax(apart))
            raise ValueError(
                f'stroke_min[{i}] = {new.stroke_min[i]:g}, stroke_max[{i}] = '
                f'{new.stroke_max[i]:g}: the new range does not overlap the range in force '
                f'[{force.stroke_min[i]:g}, {force.stroke_max[i]:g}] (cylinder {i + 1}), so '
                'the stroke could not move into it')
        self._new = new
        self._use(force, StreamLimits(_frozen(np.minimum(force.max_speed, new.max_speed)),
                                      _frozen(np.minimum(force.max_accel, new.max_accel)),
                                      _frozen(lo), _frozen(hi)))
        self._settle(self._last_dt())

    def _last_dt(self):
        # (_bounds caches the dt of every tick: no store of its own on the hot path.)
        return self._dt if self._inv_dt is None else self._inv_dt

    def _settle(self, dt):
        """Put the pending limits in force if the last output is within them (set_limits)."""
        new, x, v, a = self._new, self._x, self._v, self._a
        tol = 1.0 + _RATE_TOL
        with np.errstate(all='ignore'):
            ok = ((np.abs(v) <= new.max_speed * tol).all()
                  and (np.abs(a) <= new.max_accel * tol).all()
                  and ((x >= new.stroke_min - STEP_TOLERANCE_M)
                       & (x <= new.stroke_max + STEP_TOLERANCE_M)).all())
            if ok and (v.any() or a.any()):
                if dt is None:
                    return
                # Viable (a1 = 0 is safe next), and able to stop in the range: otherwise the
                # new limits' first knot might break a rule they set.
                ok = ((np.abs(v + (0.5 * dt) * a) <= new.max_speed * tol).all()
                      and _stops_in(dt, x, v, a, new.max_accel,
                                    new.stroke_min - STEP_TOLERANCE_M,
                                    new.stroke_max + STEP_TOLERANCE_M).all())
        if ok:
            self._new = None
            self._use(new, new)

    def reset(self, strokes, velocities=None, accelerations=None):
        """Start at measured strokes (bumpless): the returned sample is the first setpoint.

        Parameters
        ----------
        strokes : array-like, shape (n,)
            Measured strokes (m); clipped into [stroke_min, stroke_max].
        velocities : array-like, shape (n,), optional
            Measured stroke velocities (m/s); default zero. Clipped into +-max_speed and to what
            can still stop within the stroke range at max_accel.
        accelerations : array-like, shape (n,), optional
            Stroke accelerations (m/s^2); default zero. Clipped into +-max_accel. (To start
            on a known setpoint, e.g. the last one of another generator.)

        Returns
        -------
        StreamSample
            The measured strokes (clipped), the velocities, zero accelerations; mode STOPPED at
            rest, STOPPING otherwise (then :meth:`step` or :meth:`stop` takes over).

        Raises
        ------
        ValueError
            For a wrong shape or a non-finite value (named).

        Notes
        -----
        The clipping is into the limits in force; pending limits take over when the start is
        within them (:meth:`set_limits`).
        """
        vmax, amax, lo, hi = self._lim
        x = np.clip(self._checked('strokes', strokes), lo, hi)
        v = np.zeros(self.n)
        if velocities is not None:
            v = np.clip(self._checked('velocities', velocities), -vmax, vmax)
            room = np.where(v > 0, hi - x, x - lo)
            v = np.sign(v) * np.minimum(np.abs(v), np.sqrt(2.0 * amax * room))
        a = np.zeros(self.n)
        if accelerations is not None:
            a = np.clip(self._checked('accelerations', accelerations), -amax, amax)
        self._plan = None
        sample = self._set(x, v, a,
                           StreamMode.STOPPING if v.any() or a.any() else StreamMode.STOPPED)
        if self._new is not None:
            self._settle(self._last_dt())
        return sample

    def step(self, dt, target_strokes, target_velocities, target_accelerations):
        """The next setpoint, ``dt`` seconds after the last one, toward the target at that time.

        Parameters
        ----------
        dt : float
            Time since the last output (s), > 0.
        target_strokes, target_velocities, target_accelerations : array-like, shape (n,)
            The target at the new tick's time (m, m/s, m/s^2), e.g. ``solve(...).strokes`` etc.

        Returns
        -------
        StreamSample
            The target itself (TRACKING) when it is within the limits and one consistent step
            from the last output; otherwise the next knot of the time-synchronised transition
            toward it (TRANSITION).

        Raises
        ------
        ValueError
            For a non-finite target value (named), a wrong shape, or a ``dt`` that is not a
            positive finite number.
        RuntimeError
            Before :meth:`reset`.
        """
        self._check_step(dt)
        xt = np.asarray(target_strokes, dtype=float)
        vt = np.asarray(target_velocities, dtype=float)
        at = np.asarray(target_accelerations, dtype=float)
        shape = (self.n,)
        if xt.shape != shape or vt.shape != shape or at.shape != shape:
            xt = self._checked('target_strokes', xt)
            vt = self._checked('target_velocities', vt)
            at = self._checked('target_accelerations', at)
        return self._step(dt, np.array((xt, vt, at)))

    def step_setpoint(self, dt, setpoint):
        """:meth:`step` toward a target given as one block, the node's per-tick call.

        ``setpoint`` (3, n) holds the target strokes, velocities and accelerations as its rows
        (e.g. ``solve(...).setpoint``). The same result as ``step(dt, *setpoint)``, with fewer
        numpy calls. The block is read, never kept or modified.
        """
        self._check_step(dt)
        target = np.asarray(setpoint, dtype=float)
        if target.shape != (3, self.n):
            raise ValueError(f'setpoint: expected shape (3, {self.n}), got {target.shape}')
        return self._step(dt, target)

    def _check_step(self, dt):
        if self._x is None:
            raise RuntimeError('SetpointGenerator: call reset(strokes) before step() or stop()')
        if not 0.0 < dt < math.inf:
            raise ValueError(f'dt = {dt!r}: expected a positive finite time step (s)')

    def _step(self, dt, target):
        """The step toward ``target`` (3, n), its shape checked by the callers."""
        # Every rule for the target as the next output, in one (8, n) buffer of
        # |value| / bound: steps, consistency (docs/stream.md), speed, accel, range, and
        # viability: |vt + at dt / 2| <= max_speed, so that coasting from it keeps every rule.
        # (A knot on the speed limit still accelerating has no next knot within max_speed
        # dt: every one breaks the stroke step by up to max_accel dt^2 / 6.) A non-finite
        # input fails it too, and is then named by _checked.
        b, inv = self._buf, self._bounds(dt)
        state = self._block
        with np.errstate(all='ignore'):
            np.subtract(target[0:2], state[0:2], out=b[0:2])          # x and v steps
            # rows 2, 3: (v0 + vt) (-dt / 2) + (xt - x0) and (a0 + at) (-dt / 2) + (vt - v0)
            np.add(state[1:3], target[1:3], out=b[2:4])
            b[2:4] *= -0.5 * dt
            b[2:4] += b[0:2]
            b[4:6] = target[1:3]
            np.subtract(target[0], self._mid, out=b[6])
            np.multiply(target[2], 0.5 * dt, out=b[7])
            b[7] += target[1]
            np.abs(b, out=b)
            b *= inv
            if _max(b, axis=None) <= 1.0 and self._stoppable(dt, target, b[6]):
                self._plan = None
                lo3, hi3, _, _ = self._clips
                sample = self._set_block(np.minimum(np.maximum(target, lo3), hi3),
                                         StreamMode.TRACKING)
                if self._new is not None:
                    self._settle(dt)
                return sample
            in_limits = _max(b[4:7], axis=None) <= 1.0
            xt, vt, at = target
            if not in_limits:
                self._checked('target_strokes', xt)
                self._checked('target_velocities', vt)
                self._checked('target_accelerations', at)
            a1, remaining, scale = self._transition(dt, xt, vt, at, in_limits)
            sample = self._set_block(self._advance(dt, a1), StreamMode.TRANSITION, remaining,
                                     scale)
        if self._new is not None:
            self._settle(dt)
        return sample

    def stop(self, dt):
        """The next setpoint of a controlled stop: every cylinder to standstill, then hold.

        All cylinders decelerate on one common scaling (their velocities stay proportional and
        reach zero at the same tick), the one that needs it most at max_accel. At standstill the
        strokes are held with zero velocity and acceleration (STOPPED). While new limits are
        pending, a cylinder beyond the new speed limit brakes onto it first (set_limits).

        Parameters
        ----------
        dt : float
            Time since the last output (s), > 0.

        Returns
        -------
        StreamSample
            Mode STOPPING (``remaining_s`` until standstill) or STOPPED.
        """
        if self._x is None:
            raise RuntimeError('SetpointGenerator: call reset(strokes) before step() or stop()')
        if not 0.0 < dt < math.inf:
            raise ValueError(f'dt = {dt!r}: expected a positive finite time step (s)')
        self._plan = None
        zero = np.zeros(self.n)
        if self._mode is StreamMode.STOPPED or not (self._v.any() or self._a.any()):
            sample = self._set(self._x, zero, zero, StreamMode.STOPPED)
        else:
            with np.errstate(all='ignore'):
                v0, a0 = self._v, self._a
                half = v0 + (0.5 * dt) * a0
                if self._mode is StreamMode.STOPPING and (
                        (v0 * half < 0.0) & (np.abs(half) > 1e-9 * self._accel_min * dt)).any():
                    # A stop under way, on a tick longer than the last (missed ticks; with
                    # equal ticks its ramp never flips half): the braking a0 alone carries v
                    # through zero, and the common ramp from half would reverse the stop (by
                    # up to amax dt^2 / 6 in this tick and more after it). The knot a1 = -a0
                    # instead keeps v1 = v0 and moves each stroke by v0 dt + a0 dt^2 / 6, the
                    # farthest along v0 any knot within max_accel goes without speeding up;
                    # the stop then goes on from there. (In a common-scaled stop v0 and a0
                    # share one direction, and so does a1.)
                    block = self._advance(dt, -a0)
                    ticks = -1
                else:
                    a1, ticks = self._stop_knot(dt)
                    block = self._advance(dt, a1)
            if ticks == 0:
                # The last knot (a = 0): v = v0 + a0 dt / 2 = 0 to rounding; at rest now.
                sample = self._set(block[0], zero, zero, StreamMode.STOPPED)
            else:
                sample = self._set_block(block, StreamMode.STOPPING,
                                         dt if ticks < 0 else ticks * dt)
        if self._new is not None:
            self._settle(dt)
        return sample

    # ------------------------------------------------------------------ checks
    def _checked(self, name, value):
        arr = np.array(value, dtype=float)
        if arr.shape != (self.n,):
            raise ValueError(f'{name}: expected shape ({self.n},), got {arr.shape}')
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f'{name}[{i}] = {float(arr[i])!r}: expected a finite number '
                             f'(cylinder {i + 1})')
        return arr

    def _stoppable(self, dt, target, centred):
        """True if every cylinder of the target knot (3, n) can still stop in the stroke range
        at max_accel (the working limits). Far from the range ends this holds by itself; near
        one, a target tracked at speed into it would leave no knot that stops in range within
        max_accel (the knot after it broke max_accel by orders of magnitude to stay in range).
        ``centred`` is the tracking check's range row, ``|xt - mid| / (half + tol)``.
        """
        if np.count_nonzero(centred <= self._safe[2]) == self.n:
            return True
        return np.count_nonzero(_stops_in(dt, target[0], target[1], target[2], self._amax,
                                          self._lo - STEP_TOLERANCE_M,
                                          self._hi + STEP_TOLERANCE_M)) == self.n

    def _bounds(self, dt):
        """1 / bound of each row of the tracking check, for this dt (cached)."""
        if dt != self._inv_dt:
            # Steps and consistency: the rules in force; values: the working limits.
            inv = self._inv
            vmax, amax, lo_f, hi_f = self._lim
            inv[0] = 1.0 / (vmax * dt + STEP_TOLERANCE_M)
            inv[1] = 1.0 / (amax * dt + STEP_TOLERANCE_M_S)
            xtol, vtol = consistency_tolerances(dt, amax)
            inv[2] = 1.0 / xtol
            inv[3] = 1.0 / vtol
            inv[4] = 1.0 / (self._vmax * (1 + _RATE_TOL))
            inv[5] = 1.0 / (self._amax * (1 + _RATE_TOL))
            inv[6] = 1.0 / (self._half + STEP_TOLERANCE_M)
            inv[7] = inv[4]
            # Cylinders this far inside the range can always stop in it (no range check).
            # (The next tick may be _LATE_TICKS as long: so many ticks at speed, two more.)
            margin = vmax * vmax / (2.0 * amax) + (_LATE_TICKS + 2.0) * vmax * dt
            # The same for the tracking check (_stoppable), with the working limits, as a
            # bound on its range row (inv[6] times |xt - mid|): no second comparison per tick.
            work = (self._vmax * self._vmax / (2.0 * self._amax)
                    + (_LATE_TICKS + 2.0) * self._vmax * dt)
            self._safe = (lo_f + margin, hi_f - margin, (self._half - work) * inv[6])
            self._inv_dt = dt
        return self._inv

    # ------------------------------------------------------------------ one knot
    _tick = None             # the _Tick of the last dt and limits (_ticked); per instance

    def _ticked(self, dt):
        """The cached :class:`_Tick` of ``dt`` and the limits now (both in force and working)."""
        t = self._tick
        if (t is not None and t.key[0] == dt and t.key[1] is self._lim
                and t.key[2] is self._inv_accel and t.key[3] is self._inv_speed):
            return t
        # (_use replaces these arrays, never changes them: their identity is the key)
        t = _Tick(dt)
        t.key = (dt, self._lim, self._inv_accel, self._inv_speed)
        t.amax_dt = self._lim.max_accel * dt
        t.xv = np.empty((2, self.n))
        t.x1, t.v1 = t.xv
        # _warm's checks: rows of values, their |value| times scale against limit.
        check = np.empty((5, self.n))
        t.rows = tuple(check)
        t.expect_limit = 1e-3 * self._accel_min
        scale = np.array([np.ones(self.n), self._inv_accel, self._inv_accel,
                          self._inv_speed, self._inv_speed])
        limit = np.ones((5, self.n))
        limit[0] = t.expect_limit
        # The knot accelerations of a re-solved plan carry the rounding of the strokes
        # themselves (an ulp of |x|, divided by the plan's tick times, at least dt^2): a few
        # ulps over max_accel is the same plan, which _advance clips onto the limit. At 1 kHz
        # on a 2 m stroke that is 2e-7 of 0.02 m/s^2, but at 0.2 ms ticks near a plan's end
        # it exceeded the plan tolerance, and the plan was searched anew (rejoining late).
        size_m = np.maximum(np.abs(self._lo), np.abs(self._hi))
        t.accel_limit = 1.0 + float(np.max(_ROUNDING_ULPS * np.spacing(size_m) / (dt * dt)
                                           * self._inv_accel))
        limit[1:3] = t.accel_limit
        size, over = np.empty((5, self.n)), np.empty((5, self.n), dtype=bool)
        t.views = {k: (check[:k], size[:k], scale[:k], limit[:k], over[:k]) for k in (2, 4, 5)}
        self._tick = t
        return t

    def _advance(self, dt, a1):
        """The next knot (x1, v1, a1) for knot acceleration ``a1``, projected onto the safe set,
        as a new (3, n) block.

        Knot model (docs/stream.md): the acceleration is linear within the tick, so
        ``v1 = v0 + (a0 + a1) dt / 2`` and ``x1 = x0 + v0 dt + (2 a0 + a1) dt^2 / 6``.
        """
        self._bounds(dt)
        t = self._ticked(dt)
        x0, v0, a0 = self._x, self._v, self._a
        vmax, amax, n = self._vmax, self._amax, self.n
        # (count_nonzero for all() and any() on this path: a third of their cost per call)
        if np.count_nonzero(np.isfinite(a1)) != n:
            a1 = np.where(np.isfinite(a1), a1, 0.0)
        # Safe set: |a1| <= A, |v1| <= V and the viability condition |v1 + a1 dt / 2| <= V,
        # from which coasting (a = 0) keeps every rule, so a1 = 0 is inside whenever the
        # current knot is viable. With y = (V - h) / dt, h = v0 + a0 dt / 2: v1 <= V is
        # a1 <= 2 y and viability a1 <= y. (The working limits: while new limits are
        # pending, a cylinder beyond the new speed limit gets a1 = -A until v1 is on it,
        # without a sign change.)
        h = v0 + t.half_dt * a0
        y = (vmax - h) / t.dt
        z = (self._neg_speed - h) / t.dt
        hi = np.minimum(amax, y + np.minimum(y, t.zero))
        lo = np.maximum(self._neg_accel, z + np.maximum(z, t.zero))
        # Then into [-A, A]: lo >= -A and hi <= A already, so only -A can still bind.
        a1 = np.maximum(np.minimum(np.maximum(a1, lo), hi), self._neg_accel)
        drift = x0 + t.dt * v0 + t.dt2_3 * a0
        safe_lo, safe_hi, _ = self._safe
        vmax_f, amax_f, lo_f, hi_f = self._lim
        x1, v1 = t.x1, t.v1                      # rows of t.xv: one finiteness check
        if np.count_nonzero((x0 >= safe_lo) & (x0 <= safe_hi)) != n:
            # Near a stroke limit: one tick in range, and still able to stop in range at
            # max_accel after a next tick _LATE_TICKS as long; a cylinder that could not takes
            # a knot toward its own full-braking one (whose stop point is the current one's):
            # safety before the common scaling.
            # (The range and max_accel in force: the working ones may be tighter.)
            a1 = np.minimum(np.maximum(a1, (lo_f - drift) * t.k6), (hi_f - drift) * t.k6)
            np.add(v0, t.half_dt * (a0 + a1), out=v1)
            np.add(drift, t.dt2_6 * a1, out=x1)
            late = ~_stops_in(dt, x1, v1, a1, amax_f, lo_f, hi_f, t, t.amax_dt)
            if np.count_nonzero(late):
                # The knot nearest a1 on the way to the full-braking one that still stops in
                # range: near the end (a longer next tick in mind) the stream creeps onto it
                # rather than stalling short of it.
                m0 = np.ceil(np.abs(h) / t.amax_dt - 1e-9)
                brake = np.where(m0 > 0, -h / (np.maximum(m0, 1.0) * dt), 0.0)
                tries = brake + _CREEP * (a1 - brake)                    # (k, n), last: brake
                xs = drift + t.dt2_6 * tries
                vs = v0 + t.half_dt * (a0 + tries)
                ok = _stops_in(dt, xs, vs, tries, amax_f, lo_f, hi_f, t, t.amax_dt)
                ok[-1] = True
                pick = np.where(late, np.argmax(ok, axis=0), 0)
                a1 = np.where(late, np.take_along_axis(tries, pick[None], axis=0)[0], a1)
                np.add(v0, t.half_dt * (a0 + a1), out=v1)
                np.add(drift, t.dt2_6 * a1, out=x1)
        else:
            np.add(v0, t.half_dt * (a0 + a1), out=v1)
            np.add(drift, t.dt2_6 * a1, out=x1)
        block = np.empty((3, n))
        if np.count_nonzero(np.isfinite(t.xv)) != 2 * n:
            # Overflow at an absurd dt: hold, which a dt that large allows.
            block[0], block[1:] = x0, 0.0
            return block
        _, _, lo2, hi2 = self._clips
        np.minimum(np.maximum(t.xv, lo2, out=block[0:2]), hi2, out=block[0:2])
        block[2] = a1
        return block

    def _stop_knot(self, dt):
        """Knot acceleration of the common-scaled stop, and the ticks to standstill after it."""
        # Knots 1..m at d = -(v0 + a0 dt/2) / (m dt), then one at zero: v = 0. d is
        # proportional to the half-tick velocity v0 + a0 dt/2, so every cylinder's velocity is
        # that vector times one common ramp; the cylinder that needs it most brakes at max_accel.
        half = self._v + (0.5 * dt) * self._a
        ticks = float(np.max(np.abs(half) / (self._amax * dt)))
        m = math.ceil(ticks - 1e-9) if 1e-9 < ticks < 1e15 else (0 if ticks <= 1e-9 else 1e15)
        if m == 0:
            return np.zeros(self.n), 0
        return -half / (m * dt), m

    # ------------------------------------------------------------------ the plan
    def _transition(self, dt, xt, vt, at, in_limits):
        """Knot acceleration of this tick, the planned remaining time and the target scale."""
        scale = 1.0
        if not in_limits:
            # A target out of range: aim at rest on the limit. A target faster than the
            # limits: time-scale it onto TIME_SCALE_MARGIN of them (one factor for all).
            out = (xt < self._lo) | (xt > self._hi)
            if out.any():
                xt = np.clip(xt, self._lo, self._hi)
                vt, at = np.where(out, 0.0, vt), np.where(out, 0.0, at)
            if (np.abs(vt) > self._vmax).any() or (np.abs(at) > self._amax).any():
                scale = time_scale(vt, at, self._vmax, self._amax)
                vt, at = vt * scale, at * (scale * scale)
        result = self._plan_toward(dt, xt, vt, at)
        if result is None:
            # Fallback 1 (a target the plan cannot catch, or leaving the range): plan toward
            # where the target is now, at rest; re-planned every tick, this follows it with lag.
            zero = np.zeros(self.n)
            result = self._plan_toward(dt, xt, zero, zero)
            scale = 0.0
        if result is None:
            # Fallback 2: brake (the stop's common scaling) this tick; re-plan on the next.
            self._plan = None
            return self._stop_knot(dt)[0], math.inf, scale
        a1, ticks = result
        return a1, (ticks - 1.0) * dt, scale          # after this tick's knot

    def _plan_toward(self, dt, xt, vt, at):
        """Re-plan toward the target model; (knot acceleration a1, planned ticks) or None."""
        accel = np.count_nonzero(at) != 0
        if self._plan is not None and self._plan_dt == dt:
            result = self._warm(dt, xt, vt, at, accel)
            if result is not None:
                return result
        err = _Errors(self, dt, xt, vt, at, accel)
        if self._plan is not None and self._plan_dt != dt:
            # A tick of another length (a missed tick, a new rate): the last plan's phases in
            # whole ticks of this dt, exactly checked (_evaluate), before a full search. One
            # missed tick cost two full searches in a row (the longer tick, then the next one
            # back on the old dt), each several ticks' work: a chain of late ticks. Back on the
            # old dt the regridded plan served in every case tested; on a coarser grid it
            # serves in phase 1 and the cruise, not in a final phase braking at max_accel.
            result = self._pick(err, self._regridded(dt))
            if result is not None:
                return result
        top, bracket = self._search(err)
        # The candidates (3, K), rows n1, n2, n3: the short plan, then the best of the coarse
        # pass (all three, or with a fine pass the best only), each also with n3 + 1, then the
        # fine pass's best three and the same with n3 + 1. (The coarse grid has at least 4
        # phase-1 lengths, so three best.)
        if bracket is None:
            k = top.shape[1]
            cand = np.empty((3, 1 + 2 * k))
            cand[:, 1:k + 1] = top
        else:
            fine, _ = self._search(err, bracket)
            k = fine.shape[1]
            cand = np.empty((3, 3 + 2 * k))
            cand[:, 1:3] = top[:, 0:1]
            cand[2, 2] += 1.0
            cand[:, 3:k + 3] = fine
        cand[:, 0] = self._small[0]
        cand[:, -k:] = cand[:, -2 * k:-k]
        cand[2, -k:] += 1.0
        return self._pick(err, cand)

    def _pick(self, err, cand):
        """The feasible candidate plan (3, K) with the fewest ticks, kept; (knot acceleration
        a1, planned ticks), or None (no plan kept) if none is feasible."""
        ok, p, q, ticks = self._evaluate(err, cand)
        if not ok.any():
            self._plan = None
            return None
        j = int(np.argmin(np.where(ok, ticks, np.inf)))
        self._keep(err.dt, cand[:, j].tolist(), p[j], q[j])
        return (p[j] + err.at if err.accel else p[j]), float(ticks[j])

    def _regridded(self, dt):
        """Candidates (3, K) for the last plan's remainder (n1, n2, n3) in ticks of ``dt``: the
        same phase durations, each count rounded down and up, phases 1 and 3 also one (and
        phase 3 two) ticks longer: a bang-bang plan needs the room on a coarser grid. Phase 1
        has at least one tick, phase 3 only if the plan has one."""
        ratio = self._plan_dt / dt
        n1, n2, n3 = (n * ratio for n in self._plan)
        up1, up3 = math.ceil(n1), math.ceil(n3)
        cand = np.array(np.meshgrid(
            (max(1.0, math.floor(n1)), max(1.0, up1), max(1.0, up1) + 1.0),
            (math.floor(n2), math.ceil(n2)),
            (max(1.0, math.floor(n3)), max(1.0, up3), max(1.0, up3) + 1.0, max(1.0, up3) + 2.0)
            if n3 > 0 else (0.0,), indexing='ij'), dtype=float)
        return cand.reshape(3, -1)

    def _keep(self, dt, plan, p, q):
        """Store the plan's remainder (n1, n2, n3) after this tick and the knot it expects next.

        ``plan`` holds Python floats (the remainder is their arithmetic, as ever).
        """
        n1, n2, n3 = plan
        if n1 >= 2:
            self._plan, self._expect = (n1 - 1.0, n2, n3), p
        elif n2 >= 1:
            self._plan, self._expect = (1.0, n2 - 1.0, n3), np.zeros(self.n)
        elif n3 >= 2:
            self._plan, self._expect = (1.0, 0.0, n3 - 1.0), q
        elif n3 == 1:
            self._plan, self._expect = (1.0, 0.0, 0.0), q
        else:
            self._plan = None
        self._plan_dt = dt

    def _warm(self, dt, xt, vt, at, accel):
        """Re-solve the last plan's remainder exactly against the newest target.

        While the target moves as its model predicted, the remainder of the last plan is the
        optimal re-plan (Bellman), so no search is needed; the re-solved first knot then equals
        the one the plan expected. If it differs by more than 0.1 % of max_accel (the target
        moved otherwise), or the remainder is no longer feasible, returns None: full search.
        """
        n1, n2, n3 = self._plan
        t = self._ticked(dt)
        x0, v0, a0 = self._x, self._v, self._a
        if accel:
            vt0 = vt - t.dt * at
            e0 = x0 - (xt - t.dt * vt + t.half_dt2 * at)
            al0 = a0 - at
        else:
            vt0, al0 = vt, a0
            e0 = x0 - (xt - t.dt * vt)
        w0 = v0 - vt0
        pd = e0 + (0.5 * dt * (n1 + 1.0)) * w0 + (dt * dt * (3.0 * n1 + 1.0) / 12.0) * al0
        p_base = w0 + t.half_dt * al0
        # The bounds, one row each (k rows): the expected knot (0.1 % of max_accel), the knot
        # accelerations of phases 1 and 3 (max_accel), the velocity at the cruise's start and
        # end (max_speed); checked at once below.
        r = t.rows
        if n3 > 0:
            c = pd * (-1.0 / (dt * (n2 + 0.5 * (n1 + n3))))
            q = c * (-1.0 / (n3 * dt))
            p = (c - p_base) * (1.0 / (n1 * dt))
            if accel:
                ap = np.add(p, at, out=r[1]).copy()
                np.add(q, at, out=r[2])
                np.add(vt0 + ((n1 + 0.5) * dt) * at, c, out=r[3])
                k = 4
                if n2 > 0:                   # (else the cruise ends where it starts)
                    np.add(vt0 + ((n1 + n2 + 0.5) * dt) * at, c, out=r[4])
                    k = 5
            else:
                ap = p
                np.copyto(r[1], p)
                np.copyto(r[2], q)
                np.add(vt0, c, out=r[3])
                k = 4
        else:
            if np.abs(pd).max() > _END_RESIDUAL_M:
                return None
            c = q = 0.0
            p = p_base * (-1.0 / (n1 * dt))
            ap = p + at if accel else p
            np.copyto(r[1], ap)
            k = 2
        np.subtract(p, self._expect, out=r[0])
        check, size, scale, limit, over = t.views[k]
        np.abs(check, out=size)
        size *= scale                        # (|x| s is |x s| to the bit)
        if np.count_nonzero(np.greater(size, limit, out=over)):
            # A bound is broken, unless NaN in its row: the row maxima decide, as always.
            m = size.max(axis=1)
            if (m[0] > t.expect_limit or max(m[1], m[2] if n3 > 0 else 0.0) > t.accel_limit
                    or (m[3:] > 1.0).any()):
                return None
        self._keep(dt, (n1, n2, n3), p, q if n3 > 0 else p)
        return ap, n1 + n2 + n3 + 1.0

    def _best(self, err, n1, b, bb):
        """For phase-1 lengths n1 (K, 1), b = n1 dt and bb = b b (K,): the fewest ticks of the
        closed form (K,) and the plans (3, K), rows n1, n2, n3."""
        t, s = err.tick, err.srch
        pd = n1 * err.pd1                                    # (K, n)
        pd += err.pd0
        bounds = np.empty((2,) + pd.shape)                   # lo, hi
        y = n1 * err.rates
        if err.accel:
            y += err.offsets
            np.maximum(y[0], y[2], out=bounds[0])
            np.minimum(y[1], y[3], out=bounds[1])
        else:
            y += err.base
            np.maximum(y[0], err.speeds[0], out=bounds[0])
            np.minimum(y[1], err.speeds[1], out=bounds[1])
        # c = -pd u with u = 1 / S > 0 (S the effective cruise time): u's interval per cylinder,
        # (-hi, -lo) / |pd| where pd >= 0, else (lo, hi) / |pd|: (hi, lo) times -1 / |pd| there.
        mag = np.abs(pd)
        pos = np.greater_equal(pd, t.zero)
        r = np.divide(t.one, mag)
        np.negative(r, out=r, where=pos)
        w = np.where(pos, bounds[::-1], bounds)
        w *= r
        # (0 * inf = NaN where pd = 0 and c = 0 sits on a bound: no constraint, hence fmax.)
        u_lo = np.maximum(np.fmax.reduce(w[0], axis=1), t.zero)
        u_hi = np.fmin.reduce(w[1], axis=1)
        if err.accel:
            mu = np.where(pos, err.q[1], err.q[0])
            mu *= mag
        else:
            mu = mag * err.q
        mu = _max(mu, axis=1)                                # n3 >= u mu
        plans = np.empty((3, len(mu)))
        plans[0] = n1[:, 0]
        n1, n2, n3 = plans
        # n2 >= 0 boundary: u <= 4 / (b + sqrt(b^2 + 8 mu dt)).
        u = np.multiply(mu, s.dt8)
        u += bb
        np.sqrt(u, out=u)
        u += b
        np.divide(s.four, u, out=u)
        np.minimum(u_hi, u, out=u)
        np.multiply(u, mu, out=n3)
        n3 -= t.eps
        np.ceil(n3, out=n3)
        np.maximum(t.one, n3, out=n3)
        cap = np.divide(n3, mu)
        np.minimum(u_hi, cap, out=cap)
        half = n1 + n3
        half *= t.half
        np.multiply(t.dt, cap, out=n2)
        np.divide(t.one, n2, out=n2)
        n2 -= half
        n2 -= t.eps
        np.ceil(n2, out=n2)
        np.maximum(t.zero, n2, out=n2)
        inv = n2 + half                                      # S / dt
        inv *= t.dt
        np.divide(t.one, inv, out=inv)
        feasible = np.greater_equal(inv, u_lo * s.tol)
        feasible &= np.greater(u, t.zero)
        ticks = n1 + n2
        ticks += n3
        ticks += t.one
        return np.where(feasible, ticks, s.inf), plans

    def _search(self, err, bracket=None):
        """The best three plans (3, 3) of one pass, rows n1, n2, n3, and the bracket of phase-1
        lengths for the fine pass.

        Without a bracket: the coarse pass, a geometric grid of phase-1 lengths up to a bound of
        the transition; with one: the fine pass, evenly between its ends. The best three of
        the closed form (and each with one more tick of phase 3) go to the exact check.
        """
        dt, s = err.dt, err.srch
        if bracket is None:
            # Bound of the phase-1 length: a crude bound of the whole transition, in ticks
            # (match the velocity, then make up the distance, including the lag of the
            # matching, at the speed left beside the target's).
            amax = self._amax
            room = np.maximum(self._vmax - np.abs(err.vt), s.room_min)
            gap = np.abs(err.e0) + err.w0 * err.w0 / s.amax2
            bound = float(_max(s.two * np.abs(err.w0) / amax + s.two * np.sqrt(gap / amax)
                               + gap / room)) / dt + 4.0
            m = int(np.searchsorted(self._grid, bound)) + 1 if math.isfinite(bound) else 73
            m = min(max(m, 2), len(self._grid))
            coarse = s.coarse.get(m)
            if coarse is None:
                index = self._coarse_index.get(m)
                if index is None:
                    index = np.unique(np.round(np.linspace(0, m - 1, min(m, _COARSE))).astype(int))
                    self._coarse_index[m] = index
                n1 = self._grid[index]
                b = n1 * dt
                coarse = s.coarse[m] = (n1, n1[:, None], b, b * b)
            n1, col, b, bb = coarse
        else:
            lo_n, hi_n = max(bracket[0], 1.0), max(bracket[1], 1.0)
            n1 = np.round(lo_n + (hi_n - lo_n) * self._unit[:, 0])
            col, b = n1[:, None], n1 * dt
            bb = b * b
        ticks, plans = self._best(err, col, b, bb)
        top = np.argsort(ticks)[:3]
        refine = None
        if bracket is None and math.isfinite(ticks[top[0]]):
            j = int(top[0])
            refine = (n1[j - 1] if j > 0 else 1.0,
                      n1[j + 1] if j + 1 < len(n1) else n1[j] + 2.0)
        return plans[:, top], refine

    def _evaluate(self, err, cand):
        """Exact feasibility of candidate plans (3, K), rows n1, n2, n3: ok (K,), p, q (K, n),
        ticks (K,)."""
        t, s = err.tick, err.srch
        n1, n2, n3 = cand[:, :, None]                                 # (K, 1) each
        n12 = n1 + n2
        ticks = n12 + n3
        ticks += t.one
        # Knot model (docs/stream.md): p, q the knot error accelerations of phases 1 and 3,
        # c the cruise error velocity; e_N = w_N = 0 gives them in closed form. A plan without
        # a phase 3 (n3 = 0) must already end on the target: its residual is pd.
        pd = n1 * err.pd1
        pd += err.pd0
        final = np.greater(n3, t.zero)
        neg_inv_s = n1 + n3
        neg_inv_s *= t.half
        neg_inv_s += n2
        neg_inv_s *= t.dt
        np.divide(s.neg_one, neg_inv_s, out=neg_inv_s)
        c = pd * np.where(final, neg_inv_s, s.neg_zero)               # -pd / S (the same bits)
        n1_dt = n1 * t.dt
        p = c - err.base
        p *= np.divide(t.one, n1_dt)
        q_s = np.maximum(n3, t.one)
        q_s *= t.dt
        np.divide(s.neg_one, q_s, out=q_s)
        q = c * np.where(final, q_s, t.zero)
        # The bounds, one row (K, n) each, checked at once below: |value| <= limit rows first,
        # then the stroke range as -x_end <= -lo and x_end <= hi.
        at, accel = err.at, err.accel
        key = (len(ticks), accel)
        rows = s.scratch.get(key)
        if rows is None:
            rows = s.scratch[key] = np.empty((7 if accel else 5,) + pd.shape)
        if accel:
            acc = np.add(p, at, out=rows[0])
            np.add(q, at, out=rows[1])
            # Knot velocities are linear between these: cruise start and end, plan end.
            v_c = np.multiply(at, n1_dt, out=rows[2])
            v_c += err.vc0
            v_c += c
            v_e = np.multiply(at, n12 * t.dt, out=rows[3])
            v_e += err.vc0
            v_e += c
            # (the target model's own velocity is linear: the end of the plan bounds it)
            v_e = np.multiply(at, ticks * t.dt, out=rows[4])
            v_e += err.vt0
            k = 5
        else:
            acc = p
            np.abs(p, out=rows[0])
            np.abs(q, out=rows[1])
            v_c = np.add(err.vt, c, out=rows[2])
            k = 3
        if err.moving:
            # Stroke range: the target model at the plan's end. (Without at its term is a
            # zero, which cannot change a comparison.)
            span = ticks - t.one
            span *= t.dt
            x_end = np.multiply(err.vt, span, out=rows[k + 1])
            x_end += err.xt
            if accel:
                x_end += np.multiply(t.half, at) * (span * span)
            np.negative(x_end, out=rows[k])
            k += 2
        h = err.h
        turn_ok = None
        if h.any():
            # Stroke range at the turning point of phase 1 when the initial velocity points
            # away from the cruise (an unavoidable overshoot).
            turn = (h * v_c < 0) & (acc != 0)
            if turn.any():
                x_half = self._x + t.half_dt * self._v
                x_turn = x_half - (0.5 * h * h) / np.where(turn, acc, 1.0)
                turn_ok = ~turn | ((x_turn >= self._lo) & (x_turn <= self._hi))
        if accel:
            np.abs(rows[0:5], out=rows[0:5])
        else:
            np.abs(rows[2], out=rows[2])
        # (NaN or inf in p fails the comparisons.)
        ok = np.less_equal(rows[:k], s.limits[accel][:k]).all(axis=(0, 2))
        if turn_ok is not None:
            ok &= turn_ok.all(axis=1)
        ok &= final[:, 0] | (_max(np.abs(pd), axis=1) <= _END_RESIDUAL_M)
        return ok, p, q, ticks[:, 0]
