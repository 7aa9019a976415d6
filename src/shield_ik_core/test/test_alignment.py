"""The designed tunnel axis: LandXML and CSV reading, element formulas, locate, and refusals.

References are independent of the code under test (alignment_reference.py): clothoids by
numerical quadrature of the heading, arcs from centre and radius, vertical curves as offsets
from the grade lines and as circles about a centre found from the offset grade lines.
"""

import math
import re

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from alignment_reference import demo_drive, landxml, PlanDesign, ProfileDesign
from shield_ik_core.alignment import (Alignment, AlignmentError, demo_alignment_path,
                                      landxml_alignment_names, load_alignment,
                                      read_alignment_csv, read_landxml)
from shield_ik_core.alignment import landxml as landxml_module
from shield_ik_core.alignment.plan import FRESNEL_MAX_INFLECTION_LENGTHS

INF = math.inf


def write(tmp_path, text, name='axis.xml'):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return str(path)


def base_design(start=(1000.0, 2000.0), azimuth=30.0, rot='ccw'):
    plan = (PlanDesign(start, azimuth)
            .line(100.0, 'L1').clothoid(40.0, INF, 200.0, rot, 'S1').arc(200.0, 150.0, rot, 'C1')
            .clothoid(40.0, 200.0, INF, rot, 'S2').line(100.0, 'L2'))
    profile = ProfileDesign([(0.0, 50.0, None), (150.0, 48.0, ('para', 60.0)),
                             (300.0, 49.5, ('circ', 8000.0)), (430.0, 49.0, None)])
    return plan, profile


@pytest.fixture(scope='module')
def base(tmp_path_factory):
    plan, profile = base_design()
    path = write(tmp_path_factory.mktemp('base'), landxml(plan, profile))
    return plan, profile, read_landxml(path)


def chainages(plan, count=301):
    return np.linspace(plan.chainage0, plan.end, count)


# --- element formulas against independent computations -------------------------------------------

def test_line_positions_are_start_plus_distance_along_the_start_end_direction(tmp_path):
    plan = PlanDesign((123.0, -456.0), 117.0).line(80.0)
    profile = ProfileDesign([(0.0, 10.0, None), (80.0, 12.0, None)])
    a = read_landxml(write(tmp_path, landxml(plan, profile)))
    start, end = plan.elements[0].start, plan.elements[0].end()
    for s in (0.0, 13.7, 80.0):
        expected = start + s * (end - start) / np.linalg.norm(end - start)
        np.testing.assert_allclose(a.position(s)[:2], expected, rtol=0, atol=1e-11)
        assert a.position(s)[2] == pytest.approx(10.0 + 2.0 * s / 80.0, abs=1e-12)
    assert a.heading_deg(40.0) == pytest.approx(117.0, abs=1e-10)
    assert a.curvature(40.0) == 0.0


@pytest.mark.parametrize('rot, sign', [('ccw', 1.0), ('cw', -1.0)])
def test_arc_positions_lie_on_the_circle_at_the_arc_length_angle(tmp_path, rot, sign):
    plan = PlanDesign((10.0, 20.0), 45.0).line(20.0).arc(120.0, 200.0, rot, 'C1').line(20.0)
    profile = ProfileDesign([(0.0, 0.0, None), (plan.end, 0.0, None)])
    a = read_landxml(write(tmp_path, landxml(plan, profile)))
    arc = plan.elements[1]
    centre, r = arc.centre(), 120.0
    phi0 = math.atan2(*(arc.start - centre)[::-1])
    for s in np.linspace(0.0, 200.0, 11):
        phi = phi0 + sign * s / r
        expected = centre + r * np.array([math.cos(phi), math.sin(phi)])
        np.testing.assert_allclose(a.position(20.0 + s)[:2], expected, rtol=0, atol=1e-10)
    assert a.curvature(100.0) == pytest.approx(sign / r, rel=1e-12)


CLOTHOIDS = {
    # name: (rot, radius_start, radius_end, elements before, element after)
    'entry INF -> 350, right': ('cw', INF, 350.0),
    'exit 350 -> INF, left': ('ccw', 350.0, INF),
    'egg 300 -> 600, left (Fresnel)': ('ccw', 300.0, 600.0),
    'egg 350 -> 350.01, right (near-arc quadrature)': ('cw', 350.0, 350.01),
}


@pytest.mark.parametrize('case', sorted(CLOTHOIDS))
def test_clothoid_positions_match_quadrature_of_the_heading(tmp_path, case):
    rot, r0, r1 = CLOTHOIDS[case]
    plan = PlanDesign((5000.0, -3000.0), 200.0).line(30.0)
    if not math.isinf(r0):
        plan.arc(r0, 40.0, rot)
    plan.clothoid(75.0, r0, r1, rot, 'S')
    if not math.isinf(r1):
        plan.arc(r1, 40.0, rot)
    plan.line(30.0)
    profile = ProfileDesign([(0.0, 0.0, None), (plan.end, 1.0, None)])
    a = read_landxml(write(tmp_path, landxml(plan, profile)))
    spiral = next(e for e in plan.elements if e.tag == 'Spiral')
    k0, dk = spiral.k0, spiral.k1 - spiral.k0
    inflection_lengths = abs(k0 / dk)       # the branch taken (plan.py)
    assert (inflection_lengths > FRESNEL_MAX_INFLECTION_LENGTHS) == ('quadrature' in case)
    for s in np.linspace(0.0, 75.0, 16):
        c = spiral.chainage + s
        np.testing.assert_allclose(a.position(c)[:2], spiral.point(s), rtol=0, atol=1e-9)
        assert a.curvature(c) == pytest.approx(spiral.curvature_at(s), abs=1e-14)
        heading = math.degrees(spiral.heading_at(s))
        difference = (a.heading_deg(c) - (90.0 - heading) + 180.0) % 360.0 - 180.0
        assert difference == pytest.approx(0.0, abs=1e-9)


