"""Segment rings: the next ring's frame, contact strokes and shoes on two rings.

The references here build the next ring's face from its definition (widest side w + t/2 ahead,
narrowest w - t/2, at the outer diameter) with plane geometry, not from the Rodrigues formula
that :meth:`Ring.transform` uses.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import rot_x, rot_y, rot_z
from shield_ik_core import (attached_machine, ConfigError, contact_strokes, default_machine,
                            Machine, machine_from_parameters, next_ring_pose, Ring,
                            ring_from_parameters, solve)

MACHINE = default_machine()
RING = Ring(1.5, 0.04, 90.0, 6.3)


def clock(beta_deg):
    """r(beta) = (0, sin beta, cos beta): the clock-angle direction (docs/conventions.md)."""
    b = math.radians(beta_deg)
    return np.array([0.0, math.sin(b), math.cos(b)])


def face_x_at(ring, origin, rotation, beta_deg):
    """x (in ring k) of the new face where it crosses the line parallel to ring k's axis at the
    ring's outer radius and clock angle beta: the width there, measured along the axis."""
    normal = rotation[:, 0]
    lateral = 0.5 * ring.outer_diameter_m * clock(beta_deg)
    # normal . ((x, lateral_y, lateral_z) - origin) = 0, solved for x.
    return origin[0] - normal[1:] @ (lateral[1:] - origin[1:]) / normal[0]


def independent_frame(width, taper, widest_deg, diameter):
    """{A_k+1} in {A_k} from three face points and the smallest turn of x onto the normal.

    The face holds the widest point (w + t/2 at the widest clock angle), the narrowest (w - t/2
    opposite) and, by symmetry, the points at w a quarter turn away. A vector along the turn's
    axis k = x x n is unchanged; k x x goes to k x n.
    """
    rho = diameter / 2
    widest = np.array([width + taper / 2, 0, 0]) + rho * clock(widest_deg)
    narrowest = np.array([width - taper / 2, 0, 0]) - rho * clock(widest_deg)
    side = np.array([width, 0, 0]) + rho * clock(widest_deg + 90.0)
    normal = np.cross(side - narrowest, widest - narrowest)
    normal /= np.linalg.norm(normal)
    if normal[0] < 0:
        normal = -normal
    origin = 0.5 * (widest + narrowest)
    axis = np.cross([1.0, 0.0, 0.0], normal)
    if np.linalg.norm(axis) < 1e-15:
        return origin, np.eye(3)
    axis /= np.linalg.norm(axis)

    def image(v):
        along = v @ axis
        across = v @ np.cross(axis, [1.0, 0.0, 0.0])
        rest = v[0]             # component along x, which goes to the normal
        return along * axis + across * np.cross(axis, normal) + rest * normal
    return origin, np.column_stack([image(e) for e in np.eye(3)])


@pytest.mark.parametrize('widest_deg', [0.0, 90.0, 217.0, -45.0])
@pytest.mark.parametrize('taper', [0.04, 0.3])
def test_new_face_is_half_the_taper_ahead_at_the_widest_side_and_behind_at_the_narrowest(
        widest_deg, taper):
    ring = Ring(1.5, taper, widest_deg, 6.3)
    origin, rotation = ring.transform()
    assert face_x_at(ring, origin, rotation, widest_deg) == pytest.approx(1.5 + taper / 2,
                                                                        abs=1e-12)
    assert face_x_at(ring, origin, rotation, widest_deg + 180) == pytest.approx(
        1.5 - taper / 2, abs=1e-12)
    for quarter in (90.0, -90.0):
        assert face_x_at(ring, origin, rotation, widest_deg + quarter) == pytest.approx(
            1.5, abs=1e-12)
    # The widest side is the widest: the width around the ring peaks there.
    betas = widest_deg + np.linspace(-180, 180, 721)
    widths = [face_x_at(ring, origin, rotation, b) for b in betas]
    assert betas[int(np.argmax(widths))] == pytest.approx(widest_deg)


