"""Independent reference geometry for the alignment tests, and LandXML files written from it.

Nothing here uses shield_ik_core: clothoid points are numerical quadrature (scipy.integrate.quad)
of the cosine and sine of the heading polynomial, arcs come from their centre and radius, the
profile from its grade lines, with parabolas written as offsets from the incoming grade line
and circles from a centre found as the intersection of the grade lines offset by R.
"""

import math

import numpy as np
from scipy.integrate import quad

NS = 'http://www.landxml.org/schema/LandXML-1.2'


class Element:
    """A plan element of the reference design (math heading, curvature + left)."""

    def __init__(self, tag, start, heading, k0, k1, length, chainage, name=None, rot=None,
                 radius_start=None, radius_end=None):
        self.tag, self.start, self.heading = tag, np.asarray(start, float), heading
        self.k0, self.k1, self.length, self.chainage = k0, k1, length, chainage
        self.name, self.rot = name, rot
        self.radius_start, self.radius_end = radius_start, radius_end

    def heading_at(self, s):
        return self.heading + self.k0 * s + (self.k1 - self.k0) * s * s / (2 * self.length)

    def curvature_at(self, s):
        return self.k0 + (self.k1 - self.k0) * s / self.length

    def point(self, s):
        if self.tag == 'Line':
            return self.start + s * np.array([math.cos(self.heading), math.sin(self.heading)])
        if self.tag == 'Curve':
            c = self.centre()
            r = 1.0 / abs(self.k0)
            phi = math.atan2(*(self.start - c)[::-1]) + self.k0 * s
            return c + r * np.array([math.cos(phi), math.sin(phi)])
        opts = dict(epsabs=1e-13, epsrel=1e-13, limit=200)
        dx = quad(lambda u: math.cos(self.heading_at(u)), 0.0, s, **opts)[0]
        dy = quad(lambda u: math.sin(self.heading_at(u)), 0.0, s, **opts)[0]
        return self.start + np.array([dx, dy])

    def centre(self):
        sign = 1.0 if self.k0 > 0 else -1.0
        r = 1.0 / abs(self.k0)
        return self.start + sign * r * np.array([-math.sin(self.heading), math.cos(self.heading)])

    def end(self):
        return self.point(self.length)

    def pi(self):
        """Intersection of the start and end tangent lines."""
        d0 = np.array([math.cos(self.heading), math.sin(self.heading)])
        h1 = self.heading_at(self.length)
        d1 = np.array([math.cos(h1), math.sin(h1)])
        a, _ = np.linalg.solve(np.column_stack([d0, -d1]), self.end() - self.start)
        return self.start + a * d0


class PlanDesign:
    """A chain of elements from a start point (east, north) and a survey azimuth (deg)."""

    def __init__(self, start_en, azimuth_deg, chainage=0.0):
        self.start = np.asarray(start_en, dtype=float)
        self.heading0 = math.radians(90.0 - azimuth_deg)
        self.chainage0 = chainage
        self.elements = []

    def _next(self):
        if not self.elements:
            return self.start, self.heading0, self.chainage0
        e = self.elements[-1]
        return e.end(), e.heading_at(e.length), e.chainage + e.length

    def line(self, length, name=None):
        p, h, c = self._next()
        self.elements.append(Element('Line', p, h, 0.0, 0.0, length, c, name))
        return self

    def arc(self, radius, length, rot, name=None):
        p, h, c = self._next()
        k = (1.0 if rot == 'ccw' else -1.0) / radius
        self.elements.append(Element('Curve', p, h, k, k, length, c, name, rot))
        return self

    def clothoid(self, length, radius_start, radius_end, rot, name=None):
        p, h, c = self._next()
        sign = 1.0 if rot == 'ccw' else -1.0
        k0 = 0.0 if math.isinf(radius_start) else sign / radius_start
        k1 = 0.0 if math.isinf(radius_end) else sign / radius_end
        self.elements.append(Element('Spiral', p, h, k0, k1, length, c, name, rot,
                                     radius_start, radius_end))
        return self

    @property
    def end(self):
        e = self.elements[-1]
        return e.chainage + e.length

    def element_at(self, c):
        for e in self.elements:
            if c <= e.chainage + e.length:
                return e
        return self.elements[-1]

    def point(self, c):
        e = self.element_at(c)
        return e.point(c - e.chainage)

    def heading(self, c):
        e = self.element_at(c)
        return e.heading_at(c - e.chainage)

    def curvature(self, c):
        e = self.element_at(c)
        return e.curvature_at(c - e.chainage)

    def coordgeom(self, fmt=repr, extra=None):
        """CoordGeom XML; ``extra(element) -> str`` may add attributes."""
        def ne(p):
            return f'{fmt(float(p[1]))} {fmt(float(p[0]))}'
        out = ['<CoordGeom>']
        for e in self.elements:
            name = f' name="{e.name}"' if e.name else ''
            more = extra(e) if extra else ''
            common = f'{name} staStart="{e.chainage!r}" length="{e.length!r}"{more}'
            if e.tag == 'Line':
                out.append(f'<Line{common}><Start>{ne(e.start)}</Start><End>{ne(e.end())}</End>'
                           '</Line>')
            elif e.tag == 'Curve':
                out.append(f'<Curve{common} rot="{e.rot}" radius="{1 / abs(e.k0)!r}" '
                           f'crvType="arc"><Start>{ne(e.start)}</Start><Center>{ne(e.centre())}'
                           f'</Center><End>{ne(e.end())}</End><PI>{ne(e.pi())}</PI></Curve>')
            else:
                def radius(r):
                    return 'INF' if math.isinf(r) else repr(r)
                out.append(f'<Spiral{common} rot="{e.rot}" spiType="clothoid" '
                           f'radiusStart="{radius(e.radius_start)}" '
                           f'radiusEnd="{radius(e.radius_end)}"><Start>{ne(e.start)}</Start>'
                           f'<PI>{ne(e.pi())}</PI><End>{ne(e.end())}</End></Spiral>')
        out.append('</CoordGeom>')
        return '\n'.join(out)