def test_whole_alignment_matches_the_reference_design(base):
    plan, profile, a = base
    c = chainages(plan)
    p = a.position(c)
    np.testing.assert_allclose(p[:, :2], [plan.point(x) for x in c], rtol=0, atol=1e-9)
    np.testing.assert_allclose(p[:, 2], [profile.height(x) for x in c], rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.curvature(c), [plan.curvature(x) for x in c], atol=1e-12)


def test_tangent_is_the_unit_finite_difference_of_position(base):
    plan, _, a = base
    c = np.linspace(plan.chainage0 + 1, plan.end - 1, 97)
    h = 1e-3
    fd = (a.position(c + h, local=True) - a.position(c - h, local=True)) / (2 * h)
    fd /= np.linalg.norm(fd, axis=1, keepdims=True)
    np.testing.assert_allclose(a.tangent(c), fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(a.tangent(c), axis=1), 1.0, atol=1e-15)


def test_curvatures_and_grade_are_finite_differences_of_heading_and_height(base):
    plan, _, a = base
    c = np.linspace(plan.chainage0 + 1, plan.end - 1, 97)
    h = 1e-3
    heading = np.unwrap(np.radians(90.0 - a.heading_deg(np.concatenate([c - h, c + h]))))
    np.testing.assert_allclose(a.curvature(c), (heading[c.size:] - heading[:c.size]) / (2 * h),
                               rtol=0, atol=1e-7)
    z = a.position(np.concatenate([c - h, c, c + h]))[:, 2].reshape(3, -1)
    np.testing.assert_allclose(a.grade(c), (z[2] - z[0]) / (2 * h), rtol=0, atol=1e-8)
    # Away from the curves' ends, where z'' jumps.
    inside = np.array([not any(abs(x - e) < 2 * h for s in a.profile_segments
                               for e in (s.start, s.end)) for x in c])
    second = (z[2] - 2 * z[1] + z[0]) / h ** 2
    g = a.grade(c)
    np.testing.assert_allclose(a.vertical_curvature(c)[inside],
                               (second / (1 + g ** 2) ** 1.5)[inside], rtol=0, atol=2e-6)


def test_paracurve_is_tangent_to_both_grades_with_the_parabola_offset(base):
    _, profile, a = base
    g1, g2 = profile.grades()[:2]
    length, c_v, z_v = 60.0, 150.0, 48.0
    bvc, evc = c_v - length / 2, c_v + length / 2
    assert a.position(bvc)[2] == pytest.approx(z_v - g1 * length / 2, abs=1e-12)
    assert a.position(evc)[2] == pytest.approx(z_v + g2 * length / 2, abs=1e-12)
    assert a.grade(bvc + 1e-9) == pytest.approx(g1, abs=1e-10)
    assert a.grade(evc - 1e-9) == pytest.approx(g2, abs=1e-10)
    # The classical mid-curve offset from the PVI: e = (g2 - g1) L / 8.
    assert a.position(c_v)[2] - z_v == pytest.approx((g2 - g1) * length / 8, abs=1e-12)
    for x in np.linspace(bvc, evc, 9)[:-1]:      # EVC itself belongs to the next grade
        assert a.position(x)[2] == pytest.approx(profile.height(x), abs=1e-11)
        assert a.state(x).vertical_curvature == pytest.approx(
            (g2 - g1) / length / (1 + a.grade(x) ** 2) ** 1.5, rel=1e-12)


@pytest.mark.parametrize('crest', [True, False])
def test_circcurve_points_are_radius_from_the_centre_of_the_tangent_circle(tmp_path, crest):
    r = 5000.0
    z_mid = 47.0 if not crest else 53.0
    plan = PlanDesign((0.0, 0.0), 0.0).line(400.0)
    profile = ProfileDesign([(0.0, 50.0, None), (200.0, z_mid, ('circ', r)), (400.0, 50.0, None)])
    a = read_landxml(write(tmp_path, landxml(plan, profile)))
    (bvc, evc, _, (centre, radius, _)), = profile.curves()
    c = np.linspace(bvc, evc, 21)
    z = a.position(c)[:, 2]
    np.testing.assert_allclose(np.hypot(c - centre[0], z - centre[1]), r, rtol=0, atol=1e-9)
    g = profile.grades()
    assert a.grade(bvc) == pytest.approx(g[0], abs=1e-9)
    assert a.grade(evc) == pytest.approx(g[1], abs=1e-9)
    np.testing.assert_allclose(a.vertical_curvature(c[1:-1]), (-1 if crest else 1) / r, rtol=1e-9)