@pytest.mark.parametrize('widest_deg', [0.0, 90.0, 217.0])
def test_transform_equals_the_frame_built_from_the_face_points(widest_deg):
    ring = Ring(1.3, 0.05, widest_deg, 6.0)
    origin, rotation = ring.transform()
    want_origin, want_rotation = independent_frame(1.3, 0.05, widest_deg, 6.0)
    np.testing.assert_allclose(origin, want_origin, atol=1e-14)
    np.testing.assert_allclose(rotation, want_rotation, atol=1e-14)
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-15)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-15)
    assert math.degrees(math.acos(rotation[0, 0])) == pytest.approx(
        math.degrees(math.atan(0.05 / 6.0)), abs=1e-9)


def test_parallel_ring_is_a_pure_translation():
    origin, rotation = Ring(1.2, 0.0, 33.0, 6.3).transform()
    assert origin.tolist() == [1.2, 0.0, 0.0]
    np.testing.assert_array_equal(rotation, np.eye(3))


def test_two_rings_with_the_same_widest_side_turn_twice_as_far_about_the_same_axis():
    ring = Ring(1.5, 0.04, 60.0, 6.3)
    o1, r1 = ring.transform()
    turn = r1 @ r1                                    # {A_k+2} in {A_k}
    axis = np.array([0.0, -math.cos(math.radians(60)), math.sin(math.radians(60))])
    np.testing.assert_allclose(turn @ axis, axis, atol=1e-15)
    assert math.acos((np.trace(turn) - 1) / 2) == pytest.approx(2 * ring.taper_angle_rad,
                                                               rel=1e-9)
    # A pose two rings on, by hand, equals next_ring_pose applied twice.
    p, r = np.array([4.6, 0.01, -0.02]), rot_z(0.003) @ rot_y(-0.002)
    p1, q1 = next_ring_pose(ring, p, r)
    p2, q2 = next_ring_pose(ring, p1, q1)
    np.testing.assert_allclose(p2, turn.T @ (p - o1 - r1 @ o1), atol=1e-14)
    np.testing.assert_allclose(q2, turn.T @ r, atol=1e-15)


def test_two_rings_with_opposite_widest_sides_leave_the_face_parallel():
    first, second = Ring(1.5, 0.04, 30.0, 6.3), Ring(1.5, 0.04, 210.0, 6.3)
    _, r1 = first.transform()
    _, r2 = second.transform()
    np.testing.assert_allclose(r1 @ r2, np.eye(3), atol=1e-15)


