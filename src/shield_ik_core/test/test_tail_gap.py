"""Tail gaps (the paper's Delta r_i, Fig. 1): geometry, signs, the limit, both solve paths.

References: the distance of a ring surface point from the shield axis computed in the shield
frame (the point's distance from {B}'s x axis), and by brute force, the nearest of many points
sampled along the axis line.
"""

import json
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import rot_x, rot_y, rot_z
from shield_ik_core import (ConfigError, default_machine, Machine, machine_from_parameters,
                            solve, tail_gaps, TailClearance)
from shield_ik_core.workspace import limit_slacks, LIMIT_NAMES, workspace_envelope

#: The paper's machine with the recommended 0.02 m limit (the default file leaves it off).
MACHINE = machine_from_parameters({'limits.min_tail_gap_m': 0.02})
P0 = MACHINE.retracted_position()
R_S = 6.56 / 2 - 0.06            # Table 1: inner skin radius 3.22 m
RHO = 6.3 / 2                    # ring outer radius (assumed 6.3 m ring)
TAIL = 6.2


def reference_gaps(position, rotation, beta_deg=MACHINE.clock_angles_deg, rho=RHO, r_s=R_S,
                   tail=TAIL):
    """Gap per clock angle: R_s minus the larger distance from the axis of the ring surface
    points at x = 0 and at the tail station, each measured in the shield frame."""
    beta = np.radians(beta_deg)
    tail_x = (position - tail * rotation[:, 0])[0]
    gaps = []
    for x_s in (0.0, tail_x):
        q = np.stack([np.full_like(beta, x_s), rho * np.sin(beta), rho * np.cos(beta)], axis=1)
        in_shield = (q - position) @ rotation             # rows: R^T (Q - P)
        gaps.append(r_s - np.hypot(in_shield[:, 1], in_shield[:, 2]))
    return np.minimum(*gaps)


def brute_force_gaps(position, rotation, beta_deg=MACHINE.clock_angles_deg):
    """The same by sampling the axis line every 0.1 mm near each point and taking the nearest."""
    beta = np.radians(beta_deg)
    axis = rotation[:, 0]
    tail_x = (position - TAIL * axis)[0]
    out = []
    for x_s in (0.0, tail_x):
        q = np.stack([np.full_like(beta, x_s), RHO * np.sin(beta), RHO * np.cos(beta)], axis=1)
        centre = (q - position) @ axis                     # parameter of the nearest point
        s = centre[:, None] + np.linspace(-0.05, 0.05, 1001)[None, :]
        line = position + s[:, :, None] * axis
        out.append(R_S - np.linalg.norm(line - q[:, None, :], axis=2).min(axis=1))
    return np.minimum(*out)


def pose(dx=1.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0):
    return P0 + [dx, y, z], rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@pytest.mark.parametrize('args', [dict(), dict(y=0.02, z=-0.01), dict(pitch=-0.004, yaw=0.003),
                                  dict(dx=2.0, y=-0.01, pitch=0.003, roll=0.01),
                                  dict(dx=0.2, z=0.03, yaw=-0.006)])
def test_tail_gaps_equal_the_distance_measured_in_the_shield_frame_and_by_sampling(args):
    position, rotation = pose(**args)
    gaps = tail_gaps(MACHINE, position, rotation)
    np.testing.assert_allclose(gaps, reference_gaps(position, rotation), atol=1e-12)
    np.testing.assert_allclose(gaps, brute_force_gaps(position, rotation), atol=1e-8)
    single = solve(MACHINE, position, rotation)
    batch = solve(MACHINE, np.stack([position, position]), np.stack([rotation, rotation]))
    np.testing.assert_allclose(single.tail_gaps, gaps, atol=1e-12)
    np.testing.assert_allclose(batch.tail_gaps, [gaps, gaps], atol=1e-12)


def test_centred_shield_has_the_nominal_gap_all_round():
    position, rotation = pose()
    np.testing.assert_allclose(tail_gaps(MACHINE, position, rotation), R_S - RHO, atol=1e-12)
    assert MACHINE.tail_clearance.nominal_gap_m == pytest.approx(0.07)


