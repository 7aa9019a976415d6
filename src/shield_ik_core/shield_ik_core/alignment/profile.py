"""Vertical geometry (profile) of the designed tunnel axis: height z over chainage c.

A LandXML ``ProfAlign`` is a sequence of points of vertical intersection (PVI, "station
elevation"); straight grades join them, and a PVI may carry a vertical curve that replaces the
corner:

* ``ParaCurve length=L``: the symmetric parabola from ``c_v - L/2`` to ``c_v + L/2``,
  ``z = z_BVC + g1 x + (g2 - g1) x^2 / (2 L)`` (x from its start, L measured in chainage);
* ``CircCurve radius=R``: the circle of radius |R| in the (chainage, height) plane tangent to
  both grade lines; its tangent length is ``T = R tan(|a2 - a1| / 2)`` along each line
  (``a = atan(g)``). Its ``length`` is checked against the arc length ``R |a2 - a1|``
  (what exporters write) or, failing that, its chainage extent. The sign of ``radius`` is not
  used (exporters differ); crest or sag follows from the grades.

Grades are ``dz/dc``: rise per metre of chainage (plan length), the surveyor's grade.
"""

from dataclasses import dataclass
import math

import numpy as np

from .errors import AlignmentError, pair

__all__ = ['VerticalPoint', 'ElementProfile', 'SplineProfile', 'ProfileState', 'ProfileSegment',
           'TANGENT', 'PARABOLA', 'CIRCLE']

TANGENT, PARABOLA, CIRCLE = 'tangent', 'parabola', 'circle'
_CODES = {TANGENT: 0, PARABOLA: 1, CIRCLE: 2}


@dataclass(frozen=True)
class ProfileState:
    """Height ``z`` (m), grade ``dz/dc`` and ``d2z/dc2`` (1/m) at some chainages."""

    z: np.ndarray
    grade: np.ndarray
    second: np.ndarray


@dataclass(frozen=True)
class VerticalPoint:
    """One PVI of a profile, as read.

    Attributes
    ----------
    chainage, height : float
        The PVI ("station elevation", m).
    curve : str or None
        None (a plain PVI), ``'parabola'`` (ParaCurve) or ``'circle'`` (CircCurve).
    length : float or None
        The curve's ``length`` attribute (m).
    radius : float or None
        The CircCurve's ``radius`` (m; its sign is ignored).
    where : str
        Prefix for errors: ``file:LINE: ParaCurve #3``.
    """

    chainage: float
    height: float
    curve: str = None
    length: float = None
    radius: float = None
    where: str = ''


@dataclass(frozen=True)
class ProfileSegment:
    """One piece of the profile: a grade line, parabola or circle from ``start`` to ``end``."""

    kind: str
    start: float
    end: float
    where: str


