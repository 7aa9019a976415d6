"""Deviation of the shield from the designed tunnel axis: signs, trends, attitude, round trips."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from alignment_reference import landxml, PlanDesign, ProfileDesign
from shield_ik_core import matrix_from_euler_zyx, quaternion_from_matrix
from shield_ik_core.alignment import (AlignmentError, demo_alignment_path, load_alignment,
                                      PointDeviation, read_landxml, shield_deviation,
                                      shield_pose_from_deviation, shield_reference_points)

DEMO = load_alignment(demo_alignment_path())


@pytest.fixture(scope='module')
def north(tmp_path_factory):
    """A level straight line due north from (1000, 2000), chainage 0 .. 200."""
    plan = PlanDesign((1000.0, 2000.0), 0.0).line(200.0)
    profile = ProfileDesign([(0.0, 30.0, None), (200.0, 30.0, None)])
    path = tmp_path_factory.mktemp('north') / 'north.xml'
    path.write_text(landxml(plan, profile), encoding='utf-8')
    return read_landxml(str(path))


def test_deviation_signs_right_and_up_are_positive(north):
    # Looking north (increasing chainage), east is to the right.
    c, h, v = north.deviation([1000.25, 2050.0, 30.1])
    assert (c, h, v) == pytest.approx((50.0, 0.25, 0.1), abs=1e-12)
    c, h, v = north.deviation([999.6, 2070.0, 29.7])
    assert (c, h, v) == pytest.approx((70.0, -0.4, -0.3), abs=1e-12)


def test_deviation_signs_on_a_curve_follow_the_plan_cross_product():
    # On the demo's right-hand curve: a point 0.3 m off the axis toward the centre of the curve
    # (to the right of the direction of travel) has a positive horizontal deviation.
    c = 1450.0
    p = DEMO.position(c)
    t = DEMO.tangent(c)[:2] / np.linalg.norm(DEMO.tangent(c)[:2])
    centre = next(e for e in DEMO.plan_elements if e.kind == 'arc')
    to_centre = np.sign(centre.start_curvature) * np.array([-t[1], t[0]])    # right of t
    for side, expected in ((1.0, 0.3), (-1.0, -0.3)):
        q = p + np.append(side * 0.3 * to_centre, 0.05)
        cc, h, v = DEMO.deviation(q)
        right = t[0] * (q - p)[1] - t[1] * (q - p)[0] < 0        # cross(t, d) < 0: right of t
        assert right == (side > 0)
        assert (cc, h, v) == pytest.approx((c, expected, 0.05), abs=1e-9)


def test_the_reference_points_are_on_the_shield_axis():
    rotation = matrix_from_euler_zyx(0.01, -0.02, 0.3)
    position = np.array([512700.0, 5401390.0, 508.0])
    front, rear = shield_reference_points(position, rotation)
    np.testing.assert_allclose(front, position + 1.8 * rotation[:, 0], atol=1e-9)
    np.testing.assert_allclose(rear, position - 6.2 * rotation[:, 0], atol=1e-9)
    front, rear = shield_reference_points(position, quaternion_from_matrix(rotation), 2.0, 5.0)
    assert np.linalg.norm(front - rear) == pytest.approx(7.0, abs=1e-9)


def test_a_shield_on_the_axis_has_no_deviation_trend_or_relative_attitude(north):
    d = shield_deviation(north, [1000.0, 2100.0, 30.0], north.frame(100.0))
    for point, c in ((d.front, 101.8), (d.rear, 93.8)):
        assert (point.chainage, point.horizontal_m, point.vertical_m) == pytest.approx(
            (c, 0.0, 0.0), abs=1e-12)
    assert d.chainage == d.front.chainage
    assert (d.trend_horizontal_mm_per_m, d.trend_vertical_mm_per_m) == pytest.approx(
        (0.0, 0.0), abs=1e-9)
    assert (d.roll_deg, d.pitch_deg, d.yaw_deg) == pytest.approx((0, 0, 0), abs=1e-12)


@pytest.mark.parametrize('roll, pitch, yaw', [(0.0, 0.004, 0.0), (0.0, 0.0, -0.006),
                                              (0.02, -0.003, 0.005)])
def test_trends_are_the_slope_of_the_shield_axis_on_a_straight_level_line(north, roll, pitch,
                                                                          yaw):
    rotation = north.frame(100.0) @ matrix_from_euler_zyx(roll, pitch, yaw)
    d = shield_deviation(north, [1000.1, 2100.0, 30.05], rotation)
    # Positive yaw turns the nose left (horizontal deviation falls toward the front), positive
    # pitch turns it down.
    assert d.trend_horizontal_mm_per_m == pytest.approx(
        -1000 * math.sin(yaw) * math.cos(pitch), abs=1e-9)
    assert d.trend_vertical_mm_per_m == pytest.approx(-1000 * math.sin(pitch), abs=1e-9)
    assert d.trend_horizontal_mm_per_m == pytest.approx(
        1000 * (d.front.horizontal_m - d.rear.horizontal_m) / 8.0, abs=1e-12)
    assert (d.roll_deg, d.pitch_deg, d.yaw_deg) == pytest.approx(
        tuple(math.degrees(a) for a in (roll, pitch, yaw)), abs=1e-9)


def _pose_with_front_at(alignment, c, h, v, angles):
    """A shield pose whose cutterhead centre has deviation (c, h, v) and whose attitude relative
    to the DTA frame at c is the Z-Y-X ``angles`` (rad)."""
    rotation = alignment.frame(c) @ matrix_from_euler_zyx(*angles)
    position = alignment.point_at(c, h, v) - 1.8 * rotation[:, 0]
    return position, rotation


def test_attitude_is_relative_to_the_dta_frame_at_the_front_chainage():
    for c in (1100.0, 1280.0, 1450.0, 1640.0, 1900.0):      # line, clothoid, arc, clothoid, crest
        angles = (0.003, -0.002, 0.004)
        position, rotation = _pose_with_front_at(DEMO, c, 0.05, -0.03, angles)
        d = shield_deviation(DEMO, position, quaternion_from_matrix(rotation))
        assert d.chainage == pytest.approx(c, abs=1e-8)
        assert (d.front.horizontal_m, d.front.vertical_m) == pytest.approx((0.05, -0.03),
                                                                           abs=1e-8)
        assert (d.roll_deg, d.pitch_deg, d.yaw_deg) == pytest.approx(
            tuple(math.degrees(a) for a in angles), abs=1e-7)


@settings(max_examples=40, deadline=None)
@given(c=st.floats(1020.0, 2050.0), h=st.floats(-0.5, 0.5), v=st.floats(-0.5, 0.5),
       roll=st.floats(-0.05, 0.05), pitch=st.floats(-0.02, 0.02), yaw=st.floats(-0.02, 0.02))
def test_pose_deviation_pose_round_trip(c, h, v, roll, pitch, yaw):
    position, rotation = _pose_with_front_at(DEMO, c, h, v, (roll, pitch, yaw))
    d = shield_deviation(DEMO, position, rotation)
    pose = shield_pose_from_deviation(DEMO, d.front, d.rear, d.roll_deg)
    np.testing.assert_allclose(pose.position, position, rtol=0, atol=2e-9)
    np.testing.assert_allclose(pose.rotation, rotation, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pose.rotation, DEMO.frame(d.chainage) @ matrix_from_euler_zyx(
        *np.radians([d.roll_deg, d.pitch_deg, d.yaw_deg])), atol=1e-12)
    # Without the rear chainage: found from the shield's length.
    again = shield_pose_from_deviation(DEMO, d.front, (d.rear.horizontal_m, d.rear.vertical_m),
                                       d.roll_deg)
    np.testing.assert_allclose(again.position, position, rtol=0, atol=2e-9)
    q = again.quaternion
    assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(cf=st.floats(1020.0, 2050.0), hf=st.floats(-0.5, 0.5), vf=st.floats(-0.5, 0.5),
       hr=st.floats(-0.5, 0.5), vr=st.floats(-0.5, 0.5), roll=st.floats(-3.0, 3.0))
def test_deviation_pose_deviation_round_trip(cf, hf, vf, hr, vr, roll):
    pose = shield_pose_from_deviation(DEMO, (cf, hf, vf), (hr, vr), roll)
    d = shield_deviation(DEMO, pose.position, pose.quaternion)
    assert (d.front.chainage, d.front.horizontal_m, d.front.vertical_m) == pytest.approx(
        (cf, hf, vf), abs=1e-8)
    assert (d.rear.horizontal_m, d.rear.vertical_m) == pytest.approx((hr, vr), abs=1e-8)
    assert d.roll_deg == pytest.approx(roll, abs=1e-7)
    assert np.linalg.norm(d.front_point - d.rear_point) == pytest.approx(8.0, abs=1e-9)


def test_a_point_far_from_the_axis_is_refused(north):
    with pytest.raises(AlignmentError, match=r'the cutterhead centre \(front\) is 1\.200 m from '
                                             r'the axis at chainage 101\.800 \(horizontal '
                                             r'\+1\.200 m, vertical \+0\.000 m\): more than '
                                             r'max_deviation_m = 1 m'):
        shield_deviation(north, [1001.2, 2100.0, 30.0], north.frame(100.0))
    d = shield_deviation(north, [1001.2, 2100.0, 30.0], north.frame(100.0),
                         max_deviation_m=1.5)
    assert d.front.horizontal_m == pytest.approx(1.2)
    with pytest.raises(AlignmentError, match=r'the tail end \(rear\) is'):
        shield_deviation(north, [1000.0, 2100.0, 30.0],
                         north.frame(100.0) @ matrix_from_euler_zyx(0.0, 0.2, 0.0))


def test_a_shield_beyond_the_ends_of_the_axis_is_refused(north):
    with pytest.raises(AlignmentError, match='lies before the start'):
        shield_deviation(north, [1000.0, 2003.0, 30.0], north.frame(0.0))
    with pytest.raises(AlignmentError, match='lies beyond the end'):
        shield_deviation(north, [1000.0, 2199.0, 30.0], north.frame(0.0))


@pytest.mark.parametrize('kwargs, pattern', [
    ({'position': [1000.0, math.nan, 30.0]}, r'position must be 3 finite numbers'),
    ({'position': [1000.0, 2100.0]}, r'position must be 3 finite numbers'),
    ({'rotation': [0.0, 0.0, math.inf, 1.0]}, r'quaternion has non-finite entries'),
    ({'rotation': [0.0, 0.0, 0.0, 2.0]}, r'quaternion norm 2 is not 1'),
    ({'front_length_m': -1.0}, r'front_length_m = -1\.0: expected a finite length >= 0'),
    ({'front_length_m': 0.0, 'tail_length_m': 0.0}, r'the reference points coincide'),
    ({'max_deviation_m': math.nan}, r'max_deviation_m = nan: expected a positive distance'),
])
def test_bad_shield_inputs_are_refused(north, kwargs, pattern):
    args = {'position': [1000.0, 2100.0, 30.0], 'rotation': [0.0, 0.0, 0.0, 1.0], **kwargs}
    with pytest.raises(ValueError, match=pattern):
        shield_deviation(north, **args)


def test_the_inverse_refuses_inconsistent_or_impossible_deviations(north):
    with pytest.raises(AlignmentError, match=r'the points at chainages 100\.000 and 90\.000 are '
                                             r'10\.0000 m apart, not front_length_m \+ '
                                             r'tail_length_m = 8 m'):
        shield_pose_from_deviation(north, (100.0, 0.0, 0.0), (90.0, 0.0, 0.0))
    with pytest.raises(AlignmentError, match='would lie before the start'):
        shield_pose_from_deviation(north, (5.0, 0.0, 0.0), (0.0, 0.0))
    with pytest.raises(AlignmentError, match=r'rear deviation \(\+1\.100, \+0\.000\) m is more '
                                             r'than max_deviation_m'):
        shield_pose_from_deviation(north, (100.0, 0.0, 0.0), (1.1, 0.0))
    with pytest.raises(AlignmentError, match='front horizontal_m = nan'):
        shield_pose_from_deviation(north, (100.0, math.nan, 0.0), (0.0, 0.0))
    with pytest.raises(AlignmentError, match='roll_deg = inf'):
        shield_pose_from_deviation(north, (100.0, 0.0, 0.0), (0.0, 0.0), math.inf)
    with pytest.raises(AlignmentError, match='outside'):
        shield_pose_from_deviation(north, (300.0, 0.0, 0.0), (0.0, 0.0))
    pose = shield_pose_from_deviation(north, PointDeviation(100.0, 0.1, 0.2),
                                      PointDeviation(92.0, 0.1, 0.2))
    np.testing.assert_allclose(pose.position, [1000.1, 2098.2, 30.2], atol=1e-12)
    np.testing.assert_allclose(pose.rotation, north.frame(100.0), atol=1e-15)


def test_results_convert_to_plain_json(north):
    d = shield_deviation(north, [1000.1, 2100.0, 30.05], north.frame(100.0))
    out = d.to_dict()
    assert set(out) == {'chainage', 'front', 'rear', 'trend_horizontal_mm_per_m',
                        'trend_vertical_mm_per_m', 'roll_deg', 'pitch_deg', 'yaw_deg',
                        'front_point', 'rear_point'}
    assert out['front'] == {'chainage': d.front.chainage, 'horizontal_m': d.front.horizontal_m,
                            'vertical_m': d.front.vertical_m}
    assert isinstance(out['front_point'], list)
