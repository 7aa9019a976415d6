"""Plan (horizontal) geometry of the designed tunnel axis: lines, circular arcs and clothoids.

Everything here is in the **local plan frame**: x east, y north (m), with the alignment's local
origin subtracted, so that survey-size coordinates (E 5e5, N 5e6) keep their precision. Headings
are mathematical angles (rad, from east, counterclockwise); curvatures are signed, positive
turning left (counterclockwise). The chainage of an element's point is its start chainage plus
the arc length s from its start.

Element formulas (exact, float64):

* line: ``P(s) = S + s (cos h0, sin h0)``;
* arc (curvature k): ``P(s) = S + c(s) (cos(h0 + k s / 2), sin(h0 + k s / 2))`` with the chord
  ``c(s) = 2 sin(k s / 2) / k`` (written ``s sinc(k s / 2 pi)``, exact also as k -> 0);
* clothoid (curvature linear in s from k0 to k1 over the length L): heading
  ``h(s) = h0 + k0 s + a s^2``, ``a = (k1 - k0) / (2 L)``; the position is the Fresnel integral
  ``P(s) = S + lam e^{i b} [(C(t) - C(t0)) + i sgn(a) (S(t) - S(t0))]`` with ``lam =
  sqrt(pi / (2 |a|))``, ``t = (s + s0) / lam``, ``s0 = k0 / (2 a)`` (the arc length from the
  clothoid's inflection point) and ``b = h0 - a s0^2`` (scipy.special.fresnel). When the
  inflection point is more than ``FRESNEL_MAX_INFLECTION_LENGTHS`` element lengths away (an
  "egg" spiral between nearly equal radii) the Fresnel form would lose digits to the huge phase
  ``a s0^2``; such a clothoid is the arc of curvature k0 plus the integral of
  ``e^{i(h0 + k0 u)} (e^{i a u^2} - 1)``, a small smooth correction that a 16-point
  Gauss-Legendre rule integrates to rounding error.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.special import fresnel

__all__ = ['PlanElement', 'ElementPlan', 'SplinePlan', 'PlanState', 'LINE', 'ARC', 'CLOTHOID',
           'FRESNEL_MAX_INFLECTION_LENGTHS', 'element_end']

LINE, ARC, CLOTHOID = 'line', 'arc', 'clothoid'

#: A clothoid whose inflection point (zero curvature) lies farther than this many element
#: lengths from its start is evaluated as an arc plus a quadrature correction (see above).
FRESNEL_MAX_INFLECTION_LENGTHS = 100.0

#: The locate() grid samples every element at least this often in heading change (rad), so
#: that each grid interval holds at most one foot of perpendicular of a point near the axis.
GRID_MAX_TURN_RAD = math.pi / 16

_KIND_CODES = {LINE: 0, ARC: 1, CLOTHOID: 2}
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(16)


@dataclass(frozen=True)
class PlanState:
    """The plan geometry at some chainages (arrays of the chainages' shape).

    ``xy`` (..., 2): local plan position (m); ``heading`` (rad, from east, counterclockwise);
    ``curvature`` (1/m, positive left); ``speed``: |dP/dc| (1 for exact elements; a spline
    table's parameter is its chainage column, whose speed is only close to 1).
    """

    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    speed: np.ndarray


@dataclass(frozen=True)
class PlanElement:
    """One horizontal element of the axis, as read and checked.

    Attributes
    ----------
    kind : str
        ``'line'``, ``'arc'`` or ``'clothoid'``.
    label : str
        How errors name it: ``Curve 'C1'`` or ``Curve #3``.
    line : int or None
        Line of its start tag in the source file.
    start_chainage : float
        Chainage of its start (m).
    length : float
        Plan arc length (m).
    start : tuple of float
        Start point (x east, y north) in the local plan frame (m).
    start_heading : float
        Heading at the start (rad, mathematical: from east, counterclockwise).
    start_curvature, end_curvature : float
        Signed curvature at both ends (1/m, positive turning left); equal for a line (0) and
        an arc.
    """

    kind: str
    label: str
    line: int
    start_chainage: float
    length: float
    start: tuple
    start_heading: float
    start_curvature: float
    end_curvature: float

    @property
    def end_chainage(self):
        """Chainage of the element's end (m)."""
        return self.start_chainage + self.length


def element_end(kind, start_heading, start_curvature, end_curvature, length):
    """End offset and end heading of an element that starts at the origin.

    Parameters
    ----------
    kind : str
        ``'line'``, ``'arc'`` or ``'clothoid'``.
    start_heading : float
        Heading at the start (rad, from east, counterclockwise).
    start_curvature, end_curvature : float
        Signed curvatures at the ends (1/m, positive left).
    length : float
        Arc length (m).

    Returns
    -------
    offset : ndarray, shape (2,)
        End point minus start point (m).
    heading : float
        Heading at the end (rad).
    """
    table = _ElementTable([kind], [0.0], [length], [(0.0, 0.0)], [start_heading],
                          [start_curvature], [end_curvature])
    xy, heading, _ = table.evaluate(np.zeros(1, dtype=int), np.array([float(length)]))
    return xy[0], float(heading[0])


class _ElementTable:
    """Per-element arrays and the vectorised element formulas."""

    def __init__(self, kinds, start_chainages, lengths, starts, headings, k0, k1):
        self.code = np.array([_KIND_CODES[k] for k in kinds], dtype=int)
        self.c0 = np.asarray(start_chainages, dtype=float)
        self.length = np.asarray(lengths, dtype=float)
        self.start = np.asarray(starts, dtype=float).reshape(-1, 2)
        self.h0 = np.asarray(headings, dtype=float)
        self.k0 = np.asarray(k0, dtype=float)
        self.k1 = np.asarray(k1, dtype=float)
        n = len(self.code)
        self.a = np.zeros(n)
        self.fresnel = np.zeros(n, dtype=bool)
        self.lam = np.ones(n)
        self.s0 = np.zeros(n)
        self.b = np.zeros(n)
        self.sign = np.ones(n)
        self.C0 = np.zeros(n)
        self.S0 = np.zeros(n)
        for j in np.flatnonzero(self.code == 2):
            dk = self.k1[j] - self.k0[j]
            a = dk / (2.0 * self.length[j])
            self.a[j] = a
            if dk == 0.0:
                continue        # an arc written as a clothoid: the correction term is zero
            s0 = self.k0[j] / (2.0 * a)
            if abs(s0) <= FRESNEL_MAX_INFLECTION_LENGTHS * self.length[j]:
                self.fresnel[j] = True
                self.lam[j] = math.sqrt(math.pi / (2.0 * abs(a)))
                self.s0[j] = s0
                self.b[j] = self.h0[j] - a * s0 * s0
                self.sign[j] = math.copysign(1.0, a)
                self.S0[j], self.C0[j] = (float(v) for v in fresnel(s0 / self.lam[j]))

    def evaluate(self, index, s):
        """Local positions (N, 2), headings and curvatures at arc lengths s of elements index."""
        h0, k0, a = self.h0[index], self.k0[index], self.a[index]
        heading = h0 + k0 * s + a * s * s
        curvature = k0 + 2.0 * a * s
        # Lines, arcs and near-arc clothoids: the chord of the curvature k0.
        chord = s * np.sinc(k0 * s / (2.0 * np.pi))
        mid = h0 + 0.5 * k0 * s
        dx = chord * np.cos(mid)
        dy = chord * np.sin(mid)
        clothoid = self.code[index] == 2
        exact = clothoid & self.fresnel[index]
        if np.any(exact):
            j = index[exact]
            lam, sign, b = self.lam[j], self.sign[j], self.b[j]
            S1, C1 = fresnel((s[exact] + self.s0[j]) / lam)
            dC, dS = C1 - self.C0[j], S1 - self.S0[j]
            dx[exact] = lam * (np.cos(b) * dC - sign * np.sin(b) * dS)
            dy[exact] = lam * (np.sin(b) * dC + sign * np.cos(b) * dS)
        near_arc = clothoid & ~self.fresnel[index] & (a != 0.0)
        if np.any(near_arc):
            cx, cy = _near_arc_correction(h0[near_arc], k0[near_arc], a[near_arc], s[near_arc])
            dx[near_arc] += cx
            dy[near_arc] += cy
        xy = self.start[index] + np.stack([dx, dy], axis=-1)
        return xy, heading, curvature


def _near_arc_correction(h0, k0, a, s):
    """Integral over [0, s] of e^{i(h0 + k0 u)} (e^{i a u^2} - 1): Gauss-Legendre, 16 points."""
    u = 0.5 * s[:, None] * (1.0 + _GAUSS_X[None, :])
    w = 0.5 * s[:, None] * _GAUSS_W[None, :]
    phase = h0[:, None] + k0[:, None] * u
    q = a[:, None] * u * u
    re = -2.0 * np.sin(0.5 * q) ** 2        # cos q - 1 without cancellation
    im = np.sin(q)
    cos_p, sin_p = np.cos(phase), np.sin(phase)
    return ((cos_p * re - sin_p * im) * w).sum(axis=1), ((sin_p * re + cos_p * im) * w).sum(axis=1)


class ElementPlan:
    """The horizontal geometry as a sequence of elements, evaluated by their formulas.

    Parameters
    ----------
    elements : sequence of PlanElement
        In chainage order; element k covers [its start chainage, the next one's start chainage)
        (the last one up to its end). Chainage gaps or overlaps at joins are those of the file
        (within its tolerance); s beyond an element's length by that much is evaluated by the
        same formula.
    """

    def __init__(self, elements):
        if not elements:
            raise ValueError('a plan needs at least one element')
        self.elements = tuple(elements)
        self._table = _ElementTable([e.kind for e in elements],
                                    [e.start_chainage for e in elements],
                                    [e.length for e in elements], [e.start for e in elements],
                                    [e.start_heading for e in elements],
                                    [e.start_curvature for e in elements],
                                    [e.end_curvature for e in elements])
        self.start = float(elements[0].start_chainage)
        self.end = float(elements[-1].start_chainage + elements[-1].length)
        self.grid = self._grid()

    def _grid(self):
        points = []
        for k, e in enumerate(self.elements):
            stop = (self.elements[k + 1].start_chainage if k + 1 < len(self.elements)
                    else self.end)
            span = stop - e.start_chainage
            turn = 0.5 * (abs(e.start_curvature) + abs(e.end_curvature)) * span
            count = max(1, int(math.ceil(turn / GRID_MAX_TURN_RAD)))
            points.append(e.start_chainage + span * np.arange(count) / count)
        points.append([self.end])
        return np.concatenate(points)

    def element_index(self, chainage):
        """Index of the element holding each chainage (clipped to the first and last)."""
        k = np.searchsorted(self._table.c0, chainage, side='right') - 1
        return np.clip(k, 0, len(self.elements) - 1)

    def evaluate(self, chainage):
        """The plan state at chainages (1-D array, checked by the caller to be in range)."""
        c = np.asarray(chainage, dtype=float)
        k = self.element_index(c)
        xy, heading, curvature = self._table.evaluate(k, c - self._table.c0[k])
        return PlanState(xy, heading, curvature, np.ones_like(c))


class SplinePlan:
    """The horizontal geometry of a table ``chainage, x, y``: C2 cubic splines in chainage.

    Parameters
    ----------
    chainages : ndarray, shape (N,)
        Strictly increasing (m), N >= 2.
    xy : ndarray, shape (N, 2)
        Local plan positions (m).

    Notes
    -----
    x(c) and y(c) are each scipy's ``CubicSpline`` (not-a-knot ends; a straight line through 2
    rows, a parabola through 3): the curve passes through every row exactly and has continuous
    heading and curvature, but between rows it is an interpolation, not the designer's
    elements, and its own arc length differs from the chainage column by about
    ``h^3 k^2 / 24`` per row interval h (speed != 1).
    """

    def __init__(self, chainages, xy):
        from scipy.interpolate import CubicSpline
        self._x = CubicSpline(chainages, xy[:, 0])
        self._y = CubicSpline(chainages, xy[:, 1])
        self.start = float(chainages[0])
        self.end = float(chainages[-1])
        # Rows, and midpoints: the spline between two rows turns little on a tunnel axis.
        mids = 0.5 * (chainages[1:] + chainages[:-1])
        self.grid = np.sort(np.concatenate([chainages, mids]))

    def evaluate(self, chainage):
        """The plan state at chainages (1-D array, checked by the caller to be in range)."""
        c = np.asarray(chainage, dtype=float)
        x, dx, ddx = self._x(c), self._x(c, 1), self._x(c, 2)
        y, dy, ddy = self._y(c), self._y(c, 1), self._y(c, 2)
        speed = np.hypot(dx, dy)
        return PlanState(np.stack([x, y], axis=-1), np.arctan2(dy, dx),
                         (dx * ddy - dy * ddx) / speed ** 3, speed)