def test_an_exporters_sample_reads_with_its_conventions(tmp_path):
    # A vendor's documented LandXML sample: points "N E Z", dir in grads (not used), a crest
    # CircCurve written with a negative radius and its arc length.
    text = '''<?xml version="1.0"?>
<LandXML><Alignments name="Test">
<Alignment name="test_road" length="455.996361" staStart="0.000000" state="existing">
<CoordGeom>
<Line dir="93.643074" length="47.455499" staStart="0.000000">
<Start>6697099.299000 3444138.672000 8.704000</Start>
<End>6697104.029768 3444185.891109 7.756666</End>
</Line>
<Curve rot="ccw" chord="21.386317" dirEnd="66.201206" dirStart="93.643074" length="21.552792"
       radius="50.000000" staStart="47.455499">
<Start>6697104.029768 3444185.891109 7.756666</Start>
<Center>6697153.780703 3444180.906683 7.541541</Center>
<End>6697110.663374 3444206.222607 7.326416</End>
</Curve>
<Line dir="66.201206" length="21.641972" staStart="69.008291">
<Start>6697110.663374 3444206.222607 7.326416</Start>
<End>6697121.621104 3444224.885487 6.894386</End>
</Line>
</CoordGeom>
<Profile staStart="0.000000">
<ProfAlign name="test_road">
<PVI>0.000000 8.704000</PVI>
<PVI>156.339651 5.583056</PVI>
<CircCurve length="99.929380" radius="1000.000000">206.336000 4.585000</CircCurve>
<PVI>256.182497 8.579716</PVI>
<PVI>300.962830 12.168428</PVI>
<CircCurve length="102.248221" radius="-1000.000000">351.968000 16.256000</CircCurve>
<PVI>403.124000 15.116118</PVI>
<PVI>455.996000 13.938000</PVI>
</ProfAlign>
</Profile>
</Alignment></Alignments></LandXML>'''
    # Its plan stops at 90.65 m (a fragment of the page); the profile runs on to 455.996 m:
    # extend the last line to the alignment's length.
    start = np.array([6697110.663374, 3444206.222607])
    direction = np.array([6697121.621104, 3444224.885487]) - start
    end = start + (455.996361 - 69.008291) * direction / np.linalg.norm(direction)
    text = text.replace('<End>6697121.621104 3444224.885487 6.894386</End>',
                        f'<End>{end[0]:.6f} {end[1]:.6f}</End>').replace(
        'length="21.641972" staStart="69.008291"', 'staStart="69.008291"')
    a = read_landxml(write(tmp_path, text))
    assert a.end == pytest.approx(455.996, abs=1e-3)
    assert a.heading_deg(10.0) == pytest.approx(93.643074 * 0.9, abs=1e-5)   # grads -> deg
    assert a.curvature(50.0) == pytest.approx(1 / 50.0, rel=1e-6)            # ccw: left
    assert a.vertical_curvature(206.336) == pytest.approx(1 / 1000.0, rel=1e-9)    # sag
    assert a.vertical_curvature(351.968) == pytest.approx(-1 / 1000.0, rel=1e-9)   # crest


def test_heading_is_survey_azimuth_clockwise_from_north(tmp_path):
    profile = ProfileDesign([(0.0, 0.0, None), (10.0, 0.0, None)])
    for azimuth in (0.0, 45.0, 90.0, 180.0, 270.0, 359.0):
        plan = PlanDesign((0.0, 0.0), azimuth).line(10.0)
        a = read_landxml(write(tmp_path, landxml(plan, profile)))
        assert a.heading_deg(5.0) == pytest.approx(azimuth, abs=1e-9)
        t = a.tangent(5.0)
        assert t[0] == pytest.approx(math.sin(math.radians(azimuth)), abs=1e-12)   # east
        assert t[1] == pytest.approx(math.cos(math.radians(azimuth)), abs=1e-12)   # north


def test_the_demo_drive_is_the_documented_design():
    a = load_alignment(demo_alignment_path())
    plan, profile = demo_drive()
    assert a.name == 'DEMO-DRIVE'
    assert [e.kind for e in a.plan_elements] == ['line', 'clothoid', 'arc', 'clothoid', 'line']
    assert (a.start, a.end) == (1000.0, 2070.0)
    assert 1 / a.curvature(1400.0) == pytest.approx(-350.0, rel=1e-6)        # right-hand curve
    assert [s.kind for s in a.profile_segments] == ['tangent', 'parabola', 'tangent', 'circle',
                                                    'tangent']
    assert a.origin[0] > 5e5 and a.origin[1] > 5e6
    c = np.linspace(a.start, a.end, 215)
    # The file's points are rounded to 0.1 mm.
    np.testing.assert_allclose(a.position(c)[:, :2], [plan.point(x) for x in c], atol=2e-4)
    np.testing.assert_allclose(a.position(c)[:, 2], [profile.height(x) for x in c], atol=1e-4)


# --- vectorisation, shapes and the chainage range ------------------------------------------------

def test_methods_follow_the_shape_of_the_chainages(base):
    _, _, a = base
    c = np.array([[10.0, 120.0, 200.0], [250.0, 300.0, 420.0]])
    assert a.position(c).shape == (2, 3, 3)
    assert a.tangent(c).shape == (2, 3, 3)
    assert a.frame(c).shape == (2, 3, 3, 3)
    assert a.heading_deg(c).shape == a.grade(c).shape == a.curvature(c).shape == (2, 3)
    assert isinstance(a.heading_deg(10.0), float) and a.position(10.0).shape == (3,)
    np.testing.assert_array_equal(a.position(c)[1, 2], a.position(420.0))