def test_next_ring_pose_round_trips_and_takes_batches_and_quaternions():
    rng = np.random.default_rng(5)
    p = np.column_stack([rng.uniform(2.6, 4.7, 6), rng.normal(0, 0.03, (6, 2))])
    r = np.stack([rot_z(a) @ rot_y(b) @ rot_x(c) for a, b, c in rng.normal(0, 0.01, (6, 3))])
    p1, r1 = next_ring_pose(RING, p, r)
    origin, turn = RING.transform()
    np.testing.assert_allclose(origin + p1 @ turn.T, p, atol=1e-14)     # back into ring k
    np.testing.assert_allclose(turn @ r1, r, atol=1e-15)
    single = next_ring_pose(RING, p[2], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(single[0], p1[2], atol=1e-15)
    np.testing.assert_allclose(single[1], turn.T, atol=1e-15)


def shoe_points(machine, ring, position, rotation, strokes):
    """Where each shoe is at the given strokes, extending from B_i toward its point on the new
    ring (built from the face points), in ring k+1's frame."""
    origin, frame = independent_frame(ring.width_m, ring.taper_m, ring.widest_angle_deg,
                                      ring.outer_diameter_m)
    front = position + machine.shield_points @ rotation.T             # B_i in ring k
    target = origin + machine.ring_points @ frame.T                   # A_i on ring k+1
    direction = (target - front) / np.linalg.norm(target - front, axis=1)[:, None]
    shoes = front + (machine.closed_lengths + strokes)[:, None] * direction
    return (shoes - origin) @ frame


@pytest.mark.parametrize('widest_deg', [0.0, 90.0, 250.0])
def test_contact_strokes_put_each_shoe_on_the_new_face_at_its_clock_angle(widest_deg):
    ring = Ring(1.5, 0.04, widest_deg, 6.3)
    position = MACHINE.retracted_position() + [1.7, 0.012, -0.008]
    rotation = rot_z(0.002) @ rot_y(-0.003) @ rot_x(0.001)
    strokes = contact_strokes(MACHINE, ring, position, rotation)
    shoes = shoe_points(MACHINE, ring, position, rotation, strokes)
    np.testing.assert_allclose(shoes[:, 0], 0.0, atol=1e-12)             # in the face plane
    np.testing.assert_allclose(np.hypot(shoes[:, 1], shoes[:, 2]), 2.99, atol=1e-12)
    directions = np.stack([clock(b) for b in MACHINE.clock_angles_deg])
    np.testing.assert_allclose(shoes[:, 1:] / 2.99, directions[:, 1:], atol=1e-12)
    # A millimetre more and every shoe is a millimetre (times its cosine) beyond the face.
    beyond = shoe_points(MACHINE, ring, position, rotation, strokes + 1e-3)[:, 0]
    assert np.all(beyond < -0.99e-3)
    # The shoes on the new ring sit about a ring width (plus the taper there) short of ring k.
    current = solve(MACHINE, position, rotation).strokes
    ahead = [face_x_at(ring, *ring.transform(), b) for b in MACHINE.clock_angles_deg]
    np.testing.assert_allclose(current - strokes, ahead, atol=2e-3)


def test_contact_strokes_take_a_batch_of_poses():
    position = MACHINE.retracted_position() + np.array([[1.6, 0, 0], [1.8, 0.01, 0.0]])
    rotation = np.stack([np.eye(3), rot_y(0.002)])
    batch = contact_strokes(MACHINE, RING, position, rotation)
    assert batch.shape == (2, 27)
    np.testing.assert_allclose(batch[1], contact_strokes(MACHINE, RING, position[1],
                                                         rotation[1]), atol=1e-15)


def mixed(seed=2):
    rng = np.random.default_rng(seed)
    on_next = rng.random(27) < 0.4
    on_next[[0, 1]] = True, False
    return on_next


def test_solve_with_shoes_on_two_rings_is_the_stroke_equation_per_cylinder():
    on_next = mixed()
    machine = attached_machine(MACHINE, RING, on_next)
    position = MACHINE.retracted_position() + [1.8, 0.01, 0.02]
    rotation = rot_z(-0.002) @ rot_y(0.001)
    origin, frame = independent_frame(1.5, 0.04, 90.0, 6.3)
    want, sway = [], []
    for i in range(27):
        front = position + rotation @ MACHINE.shield_points[i]
        if on_next[i]:
            shoe, axis = origin + frame @ MACHINE.ring_points[i], frame[:, 0]
        else:
            shoe, axis = MACHINE.ring_points[i], np.array([1.0, 0.0, 0.0])
        gap = front - shoe
        want.append(math.sqrt(gap @ gap) - MACHINE.closed_lengths[i])
        sway.append(math.degrees(math.acos(min(1.0, gap @ axis / math.sqrt(gap @ gap)))))
    single = solve(machine, position, rotation)
    batch = solve(machine, np.stack([position, position]), rotation)
    for sol in (single, batch):
        np.testing.assert_allclose(np.reshape(sol.strokes, (-1, 27)), [want] * sol.strokes.ndim,
                                   atol=1e-12)
        np.testing.assert_allclose(np.reshape(sol.ring_sway_deg, (-1, 27)),
                                   [sway] * sol.strokes.ndim, atol=1e-7)
    np.testing.assert_allclose(single.strokes[on_next],
                               contact_strokes(MACHINE, RING, position, rotation)[on_next],
                               atol=1e-12)


def test_ring_sway_on_the_next_ring_is_checked_against_its_own_axis():
    # A shoe on the tilted ring whose cylinder is parallel to ring k's axis sways by about the
    # taper angle there: a limit between that and zero tells which axis is used.
    ring = Ring(1.5, 0.3, 0.0, 6.3)                   # 2.7 deg: clearly apart from rounding
    taper_deg = math.degrees(ring.taper_angle_rad)
    on_next = np.zeros(27, bool)
    on_next[13] = True
    params = {'limits.max_sway_angle_deg': taper_deg / 2, 'limits.min_tail_gap_m': 0.0}
    strict = machine_from_parameters(params)
    position = strict.retracted_position() + [1.8, 0, 0]
    assert solve(strict, position, np.eye(3)).feasible          # every cylinder along x
    machine = attached_machine(strict, ring, on_next)
    for sol in (solve(machine, position, np.eye(3)),
                solve(machine, np.stack([position, position]), np.eye(3))):
        assert not np.any(sol.feasible)
        assert {(v.limit, v.cylinder) for v in sol.violations} == {('ring_sway', 14)}
        # The taper angle, less the 0.06 deg by which the shoe's point moves inward there.
        assert all(v.value == pytest.approx(taper_deg, abs=0.1) for v in sol.violations)


def test_attached_machine_keeps_limits_groups_and_tail_data():
    on_next = mixed(4)
    machine = attached_machine(MACHINE, RING, on_next)
    assert machine.groups == MACHINE.groups
    assert machine.tail_clearance == MACHINE.tail_clearance
    for name in ('shield_points', 'closed_lengths', 'stroke_min', 'stroke_max'):
        np.testing.assert_array_equal(getattr(machine, name), getattr(MACHINE, name))
    assert machine.limit_bounds.max_speed.tolist() == MACHINE.limit_bounds.max_speed.tolist()
    assert machine.max_sway_angle_deg == MACHINE.max_sway_angle_deg
    np.testing.assert_array_equal(machine.ring_points[~on_next], MACHINE.ring_points[~on_next])
    assert np.all(machine.ring_points[on_next, 0] > 1.45)
    assert attached_machine(MACHINE, RING, np.zeros(27, bool)) is MACHINE


def test_attached_machine_refuses_a_bad_mask_and_a_second_attachment():
    with pytest.raises(ValueError, match='27 booleans'):
        attached_machine(MACHINE, RING, np.ones(26, bool))
    with pytest.raises(ValueError, match='27 booleans'):
        attached_machine(MACHINE, RING, np.ones(27, int))
    machine = attached_machine(MACHINE, RING, mixed())
    with pytest.raises(ValueError, match='layout machine'):
        attached_machine(machine, RING, mixed())
    with pytest.raises(ValueError, match='layout machine'):
        contact_strokes(machine, RING, MACHINE.retracted_position(), np.eye(3))


@pytest.mark.parametrize('kwargs, parameter', [
    (dict(width_m=0.0), 'ring.width_m'),
    (dict(width_m=-1.5), 'ring.width_m'),
    (dict(taper_m=1.5), 'ring.taper_m'),                  # taper = width
    (dict(taper_m=2.0), 'ring.taper_m'),
    (dict(taper_m=-0.01), 'ring.taper_m'),
    (dict(outer_diameter_m=0.0), 'ring.outer_diameter_m'),
    (dict(width_m=math.nan), 'ring.width_m'),
    (dict(taper_m=math.inf), 'ring.taper_m'),
    (dict(widest_angle_deg=math.nan), 'ring.widest_angle_deg'),
    (dict(outer_diameter_m=-math.inf), 'ring.outer_diameter_m'),
    (dict(width_m=True), 'ring.width_m'),
    (dict(taper_m='0.04'), 'ring.taper_m'),
])
def test_a_non_physical_ring_is_refused_naming_the_parameter(kwargs, parameter):
    values = dict(width_m=1.5, taper_m=0.04, widest_angle_deg=0.0, outer_diameter_m=6.3)
    values.update(kwargs)
    with pytest.raises(ConfigError) as info:
        Ring(**values)
    assert info.value.parameter == parameter and parameter in str(info.value)


def test_ring_from_parameters_reads_the_defaults_and_refuses_a_ring_inside_the_shoes():
    assert ring_from_parameters({}) == Ring(1.5, 0.04, 0.0, 6.3)
    assert ring_from_parameters({'ring.taper_m': 0, 'ring.widest_angle_deg': 45}) == Ring(
        1.5, 0.0, 45.0, 6.3)
    for diameter in (5.98, 5.0):                      # the shoes' circle is 2 x 2.99 m
        with pytest.raises(ConfigError, match='circle of shoes') as info:
            ring_from_parameters({'ring.outer_diameter_m': diameter}, MACHINE)
        assert info.value.parameter == 'ring.outer_diameter_m'
        with pytest.raises(ConfigError, match='circle of shoes'):
            machine_from_parameters({'ring.outer_diameter_m': diameter})
    with pytest.raises(ConfigError) as info:
        ring_from_parameters({'ring.taper_m': 1.6, 'ring.width_m': 1.5})
    assert info.value.parameter == 'ring.taper_m'
    with pytest.raises(ConfigError) as info:                 # checked at machine load too
        machine_from_parameters({'ring.width_m': 0.5, 'ring.taper_m': 0.6})
    assert info.value.parameter == 'ring.taper_m'
    with pytest.raises(ConfigError, match='a known ring parameter'):
        machine_from_parameters({'ring.widht_m': 1.5})


rings = st.builds(Ring, st.floats(0.3, 2.5), st.floats(0.0, 0.2), st.floats(-360.0, 360.0),
                  st.floats(6.0, 12.0))
poses = st.tuples(st.floats(2.7, 4.7), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05),
                  st.floats(-0.01, 0.01), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01))


