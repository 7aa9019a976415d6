"""The key position of the next ring (shield_ik_core.key_position): the stroke-difference rule.

The references here take each candidate ring's axis from :meth:`Ring.transform` (the Rodrigues
formula), not from the closed form ``cos(a) x - sin(a) r(beta)`` that key_position uses, and
check the physical claim behind the rule with the contact strokes of the paper's machine: the
chosen ring evens out the strokes at which the shoes land on it.
"""

import doctest
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import rot_x, rot_y, rot_z
import shield_ik_core.rings
from shield_ik_core import contact_strokes, default_machine, key_position, Ring

MACHINE = default_machine()
RING = Ring(1.5, 0.04, 0.0, 6.3)
TAPER = RING.taper_angle_rad             # 6.35 mrad


def axis_angle(u, v):
    """Angle between two vectors, rad (acos of the normalised dot product, clipped)."""
    c = np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v))
    return math.acos(min(1.0, max(-1.0, c)))


def candidate_residuals(ring, rotation, n):
    """Each candidate's angle between the new ring's axis (Ring.transform) and the shield's."""
    angles = [360.0 * j / n for j in range(n)]
    shield_axis = np.asarray(rotation)[:, 0]
    return angles, [axis_angle(Ring(ring.width_m, ring.taper_m, b, ring.outer_diameter_m)
                               .transform()[1][:, 0], shield_axis) for b in angles]


def stroke_difference(ring, rotation, position=(3.2, 0.0, 0.0)):
    """Amplitude (m) of the contact strokes' first harmonic over the cylinders' clock angles:
    the stroke difference the shield's tilt against the new face makes."""
    lengths = contact_strokes(MACHINE, ring, np.asarray(position), np.asarray(rotation))
    beta = np.radians(MACHINE.clock_angles_deg)
    design = np.column_stack([np.ones_like(beta), np.sin(beta), np.cos(beta)])
    coef, *_ = np.linalg.lstsq(design, lengths, rcond=None)
    return math.hypot(coef[1], coef[2])


# Signs from Ring.transform: pitch > 0 is nose down (x toward -z), yaw > 0 turns left (+y).
@pytest.mark.parametrize('rotation, expected', [
    (rot_z(2 * TAPER), 270.0),             # yawed left: widest on the right
    (rot_z(-2 * TAPER), 90.0),             # yawed right: widest on the left
    (rot_y(-2 * TAPER), 180.0),            # nose up: widest at the invert
    (rot_y(2 * TAPER), 0.0),               # nose down: widest at the crown
])
def test_the_widest_side_goes_opposite_the_shields_lean(rotation, expected):
    angle, residual = key_position(RING, rotation)
    assert angle == expected
    # The chosen ring's axis really turns toward the shield's: from 2a to exactly a.
    new_axis = Ring(1.5, 0.04, angle, 6.3).transform()[1][:, 0]
    assert axis_angle(new_axis, rotation[:, 0]) == pytest.approx(TAPER, rel=1e-9)
    assert residual == pytest.approx(TAPER, rel=1e-9)
    assert axis_angle(np.array([1.0, 0, 0]), rotation[:, 0]) == pytest.approx(2 * TAPER)


def test_a_shield_leaning_by_one_taper_angle_gets_a_face_square_to_it():
    for lean_deg in (0.0, 45.0, 112.5, 247.5):
        # The shield's axis exactly where a ring keyed at lean_deg + 180 deg turns it.
        keyed = (lean_deg + 180.0) % 360.0
        turn = Ring(1.5, 0.04, keyed, 6.3).transform()[1]
        angle, residual = key_position(RING, turn @ rot_x(0.3))     # roll does not matter
        assert angle == keyed and residual < 1e-14