def test_shield_moved_up_closes_the_gap_at_the_bottom_and_opens_it_at_the_top():
    # The skin surrounds the rings: lifted, its bottom comes down onto the ring's bottom.
    position, rotation = pose(z=0.01)
    gaps = tail_gaps(MACHINE, position, rotation)
    top, bottom = 0, 13                               # clock 0 and 173.3 deg
    assert gaps[top] == pytest.approx(0.07 + 0.01, abs=1e-9)
    assert gaps[bottom] < 0.0601 and np.argmin(gaps) in (13, 14)
    # Moved left (+y): the smallest gap is on the right, at cylinder 21 (266.7 deg).
    assert np.argmin(tail_gaps(MACHINE, *pose(y=0.01))) == 20


def test_nose_up_lowers_the_tail_and_closes_the_gap_at_the_top():
    # Negative pitch raises the nose (docs/conventions.md); the tail end 6.2 m behind goes down
    # and its skin's top comes down onto the ring's top.
    position, rotation = pose(pitch=-0.003)
    gaps = tail_gaps(MACHINE, position, rotation)
    assert np.argmin(gaps) == 0                       # cylinder 1, 12 o'clock
    assert gaps.min() == pytest.approx(0.07 - 6.2 * math.sin(0.003), abs=2e-4)
    assert gaps[13] > 0.07                            # more room at the bottom
    # The ring face (x = 0) is 3.6 m behind B, the tail end 6.2 m: the tail station decides.
    face = reference_gaps(position, rotation, tail=0.0)
    assert face.min() == pytest.approx(0.07 - position[0] * 0.003, abs=1e-4)
    assert face.min() > gaps.min() + 0.007


def test_solve_reports_tail_gaps_in_to_dict_and_checks_the_limit():
    position, rotation = pose(pitch=-0.01)             # tail end 62 mm low: 8 mm at the top
    sol = solve(MACHINE, position, rotation)
    assert sol.feasible is False
    assert {v.limit for v in sol.violations} == {'tail_gap'}
    top = sol.violations[0]
    assert top.cylinder == 1 and top.bound == 0.02
    assert top.value == pytest.approx(sol.tail_gaps[0]) and top.value < 0.01
    assert 'cylinder 1: tail_gap' in str(top) and ' m ' in str(top)
    assert sorted(v.cylinder for v in sol.violations) == [
        i + 1 for i in np.flatnonzero(sol.tail_gaps < 0.02)]
    data = json.loads(json.dumps(sol.to_dict()))
    np.testing.assert_allclose(data['tail_gaps'], sol.tail_gaps, atol=0)
    assert any(v['limit'] == 'tail_gap' for v in data['violations'])
    # Turned back inside the limit, feasible again.
    assert solve(MACHINE, *pose(pitch=-0.002)).feasible


@pytest.mark.parametrize('beyond_m, feasible', [(5e-10, True), (1e-8, False)])
def test_tail_gap_limit_has_the_1nm_stroke_tolerance(beyond_m, feasible):
    # Shift down until the top gap is 0.02 m minus beyond_m.
    position, rotation = pose(z=-0.05 - beyond_m)
    assert tail_gaps(MACHINE, position, rotation)[0] == pytest.approx(0.02 - beyond_m, abs=1e-13)
    assert solve(MACHINE, position, rotation).feasible is feasible
    batch = solve(MACHINE, np.stack([position, P0 + [1.0, 0, 0]]), rotation)
    assert batch.feasible.tolist() == [feasible, True]


def test_disabled_limit_still_computes_the_gaps_and_no_data_gives_nan():
    off = default_machine()                           # the default file: limit off (0)
    assert off.tail_clearance.min_gap_m is None
    assert off.tail_clearance == TailClearance(6.56, 0.06, 6.2, 6.3, None, 1.8)
    position, rotation = pose(pitch=-0.02)            # the tail would cut into the rings
    sol = solve(off, position, rotation)
    assert sol.tail_gaps.min() < 0 and not [v for v in sol.violations if v.limit == 'tail_gap']
    bare = Machine.uniform(27, 2.99, 2.6, 0.0, 2.15)
    sol = solve(bare, position, rotation)
    assert np.isnan(sol.tail_gaps).all() and np.isnan(tail_gaps(bare, position, rotation)).all()
    assert np.isnan(solve(bare, np.stack([position] * 2), rotation).tail_gaps).all()
    assert not [v for v in sol.violations if v.limit == 'tail_gap']


