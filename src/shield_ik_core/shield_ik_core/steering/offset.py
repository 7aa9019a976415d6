"""The 1-D correction planner: the offset of the shield from the DTA in one plane.

In one plane (plan or profile) the shield's origin B is ``e(s)`` metres off the designed
tunnel axis (DTA) at chainage ``s0 + s``, with trend ``g = de/ds`` (m/m; guidance displays
show ``1000 g`` mm/m) and curvature ``u = d2e/ds2`` (1/m) RELATIVE to the DTA: the curve's
absolute curvature in that plane is the DTA's plus ``u`` (to first order in the offset and the
trend; :mod:`.curve` checks the exact 3-D curvature of the result).

Limits, all on the offset relative to the DTA:

* curvature ``|u| <= k`` (``max_curvature``: the budget ``1/R_min`` less the DTA's own
  curvature, :mod:`.planes`);
* trend change: ``|g(t) - g(s)| <= dg`` (``max_trend_change``) whenever ``|t - s| <= w``, the
  ring width: over ANY distance of one ring width advanced, not only between ring boundaries
  (and so also between them);
* no overshoot: the offset never lies beyond ``tolerance_m`` on the other side of the DTA (the
  side opposite the start's; for a start on the DTA, opposite the side the trend points to).

The plan is the fewest-rings (shortest) return to ``e = g = 0``, exactly. Over a distance d
no plan can change its trend by more than ``omega(d) = n min(k w, dg) + min(k r, dg)`` (``d =
n w + r``): full curvature for the first ``b = min(w, dg / k)`` of every ring width, a
staircase. The shortest plan lets the trend fall from g0 as fast as that allows and rise to 0
at the end as late as it allows, ``g(s) = max(g0 - omega(s), -omega(L - s))`` (or the mirror
image, rising first), with the length L found by a root search (scipy brentq) on the closed-
form area ``integral of g = -e0``; pieces of curvature -k, 0 and +k ("bang-coast-bang" in each
ring width). Any plan of length L lies above that profile, so none is shorter. When ``k w <=
dg`` no ring width can use up the trend change, omega is linear, and this is the classical
minimum-time bang-bang of a double integrator in closed form (two circular arcs relative to
the DTA, switching on ``e = -g |g| / (2 k)``). The plan crosses the DTA only when the start
trend forces it (heading for the DTA too steeply to stop in front of it), then by the least
possible amount (braking as hard as the limits allow); beyond the tolerance it is refused with
:class:`~.errors.SteeringError` naming the binding limit. :mod:`.optimum` solves the same
problem as an LP on a grid (scipy HiGHS); the planner is never longer (the tests and
bench/results_steering.md).
"""

from dataclasses import dataclass
import math

import numpy as np

from .errors import SteeringError

__all__ = ['OffsetPlan', 'plan_offset', 'effective_curvature', 'MIN_RADIUS', 'TREND_CHANGE',
           'TOLERANCE']

#: Pieces shorter than this (m) are rounding left-overs of coinciding knots, merged.
_MIN_PIECE_M = 1e-9

#: Parameter names the planner's errors name (the limits it is given come from them).
MIN_RADIUS = 'steering.min_radius_m'
TREND_CHANGE = 'steering.max_trend_change_mm_per_m'
TOLERANCE = 'steering.tolerance_m'


def effective_curvature(max_curvature, max_trend_change, ring_width_m):
    """The planner's bound ``a`` on ``|e''|`` and the parameter that sets it.

    Parameters
    ----------
    max_curvature : float
        Curvature budget relative to the DTA (1/m).
    max_trend_change : float
        Largest trend change per ring width advanced (m/m, i.e. mm/m / 1000).
    ring_width_m : float
        Ring width w (m).

    Returns
    -------
    bound : float
        ``min(max_curvature, max_trend_change / ring_width_m)`` (1/m).
    limit : str
        :data:`MIN_RADIUS` if the curvature budget is the smaller, else :data:`TREND_CHANGE`.
    """
    per_ring = max_trend_change / ring_width_m
    if max_curvature <= per_ring:
        return max_curvature, MIN_RADIUS
    return per_ring, TREND_CHANGE