@settings(max_examples=40, deadline=None)
@given(ring=rings, pose=poses)
def test_property_face_widths_frame_round_trip_and_contact(ring, pose):
    origin, rotation = ring.transform()
    b = ring.widest_angle_deg
    assert face_x_at(ring, origin, rotation, b) == pytest.approx(
        ring.width_m + ring.taper_m / 2, abs=1e-12)
    assert face_x_at(ring, origin, rotation, b + 180) == pytest.approx(
        ring.width_m - ring.taper_m / 2, abs=1e-12)
    want_origin, want_rotation = independent_frame(ring.width_m, ring.taper_m, b,
                                                   ring.outer_diameter_m)
    np.testing.assert_allclose(rotation, want_rotation, atol=1e-13)
    position = np.array(pose[:3])
    turn = rot_z(pose[3]) @ rot_y(pose[4]) @ rot_x(pose[5])
    p1, r1 = next_ring_pose(ring, position, turn)
    np.testing.assert_allclose(origin + rotation @ p1, position, atol=1e-13)
    np.testing.assert_allclose(rotation @ r1, turn, atol=1e-14)
    strokes = contact_strokes(MACHINE, ring, position + [ring.width_m, 0, 0], turn)
    shoes = shoe_points(MACHINE, ring, position + [ring.width_m, 0, 0], turn, strokes)
    np.testing.assert_allclose(shoes[:, 0], 0.0, atol=1e-11)