def test_without_the_limit_a_batch_computes_the_gaps_on_access_the_same():
    # The batch path leaves the gap rows out when no limit needs them (docs/rings.md).
    off = default_machine()
    rng = np.random.default_rng(4)
    position = P0 + np.column_stack([rng.uniform(0, 2, 6), rng.normal(0, 0.02, (6, 2))])
    rotation = np.stack([rot_z(a) @ rot_y(b) for a, b in rng.normal(0, 0.004, (6, 2))])
    batch = solve(off, position.reshape(2, 3, 3), rotation.reshape(2, 3, 3, 3))
    assert batch.tail_gaps.shape == (2, 3, 27)
    for k in range(6):
        want = reference_gaps(position[k], rotation[k])
        np.testing.assert_allclose(batch.tail_gaps.reshape(6, 27)[k], want, atol=1e-12)
        np.testing.assert_allclose(solve(off, position[k], rotation[k]).tail_gaps, want,
                                   atol=1e-12)
    nan = solve(off, np.stack([P0, [math.nan, 0, 0]]), np.eye(3))
    assert np.isnan(nan.tail_gaps[1]).all() and np.isfinite(nan.tail_gaps[0]).all()
    assert {v.limit for v in nan.violations if v.sample == 1} >= {'tail_gap', 'input'}
    assert not [v for v in nan.violations if v.sample == 0]


def test_tail_gaps_take_any_batch_shape_and_quaternions():
    rng = np.random.default_rng(8)
    position = P0 + np.stack([rng.uniform(0, 2, (4, 5)), rng.normal(0, 0.01, (4, 5)),
                              rng.normal(0, 0.01, (4, 5))], axis=-1)
    rotation = np.stack([rot_z(a) @ rot_y(b) for a, b in rng.normal(0, 0.003, (5, 2))])
    gaps = tail_gaps(MACHINE, position, rotation)     # (4, 5) poses, rotations broadcast
    assert gaps.shape == (4, 5, 27)
    for i, j in ((0, 0), (3, 4), (2, 1)):
        np.testing.assert_allclose(gaps[i, j], reference_gaps(position[i, j], rotation[j]),
                                   atol=1e-12)
    np.testing.assert_allclose(tail_gaps(MACHINE, P0, [0.0, 0.0, 0.0, 1.0]), 0.07, atol=1e-12)
    with np.errstate(all='raise'):
        bad = tail_gaps(MACHINE, [math.nan, 0, 0], np.eye(3))
    assert np.isnan(bad).all()


def test_explicit_layout_uses_each_ring_points_clock_angle():
    angles = np.array([10.0, 100.0, 170.0, 260.0, 300.0])
    radius = np.array([2.5, 2.7, 2.9, 2.6, 2.8])
    b = np.radians(angles)
    ring = np.stack([np.zeros(5), radius * np.sin(b), radius * np.cos(b)], axis=1)
    tail = TailClearance(6.56, 0.06, 5.0, 6.3, min_gap_m=0.01)
    machine = Machine(ring, ring, 2.6, 0.0, 2.15, tail_clearance=tail)
    position, rotation = np.array([3.5, 0.01, -0.02]), rot_y(0.002) @ rot_z(-0.003)
    np.testing.assert_allclose(tail_gaps(machine, position, rotation),
                               reference_gaps(position, rotation, angles, tail=5.0), atol=1e-12)
    np.testing.assert_allclose(solve(machine, position, rotation).tail_gaps,
                               reference_gaps(position, rotation, angles, tail=5.0), atol=1e-12)


@pytest.mark.parametrize('kwargs, parameter', [
    (dict(ring_outer_diameter_m=6.44), 'ring.outer_diameter_m'),    # = 2 R_s: no gap
    (dict(ring_outer_diameter_m=7.0), 'ring.outer_diameter_m'),
    (dict(shell_thickness_m=3.28), 'geometry.shell_thickness_m'),   # = D/2
    (dict(shell_thickness_m=-0.01), 'geometry.shell_thickness_m'),
    (dict(shield_diameter_m=0.0), 'geometry.shield_diameter_m'),
    (dict(shield_diameter_m=math.nan), 'geometry.shield_diameter_m'),
    (dict(tail_length_m=-1.0), 'geometry.tail_length_m'),
    (dict(tail_length_m=math.inf), 'geometry.tail_length_m'),
    (dict(min_gap_m=0.07), 'limits.min_tail_gap_m'),               # = the nominal gap
    (dict(min_gap_m=-0.01), 'limits.min_tail_gap_m'),
    (dict(front_length_m=-1.8), 'geometry.front_length_m'),
])
def test_a_non_physical_tail_clearance_is_refused_naming_the_parameter(kwargs, parameter):
    values = dict(shield_diameter_m=6.56, shell_thickness_m=0.06, tail_length_m=6.2,
                  ring_outer_diameter_m=6.3, min_gap_m=0.02, front_length_m=1.8)
    values.update(kwargs)
    with pytest.raises(ConfigError) as info:
        TailClearance(**values)
    assert info.value.parameter == parameter and parameter in str(info.value)