class ElementProfile:
    """Heights from PVIs and vertical curves, by their formulas (see the module docstring).

    Parameters
    ----------
    points : sequence of VerticalPoint
        At least two, in chainage order; the first and the last without a curve.
    tolerance_m : float
        Largest accepted overlap of neighbouring curves and misfit of a curve's length (m).

    Raises
    ------
    AlignmentError
        Naming the PVI (file, line, tag and index) for chainages that do not increase, a curve
        at the first or last PVI, a curve that overlaps its neighbour or reaches past the next
        PVI, a non-positive length or radius, a length that disagrees with the radius.
    """

    def __init__(self, points, tolerance_m=1e-3):
        points = list(points)
        if len(points) < 2:
            where = points[0].where if points else 'profile'
            raise AlignmentError(f'{where}: a profile needs at least two PVIs, got '
                                 f'{len(points)}')
        for k in (0, len(points) - 1):
            if points[k].curve is not None:
                raise AlignmentError(f'{points[k].where}: a vertical curve at the '
                                     f'{"first" if k == 0 else "last"} PVI has no grade on '
                                     'one side; expected a plain PVI there')
        for prev, cur in zip(points, points[1:]):
            if not cur.chainage > prev.chainage:
                raise AlignmentError(f'{cur.where}: chainage {cur.chainage:.3f} does not '
                                     f'increase (previous PVI at {prev.chainage:.3f})')
        grades = [(b.height - a.height) / (b.chainage - a.chainage)
                  for a, b in zip(points, points[1:])]
        starts, codes, params, segments = [], [], [], []
        # cursor: where the previous piece ends; after a curve, its EVC; else the last PVI.
        cursor, cursor_where, after_curve = points[0].chainage, points[0].where, False

        def tangent(start, end, k, where):
            starts.append(start)
            codes.append(0)
            g = grades[k]
            params.append((points[k].height + g * (start - points[k].chainage), g, 0.0, 0.0))
            segments.append(ProfileSegment(TANGENT, start, end, where))

        for k in range(1, len(points) - 1):
            p = points[k]
            g1, g2 = grades[k - 1], grades[k]
            if p.curve == PARABOLA:
                bvc, evc, code, par = self._parabola(p, g1, g2)
            elif p.curve == CIRCLE:
                bvc, evc, code, par = self._circle(p, g1, g2, tolerance_m)
            else:
                bvc = evc = p.chainage
            if not evc - bvc > 0.0:             # a plain PVI, no grade change or no length
                tangent(cursor, p.chainage, k - 1, cursor_where)
                cursor, cursor_where, after_curve = p.chainage, p.where, False
                continue
            if bvc < cursor - tolerance_m:
                before = (f'the curve of {cursor_where} ends' if after_curve
                          else f'the previous PVI ({cursor_where}) at')
                raise AlignmentError(f'{p.where}: the curve starts at chainage {bvc:.3f}, '
                                     f'before {before} {cursor:.3f}: they overlap')
            if evc > points[k + 1].chainage + tolerance_m:
                raise AlignmentError(f'{p.where}: the curve ends at chainage {evc:.3f}, '
                                     f'after the next PVI at {points[k + 1].chainage:.3f}')
            bvc = max(bvc, cursor)
            tangent(cursor, bvc, k - 1, cursor_where)
            starts.append(bvc)
            codes.append(code)
            params.append(par)
            segments.append(ProfileSegment(PARABOLA if code == 1 else CIRCLE, bvc, evc, p.where))
            cursor, cursor_where, after_curve = evc, p.where, True
        tangent(cursor, points[-1].chainage, len(points) - 2, cursor_where)
        self.start = float(points[0].chainage)
        self.end = float(points[-1].chainage)
        self.segments = tuple(segments)
        self._starts = np.array(starts)
        self._codes = np.array(codes)
        self._params = np.array(params)

    @staticmethod
    def _parabola(p, g1, g2):
        if p.length is None or not p.length >= 0.0:
            raise AlignmentError(f'{p.where}: length = {p.length}: expected a length >= 0 (m)')
        bvc = p.chainage - 0.5 * p.length
        z0 = p.height - g1 * 0.5 * p.length
        rate = (g2 - g1) / p.length if p.length > 0 else 0.0
        return bvc, p.chainage + 0.5 * p.length, 1, (z0, g1, rate, 0.0)

    @staticmethod
    def _circle(p, g1, g2, tolerance_m):
        if p.radius is None or not abs(p.radius) > 0.0:
            raise AlignmentError(f'{p.where}: radius = {p.radius}: expected a non-zero radius '
                                 '(m)')
        r = abs(p.radius)
        a1, a2 = math.atan(g1), math.atan(g2)
        turn = a2 - a1
        t = r * math.tan(0.5 * abs(turn))
        bvc = (p.chainage - t * math.cos(a1), p.height - t * math.sin(a1))
        evc = p.chainage + t * math.cos(a2)
        sign = -1.0 if turn > 0 else 1.0            # sag: centre above, z = zc - sqrt(...)
        centre = (bvc[0] + sign * r * math.sin(a1), bvc[1] - sign * r * math.cos(a1))
        if p.length is not None:
            arc, extent = r * abs(turn), evc - bvc[0]
            if min(abs(p.length - arc), abs(p.length - extent)) > tolerance_m:
                shown = pair(p.length, arc)
                raise AlignmentError(f'{p.where}: length {shown[0]} disagrees with '
                                     f'radius*angle {shown[1]} (m) of the circle tangent to '
                                     f'grades {g1:.6g} and {g2:.6g} (chainage extent '
                                     f'{extent:.4f} m)')
        return bvc[0], evc, 2, (centre[0], centre[1], r, sign)

    def evaluate(self, chainage):
        """Height, grade and second derivative at chainages (1-D array)."""
        c = np.asarray(chainage, dtype=float)
        k = np.clip(np.searchsorted(self._starts, c, side='right') - 1, 0, len(self._starts) - 1)
        code = self._codes[k]
        p0, p1, p2, p3 = self._params[k].T
        x = c - self._starts[k]
        z = p0 + p1 * x + 0.5 * p2 * x * x
        grade = p1 + p2 * x
        second = p2.copy()
        circle = code == 2
        if np.any(circle):
            u = c[circle] - p0[circle]
            r, sign = p2[circle], p3[circle]
            w = np.sqrt(np.maximum(r * r - u * u, 0.0))
            z[circle] = p1[circle] + sign * w
            grade[circle] = -sign * u / w
            second[circle] = -sign * r * r / w ** 3
        return ProfileState(z, grade, second)


class SplineProfile:
    """Heights of a table ``chainage, z``: a C2 cubic spline (not-a-knot ends) in chainage.

    Parameters
    ----------
    chainages : ndarray, shape (N,)
        Strictly increasing (m).
    heights : ndarray, shape (N,)
        z (m).
    """

    def __init__(self, chainages, heights):
        from scipy.interpolate import CubicSpline
        self._z = CubicSpline(chainages, heights)
        self.start = float(chainages[0])
        self.end = float(chainages[-1])
        self.segments = ()

    def evaluate(self, chainage):
        """Height, grade and second derivative at chainages (1-D array)."""
        c = np.asarray(chainage, dtype=float)
        return ProfileState(self._z(c), self._z(c, 1), self._z(c, 2))