def test_yaw_to_the_left_needs_the_widest_side_on_the_right_by_the_strokes():
    # Without Ring.transform: the shield yawed left reaches the right-hand side of ring k's
    # face later (longer strokes there), so the ring that evens the strokes is widest there.
    rotation = rot_z(1.5 * TAPER)
    widths = {b: stroke_difference(Ring(1.5, 0.04, b, 6.3), rotation)
              for b in (0.0, 90.0, 180.0, 270.0)}
    assert min(widths, key=widths.get) == 270.0
    assert key_position(RING, rotation, 4)[0] == 270.0


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.5, 0.5),
       st.sampled_from([1, 2, 3, 4, 7, 16, 36]))
def test_the_choice_is_the_best_candidate_of_a_brute_force_search(pitch, yaw, roll, n):
    rotation = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    angle, residual = key_position(RING, rotation, n)
    angles, residuals = candidate_residuals(RING, rotation, n)
    assert angle in angles
    # Its residual is that candidate's, and none is smaller (acos vs atan2: 1e-8 rad).
    assert residual == pytest.approx(residuals[angles.index(angle)], abs=1e-8)
    assert residual <= min(residuals) + 1e-8


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.02, 0.02), st.floats(-0.02, 0.02))
def test_a_fine_grid_finds_the_continuous_optimum_opposite_the_lean(pitch, yaw):
    rotation = rot_z(yaw) @ rot_y(pitch)
    lean = np.degrees(np.arctan2(rotation[1, 0], rotation[2, 0]))   # clock angle of R x
    if math.hypot(rotation[1, 0], rotation[2, 0]) < 1e-4:
        return                                       # no lean to speak of
    angle, residual = key_position(RING, rotation, 3600)
    offset = (angle - (lean + 180.0) + 180.0) % 360.0 - 180.0
    assert abs(offset) <= 0.05 + 1e-9
    # The best possible: |lean angle - taper angle| (both axes in one plane with x).
    tilt = axis_angle(np.array([1.0, 0, 0]), rotation[:, 0])
    assert residual == pytest.approx(abs(tilt - TAPER), abs=math.radians(0.05) * TAPER + 1e-9)


def test_the_chosen_ring_evens_the_contact_strokes_best():
    rotation = rot_z(0.004) @ rot_y(-0.009)
    angle, _ = key_position(RING, rotation, 8)
    widths = {b: stroke_difference(Ring(1.5, 0.04, b, 6.3), rotation)
              for b in np.arange(8) * 45.0}
    assert min(widths, key=widths.get) == angle
    # And less than the parallel ring's: the taper took out part of the lean.
    assert widths[angle] < stroke_difference(Ring(1.5, 0.0, 0.0, 6.3), rotation)


def test_mirror_images_get_mirrored_keys():
    # Mirroring y (yaw -> -yaw) maps clock angle beta to 360 - beta.
    for yaw, pitch in ((0.01, 0.004), (0.002, -0.011), (-0.007, 0.0)):
        a, ra = key_position(RING, rot_z(yaw) @ rot_y(pitch), 32)
        b, rb = key_position(RING, rot_z(-yaw) @ rot_y(pitch), 32)
        assert (360.0 - a) % 360.0 == b and ra == pytest.approx(rb, abs=1e-15)


def test_ties_go_to_the_smallest_angle():
    # Square to ring k: every candidate leaves the taper angle.
    assert key_position(RING, np.eye(3)) == (0.0, pytest.approx(TAPER, rel=1e-12))
    # A parallel ring changes nothing: the lean stays, at any key.
    rotation = rot_z(0.01)
    angle, residual = key_position(Ring(1.5, 0.0, 90.0, 6.3), rotation)
    assert angle == 0.0 and residual == pytest.approx(0.01, rel=1e-12)
    # Yawed exactly between the candidates 270 and 315 (of 8): the first of the two.
    between = rot_x(math.radians(-22.5)) @ rot_z(0.01)
    lean = math.degrees(math.atan2(between[1, 0], between[2, 0]))
    assert lean == pytest.approx(112.5)
    assert key_position(RING, between, 8)[0] == 270.0