def _check(name, value, positive=True):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or (positive and value <= 0.0):
        what = 'a finite number > 0' if positive else 'a finite number'
        raise ValueError(f'{name} = {value!r}: expected {what}')
    return float(value)


def _bang_bang(e0, g0, a):
    """Minimum-time pieces to (0, 0) under |u| <= a: [(length, u), ...] (at most two)."""
    if e0 == 0.0 and g0 == 0.0:
        return []
    switching = e0 + g0 * abs(g0) / (2.0 * a)
    m = math.copysign(1.0, switching) if switching != 0.0 else -math.copysign(1.0, g0)
    et, gt = m * e0, m * g0               # above the switching curve: u = -a, then +a
    energy = et + gt * gt / (2.0 * a)     # conserved along u = -a
    g_switch = math.sqrt(max(a * energy, 0.0))
    first = max((gt + g_switch) / a, 0.0)
    second = g_switch / a
    pieces = [(first, -m * a)] if first > 0.0 else []
    if second > 0.0:
        pieces.append((second, m * a))
    return pieces


class _Envelope:
    """The largest trend change over a distance d: ``omega(d) = n c + min(k r, dg)``.

    ``d = n w + r`` (0 <= r < w) and ``c = min(k w, dg)``: full curvature k for the first
    ``b = min(w, dg / k)`` of every ring width (a staircase), the most any plan within both
    limits can change its trend over d (the increments over consecutive ring widths add up).
    """

    def __init__(self, k, dg, w):
        self.k, self.dg, self.w = k, dg, w
        self.c = min(k * w, dg)
        self.b = min(w, dg / k)

    def __call__(self, d):
        d = np.maximum(d, 0.0)
        n = np.floor(d / self.w)
        return n * self.c + np.minimum(self.k * (d - n * self.w), self.dg)

    def inverse(self, g):
        """Shortest distance over which the trend can change by g >= 0 (m)."""
        n = math.floor(g / self.c)
        rest = g - n * self.c
        if rest > 0.0:
            return n * self.w + rest / self.k
        return max(0.0, (n - 1) * self.w + self.b)

    def integral(self, d):
        """``Omega(d)``, the integral of omega from 0 to d >= 0 (closed form, scalar)."""
        n = math.floor(d / self.w)
        r = d - n * self.w
        return (self.c * self.w * n * (n - 1) / 2.0 + n * self._burst(self.w)
                + n * self.c * r + self._burst(r))

    def _burst(self, r):
        # Integral of min(k x, dg) from 0 to r < w.
        b = min(r, self.b)
        return 0.5 * self.k * b * b + self.dg * max(r - self.b, 0.0)

    def breaks(self, length):
        """Where omega's slope changes, within (0, length)."""
        n = np.arange(int(length // self.w) + 1) * self.w
        out = np.concatenate([n, n + self.b])
        return out[(out > 0.0) & (out < length)]

    def scalar(self, d):
        """omega(d) for one float d (no numpy: the search below calls it often)."""
        if d <= 0.0:
            return 0.0
        n = math.floor(d / self.w)
        return n * self.c + min(self.k * (d - n * self.w), self.dg)

    def crossing(self, g0, length):
        """s in [0, L] where ``g0 - omega(s) = -omega(L - s)`` (for omega(L) >= |g0|).

        ``phi(s) = omega(s) - omega(L - s)`` is non-decreasing and linear between the break
        points of both terms. Since ``c d / w <= omega(d) <= c d / w + dg``, the crossing
        lies within ``(L + (g0 -+ dg) w / c) / 2``, about one ring width: the break points
        there bracket it, then linear interpolation.
        """
        w, c, b, L = self.w, self.c, self.b, length
        lo = min(max(0.5 * (L + (g0 - self.dg) * w / c), 0.0), L)
        hi = min(max(0.5 * (L + (g0 + self.dg) * w / c), 0.0), L)
        points = [lo, hi]
        for n in range(max(int(lo // w) - 1, 0), int(hi // w) + 2):
            points.extend(x for x in (n * w, n * w + b) if lo < x < hi)
        for n in range(max(int((L - hi) // w) - 1, 0), int((L - lo) // w) + 2):
            points.extend(x for x in (L - n * w, L - n * w - b) if lo < x < hi)
        points.sort()
        prev_s, prev_phi = None, None
        for x in points:
            phi = self.scalar(x) - self.scalar(L - x)
            if phi >= g0:
                if prev_s is None or phi == prev_phi:
                    return x
                return prev_s + (g0 - prev_phi) / (phi - prev_phi) * (x - prev_s)
            prev_s, prev_phi = x, phi
        return hi

    def descent_area(self, g0, length):
        """Integral of ``max(g0 - omega(s), -omega(L - s))`` over [0, L] (see _descent)."""
        s = self.crossing(g0, length)
        return g0 * s - self.integral(s) - self.integral(length - s)


def _descent(env, g0, length):
    """Knots and trends of ``g = max(g0 - omega(s), -omega(L - s))`` on [0, L] (exact).

    The trend falls from g0 as fast as the limits allow and rises to 0 at L as late as they
    allow; g is linear between the knots, so its integral is the trapezoid sum.
    """
    br = env.breaks(length)
    cross = env.crossing(g0, length)
    knots = np.unique(np.concatenate([[0.0, length, cross], br, length - br]))
    return knots, np.maximum(g0 - env(knots), -env(length - knots))


def _area(knots, g):
    return float(np.sum(0.5 * (g[1:] + g[:-1]) * np.diff(knots)))


def _staircase_trends(e0, g0, env, uniform_length):
    """Knots and trends of the fewest-rings plan under both limits (module docstring)."""
    from scipy.optimize import brentq

    target = -e0
    shortest = env.inverse(abs(g0))
    knots_a, g_a = _descent(env, g0, shortest)
    knots_b, g_b = _descent(env, -g0, shortest)
    low, high = _area(knots_a, g_a), -_area(knots_b, g_b)
    if low <= target <= high:
        # Both the fastest-falling and the fastest-rising profile of the shortest length
        # bracket the area: a convex combination of them (the limits are convex) hits it.
        knots = np.union1d(knots_a, knots_b)
        lam = 1.0 if high == low else (high - target) / (high - low)
        g = lam * np.interp(knots, knots_a, g_a) - (1.0 - lam) * np.interp(knots, knots_b, g_b)
        return knots, g
    sign = 1.0 if target < low else -1.0   # fall first, or (mirrored) rise first
    e, g = sign * e0, sign * g0

    def miss(length):
        return env.descent_area(g, length) + e

    top = max(uniform_length, shortest) * (1.0 + 1e-9) + 1e-12
    while miss(top) > 0.0:                # the uniform plan bounds it; rounding only
        top *= 1.0 + 1e-6
    length = brentq(miss, shortest, top, xtol=1e-12, rtol=4.0 * np.finfo(float).eps)
    knots, trends = _descent(env, g, length)
    return knots, sign * trends


@dataclass(frozen=True)
class OffsetPlan:
    """The planned offset from the DTA in one plane: pieces of constant curvature.

    ``s`` is the distance advanced along the DTA from the start (m, chainage minus the start
    chainage). Beyond :attr:`length_m` the plan stays on the DTA (``e = g = u = 0``).

    Attributes
    ----------
    knots : ndarray, shape (K + 1,)
        Piece ends (m), ``knots[0] = 0``, ``knots[-1] = length_m``.
    offsets, trends : ndarray, shape (K + 1,)
        e (m) and g (m/m) at the knots; the last ones are exactly 0.
    curvatures : ndarray, shape (K,)
        u (1/m) on each piece.
    max_curvature, max_trend_change : float
        The limits the plan keeps: ``|u| <= max_curvature`` (1/m) and a trend change of at
        most ``max_trend_change`` (m/m) over any distance of one ring width.
    limit : str
        The binding one: :data:`MIN_RADIUS` if ``max_curvature * w <= max_trend_change``
        (no ring width can use up the trend change), else :data:`TREND_CHANGE`.
    ring_width_m, tolerance_m : float
        w and the tolerance the plan was made for.
    side : float
        +1 or -1: the side of the DTA the start is on (the overshoot is measured opposite).
    """

    knots: np.ndarray
    offsets: np.ndarray
    trends: np.ndarray
    curvatures: np.ndarray
    max_curvature: float
    max_trend_change: float
    limit: str
    ring_width_m: float
    tolerance_m: float
    side: float

    @property
    def length_m(self):
        """Distance advanced until the shield is on the DTA at zero trend (m)."""
        return float(self.knots[-1])

    @property
    def rings(self):
        """Ring widths (pushes) the correction takes: ``ceil(length / w)``, 0 if none."""
        return int(math.ceil(self.length_m / self.ring_width_m - 1e-9))

    @property
    def overshoot_m(self):
        """Largest excursion past the DTA on the side opposite the start (m, >= 0)."""
        if len(self.curvatures) == 0:
            return 0.0
        # The extremes are at the knots or where g = 0 inside a piece.
        u, g0, e0 = self.curvatures, self.trends[:-1], self.offsets[:-1]
        span = np.diff(self.knots)
        with np.errstate(divide='ignore', invalid='ignore'):
            at = np.where(u != 0.0, -g0 / u, -1.0)
        inside = (at > 0.0) & (at < span)
        turn = np.where(inside, e0 + g0 * at + 0.5 * u * at * at, e0)
        return max(0.0, float(np.max(-self.side * np.concatenate([self.offsets, turn]))))

    @property
    def tolerance_reached_m(self):
        """Distance after which ``|e| <= tolerance_m`` holds for the rest of the plan (m)."""
        tol = self.tolerance_m
        last = 0.0
        for k, u in enumerate(self.curvatures):
            e0, g0 = self.offsets[k], self.trends[k]
            span = self.knots[k + 1] - self.knots[k]
            for target in (tol, -tol):
                # 0.5 u s^2 + g0 s + (e0 - target) = 0, in the form without cancellation.
                c0 = e0 - target
                disc = g0 * g0 - 2.0 * u * c0
                if disc < 0.0:
                    continue
                q = -(g0 + math.copysign(math.sqrt(disc), g0))
                roots = ([q / u] if u != 0.0 else []) + ([2.0 * c0 / q] if q != 0.0 else [])
                for s in roots:
                    if 0.0 <= s <= span:
                        last = max(last, self.knots[k] + s)
        return float(last)

    def evaluate(self, s):
        """Offset, trend and curvature at distances ``s`` advanced from the start.

        Parameters
        ----------
        s : array-like
            Distance from the start (m); values beyond :attr:`length_m` give the DTA (zeros),
            negative values extend the first piece backward.

        Returns
        -------
        offset, trend, curvature : ndarray
            e (m), g (m/m) and u (1/m), of the shape of ``s``. At a knot the curvature is that
            of the piece that starts there.
        """
        s = np.asarray(s, dtype=float)
        if len(self.curvatures) == 0:
            zero = np.zeros_like(s)
            return zero, zero.copy(), zero.copy()
        k = np.clip(np.searchsorted(self.knots, s, side='right') - 1, 0,
                    len(self.curvatures) - 1)
        d = s - self.knots[k]
        u = self.curvatures[k]
        e = self.offsets[k] + self.trends[k] * d + 0.5 * u * d * d
        g = self.trends[k] + u * d
        done = s >= self.length_m
        return (np.where(done, 0.0, e), np.where(done, 0.0, g), np.where(done, 0.0, u))


def plan_offset(offset_m, trend, *, max_curvature, max_trend_change, ring_width_m,
                tolerance_m, allow_overshoot=False):
    """The fewest-rings return of one plane's offset to the DTA (module docstring).

    Parameters
    ----------
    offset_m : float
        Start offset e0 from the DTA (m; horizontal: positive right, vertical: positive up).
    trend : float
        Start trend g0 = de/ds (m/m; 0.005 is 5 mm/m).
    max_curvature : float
        Curvature budget relative to the DTA (1/m, > 0).
    max_trend_change : float
        Largest trend change over one ring width advanced (m/m, > 0).
    ring_width_m : float
        Ring width w (m, > 0).
    tolerance_m : float
        How far past the DTA the offset may swing (m, > 0).
    allow_overshoot : bool
        If True, a start whose trend forces an overshoot beyond the tolerance gets the plan
        with the least overshoot (:attr:`OffsetPlan.overshoot_m` says how much) instead of
        the error.

    Returns
    -------
    OffsetPlan

    Raises
    ------
    ValueError
        For a non-finite input or a bound that is not positive.
    SteeringError
        When the start trend forces an overshoot beyond ``tolerance_m`` (``limit`` names the
        binding limit, :data:`MIN_RADIUS` or :data:`TREND_CHANGE`).

    Examples
    --------
    >>> p = plan_offset(0.1, 0.0, max_curvature=1 / 250, max_trend_change=0.005,
    ...                 ring_width_m=1.5, tolerance_m=0.01)
    >>> round(p.length_m, 3), p.rings, p.limit
    (10.7, 8, 'steering.max_trend_change_mm_per_m')
    """
    e0 = _check('offset_m', offset_m, positive=False)
    g0 = _check('trend', trend, positive=False)
    k = _check('max_curvature', max_curvature)
    dg = _check('max_trend_change', max_trend_change)
    w = _check('ring_width_m', ring_width_m)
    tol = _check('tolerance_m', tolerance_m)
    a, limit = effective_curvature(k, dg, w)
    side = math.copysign(1.0, e0) if e0 != 0.0 else -math.copysign(1.0, g0)
    pieces = _bang_bang(e0, g0, a)
    if limit == MIN_RADIUS or not pieces:
        # k w <= dg: no ring width can use up the trend change; plain bang-bang is optimal.
        knots, offsets, trends, curvatures = [0.0], [e0], [g0], []
        for length, u in pieces:
            e, g = offsets[-1], trends[-1]
            knots.append(knots[-1] + length)
            offsets.append(e + g * length + 0.5 * u * length * length)
            trends.append(g + u * length)
            curvatures.append(u)
        knots, offsets, trends = np.array(knots), np.array(offsets), np.array(trends)
        curvatures = np.array(curvatures)
    else:
        uniform = sum(length for length, _ in pieces)
        knots, trends = _staircase_trends(e0, g0, _Envelope(k, dg, w), uniform)
        keep = np.concatenate([[True], np.diff(knots) > _MIN_PIECE_M])
        keep[-1] = True
        knots, trends = knots[keep], trends[keep]
        if len(knots) > 2 and knots[-1] - knots[-2] <= _MIN_PIECE_M:
            knots, trends = np.delete(knots, -2), np.delete(trends, -2)
        span = np.diff(knots)
        curvatures = np.clip(np.diff(trends) / span, -k, k)
        # The pieces are bursts (+-k) and coasts (0); rounding of the trends only.
        curvatures[np.abs(curvatures) < 1e-9 * k] = 0.0
        offsets = e0 + np.concatenate([[0.0], np.cumsum(trends[:-1] * span
                                                        + 0.5 * curvatures * span ** 2)])
    if len(curvatures):
        offsets[-1] = trends[-1] = 0.0        # exactly on the DTA (rounding only)
    plan = OffsetPlan(knots, offsets, trends, curvatures, k, dg, limit, w, tol, side)
    over = plan.overshoot_m
    if over > tol and not allow_overshoot:
        raise SteeringError(
            limit, f'{limit}: the start (offset {1000.0 * e0:.1f} mm, trend '
            f'{1000.0 * g0:.2f} mm/m) heads for the DTA too steeply: with curvature at most '
            f'{k:.4g} 1/m (R {1.0 / k:.0f} m) and {1000.0 * dg:g} mm/m of trend change per '
            f'{w:g} m ring the shield swings {1000.0 * over:.1f} mm past it, beyond '
            f'{TOLERANCE} = {1000.0 * tol:g} mm')
    return plan