def test_the_dta_frame_is_tangent_left_up_and_right_handed(base):
    _, _, a = base
    c = np.linspace(0.0, 430.0, 23)
    frame = a.frame(c)
    np.testing.assert_allclose(frame[..., 0], a.tangent(c), atol=1e-15)
    np.testing.assert_allclose(frame[..., 2, 1], 0.0, atol=0)              # y is horizontal
    np.testing.assert_allclose(np.einsum('...ji,...jk->...ik', frame, frame),
                               np.broadcast_to(np.eye(3), frame.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(frame), 1.0, atol=1e-14)
    assert np.all(frame[..., 2, 2] > 0.99)                                  # z is up
    # y to the left: a point left of the axis has a negative horizontal deviation.
    q = a.position(c) + 0.5 * frame[..., 1]
    np.testing.assert_allclose(a.deviation(q)[1], -0.5, atol=1e-9)


@pytest.mark.parametrize('chainage', [-0.001, 430.001, 1e9, -1e9])
def test_a_chainage_outside_the_alignment_names_it_and_the_range(base, chainage):
    _, _, a = base
    with pytest.raises(AlignmentError, match=r"chainage .* m is outside the alignment 'A1' "
                                             r'\(0\.000 \.\. 430\.000 m\)'):
        a.position(chainage)
    with pytest.raises(AlignmentError, match='outside'):
        a.heading_deg([10.0, chainage])


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_chainages_and_points_are_refused(base, value):
    _, _, a = base
    with pytest.raises(AlignmentError, match='is not finite'):
        a.position(value)
    with pytest.raises(AlignmentError, match='non-finite'):
        a.locate([1000.0, value])
    with pytest.raises(AlignmentError, match='non-finite'):
        a.deviation([1000.0, 2000.0, value])
    with pytest.raises(AlignmentError, match='non-finite'):
        a.point_at(100.0, value, 0.0)


def test_points_of_the_wrong_shape_are_refused(base):
    _, _, a = base
    with pytest.raises(AlignmentError, match=r'shape \(\.\.\., 2 or 3\)'):
        a.locate([1.0, 2.0, 3.0, 4.0])
    with pytest.raises(AlignmentError, match=r'shape \(\.\.\., 3\)'):
        a.deviation([1000.0, 2000.0])


# --- locate --------------------------------------------------------------------------------------

def test_locate_finds_the_foot_of_the_perpendicular_on_every_element(base):
    plan, _, a = base
    c = np.linspace(0.0, 430.0, 87)
    for h in (-0.9, -0.01, 0.0, 0.3, 0.9):
        for v in (-0.4, 0.6):
            q = a.point_at(c, h, v)
            np.testing.assert_allclose(a.locate(q), c, rtol=0, atol=1e-9)
            cc, hh, vv = a.deviation(q)
            np.testing.assert_allclose(cc, c, rtol=0, atol=1e-9)
            np.testing.assert_allclose(hh, h, rtol=0, atol=1e-10)
            np.testing.assert_allclose(vv, v, rtol=0, atol=1e-10)
    # The foot is perpendicular: (Q - P(c)) . t = 0 in plan, independently of locate.
    q = a.point_at(c, 0.7, 0.0)
    ref = np.array([plan.point(x) for x in c])
    t = np.array([[math.cos(plan.heading(x)), math.sin(plan.heading(x))] for x in c])
    np.testing.assert_allclose(((q[:, :2] - ref) * t).sum(axis=1), 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(c=st.floats(0.0, 430.0), h=st.floats(-1.0, 1.0), v=st.floats(-1.0, 1.0))
def test_locate_and_point_at_are_inverse(base, c, h, v):
    _, _, a = base
    cc, hh, vv = a.deviation(a.point_at(c, h, v))
    assert cc == pytest.approx(c, abs=1e-9)
    assert hh == pytest.approx(h, abs=1e-9)
    assert vv == pytest.approx(v, abs=1e-9)


def test_points_beyond_the_ends_are_refused_or_extended(base):
    plan, _, a = base
    t0 = a.tangent(0.0)[:2] / np.linalg.norm(a.tangent(0.0)[:2])
    before = a.position(0.0)[:2] - 3.0 * t0 + 0.2 * np.array([t0[1], -t0[0]])
    with pytest.raises(AlignmentError, match=r"lies before the start of the alignment 'A1'.*"
                                             r'3\.000 m from chainage 0\.000'):
        a.locate(before)
    assert a.locate(before, extend=True) == pytest.approx(-3.0, abs=1e-9)
    t1 = a.tangent(430.0)[:2] / np.linalg.norm(a.tangent(430.0)[:2])
    after = a.position(430.0)[:2] + 2.5 * t1
    with pytest.raises(AlignmentError, match='beyond the end'):
        a.deviation(np.append(after, 0.0))
    assert a.locate(after, extend=True) == pytest.approx(432.5, abs=1e-9)


def test_locate_takes_the_nearest_of_several_feet(tmp_path):
    # A hairpin: two parallel lines 40 m apart joined by a half circle.
    plan = PlanDesign((0.0, 0.0), 90.0).line(100.0).arc(20.0, 20.0 * math.pi, 'ccw').line(100.0)
    profile = ProfileDesign([(0.0, 0.0, None), (plan.end, 0.0, None)])
    a = read_landxml(write(tmp_path, landxml(plan, profile)))
    back = 100.0 + 20.0 * math.pi
    # 5 m north of the first line, 35 m south of the second: the first line's foot.
    assert a.locate([50.0, 5.0]) == pytest.approx(50.0, abs=1e-9)
    assert a.locate([50.0, 35.0]) == pytest.approx(back + 50.0, abs=1e-9)
    # Equidistant (20 m from both lines): the lower chainage.
    assert a.locate([50.0, 20.0]) == pytest.approx(50.0, abs=1e-9)


# --- survey-size coordinates ---------------------------------------------------------------------

def _dyadic(design, offset):
    """The design's LandXML with coordinates rounded to 2^-16 m (exact at any offset)."""
    def fmt(v):
        return repr(round(v * 65536.0) / 65536.0)
    text = landxml(*design, fmt=fmt)
    if offset is None:
        return text

    def shift(match):
        n, e = float(match.group(2)), float(match.group(3))
        return f'{match.group(1)}{n + offset[1]!r} {e + offset[0]!r}<'
    return re.sub(r'(<(?:Start|End|Center|PI)>)([^\s<]+) ([^\s<]+)<', shift, text)


def test_survey_size_coordinates_lose_no_precision(tmp_path):
    design = base_design(start=(0.0, 0.0))
    offset = (500000.0, 5000000.0)
    small = read_landxml(write(tmp_path, _dyadic(design, None), 'small.xml'))
    big = read_landxml(write(tmp_path, _dyadic(design, offset), 'big.xml'))
    assert big.origin[1] == 5e6 and big.origin[0] == 5e5
    # Not at the joins, where the rounded points leave a kink of ~1e-7 rad: there an offset
    # point has two feet within ~1e-6 m, and rounding may pick either.
    c = np.linspace(0.3, 429.7, 173)
    # Relative to the local origin the two are the same computation.
    np.testing.assert_array_equal(big.position(c, local=True), small.position(c, local=True))
    # In survey coordinates they differ only by the final rounding (ulp(5e6) = 9.3e-10 m).
    shifted = big.position(c) - np.array([*offset, 0.0])
    np.testing.assert_allclose(shifted, small.position(c), rtol=0, atol=1e-9)
    # And both match the (unrounded) reference within the 2^-17 m rounding of the points.
    plan = design[0]
    np.testing.assert_allclose(small.position(c)[:, :2], [plan.point(x) for x in c], atol=3e-5)
    for h, v in ((0.4, -0.2), (-0.8, 0.5)):
        q = small.point_at(c, h, v)
        got = big.deviation(q + np.array([*offset, 0.0]))
        want = small.deviation(q)
        for k in range(3):
            np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-9)
        # The rounded points leave joins with gaps and kinks of ~1e-5 m, 1e-7 rad: at a join
        # the foot of an offset point moves by about that much.
        np.testing.assert_allclose(got[0], c, rtol=0, atol=1e-5)
        np.testing.assert_allclose(got[1], h, rtol=0, atol=1e-5)


# --- reading: names, namespaces, points ----------------------------------------------------------

def test_alignments_are_selected_by_name_and_default_to_the_first(tmp_path):
    plan, profile = base_design()
    other = PlanDesign((0.0, 0.0), 0.0, chainage=500.0).line(50.0)
    extra = ('<Alignment name="B2" staStart="500.0">' + other.coordgeom()
             + ProfileDesign([(500.0, 1.0, None), (550.0, 2.0, None)]).xml() + '</Alignment>\n')
    path = write(tmp_path, landxml(plan, profile, extra_alignments=extra))
    assert landxml_alignment_names(path) == ['A1', 'B2']
    assert read_landxml(path).name == 'A1'
    b = read_landxml(path, name='B2')
    assert (b.name, b.start, b.end) == ('B2', 500.0, 550.0)
    with pytest.raises(AlignmentError,
                       match=r"no Alignment named 'C3' \(the file has 'A1', 'B2'\)"):
        read_landxml(path, name='C3')


def test_the_profile_is_selected_by_name_and_defaults_to_the_first(tmp_path):
    plan, profile = base_design()
    flat = ProfileDesign([(0.0, 10.0, None), (430.0, 10.0, None)])
    text = landxml(plan, profile).replace(
        '</ProfAlign></Profile>', '</ProfAlign>' + flat.xml(name='flat')[len('<Profile>'):], 1)
    path = write(tmp_path, text)
    assert read_landxml(path).position(200.0)[2] == pytest.approx(profile.height(200.0),
                                                                  abs=1e-10)
    assert read_landxml(path, profile='flat').position(200.0)[2] == 10.0
    with pytest.raises(AlignmentError, match=r"no ProfAlign in Alignment 'A1' named 'x' \(the "
                                             r"file has 'design', 'flat'\)"):
        read_landxml(path, profile='x')


def test_no_namespace_and_the_12_namespace_read_the_same(tmp_path, base):
    plan, profile, a = base
    b = read_landxml(write(tmp_path, landxml(plan, profile, namespace=None)))
    c = np.linspace(0.0, 430.0, 31)
    np.testing.assert_array_equal(a.position(c), b.position(c))


def test_points_by_cgpoint_reference_are_resolved(tmp_path):
    text = '''<LandXML xmlns="http://www.landxml.org/schema/LandXML-1.2">
<CgPoints><CgPoint name="P1">2000.0 1000.0 5.0</CgPoint><CgPoint name="P2">2100.0 1000.0</CgPoint>
</CgPoints><Alignments><Alignment name="R" staStart="0"><CoordGeom>
<Line><Start pntRef="P1"/><End pntRef="P2"/></Line></CoordGeom>
<Profile><ProfAlign name="p"><PVI>0 1</PVI><PVI>100 2</PVI></ProfAlign></Profile>
</Alignment></Alignments></LandXML>'''
    a = read_landxml(write(tmp_path, text))
    np.testing.assert_allclose(a.position(50.0), [1000.0, 2050.0, 1.5], atol=1e-12)
    assert a.heading_deg(50.0) == pytest.approx(0.0, abs=1e-12)     # due north
    with pytest.raises(AlignmentError, match=r":4: Line #1: <End> pntRef 'P3': no CgPoint"):
        read_landxml(write(tmp_path, text.replace('pntRef="P2"', 'pntRef="P3"')))


# --- refusals, each with its line ----------------------------------------------------------------

def line_of(text, fragment):
    return text[:text.index(fragment)].count('\n') + 1


def edit_points(text, name, transform):
    """Apply transform(east, north) to every point of the element named ``name``."""
    out = []
    for row in text.split('\n'):
        if f'name="{name}"' in row:
            def move(m):
                e, n = transform(float(m.group(3)), float(m.group(2)))
                return f'{m.group(1)}{float(n)!r} {float(e)!r}<'
            row = re.sub(r'(<(?:Start|End|Center|PI)>)([^\s<]+) ([^\s<]+)<', move, row)
        out.append(row)
    return '\n'.join(out)


@pytest.fixture
def base_text():
    return landxml(*base_design())


def _refused(tmp_path, text, pattern):
    path = write(tmp_path, text)
    with pytest.raises(AlignmentError) as info:
        read_landxml(path)
    message = str(info.value)
    assert '\n' not in message
    assert re.search(pattern, message), message
    return message


def test_malformed_xml_is_refused_with_its_line(tmp_path, base_text):
    broken = base_text.replace('<Curve', '<Curve <', 1)
    line = line_of(base_text, '<Curve')
    _refused(tmp_path, broken, rf'axis\.xml:{line}: malformed XML: not well-formed')


@pytest.mark.parametrize('header, what', [
    ('<!DOCTYPE LandXML [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;">]>\n',
     'DOCTYPE declaration refused'),
    ('<!DOCTYPE LandXML SYSTEM "file:///etc/passwd">\n', 'DOCTYPE declaration refused'),
])
def test_doctype_and_entities_are_refused(tmp_path, base_text, header, what):
    text = landxml(*base_design(), header=header)
    _refused(tmp_path, text, rf'axis\.xml:2: {what}')


@pytest.mark.parametrize('kind', ['cubic', 'bloss', 'sinusoid', 'revBiquadratic'])
def test_other_spiral_types_are_refused_by_name(tmp_path, base_text, kind):
    text = base_text.replace('spiType="clothoid"', f'spiType="{kind}"', 1)
    line = line_of(base_text, 'name="S1"')
    _refused(tmp_path, text, rf":{line}: Spiral 'S1': spiType '{kind}' is not supported: only "
                             r'spiType="clothoid"')


def test_a_spiral_without_spiral_type_is_refused(tmp_path, base_text):
    text = base_text.replace(' spiType="clothoid"', '', 1)
    _refused(tmp_path, text, r"Spiral 'S1': no spiType is not supported")


def test_elements_that_do_not_meet_are_refused_with_both_lines(tmp_path, base_text):
    text = edit_points(base_text, 'C1', lambda e, n: (e + 0.03, n + 0.04))
    line, prev = line_of(base_text, 'name="C1"'), line_of(base_text, 'name="S1"')
    _refused(tmp_path, text, rf":{line}: Curve 'C1': Start is 0\.0500 m from the End of Spiral "
                             rf"'S1' \(line {prev}\): the elements do not meet \(tolerance "
                             r'0\.001 m\)')
    # Within the tolerance they are accepted.
    read_landxml(write(tmp_path, edit_points(base_text, 'C1', lambda e, n: (e, n + 0.0004))))


def test_a_kink_between_elements_is_refused(tmp_path, base_text):
    plan = base_design()[0]
    start = plan.elements[4].start
    turn = math.radians(0.1)

    def rotate(e, n):
        d = np.array([e, n]) - start
        r = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
        return tuple(start + r @ d)
    text = edit_points(base_text, 'L2', rotate)
    _refused(tmp_path, text, r"Line 'L2': its direction at Start differs by 0\.1 deg from the "
                             r"direction at the End of Spiral 'S2'")


@pytest.mark.parametrize('name, attribute, value, pattern', [
    ('C1', 'length', '151.0', r"Curve 'C1': length 151\.0 disagrees with radius\*angle 150\.0 \(m\)"),
    ('L1', 'length', '100.5', r"Line 'L1': length 100\.5 disagrees with the distance Start-End "
                              r'100\.0 \(m\)'),
    ('C1', 'radius', '201.0', r"Curve 'C1': radius 201\.0 disagrees with the distance "
                              r'Start-Center 200\.0 \(m\)'),
    ('S1', 'length', '40.5', r"Spiral 'S1': the distance Start-End \d+\.\d+ disagrees with the "
                             r'chord 40\.\d+ \(m\) of a clothoid of length 40\.5 from radius INF '
                             r'to 200'),
    ('S2', 'radiusStart', '210.0', r"Spiral 'S2': the distance Start-End .* from radius 210"),
    ('C1', 'rot', 'left', r"Curve 'C1': rot = 'left': expected \"cw\""),
    ('S1', 'radiusEnd', 'big', r"Spiral 'S1': radiusEnd = 'big' is not a number"),
    ('S1', 'radiusEnd', 'NaN', r"Spiral 'S1': radiusEnd = 'NaN' is not finite"),
    ('L2', 'staStart', '331.0', r"Line 'L2': staStart 331\.0 disagrees with the chainage "
                                r'330\.0 '),
])
def test_attributes_that_disagree_with_the_geometry_are_refused(tmp_path, base_text, name,
                                                                attribute, value, pattern):
    rows = base_text.split('\n')
    k = next(i for i, r in enumerate(rows) if f'name="{name}"' in r)
    rows[k] = re.sub(rf' {attribute}="[^"]*"', f' {attribute}="{value}"', rows[k])
    message = _refused(tmp_path, '\n'.join(rows), pattern)
    assert message.startswith(f'{tmp_path / "axis.xml"}:{k + 1}: ')


def test_a_curve_end_off_its_circle_is_refused(tmp_path, base_text):
    rows = base_text.split('\n')
    k = next(i for i, r in enumerate(rows) if 'name="C1"' in r)
    rows[k] = re.sub(r'<End>([^\s<]+) ([^\s<]+)<', lambda m: f'<End>{float(m.group(1)) + 0.01!r} '
                     f'{m.group(2)}<', rows[k])
    _refused(tmp_path, '\n'.join(rows), r"Curve 'C1': End is 0\.00\d+ m off the circle")


def test_an_alignment_length_that_disagrees_with_its_elements_is_refused(tmp_path, base_text):
    text = re.sub(r'(<Alignment name="A1" staStart="0.0") length="[^"]*"', r'\1 length="431.0"',
                  base_text)
    _refused(tmp_path, text, r"Alignment 'A1': length 431\.0 disagrees with the summed "
                             r'element lengths 430\.0 ')


_Z420 = repr(49.5 - 0.5 * 120.0 / 130.0)      # the last PVI moved along its grade line
_Z440 = repr(49.5 - 0.5 * 140.0 / 130.0)


@pytest.mark.parametrize('edit, at, pattern', [
    (('<PVI>0.0 50.0</PVI>', '<PVI>-5.0 50.0</PVI>'), '<ProfAlign',
     r"ProfAlign 'design': the profile starts at chainage -5\.000, before the alignment start "
     r'0\.000 by 5\.0000 m .*: PVIs outside the alignment'),
    (('<PVI>430.0 49.0</PVI>', f'<PVI>420.0 {_Z420}</PVI>'), '<ProfAlign',
     r'the profile ends at chainage 420\.000, before the alignment end 430\.000 .*: no height '
     r'defined'),
    (('<PVI>430.0 49.0</PVI>', f'<PVI>440.0 {_Z440}</PVI>'), '<ProfAlign',
     r'ends at chainage 440\.000, after the alignment end 430\.000 .*: PVIs outside the '
     r'alignment'),
    (('<PVI>0.0 50.0</PVI>', '<PVI>0.0 50.0</PVI>\n<PVI>0.0 51.0</PVI>'), '<PVI>0.0 51.0',
     r'PVI #2: chainage 0\.000 does not increase \(previous PVI at 0\.000\)'),
    (('<ParaCurve length="60.0">', '<ParaCurve length="310.0">'), '<ParaCurve',
     r'ParaCurve #2: the curve starts at chainage -5\.000, before the previous PVI '
     r'\(.*PVI #1\) at 0\.000: they overlap'),
    (('<ParaCurve length="60.0">', '<ParaCurve length="-1">'), '<ParaCurve',
     r'ParaCurve #2: length = -1.0: expected a length >= 0'),
    (('<PVI>0.0 50.0</PVI>', '<ParaCurve length="10">0.0 50.0</ParaCurve>'), '<ParaCurve',
     r'ParaCurve #1: a vertical curve at the first PVI'),
    (('length="110.', 'length="90.'), '<CircCurve',
     r'CircCurve #3: length 90\.\d+ disagrees with radius\*angle'),
    (('<ParaCurve length="60.0">150.0 48.0</ParaCurve>',
      '<UnsymParaCurve lengthIn="20" lengthOut="40">150.0 48.0</UnsymParaCurve>'),
     '<UnsymParaCurve', r'UnsymParaCurve #2: <UnsymParaCurve> is not supported in ProfAlign'),
    (('<PVI>0.0 50.0</PVI>', '<PVI>0.0</PVI>'), '<PVI>0.0<',
     r'PVI #1: "station elevation" \'0\.0\': expected 2 numbers'),
])
def test_profile_errors_are_refused_with_their_line(tmp_path, base_text, edit, at, pattern):
    assert edit[0] in base_text
    text = base_text.replace(*edit, 1)
    message = _refused(tmp_path, text, pattern)
    assert re.match(rf'.*axis\.xml:{line_of(text, at)}: ', message), message


@pytest.mark.parametrize('edit, pattern', [
    (('<Line name="L2"', '<IrregularLine name="L2"'), r"IrregularLine 'L2': <IrregularLine> is "
                                                      'not supported in CoordGeom'),
    (('</CoordGeom>', '</CoordGeom><StaEquation staBack="10" staAhead="20" staInternal="10"/>'),
     r'StaEquation: station equations are not supported'),
    (('linearUnit="meter"', 'linearUnit="millimeter"'),
     r"Units: linearUnit 'millimeter' is not supported"),
    (('<Metric linearUnit="meter"', '<Imperial linearUnit="USSurveyFoot"'),
     r"Units: Imperial units \(linearUnit 'USSurveyFoot'\) are not supported"),
    (('xmlns="http://www.landxml.org/schema/LandXML-1.2"',
      'xmlns="http://www.landxml.org/schema/LandXML-1.1"'),
     r"namespace 'http://www.landxml.org/schema/LandXML-1.1' is not LandXML 1\.2"),
    (('<Profile><ProfAlign name="design">', '<Profile><ProfSurf name="ground">'),
     r"Alignment 'A1': no <Profile><ProfAlign>"),
    (('<Alignment name="A1" staStart="0.0"', '<Alignment name="A1"'),
     r"Alignment 'A1': no staStart attribute"),
])
def test_unsupported_content_is_refused_by_name(tmp_path, base_text, edit, pattern):
    assert edit[0] in base_text
    text = base_text.replace(*edit, 1)
    if 'IrregularLine' in edit[1]:
        text = text.replace('</End></Line>\n</CoordGeom>', '</End></IrregularLine>\n</CoordGeom>')
    if 'ProfSurf' in edit[1]:
        text = text.replace('</ProfAlign>', '</ProfSurf>')
    if 'staStart' in edit[0]:
        text = text.replace(' staStart="0.0" length="100.0"', ' length="100.0"', 1)
    _refused(tmp_path, text, pattern)


def test_files_that_are_not_alignments_are_refused(tmp_path):
    _refused(tmp_path, '<Other/>', r'axis\.xml:1: root element <Other>: expected <LandXML>')
    _refused(tmp_path, '<LandXML/>', r'no <Alignments><Alignment> in the file')
    _refused(tmp_path, '', r'axis\.xml:1: malformed XML: no element found')
    with pytest.raises(AlignmentError, match=r'cannot read .*missing\.xml'):
        read_landxml(str(tmp_path / 'missing.xml'))


def test_an_oversized_file_is_refused_before_parsing(tmp_path, base_text, monkeypatch):
    monkeypatch.setattr(landxml_module, 'MAX_FILE_BYTES', 1000)
    _refused(tmp_path, base_text, r'bytes, more than the 1000')


def test_bad_tolerances_are_refused(tmp_path, base_text):
    path = write(tmp_path, base_text)
    with pytest.raises(AlignmentError, match='tolerance_m = 0'):
        read_landxml(path, tolerance_m=0)
    with pytest.raises(AlignmentError, match='angle_tolerance_deg = nan'):
        read_landxml(path, angle_tolerance_deg=math.nan)


# --- the CSV table -------------------------------------------------------------------------------

def _table(tmp_path, plan, profile, step=5.0, name='axis.csv', rows=None):
    c = np.arange(plan.chainage0, plan.end + 1e-9, step)
    rows = rows or [f'{float(x)!r},{float(p[0])!r},{float(p[1])!r},{float(profile.height(x))!r}'
                    for x, p in ((x, plan.point(x)) for x in c)]
    return write(tmp_path, 'chainage,x,y,z\n' + '\n'.join(rows) + '\n', name)


def test_a_table_passes_through_its_rows_and_follows_the_design_between_them(tmp_path):
    plan = (PlanDesign((512000.0, 5400000.0), 80.0).line(50.0).clothoid(60.0, INF, 350.0, 'cw')
            .arc(350.0, 100.0, 'cw').clothoid(60.0, 350.0, INF, 'cw').line(50.0))
    profile = ProfileDesign([(0.0, 20.0, None), (150.0, 19.0, ('para', 80.0)),
                             (plan.end, 19.6, None)])
    a = load_alignment(_table(tmp_path, plan, profile))
    rows = np.arange(0.0, plan.end + 1e-9, 5.0)
    np.testing.assert_allclose(a.position(rows)[:, :2], [plan.point(x) for x in rows], rtol=0,
                               atol=1e-9)
    # Between rows: the accuracy docs/alignment.md gives for 5 m rows (curvature continuous).
    c = np.linspace(0.0, plan.end, 641)
    np.testing.assert_allclose(a.position(c)[:, :2], [plan.point(x) for x in c], rtol=0,
                               atol=2e-6)
    np.testing.assert_allclose(a.curvature(c), [plan.curvature(x) for x in c], atol=1e-7)
    assert a.heading_deg(25.0) == pytest.approx(80.0, abs=1e-6)
    np.testing.assert_allclose(a.position(c)[:, 2], [profile.height(x) for x in c], atol=2e-4)
    assert a.plan_elements == ()


def test_a_table_cannot_follow_a_curvature_jump_exactly(tmp_path):
    # A line straight into a 350 m arc (no transition), rows every 5 m: the spline rounds the
    # jump off by up to about 1.8 mm (the figure docs/alignment.md gives).
    plan = PlanDesign((0.0, 0.0), 80.0).line(50.0).arc(350.0, 200.0, 'cw').line(50.0)
    profile = ProfileDesign([(0.0, 0.0, None), (plan.end, 0.0, None)])
    a = load_alignment(_table(tmp_path, plan, profile))
    c = np.linspace(0.0, plan.end, 1201)
    error = np.hypot(*(a.position(c)[:, :2] - [plan.point(x) for x in c]).T)
    assert 1e-3 < error.max() < 2.5e-3
    assert error[(c > 120) & (c < 180)].max() < 1e-7


def test_a_two_row_table_is_a_straight_axis(tmp_path):
    path = write(tmp_path, 'chainage,x,y,z\n10,0,0,5\n110,0,100,6\n', 'two.csv')
    a = read_alignment_csv(path, name='T')
    np.testing.assert_allclose(a.position(60.0), [0.0, 50.0, 5.5], atol=1e-12)
    assert a.heading_deg(60.0) == pytest.approx(0.0, abs=1e-12)
    assert a.curvature(60.0) == pytest.approx(0.0, abs=1e-15)
    assert a.locate([0.3, 20.0]) == pytest.approx(30.0, abs=1e-9)


@pytest.mark.parametrize('text, pattern', [
    ('', 'empty file'),
    ('c,x,y,z\n0,0,0,0\n', r":1: header 'c,x,y,z': expected chainage,x,y,z"),
    ('chainage,x,y,z\n0,0,0,0\n', r'1 row\(s\) after the header'),
    ('chainage,x,y,z\n0,0,0,0\n1,0,a,0\n', r":3: y = 'a' is not a number"),
    ('chainage,x,y,z\n0,0,0,0\n1,0,nan,0\n', r":3: y = 'nan' is not finite"),
    ('chainage,x,y,z\n0,0,0,0\n1,0,1\n', r':3: 3 values, expected 4'),
    ('chainage,x,y,z\n0,0,0,0\n10,0,10,0\n10,0,20,0\n', r':4: chainage 10\.000000 does not '
                                                       r'increase'),
    ('chainage,x,y,z\n0,0,0,0\n10,0,10.5,0\n', r':3: the plan distance 10\.500000 m from the '
                                              r'previous row exceeds the chainage step'),
    ('chainage,x,y,z\n0,0,0,0\n10,0,9,0\n', r':3: the plan distance 9\.000000 m .* much shorter'),
])
def test_bad_tables_are_refused_with_their_line(tmp_path, text, pattern):
    path = write(tmp_path, text, 'bad.csv')
    with pytest.raises(AlignmentError, match=pattern):
        load_alignment(path)


def test_load_alignment_reads_either_format(tmp_path, base_text):
    assert isinstance(load_alignment(write(tmp_path, '\ufeff' + base_text)), Alignment)
    with pytest.raises(AlignmentError, match='has no profile name'):
        load_alignment(write(tmp_path, 'chainage,x,y,z\n0,0,0,0\n1,0,1,0\n', 't.csv'),
                       profile='P')