def test_one_key_position_is_twelve_o_clock_whatever_the_shield_does():
    assert key_position(RING, rot_z(0.02), 1) == (0.0, pytest.approx(
        axis_angle(RING.transform()[1][:, 0], rot_z(0.02)[:, 0]), abs=1e-12))


def test_the_ring_s_own_widest_angle_does_not_matter_and_a_quaternion_works():
    rotation = rot_z(0.008) @ rot_y(0.003)
    expected = key_position(RING, rotation)
    assert key_position(Ring(1.5, 0.04, 123.0, 6.3), rotation) == expected
    w = math.cos(0.004)
    assert key_position(RING, [0.0, 0.0, math.sin(0.004), w]) == \
        key_position(RING, rot_z(0.008))


@pytest.mark.parametrize('kwargs, error, match', [
    (dict(key_positions=0), ValueError, r'key_positions = 0: expected an integer >= 1'),
    (dict(key_positions=2.0), ValueError, 'key_positions = 2.0'),
    (dict(key_positions=True), ValueError, 'key_positions = True'),
    (dict(key_positions='16'), ValueError, "key_positions = '16'"),
    (dict(rotation=np.eye(3)[:2]), ValueError, r'rotation: .*shape \(2, 3\)'),
    (dict(rotation=np.zeros((2, 3, 3))), ValueError, r'rotation: .*shape \(2, 3, 3\)'),
    (dict(rotation=2 * np.eye(3)), ValueError, 'rotation: rotation matrix is not orthonormal'),
    (dict(rotation=np.diag([1.0, 1.0, -1.0])), ValueError, 'rotation: .*reflection'),
    (dict(rotation=np.full((3, 3), np.nan)), ValueError, 'rotation: .*non-finite'),
    (dict(ring=(1.5, 0.04, 0.0, 6.3)), TypeError, 'ring must be a Ring, not tuple'),
])
def test_bad_input_is_refused_naming_it(kwargs, error, match):
    args = dict(ring=RING, rotation=np.eye(3), key_positions=16)
    args.update(kwargs)
    with pytest.raises(error, match=match):
        key_position(**args)


def test_the_docstring_example_holds():
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner()
    for test in finder.find(shield_ik_core.rings.key_position, 'key_position',
                            globs=vars(shield_ik_core.rings)):
        runner.run(test)
    assert runner.failures == 0 and runner.tries >= 4


def test_aim_follows_the_shields_lateral_offset():
    """With position, the new ring's axis aims at B after one more push along its axis."""
    ring = Ring(1.5, 0.04, 0.0, 6.3)
    square = np.eye(3)
    # Square to the ring and centred: 0 either way (the tie goes to 0 deg).
    assert key_position(ring, square, 16, position=[4.2, 0.0, 0.0])[0] == \
        key_position(ring, square, 16)[0]
    # Square to the ring but 20 mm to its left: the attitude rule sees nothing to take out
    # (every candidate leans the same), the aim turns the new ring left (widest side right).
    angle, residual = key_position(ring, square, 16, position=[4.2, 0.02, 0.0])
    assert angle == 270.0
    # Independently: the aim direction from the new ring's origin, against every candidate.
    aim = np.array([4.2 + 1.5 - 1.5, 0.02, 0.0])
    aim /= np.linalg.norm(aim)
    o, r = Ring(1.5, 0.04, 270.0, 6.3).transform()
    assert residual == pytest.approx(np.arccos(np.clip(r[:, 0] @ aim, -1, 1)), abs=1e-9)
    # 20 mm low instead: the widest side at the crown turns it down (0 deg: nose-down lean).
    assert key_position(ring, square, 16, position=[4.2, 0.0, -0.02])[0] == 0.0
    with pytest.raises(ValueError, match='position'):
        key_position(ring, square, 16, position=[4.2, np.nan, 0.0])