def test_configuration_reads_the_new_parameters():
    machine = machine_from_parameters({'geometry.shield_diameter_m': 6.8,
                                       'geometry.shell_thickness_m': 0.05,
                                       'geometry.tail_length_m': 5.0,
                                       'ring.outer_diameter_m': 6.4,
                                       'limits.min_tail_gap_m': 0.03})
    tail = machine.tail_clearance
    assert (tail.shield_inner_radius_m, tail.tail_length_m, tail.ring_outer_radius_m,
            tail.min_gap_m) == (pytest.approx(3.35), 5.0, 3.2, 0.03)
    with pytest.raises(ConfigError, match='fits inside the shield skin') as info:
        machine_from_parameters({'ring.outer_diameter_m': 6.5})
    assert info.value.parameter == 'ring.outer_diameter_m'
    with pytest.raises(ConfigError) as info:
        machine_from_parameters({'limits.min_tail_gap_m': 0.08})
    assert info.value.parameter == 'limits.min_tail_gap_m'


def test_renumbered_machine_keeps_the_tail_data_and_its_gaps():
    order = np.roll(np.arange(27), 5)
    position, rotation = pose(y=0.01, pitch=0.002)
    machine = MACHINE.renumbered(order)
    assert machine.tail_clearance == MACHINE.tail_clearance
    np.testing.assert_allclose(tail_gaps(machine, position, rotation),
                               tail_gaps(MACHINE, position, rotation)[order], atol=1e-15)


def test_workspace_envelope_stops_at_the_tail_gap_where_the_gap_is_the_minimum():
    env = workspace_envelope(MACHINE, 1.0, directions=8, max_angle_rad=math.radians(5))
    assert set(env.limits) == {'tail_gap'}
    # About (0.07 - 0.02) / 6.2 rad: the tail end swings 6.2 m behind the origin.
    assert np.all(np.abs(env.radius_rad - 0.05 / 6.2) < 0.05 * 0.05 / 6.2)
    x = env.axial_position_m[0]
    rotation = rot_y(env.pitch_rad[0]) @ rot_z(0.0)
    gaps = tail_gaps(MACHINE, [x, 0.0, 0.0], rotation)
    assert gaps.min() == pytest.approx(0.02, abs=1e-6)
    # The slack column is the tail gap's and it is zero on the boundary.
    sol = solve(MACHINE, [x, 0.0, 0.0], rotation)
    slacks, cylinders = limit_slacks(sol)
    k = LIMIT_NAMES.index('tail_gap')
    assert slacks[k] == pytest.approx(0.0, abs=1e-4) and slacks.argmin() == k
    assert cylinders[k] - 1 == int(np.argmin(gaps))


@settings(max_examples=60, deadline=None)
@given(dx=st.floats(0.0, 2.15), y=st.floats(-0.06, 0.06), z=st.floats(-0.06, 0.06),
       roll=st.floats(-0.05, 0.05), pitch=st.floats(-0.02, 0.02), yaw=st.floats(-0.02, 0.02))
def test_property_gaps_match_the_shield_frame_reference_on_both_paths(dx, y, z, roll, pitch,
                                                                      yaw):
    position, rotation = pose(dx, y, z, roll, pitch, yaw)
    want = reference_gaps(position, rotation)
    single = solve(MACHINE, position, rotation)
    batch = solve(MACHINE, np.stack([position, P0]), np.stack([rotation, np.eye(3)]))
    np.testing.assert_allclose(single.tail_gaps, want, atol=1e-12)
    np.testing.assert_allclose(batch.tail_gaps[0], want, atol=1e-12)
    broken = want < 0.02 - 1e-9
    assert single.feasible == batch.feasible[0]
    flagged = {v.cylinder - 1 for v in single.violations if v.limit == 'tail_gap'}
    assert flagged == set(np.flatnonzero(broken).tolist())
