"""Reading a designed tunnel axis from a LandXML 1.2 ``Alignment`` (stdlib XML only).

What is read (docs/alignment.md has the full table):

* ``CoordGeom``: ``Line``, ``Curve`` (circular arc: ``rot``, ``Start``, ``Center``, ``End``;
  ``radius``, ``length`` and ``PI`` checked when present), ``Spiral`` with
  ``spiType="clothoid"`` (``length``, ``radiusStart``, ``radiusEnd`` (``INF`` for a straight
  end), ``rot``, ``Start``, ``End``; ``PI`` checked when present). Points are "north east
  [elevation]" text, or ``pntRef`` to a ``CgPoint``: x = east = the second number, y = north =
  the first. Direction attributes (``dir``, ``dirStart`` ...) are not used: their units and
  zero differ between exporters, and the points fix the geometry.
* ``Profile/ProfAlign``: ``PVI``, ``ParaCurve`` (``length``), ``CircCurve`` (``length``,
  ``radius``), "station elevation" text.
* Chainage: the Alignment's ``staStart`` plus the plan lengths (an element's ``length``
  attribute when given, checked against its points; else the length its points give); an
  element's ``staStart``, when present, is checked against that and then used (the surveyor's
  chainage is authoritative).
* Units: ``Units/Metric linearUnit="meter"``; a file without ``Units`` is read as metres;
  any other linear unit is refused by name.

Everything else is refused by name (another spiral type, ``IrregularLine``, ``Chain``,
``StaEquation``, ``UnsymParaCurve``) rather than approximated. Consistency checks name the
element and its line: element ends that do not meet, tangent directions that jump, lengths
that disagree with the points, ``staStart`` values that disagree with the summed lengths, a
profile that does not cover the alignment.

The parser is expat with line numbers (a TreeBuilder fed by expat's CurrentLineNumber). It
refuses any DOCTYPE, entity declaration or external entity: a LandXML file needs none, and
they are how XML files read other files or exhaust memory.
"""

import math
import os
from xml.etree.ElementTree import TreeBuilder
from xml.parsers import expat

import numpy as np

from .axis import Alignment
from .errors import AlignmentError, pair
from .plan import ARC, CLOTHOID, element_end, ElementPlan, LINE, PlanElement
from .profile import CIRCLE, ElementProfile, PARABOLA, VerticalPoint

__all__ = ['read_landxml', 'landxml_alignment_names', 'NAMESPACE', 'DEFAULT_TOLERANCE_M',
           'DEFAULT_ANGLE_TOLERANCE_DEG', 'MAX_FILE_BYTES']

#: The LandXML 1.2 namespace; a file in no namespace is read the same way.
NAMESPACE = 'http://www.landxml.org/schema/LandXML-1.2'
#: Default tolerance of the consistency checks on positions, lengths and chainages (m).
DEFAULT_TOLERANCE_M = 1e-3
#: Default tolerance of a direction jump between elements and of PI directions (deg), on top of
#: what the points' rounding explains (``tolerance_m`` over the length that fixes the direction).
DEFAULT_ANGLE_TOLERANCE_DEG = 0.01
#: Largest file read (bytes): a tunnel alignment is a few kB to a few MB.
MAX_FILE_BYTES = 64 * 2 ** 20

_SUPPORTED_SPIRAL = 'clothoid'
_PLAN_TAGS = ('Line', 'Curve', 'Spiral')
_REFUSED_PLAN_TAGS = ('IrregularLine', 'Chain')
_PROFILE_TAGS = ('PVI', 'ParaCurve', 'CircCurve')


