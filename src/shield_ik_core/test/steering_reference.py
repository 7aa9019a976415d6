"""A small designed tunnel axis written independently of shield_ik_core.alignment, for tests.

It offers what the steering planner reads from an ``Alignment`` (docs/alignment.md):
``state(c)`` (heading, plan curvature, grade, vertical curvature), ``position(c, local)``,
``deviation(point)``, ``origin``, ``start`` and ``end``. The plan is a chain of elements whose
curvature is linear in the arc length (lines, arcs, clothoids), integrated by Gauss-Legendre
quadrature of (cos, sin) of the heading, not by Fresnel integrals; the profile is one
parabola (constant z'').
"""

from types import SimpleNamespace

import numpy as np

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(40)


class ReferenceAlignment:
    """Elements ``(length, start curvature, end curvature)`` from a start heading and point.

    Parameters
    ----------
    elements : list of (float, float, float)
        Length (m), curvature at its start and end (1/m, positive left).
    heading : float
        Start heading (rad, from east, counterclockwise).
    origin : (float, float)
        Survey coordinates of the start point (m); positions are local to it.
    start : float
        Chainage of the start (m).
    height, grade, second : float
        Profile ``z = height + grade s + second s^2 / 2`` (s from the start).
    """

    def __init__(self, elements, heading=0.3, origin=(512345.678, 5401234.567), start=1000.0,
                 height=500.0, grade=-0.01, second=1.0 / 20000.0):
        self.elements = [tuple(map(float, e)) for e in elements]
        self.heading0 = float(heading)
        self.origin = np.array([origin[0], origin[1], 0.0])
        self.start = float(start)
        self.end = self.start + sum(e[0] for e in self.elements)
        self.height, self.grade0, self.second = height, grade, second
        # Element starts: chainage, heading, local point.
        self._starts = []
        c, th, xy = self.start, self.heading0, np.zeros(2)
        for length, k0, k1 in self.elements:
            self._starts.append((c, th, xy.copy()))
            xy = xy + self._integral(th, k0, k1, length, length)
            th = th + k0 * length + 0.5 * (k1 - k0) * length
            c += length

    @staticmethod
    def _integral(th, k0, k1, length, s):
        u = 0.5 * s * (_NODES + 1.0)
        ang = th + k0 * u + 0.5 * (k1 - k0) / length * u * u
        return 0.5 * s * np.array([np.sum(_WEIGHTS * np.cos(ang)), np.sum(_WEIGHTS * np.sin(ang))])

    def _one(self, c):
        i = 0
        while i + 1 < len(self._starts) and c >= self._starts[i + 1][0]:
            i += 1
        c0, th0, xy0 = self._starts[i]
        length, k0, k1 = self.elements[i]
        s = c - c0
        xy = xy0 + self._integral(th0, k0, k1, length, s)
        heading = th0 + k0 * s + 0.5 * (k1 - k0) / length * s * s
        kappa = k0 + (k1 - k0) * s / length
        return xy, heading, kappa

    def _eval(self, c):
        c = np.asarray(c, dtype=float)
        flat = c.reshape(-1)
        if np.any(flat < self.start - 1e-9) or np.any(flat > self.end + 1e-9):
            raise ValueError(f'chainage outside {self.start} .. {self.end}')
        parts = [self._one(x) for x in flat]
        xy = np.array([p[0] for p in parts]).reshape(c.shape + (2,))
        heading = np.array([p[1] for p in parts]).reshape(c.shape)
        kappa = np.array([p[2] for p in parts]).reshape(c.shape)
        s = c - self.start
        z = self.height + self.grade0 * s + 0.5 * self.second * s * s
        grade = self.grade0 + self.second * s
        return xy, heading, kappa, z, grade

    def position(self, chainage, local=False):
        xy, _, _, z, _ = self._eval(chainage)
        out = np.concatenate([xy, np.asarray(z)[..., None]], axis=-1)
        return out if local else out + self.origin

    def state(self, chainage):
        xy, heading, kappa, z, grade = self._eval(chainage)
        vertical = self.second / (1.0 + grade ** 2) ** 1.5
        position = np.concatenate([xy, np.asarray(z)[..., None]], axis=-1) + self.origin
        return SimpleNamespace(position=position, heading=heading, curvature=kappa, grade=grade,
                               vertical_curvature=vertical)

    def deviation(self, point):
        """(chainage, horizontal right, vertical up) of one point (Newton on the foot)."""
        q = np.asarray(point, dtype=float) - self.origin
        grid = np.linspace(self.start, self.end, 200)
        xy = self.position(grid, local=True)[:, :2]
        c = float(grid[np.argmin(np.hypot(*(xy - q[:2]).T))])
        for _ in range(50):
            p, th, k = self._one(c)
            t = np.array([np.cos(th), np.sin(th)])
            d = q[:2] - p
            f = d @ t
            normal = d @ np.array([-np.sin(th), np.cos(th)])
            step = f / (1.0 - k * normal)
            c = min(max(c + step, self.start), self.end)
            if abs(step) < 1e-13:
                break
        p, th, _ = self._one(c)
        d = q[:2] - p
        h = d @ np.array([np.sin(th), -np.cos(th)])
        s = c - self.start
        v = q[2] - (self.height + self.grade0 * s + 0.5 * self.second * s * s)
        return c, float(h), float(v)

    def point_at(self, chainage, horizontal_m=0.0, vertical_m=0.0):
        """Survey point at offsets (right, up) from the axis at one chainage."""
        p, th, _ = self._one(chainage)
        s = chainage - self.start
        z = self.height + self.grade0 * s + 0.5 * self.second * s * s
        return self.origin + np.array([p[0] + horizontal_m * np.sin(th),
                                       p[1] - horizontal_m * np.cos(th), z + vertical_m])

    def frame(self, chainage):
        """DTA frame (x tangent, y left horizontal, z = x cross y) at one chainage."""
        _, th, _ = self._one(chainage)
        s = chainage - self.start
        grade = self.grade0 + self.second * s
        x = np.array([np.cos(th), np.sin(th), grade]) / np.sqrt(1.0 + grade ** 2)
        y = np.array([-np.sin(th), np.cos(th), 0.0])
        return np.stack([x, y, np.cross(x, y)], axis=-1)


def demo_reference():
    """A line, a clothoid into a 400 m left curve, the curve, all over 230 m."""
    return ReferenceAlignment([(60.0, 0.0, 0.0), (50.0, 0.0, 1.0 / 400.0),
                               (120.0, 1.0 / 400.0, 1.0 / 400.0)])