def test_constructor_arguments_rebuild_the_machine_with_its_limits_off_and_on():
    machine = machine_from_parameters({'limits.max_speed_m_s': 0.0, 'limits.min_tail_gap_m': 0.03})
    again = Machine(**machine.constructor_arguments())
    for name in ('ring_points', 'shield_points', 'closed_lengths', 'stroke_min', 'stroke_max'):
        np.testing.assert_array_equal(getattr(again, name), getattr(machine, name))
    assert np.isinf(again.limit_bounds.max_speed).all()                # still off
    np.testing.assert_array_equal(again.limit_bounds.max_accel, machine.limit_bounds.max_accel)
    assert again.tail_clearance == machine.tail_clearance
    assert again.groups == machine.groups and again.ring_axes is None
    attached = attached_machine(MACHINE, RING, mixed())
    np.testing.assert_array_equal(Machine(**attached.constructor_arguments()).ring_axes,
                                  attached.ring_axes)


@pytest.mark.parametrize('axes, message', [
    (np.tile([1.1, 0.0, 0.0], (27, 1)), 'unit vectors'),
    (np.tile([-1.0, 0.0, 0.0], (27, 1)), 'positive x'),
    (np.ones((26, 3)), 'shape'),
    (np.full((27, 3), math.nan), 'finite'),
])
def test_ring_axes_must_be_unit_and_forward(axes, message):
    args = MACHINE.constructor_arguments()
    args['ring_axes'] = axes
    with pytest.raises(ConfigError, match=message) as info:
        Machine(**args)
    assert info.value.parameter == 'ring_axes'