class _Document:
    """A parsed file: the element tree, each element's line, and the LandXML namespace."""

    def __init__(self, path):
        self.path = str(path)
        self.root, self._lines = _parse(self.path)
        tag = self.root.tag
        self.ns = tag[1:tag.index('}')] if tag.startswith('{') else ''
        local = tag.rsplit('}', 1)[-1]
        if local != 'LandXML':
            raise AlignmentError(f'{self.where(self.root)}: root element <{local}>: expected '
                                 '<LandXML>')
        if self.ns not in (NAMESPACE, ''):
            raise AlignmentError(f'{self.where(self.root)}: namespace {self.ns!r} is not '
                                 f'LandXML 1.2 ({NAMESPACE}) and not empty')
        self.points = {p.get('name'): p for p in self.root.iter(self.q('CgPoint'))
                       if p.get('name')}

    def q(self, name):
        return f'{{{self.ns}}}{name}' if self.ns else name

    def local(self, element):
        """The element's tag without the LandXML namespace; None for another namespace."""
        tag = element.tag
        if self.ns:
            prefix = f'{{{self.ns}}}'
            return tag[len(prefix):] if tag.startswith(prefix) else None
        return None if tag.startswith('{') else tag

    def line(self, element):
        return self._lines.get(element)

    def where(self, element, label=None):
        head = f'{self.path}:{self.line(element)}'
        return f'{head}: {label}' if label else head

    def children(self, element, name):
        return element.findall(self.q(name))


def _parse(path):
    """The element tree and {element: line} of an XML file, refusing DTDs and entities."""
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise AlignmentError(f'{path}: {size} bytes, more than the {MAX_FILE_BYTES} a '
                                 'LandXML alignment file may have')
        with open(path, 'rb') as f:
            data = f.read()
    except OSError as exc:
        raise AlignmentError(f'cannot read {path}: {exc.strerror or exc}') from None
    builder = TreeBuilder()
    lines = {}
    parser = expat.ParserCreate(namespace_separator='}')
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def name(raw):
        return '{' + raw if '}' in raw else raw

    def start(tag, attributes):
        element = builder.start(name(tag), {name(k): v for k, v in attributes.items()})
        lines[element] = parser.CurrentLineNumber

    def refuse(what):
        def handler(*_):
            raise AlignmentError(f'{path}:{parser.CurrentLineNumber}: {what} refused: a LandXML '
                                 'file needs none (entities can read other files or exhaust '
                                 'memory)')
        return handler

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: builder.end(name(tag))
    parser.CharacterDataHandler = builder.data
    parser.StartDoctypeDeclHandler = refuse('DOCTYPE declaration')
    parser.EntityDeclHandler = refuse('entity declaration')
    parser.ExternalEntityRefHandler = refuse('external entity')
    parser.buffer_text = True
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise AlignmentError(f'{path}:{exc.lineno}: malformed XML: {expat.ErrorString(exc.code)}'
                             f' (column {exc.offset + 1})') from None
    return builder.close(), lines


def _label(doc, element, index):
    tag = doc.local(element)
    name = element.get('name')
    return f"{tag} '{name}'" if name else f'{tag} #{index}'


def _number(doc, element, label, attribute, required=True, allow_inf=False):
    text = element.get(attribute)
    if text is None:
        if required:
            raise AlignmentError(f'{doc.where(element, label)}: no {attribute} attribute')
        return None
    try:
        value = float(text)
    except ValueError:
        raise AlignmentError(f'{doc.where(element, label)}: {attribute} = {text!r} is not a '
                             'number') from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise AlignmentError(f'{doc.where(element, label)}: {attribute} = {text!r} is not '
                             'finite')
    return value


def _numbers(doc, element, label, text, what, count):
    values = (text or '').split()
    if len(values) not in count:
        expected = ' or '.join(str(c) for c in count)
        raise AlignmentError(f'{doc.where(element, label)}: {what} {" ".join(values)!r}: '
                             f'expected {expected} numbers')
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        raise AlignmentError(f'{doc.where(element, label)}: {what} {" ".join(values)!r} is not '
                             'numbers') from None
    if not all(math.isfinite(v) for v in numbers):
        raise AlignmentError(f'{doc.where(element, label)}: {what} {" ".join(values)!r} is not '
                             'finite')
    return numbers