class ProfileDesign:
    """PVIs ``(chainage, height, curve)`` with curve None, ('para', L) or ('circ', R)."""

    def __init__(self, pvis):
        self.pvis = pvis

    def grades(self):
        return [(b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(self.pvis, self.pvis[1:])]

    def curves(self):
        """[(bvc, evc, kind, data)] of the vertical curves, found independently."""
        out = []
        g = self.grades()
        for k in range(1, len(self.pvis) - 1):
            c, z, curve = self.pvis[k]
            if curve is None:
                continue
            g1, g2 = g[k - 1], g[k]
            if curve[0] == 'para':
                length = curve[1]
                out.append((c - length / 2, c + length / 2, 'para', (c, z, g1, g2, length)))
            else:
                r = curve[1]
                # The centre is R from both grade lines: intersect the lines offset by R
                # toward the concave side (up for a sag).
                side = 1.0 if g2 > g1 else -1.0
                n1 = side * np.array([-g1, 1.0]) / math.hypot(1, g1)
                n2 = side * np.array([-g2, 1.0]) / math.hypot(1, g2)
                d1 = np.array([1.0, g1]) / math.hypot(1, g1)
                d2 = np.array([1.0, g2]) / math.hypot(1, g2)
                p = np.array([c, z])
                a, _ = np.linalg.solve(np.column_stack([d1, -d2]), (p + r * n2) - (p + r * n1))
                centre = p + r * n1 + a * d1
                bvc = centre - r * n1
                evc = centre - r * n2
                out.append((bvc[0], evc[0], 'circ', (centre, r, side)))
        return out

    def height(self, c):
        for bvc, evc, kind, data in self.curves():
            if bvc <= c <= evc:
                if kind == 'para':
                    pc, pz, g1, g2, length = data
                    tangent_in = pz + g1 * (c - pc)
                    return tangent_in + (g2 - g1) * (c - bvc) ** 2 / (2 * length)
                centre, r, side = data
                return centre[1] - side * math.sqrt(r * r - (c - centre[0]) ** 2)
        for a, b in zip(self.pvis, self.pvis[1:]):
            if a[0] <= c <= b[0]:
                return a[1] + (b[1] - a[1]) * (c - a[0]) / (b[0] - a[0])
        raise ValueError(f'chainage {c} outside the profile')

    def grade(self, c, h=1e-4):
        return (self.height(c + h) - self.height(c - h)) / (2 * h)

    def xml(self, name='design', fmt=repr, circ_length=True):
        rows = [f'<Profile><ProfAlign name="{name}">']
        g = self.grades()
        for k, (c, z, curve) in enumerate(self.pvis):
            text = f'{fmt(float(c))} {fmt(float(z))}'
            if curve is None:
                rows.append(f'<PVI>{text}</PVI>')
            elif curve[0] == 'para':
                rows.append(f'<ParaCurve length="{curve[1]!r}">{text}</ParaCurve>')
            else:
                r = curve[1]
                arc = r * abs(math.atan(g[k]) - math.atan(g[k - 1]))
                length = f' length="{arc!r}"' if circ_length else ''
                rows.append(f'<CircCurve radius="{r!r}"{length}>{text}</CircCurve>')
        rows.append('</ProfAlign></Profile>')
        return '\n'.join(rows)


def landxml(plan, profile, name='A1', namespace=NS, fmt=repr, units=True, extra_alignments='',
            header='', plan_extra=None):
    """A whole LandXML document with one Alignment (plus ``extra_alignments`` XML)."""
    ns = f' xmlns="{namespace}"' if namespace else ''
    unit = ('<Units><Metric linearUnit="meter" areaUnit="squareMeter" volumeUnit="cubicMeter" '
            'angularUnit="decimal degrees" directionUnit="decimal degrees"/></Units>'
            if units else '')
    length = plan.end - plan.chainage0
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n{header}<LandXML{ns} version="1.2">\n'
            f'{unit}\n<Alignments name="test">\n'
            f'<Alignment name="{name}" staStart="{plan.chainage0!r}" length="{length!r}">\n'
            f'{plan.coordgeom(fmt, plan_extra)}\n{profile.xml(fmt=fmt)}\n</Alignment>\n'
            f'{extra_alignments}</Alignments>\n</LandXML>\n')


def demo_drive():
    """The demo drive (package data demo_drive.xml): plan and profile designs."""
    plan = (PlanDesign((512345.6789, 5401234.5678), 63.5, chainage=1000.0)
            .line(250.0, 'L1')
            .clothoid(60.0, math.inf, 350.0, 'cw', 'S1')
            .arc(350.0, 300.0, 'cw', 'C1')
            .clothoid(60.0, 350.0, math.inf, 'cw', 'S2')
            .line(400.0, 'L2'))
    profile = ProfileDesign([(1000.0, 512.3, None), (1400.0, 508.3, ('para', 160.0)),
                             (1850.0, 510.55, ('circ', 15000.0)), (plan.end, 509.89, None)])
    return plan, profile