def _point(doc, element, label, child, required=True):
    """(east, north) of a child point element ("north east [z]" text or pntRef), or None."""
    found = doc.children(element, child)
    if not found:
        if required:
            raise AlignmentError(f'{doc.where(element, label)}: no <{child}> point')
        return None
    point = found[0]
    text = point.text
    if not (text and text.strip()) and point.get('pntRef'):
        ref = point.get('pntRef')
        if ref not in doc.points:
            raise AlignmentError(f'{doc.where(point, label)}: <{child}> pntRef {ref!r}: no '
                                 'CgPoint of that name in the file')
        text = doc.points[ref].text
    north, east = _numbers(doc, point, label, text, f'<{child}> "north east"', (2, 3))[:2]
    return np.array([east, north])


def _rotation(doc, element, label):
    rot = element.get('rot')
    if rot not in ('cw', 'ccw'):
        raise AlignmentError(f'{doc.where(element, label)}: rot = {rot!r}: expected "cw" '
                             '(turning right) or "ccw" (turning left)')
    return 1.0 if rot == 'ccw' else -1.0


def _angle(vector):
    return math.atan2(vector[1], vector[0])


def _wrap(angle):
    """Angle in (-pi, pi]."""
    return angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))


class _Raw:
    """One plan element being read: its geometry and what the checks need."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _line(doc, e, label, origin, tol):
    s = _point(doc, e, label, 'Start') - origin
    end = _point(doc, e, label, 'End') - origin
    length = float(np.hypot(*(end - s)))
    if length <= tol:
        raise AlignmentError(f'{doc.where(e, label)}: Start and End are {length:.4f} m apart: '
                             'a line needs a length')
    given = _number(doc, e, label, 'length', required=False)
    if given is not None and abs(given - length) > tol:
        raise AlignmentError(f'{doc.where(e, label)}: length %s disagrees with the distance '
                             'Start-End %s (m)' % pair(given, length))
    heading = _angle(end - s)
    return _Raw(kind=LINE, start=s, end=end, length=length if given is None else given,
                heading=heading, k0=0.0, k1=0.0, end_heading=heading, baseline=length)


def _curve(doc, e, label, origin, tol, angle_tol):
    sign = _rotation(doc, e, label)
    s = _point(doc, e, label, 'Start') - origin
    centre = _point(doc, e, label, 'Center') - origin
    end = _point(doc, e, label, 'End') - origin
    radius = float(np.hypot(*(s - centre)))
    radius_end = float(np.hypot(*(end - centre)))
    if radius <= tol:
        raise AlignmentError(f'{doc.where(e, label)}: Start and Center coincide: no radius')
    if abs(radius_end - radius) > tol:
        raise AlignmentError(f'{doc.where(e, label)}: End is {abs(radius_end - radius):.4f} m '
                             'off the circle (radius %s from Start, %s from End to Center)'
                             % pair(radius, radius_end))
    given_radius = _number(doc, e, label, 'radius', required=False)
    if given_radius is not None and abs(abs(given_radius) - radius) > tol:
        raise AlignmentError(f'{doc.where(e, label)}: radius %s disagrees with the distance '
                             'Start-Center %s (m)' % pair(given_radius, radius))
    sweep = (sign * (_angle(end - centre) - _angle(s - centre))) % (2.0 * math.pi)
    if radius * min(sweep, 2.0 * math.pi - sweep) <= tol:
        raise AlignmentError(f'{doc.where(e, label)}: Start and End coincide: a zero or '
                             'full-circle arc is ambiguous')
    length = radius * sweep
    given = _number(doc, e, label, 'length', required=False)
    if given is not None and abs(given - length) > tol:
        raise AlignmentError(f'{doc.where(e, label)}: length %s disagrees with radius*angle %s '
                             '(m)' % pair(given, length))
    if given is not None:
        length = given          # the designer's number; the points' rounding is within tol
    heading = _angle(s - centre) + sign * 0.5 * math.pi
    k = sign / radius
    raw = _Raw(kind=ARC, start=s, end=end, length=length, heading=heading, k0=k, k1=k,
               end_heading=heading + k * length, baseline=radius)
    _check_pi(doc, e, label, origin, raw, tol, angle_tol, sweep < math.pi - 0.05)
    return raw


def _spiral(doc, e, label, origin, tol, angle_tol):
    kind = e.get('spiType')
    if kind != _SUPPORTED_SPIRAL:
        what = f'spiType {kind!r}' if kind is not None else 'no spiType'
        raise AlignmentError(f'{doc.where(e, label)}: {what} is not supported: only '
                             f'spiType="{_SUPPORTED_SPIRAL}" (curvature linear in length)')
    sign = _rotation(doc, e, label)
    length = _number(doc, e, label, 'length')
    if not length > tol:
        raise AlignmentError(f'{doc.where(e, label)}: length {length!r}: expected a positive '
                             'length (m)')
    curvatures = []
    for attribute in ('radiusStart', 'radiusEnd'):
        r = _number(doc, e, label, attribute, allow_inf=True)
        if not abs(r) > 0:
            raise AlignmentError(f'{doc.where(e, label)}: {attribute} = {r:g}: expected a '
                                 'positive radius or INF (m)')
        curvatures.append(0.0 if math.isinf(r) else sign / abs(r))
    k0, k1 = curvatures
    if k0 == k1:
        raise AlignmentError(f'{doc.where(e, label)}: radiusStart = radiusEnd: a clothoid '
                             'changes its curvature (a constant one is a Line or a Curve)')
    s = _point(doc, e, label, 'Start') - origin
    end = _point(doc, e, label, 'End') - origin
    offset, turn = element_end(CLOTHOID, 0.0, k0, k1, length)
    chord, given_chord = float(np.hypot(*offset)), float(np.hypot(*(end - s)))
    if abs(chord - given_chord) > tol:
        shown = pair(given_chord, chord)
        raise AlignmentError(f'{doc.where(e, label)}: the distance Start-End {shown[0]} '
                             f'disagrees with the chord {shown[1]} (m) of a clothoid of length '
                             f'{length:g} from radius {_radius(k0)} to {_radius(k1)}: check '
                             'length and radii')
    # The start direction: the chord's direction minus the chord's angle in the clothoid's own
    # frame (well conditioned; dirStart is not used, see the module docstring).
    heading = _angle(end - s) - _angle(offset)
    raw = _Raw(kind=CLOTHOID, start=s, end=end, length=length, heading=heading, k0=k0, k1=k1,
               end_heading=heading + turn, baseline=given_chord)
    _check_pi(doc, e, label, origin, raw, tol, angle_tol, abs(turn) > 1e-3)
    return raw


def _radius(k):
    return 'INF' if k == 0 else f'{1.0 / abs(k):g}'


def _check_pi(doc, e, label, origin, raw, tol, angle_tol, well_defined):
    """PI (intersection of the end tangents), when given: its directions from Start and to End."""
    pi = _point(doc, e, label, 'PI', required=False)
    if pi is None or not well_defined:
        return
    pi = pi - origin
    for a, b, heading, end_name in ((raw.start, pi, raw.heading, 'Start'),
                                    (pi, raw.end, raw.end_heading, 'End')):
        distance = float(np.hypot(*(b - a)))
        if distance <= tol:
            continue
        error = abs(_wrap(_angle(b - a) - heading))
        allowed = angle_tol + 2.0 * tol / distance
        if error > allowed:
            raise AlignmentError(f'{doc.where(e, label)}: PI is off the tangent at {end_name} by '
                                 f'{math.degrees(error):.4g} deg (tolerance '
                                 f'{math.degrees(allowed):.4g} deg)')


def _select(doc, parents, tag, name, what):
    found = [x for p in parents for x in doc.children(p, tag)]
    if not found:
        return None, []
    if name is None:
        return found[0], found
    for x in found:
        if x.get('name') == name:
            return x, found
    names = ', '.join(repr(x.get('name')) for x in found)
    raise AlignmentError(f'{doc.path}: no {what} named {name!r} (the file has {names})')


def landxml_alignment_names(path):
    """Names of the alignments in a LandXML file, in file order.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    list of str
        The ``name`` attributes (an empty string for an unnamed Alignment).

    Raises
    ------
    AlignmentError
        For an unreadable or malformed file.
    """
    doc = _Document(path)
    return [a.get('name', '') for s in doc.children(doc.root, 'Alignments')
            for a in doc.children(s, 'Alignment')]


def read_landxml(path, name=None, profile=None, tolerance_m=DEFAULT_TOLERANCE_M,
                 angle_tolerance_deg=DEFAULT_ANGLE_TOLERANCE_DEG):
    """Read one alignment of a LandXML 1.2 file as the designed tunnel axis.

    Parameters
    ----------
    path : str or os.PathLike
        The LandXML file.
    name : str, optional
        The Alignment's ``name``; default the first Alignment in the file.
    profile : str, optional
        The ``ProfAlign``'s ``name``; default the Alignment's first ProfAlign.
    tolerance_m : float
        Consistency tolerance (m): element ends that meet, lengths and radii that agree with the
        points, ``staStart`` values, the profile's ends.
    angle_tolerance_deg : float
        Direction jump allowed between elements and PI misfit (deg), on top of what
        ``tolerance_m`` over the length that fixes each direction explains.

    Returns
    -------
    Alignment
        Evaluated exactly from the elements' formulas.

    Raises
    ------
    AlignmentError
        One line, ``file:LINE: Element 'name': what is wrong``: malformed XML, a DOCTYPE or
        entity, an unsupported element or spiral type (named), a missing or non-numeric value,
        elements that do not meet, lengths, radii or chainages that disagree with the geometry,
        a profile that does not cover the alignment.
    """
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise AlignmentError(f'tolerance_m = {tolerance_m!r}: expected a positive number (m)')
    if not (angle_tolerance_deg >= 0 and math.isfinite(angle_tolerance_deg)):
        raise AlignmentError(f'angle_tolerance_deg = {angle_tolerance_deg!r}: expected a '
                             'number >= 0 (deg)')
    doc = _Document(path)
    _check_units(doc)
    alignment, found = _select(doc, doc.children(doc.root, 'Alignments'), 'Alignment', name,
                               'Alignment')
    if alignment is None:
        raise AlignmentError(f'{doc.path}: no <Alignments><Alignment> in the file')
    title = _label(doc, alignment, found.index(alignment) + 1)
    for tag in ('StaEquation',):
        for x in doc.children(alignment, tag):
            raise AlignmentError(f'{doc.where(x, tag)}: station equations are not supported '
                                 '(the chainage must run continuously)')
    geometries = doc.children(alignment, 'CoordGeom')
    if len(geometries) != 1:
        raise AlignmentError(f'{doc.where(alignment, title)}: {len(geometries)} <CoordGeom> '
                             'elements: expected one')
    plan = _read_plan(doc, alignment, title, geometries[0], tolerance_m,
                      math.radians(angle_tolerance_deg))
    origin = plan[1]
    prof_parents = doc.children(alignment, 'Profile')
    prof, _ = _select(doc, prof_parents, 'ProfAlign', profile, f'ProfAlign in {title}')
    if prof is None:
        raise AlignmentError(f'{doc.where(alignment, title)}: no <Profile><ProfAlign>: the '
                             'tunnel axis needs its heights (vertical geometry)')
    prof_label = _label(doc, prof, 1)
    vertical = ElementProfile(_read_profile(doc, prof), tolerance_m)
    return Alignment(plan[0], vertical, origin=origin, name=alignment.get('name', ''),
                     source=doc.path, tolerance_m=tolerance_m,
                     profile_where=doc.where(prof, prof_label))


def _check_units(doc):
    for units in doc.children(doc.root, 'Units'):
        for imperial in doc.children(units, 'Imperial'):
            raise AlignmentError(f'{doc.where(imperial, "Units")}: Imperial units (linearUnit '
                                 f'{imperial.get("linearUnit")!r}) are not supported: expected '
                                 '<Metric linearUnit="meter">')
        for metric in doc.children(units, 'Metric'):
            unit = metric.get('linearUnit', 'meter')
            if unit != 'meter':
                raise AlignmentError(f'{doc.where(metric, "Units")}: linearUnit {unit!r} is not '
                                     'supported: expected "meter"')


def _read_plan(doc, alignment, title, geometry, tol, angle_tol):
    items = []
    for element in geometry:
        tag = doc.local(element)
        if tag is None or tag == 'Feature':
            continue                     # another namespace (an extension) or metadata
        label = _label(doc, element, len(items) + 1)
        if tag in _REFUSED_PLAN_TAGS or tag not in _PLAN_TAGS:
            raise AlignmentError(f'{doc.where(element, label)}: <{tag}> is not supported in '
                                 'CoordGeom (Line, Curve and Spiral are)')
        items.append((element, label, tag))
    if not items:
        raise AlignmentError(f'{doc.where(geometry, title)}: CoordGeom has no Line, Curve or '
                             'Spiral')
    origin = _point(doc, items[0][0], items[0][1], 'Start')
    raws = []
    for element, label, tag in items:
        if tag == 'Line':
            raw = _line(doc, element, label, origin, tol)
        elif tag == 'Curve':
            raw = _curve(doc, element, label, origin, tol, angle_tol)
        else:
            raw = _spiral(doc, element, label, origin, tol, angle_tol)
        raw.element, raw.label = element, label
        raws.append(raw)
    sta = _number(doc, alignment, title, 'staStart', required=False)
    if sta is None:
        sta = _number(doc, items[0][0], items[0][1], 'staStart', required=False)
    if sta is None:
        raise AlignmentError(f'{doc.where(alignment, title)}: no staStart attribute (the '
                             'chainage of its start)')
    elements, running = [], sta
    for k, raw in enumerate(raws):
        here = doc.where(raw.element, raw.label)
        if k:
            prev = raws[k - 1]
            gap = float(np.hypot(*(raw.start - prev.end)))
            if gap > tol:
                raise AlignmentError(f'{here}: Start is {gap:.4f} m from the End of {prev.label} '
                                     f'(line {doc.line(prev.element)}): the elements do not meet '
                                     f'(tolerance {tol:g} m)')
            kink = abs(_wrap(raw.heading - prev.end_heading))
            allowed = angle_tol + tol / prev.baseline + tol / raw.baseline
            if kink > allowed:
                raise AlignmentError(f'{here}: its direction at Start differs by '
                                     f'{math.degrees(kink):.4g} deg from the direction at the End '
                                     f'of {prev.label} (line {doc.line(prev.element)}; tolerance '
                                     f'{math.degrees(allowed):.4g} deg): the axis would kink')
        given = _number(doc, raw.element, raw.label, 'staStart', required=False)
        if given is not None:
            if abs(given - running) > tol:
                raise AlignmentError(f'{here}: staStart %s disagrees with the chainage %s of '
                                     'the alignment start plus the lengths before it (m)'
                                     % pair(given, running))
            running = given
        elements.append(PlanElement(raw.kind, raw.label, doc.line(raw.element), running,
                                    raw.length, (float(raw.start[0]), float(raw.start[1])),
                                    raw.heading, raw.k0, raw.k1))
        running += raw.length
    total = _number(doc, alignment, title, 'length', required=False)
    if total is not None and abs(total - (running - sta)) > tol:
        raise AlignmentError(f'{doc.where(alignment, title)}: length %s disagrees with the '
                             'summed element lengths %s (m)' % pair(total, running - sta))
    return ElementPlan(elements), origin


def _read_profile(doc, prof):
    points = []
    for element in prof:
        tag = doc.local(element)
        if tag is None or tag == 'Feature':
            continue
        label = f'{tag} #{len(points) + 1}'
        where = doc.where(element, label)
        if tag not in _PROFILE_TAGS:
            raise AlignmentError(f'{where}: <{tag}> is not supported in ProfAlign (PVI, '
                                 'ParaCurve and CircCurve are)')
        chainage, height = _numbers(doc, element, label, element.text, '"station elevation"',
                                    (2,))
        if tag == 'PVI':
            points.append(VerticalPoint(chainage, height, where=where))
        elif tag == 'ParaCurve':
            points.append(VerticalPoint(chainage, height, PARABOLA,
                                        _number(doc, element, label, 'length'), where=where))
        else:
            points.append(VerticalPoint(chainage, height, CIRCLE,
                                        _number(doc, element, label, 'length', required=False),
                                        _number(doc, element, label, 'radius'), where=where))
    return points
