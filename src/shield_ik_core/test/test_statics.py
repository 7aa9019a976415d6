"""Statics: the wrench J^T f against r x F, and the ring-build hold check against hand cases.

The hand cases use the uniform layout at zero attitude with the shield on the ring axis, where
every cylinder is exactly parallel to the axis (u_i = x): the axial force is the sum of the
forces, the pitch moment sum f_i z_i and the yaw moment -sum f_i y_i, with (y_i, z_i) the
shield point. For a release set that is symmetric about the vertical plane the yaw balance comes
free (mirror and average any solution), and the largest pitch-balanced force is a fractional
knapsack (:func:`largest_pitch_balanced`): every cylinder on the side with the smaller total
moment arm at max force, and on the other side the cylinders with the shortest arms first
until their moment matches. The general case (inclined cylinders) is checked against an
enumeration of the vertices of the LP's polytope (:func:`largest_by_vertices`).
"""

import dataclasses
import doctest
import math
import re

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

import shield_ik_core.statics
from shield_ik_core import (ConfigError, default_machine, hold_check,
                            hold_settings_from_parameters, HoldSettings, load_parameters, Machine, machine_from_parameters,
                            MACHINE_PARAMETERS, matrix_from_euler_zyx, shield_wrench, solve)
from shield_ik_core.config import default_config_path

F_MAX = 1.33e6
HOLD = 6.76e6
MACHINE = default_machine()
# Group A of the paper's machine: the 90-degree sector centred on top.
TOP_SECTOR = [1, 2, 3, 4, 25, 26, 27]


def parallel_pose(machine, advance=1.5):
    return machine.retracted_position() + [advance, 0.0, 0.0], np.eye(3)


def independent_wrench(machine, position, rotation, forces):
    """Sum of F_i = f_i u_i and of r_i x F_i, r_i = R B_i, from the points themselves."""
    r = machine.shield_points @ rotation.T                      # R B_i, (n, 3)
    d = np.asarray(position) + r - machine.ring_points           # ring point -> shield point
    u = d / np.linalg.norm(d, axis=1)[:, None]
    f = np.asarray(forces)[:, None] * u
    return np.concatenate([f.sum(axis=0), np.cross(r, f).sum(axis=0)])


def largest_pitch_balanced(machine, engaged, f_max):
    """Largest axial force with zero pitch moment, parallel cylinders (see the module doc)."""
    arms = machine.shield_points[np.asarray(engaged) - 1, 2]
    zero = int(np.count_nonzero(np.abs(arms) < 1e-12))
    up = sorted(a for a in arms if a >= 1e-12)
    down = sorted(-a for a in arms if a <= -1e-12)
    if sum(up) > sum(down):
        up, down = down, up
    budget, total = sum(up), zero + len(up)
    for a in down:
        take = min(1.0, budget / a)
        total += take
        budget -= take * a
        if take < 1.0:
            break
    return total * f_max


def greedy_at_max(machine, engaged):
    """The engaged cylinders at max force in the knapsack optimum (parallel cylinders)."""
    arms = {i: machine.shield_points[i - 1, 2] for i in engaged}
    up = [i for i in engaged if arms[i] > 0]
    down = [i for i in engaged if arms[i] < 0]
    if sum(arms[i] for i in up) > -sum(arms[i] for i in down):
        up, down = down, up
    budget = sum(abs(arms[i]) for i in up)
    at_max = list(up)
    for i in sorted(down, key=lambda i: abs(arms[i])):
        if abs(arms[i]) > budget:
            break
        budget -= abs(arms[i])
        at_max.append(i)
    return sorted(at_max)


def largest_by_vertices(machine, position, rotation, engaged):
    """max sum x_k u_kx s.t. pitch = yaw = 0, 0 <= x <= 1: the best vertex, by enumeration.

    Returns the optimum and the cylinders at 1 in it.

    A vertex has at most two components strictly inside (0, 1) (two equality constraints):
    fix the others at 0 or 1 and solve the 2x2 system for the remaining two.
    """
    r = machine.shield_points @ rotation.T
    d = position + r - machine.ring_points
    u = d / np.linalg.norm(d, axis=1)[:, None]
    moment = np.cross(r, u)[:, 1:]                 # pitch, yaw arms, (n, 2)
    idx = np.asarray(engaged) - 1
    u_x, arm = u[idx, 0], moment[idx]
    m = len(idx)
    best, best_x = 0.0, np.zeros(m)
    for j in range(m):
        for k in range(j + 1, m):
            rest = [q for q in range(m) if q not in (j, k)]
            basis = np.column_stack([arm[j], arm[k]])
            if abs(np.linalg.det(basis)) < 1e-12:
                continue
            for bits in range(2 ** len(rest)):
                x = np.zeros(m)
                for b, q in enumerate(rest):
                    x[q] = (bits >> b) & 1
                x[[j, k]] = np.linalg.solve(basis, -arm[rest].T @ x[rest])
                if np.all(x >= -1e-12) and np.all(x <= 1 + 1e-12) and u_x @ x > best:
                    best, best_x = float(u_x @ x), x
    return best, [engaged[q] for q in range(m) if best_x[q] > 1 - 1e-9]


def numbers_in(text):
    """Cylinder numbers named in a binding text such as 'cylinders 3-12, 17 at max force'."""
    listed = re.match(r'cylinders? ([\d, -]+) at max force', text).group(1)
    out = []
    for part in listed.split(','):
        lo, _, hi = part.strip().partition('-')
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


# --------------------------------------------------------------------------- wrench
def test_wrench_equals_independent_sum_of_r_cross_f():
    rng = np.random.default_rng(7)
    rotation = matrix_from_euler_zyx(0.02, -0.015, 0.01)
    position = MACHINE.retracted_position() + [1.1, 0.04, -0.03]
    forces = rng.uniform(0.0, F_MAX, MACHINE.cylinder_count)
    wrench = shield_wrench(solve(MACHINE, position, rotation).jacobian, forces)
    expected = independent_wrench(MACHINE, position, rotation, forces)
    np.testing.assert_allclose(wrench[:3], expected[:3], rtol=0, atol=1e-9 * F_MAX)
    np.testing.assert_allclose(wrench[3:], expected[3:], rtol=0, atol=1e-9 * F_MAX * 3)
    # The inclined cylinders give lateral force and roll moment too: the check is not trivial.
    assert abs(wrench[1]) > 1e3 and abs(wrench[3]) > 1e3


def test_wrench_batches_like_the_jacobian():
    rng = np.random.default_rng(3)
    positions = MACHINE.retracted_position() + rng.uniform(-0.05, 0.05, (4, 3)) + [1, 0, 0]
    rotations = np.array([matrix_from_euler_zyx(*rng.uniform(-0.01, 0.01, 3)) for _ in range(4)])
    forces = rng.uniform(0.0, F_MAX, (4, MACHINE.cylinder_count))
    wrench = shield_wrench(solve(MACHINE, positions, rotations).jacobian, forces)
    assert wrench.shape == (4, 6)
    for k in range(4):
        np.testing.assert_allclose(
            wrench[k], independent_wrench(MACHINE, positions[k], rotations[k], forces[k]),
            rtol=0, atol=1e-8 * F_MAX)


@pytest.mark.parametrize('jacobian_shape, forces_shape, message', [
    ((27, 5), (27,), r'jacobian has shape \(27, 5\): expected \(n, 6\)'),
    ((27,), (27,), r'jacobian has shape \(27,\)'),
    ((27, 6), (26,), r'forces has shape \(26,\): expected \(27,\)'),
    ((3, 27, 6), (2, 27), 'do not broadcast'),
])
def test_wrench_refuses_mismatched_shapes(jacobian_shape, forces_shape, message):
    with pytest.raises(ValueError, match=message):
        shield_wrench(np.zeros(jacobian_shape), np.zeros(forces_shape))


# --------------------------------------------------------------------------- hand cases
def test_all_engaged_at_the_symmetric_pose_hold_n_times_max_with_equal_forces():
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, [], HOLD, F_MAX, min_engaged=12)
    assert check.feasible and check.reason == ''
    assert check.largest_force_n == pytest.approx(27 * F_MAX, rel=1e-9)
    # Min-max: the largest force is at least HOLD / 27, with equality only if all are equal.
    np.testing.assert_allclose(check.forces, HOLD / 27, rtol=1e-7)
    assert check.binding.startswith('every engaged cylinder (27) at max force')
    assert check.engaged == tuple(range(1, 28)) and check.required_force_n == HOLD


def test_symmetric_top_and_bottom_release_stays_balanced():
    # 24 cylinders every 15 deg: top (1, 2, 24) and bottom (12, 13, 14) mirror each other.
    machine = Machine.uniform(24, 2.99, 2.6, 0.0, 2.15)
    position, rotation = parallel_pose(machine)
    check = hold_check(machine, position, rotation, [1, 2, 24, 12, 13, 14], HOLD, F_MAX)
    assert check.feasible
    assert check.largest_force_n == pytest.approx(18 * F_MAX, rel=1e-9)
    assert check.largest_force_n == pytest.approx(
        largest_pitch_balanced(machine, check.engaged, F_MAX), rel=1e-9)
    engaged = np.asarray(check.engaged) - 1
    np.testing.assert_allclose(check.forces[engaged], HOLD / 18, rtol=1e-7)
    assert np.all(check.forces[[0, 1, 23, 11, 12, 13]] == 0.0)


@pytest.mark.parametrize('released', [[1, 2, 27], TOP_SECTOR], ids=['top-3', 'top-sector'])
def test_top_release_largest_force_is_the_pitch_knapsack(released):
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, released, HOLD, F_MAX)
    expected = largest_pitch_balanced(MACHINE, check.engaged, F_MAX)
    assert check.largest_force_n == pytest.approx(expected, rel=1e-9)
    assert check.largest_force_n < (27 - len(released)) * F_MAX * 0.999   # load had to shift
    # The binding cylinders: the short-armed side in full, then the other side's shortest arms.
    assert numbers_in(check.binding) == greedy_at_max(MACHINE, check.engaged)
    assert check.feasible
    # Min-max: a distribution with largest force t, divided by t, is balanced within [0, 1],
    # so t >= f_max HOLD / largest; the check's distribution reaches that bound.
    assert check.forces.max() == pytest.approx(F_MAX * HOLD / expected, rel=1e-9)
    assert check.forces.sum() == pytest.approx(HOLD, rel=1e-9)


def test_top_sector_release_numbers_by_hand():
    # Engaged above the axis: 53.3, 66.7, 80.0 deg each side, arms (cos) 2 x 1.1669 R0 in all.
    # Below, shortest first: 93.3, 106.7, 120.0 deg (2 x 0.8449 R0) in full, then the pair at
    # 133.3 deg (2 x 0.6862 R0) for the rest: (2.3338 - 1.6899) / 1.3725 = 0.4691 of it each.
    beta = np.radians(np.arange(27) * 360 / 27)
    up = np.cos(beta[[4, 5, 6]]).sum() * 2
    full = -np.cos(beta[[7, 8, 9]]).sum() * 2
    pair = -np.cos(beta[10]) * 2
    expected = (12 + (up - full) / pair * 2) * F_MAX
    assert expected / F_MAX == pytest.approx(12 + 2 * 0.4691, abs=1e-4)
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, TOP_SECTOR, HOLD, F_MAX)
    assert check.largest_force_n == pytest.approx(expected, rel=1e-9)


def test_force_beyond_the_largest_is_refused_naming_limits_and_cylinders():
    position, rotation = parallel_pose(MACHINE)
    largest = hold_check(MACHINE, position, rotation, TOP_SECTOR, 0.0, F_MAX).largest_force_n
    just_in = hold_check(MACHINE, position, rotation, TOP_SECTOR, largest * (1 - 1e-6), F_MAX)
    assert just_in.feasible
    out = hold_check(MACHINE, position, rotation, TOP_SECTOR, largest * 1.01, F_MAX)
    assert not out.feasible and out.forces is None
    assert out.reason.startswith('hold check: engaged cylinders can hold at most 17.2 MN along '
                                 'the ring axis without pitch/yaw moment, 17.4 MN required '
                                 '(ring_build.hold_force_n); cylinders 5-10, 19-24 at max '
                                 'force (thrust.max_cylinder_force_n = 1.33 MN)')


def test_close_forces_are_shown_with_enough_digits_to_differ():
    position, rotation = parallel_pose(MACHINE)
    largest = hold_check(MACHINE, position, rotation, TOP_SECTOR, 0.0, F_MAX).largest_force_n
    out = hold_check(MACHINE, position, rotation, TOP_SECTOR, largest * (1 + 1e-5), F_MAX)
    at_most, required = re.findall(r'([\d.]+) MN', out.reason)[:2]
    assert at_most != required


@pytest.mark.parametrize('released', [list(range(1, 15)), [1] + list(range(14, 28))],
                         ids=['left-half', 'right-half'])
def test_half_released_has_no_moment_balance(released):
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, released, HOLD, F_MAX)
    assert not check.feasible and check.forces is None
    assert check.largest_force_n == 0.0
    assert check.binding == ('no moment balance: the engaged cylinders cannot push without '
                             'pitch or yaw moment (as when all are on one side of the shield '
                             'axis)')
    assert check.reason.startswith('hold check: no moment balance')
    assert '6.76 MN required (ring_build.hold_force_n)' in check.reason


def test_too_few_engaged_is_refused_even_when_the_force_holds():
    position, rotation = parallel_pose(MACHINE)
    released = list(range(1, 6)) + list(range(12, 18)) + list(range(24, 28))   # 6-11, 18-23
    check = hold_check(MACHINE, position, rotation, released, 1e6, F_MAX, min_engaged=13)
    assert not check.feasible and check.forces is None
    assert check.reason == 'hold check: only 12 engaged, ring_build.min_engaged = 13'
    assert check.largest_force_n > 1e6
    assert hold_check(MACHINE, position, rotation, released, 1e6, F_MAX, min_engaged=12).feasible


def test_both_failures_are_named():
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, list(range(1, 15)), HOLD, F_MAX,
                       min_engaged=14)
    assert check.reason.startswith('hold check: only 13 engaged, ring_build.min_engaged = 14; '
                                   'no moment balance')


def test_nothing_to_hold_is_feasible_with_zero_forces():
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, list(range(1, 15)), 0.0, F_MAX)
    assert check.feasible and np.all(check.forces == 0.0)
    assert not check.forces.flags.writeable


def test_inclined_cylinders_largest_force_matches_vertex_enumeration():
    machine = Machine.uniform(6, 1.0, 1.2, 0.0, 2.0)
    position = machine.retracted_position() + [0.6, 0.12, -0.08]
    rotation = matrix_from_euler_zyx(0.05, 0.03, -0.02)
    for released in ([], [1], [3], [2, 5], [1, 2]):
        check = hold_check(machine, position, rotation, released, 0.0, F_MAX)
        best, at_max = largest_by_vertices(machine, position, rotation, check.engaged)
        assert check.largest_force_n == pytest.approx(F_MAX * best, rel=1e-8, abs=1e-6), released
        if 0 < len(at_max) < len(check.engaged):
            assert numbers_in(check.binding) == at_max, released
    # Cylinders 3 and 6 are opposite: parallel, they balance each other; inclined, they do not.
    assert hold_check(machine, *parallel_pose(machine), [1, 2, 4, 5], 0.0,
                      F_MAX).largest_force_n == pytest.approx(2 * F_MAX, rel=1e-9)
    assert hold_check(machine, position, rotation, [1, 2, 4, 5], 0.0, F_MAX).largest_force_n == 0
    # Not parallel: the largest force of all six is below 6 f_max but not by much.
    all_six = hold_check(machine, position, rotation, [], 0.0, F_MAX).largest_force_n
    assert 5.5 * F_MAX < all_six < 6 * F_MAX * (1 - 1e-6)


# --------------------------------------------------------------------------- property
@settings(max_examples=30, deadline=None)
@given(advance=st.floats(0.1, 2.0), lateral=st.tuples(st.floats(-0.03, 0.03),
                                                       st.floats(-0.03, 0.03)),
       angles=st.tuples(*[st.floats(-0.01, 0.01)] * 3),
       released=st.sets(st.integers(1, 27), max_size=20),
       hold=st.one_of(st.just(0.0), st.floats(1.0, 36e6)), min_engaged=st.integers(0, 20))
def test_feasible_forces_meet_every_constraint(advance, lateral, angles, released, hold,
                                               min_engaged):
    position = MACHINE.retracted_position() + [advance, *lateral]
    rotation = matrix_from_euler_zyx(*angles)
    check = hold_check(MACHINE, position, rotation, sorted(released), hold, F_MAX, min_engaged)
    assert set(check.engaged) == set(range(1, 28)) - released
    if check.feasible:
        assert check.reason == ''
        assert len(check.engaged) >= min_engaged
        assert check.largest_force_n >= hold * (1 - 1e-9)
        f = check.forces
        assert np.all(f >= 0.0) and np.all(f <= F_MAX)
        assert all(f[i - 1] == 0.0 for i in released)
        wrench = independent_wrench(MACHINE, position, rotation, f)
        assert wrench[0] == pytest.approx(hold, abs=1e-6 * F_MAX)
        assert np.all(np.abs(wrench[4:]) <= 1e-6 * F_MAX * 2.99)
        if hold > 0:      # min-max: no distribution has a smaller largest force (see above)
            assert f.max() <= F_MAX * hold / check.largest_force_n * (1 + 1e-9)
    else:
        assert check.forces is None and check.reason.startswith('hold check: ')
        assert len(check.engaged) < min_engaged or check.largest_force_n < hold
    # The largest force is attainable, and it is the largest.
    if check.largest_force_n > 0:
        at = hold_check(MACHINE, position, rotation, sorted(released), check.largest_force_n,
                        F_MAX)
        assert at.feasible
        wrench = independent_wrench(MACHINE, position, rotation, at.forces)
        assert wrench[0] == pytest.approx(check.largest_force_n, abs=1e-6 * F_MAX)
    beyond = hold_check(MACHINE, position, rotation, sorted(released),
                        check.largest_force_n * (1 + 1e-6) + 1.0, F_MAX)
    assert not beyond.feasible


# --------------------------------------------------------------------------- refusals
@pytest.mark.parametrize('released, message', [
    ([1, 2, 2], r'released: cylinder 2 given more than once'),
    ([3, 3, 4, 4], r'cylinders 3, 4 given more than once'),
    ([0, 5], r'unknown cylinder number 0 \(the machine has cylinders 1..27\)'),
    ([28, -1], r'unknown cylinder numbers -1, 28'),
    ([28, 1, 1], r'unknown cylinder number 28 .*; cylinder 1 given more than once'),
    ([1.5], r"1.5 not a cylinder number: expected 1-based integers 1..27"),
    ([True], r'True not a cylinder number'),
    (['3'], r"'3' not a cylinder number"),
    ('1,2', r"released = '1,2': expected a sequence"),
    (5, r'released = 5: expected a sequence'),
])
def test_bad_released_lists_are_refused_naming_them(released, message):
    position, rotation = parallel_pose(MACHINE)
    with pytest.raises(ValueError, match=message):
        hold_check(MACHINE, position, rotation, released, HOLD, F_MAX)


def test_numpy_integers_are_cylinder_numbers():
    position, rotation = parallel_pose(MACHINE)
    check = hold_check(MACHINE, position, rotation, np.array([1, 2, 27]), HOLD, F_MAX)
    assert check.engaged == tuple(range(3, 27))


@pytest.mark.parametrize('kwargs, message', [
    ({'hold_force_n': -1.0}, r'hold_force_n = -1.0: expected a finite number >= 0'),
    ({'hold_force_n': math.nan}, r'hold_force_n = nan'),
    ({'max_force_n': 0.0}, r'max_force_n = 0.0: expected a finite number > 0'),
    ({'max_force_n': math.inf}, r'max_force_n = inf'),
    ({'min_engaged': -1}, r'min_engaged = -1: expected an integer >= 0'),
    ({'min_engaged': 2.0}, r'min_engaged = 2.0'),
])
def test_bad_settings_are_refused_naming_them(kwargs, message):
    position, rotation = parallel_pose(MACHINE)
    args = {'hold_force_n': HOLD, 'max_force_n': F_MAX, 'min_engaged': 0, **kwargs}
    with pytest.raises(ValueError, match=message):
        hold_check(MACHINE, position, rotation, [], **args)


def test_bad_poses_are_refused():
    position, rotation = parallel_pose(MACHINE)
    with pytest.raises(ValueError, match=r'position has shape \(2, 3\): expected \(3,\)'):
        hold_check(MACHINE, np.stack([position, position]), rotation, [], HOLD, F_MAX)
    with pytest.raises(ValueError, match='non-finite Jacobian'):
        hold_check(MACHINE, [np.nan, 0.0, 0.0], rotation, [], HOLD, F_MAX)


# --------------------------------------------------------------------------- configuration
def test_default_settings_are_the_stated_assumptions():
    params = load_parameters(default_config_path())
    s = hold_settings_from_parameters(params, machine_from_parameters(params))
    assert s.max_force_n == pytest.approx(math.pi * 0.11 ** 2 * 35e6, rel=1e-3)   # 35 MPa
    assert s.hold_force_n == pytest.approx(0.2e6 * math.pi * 3.28 ** 2, rel=1e-3)  # 0.2 MPa
    assert s.min_engaged == 12
    check = hold_check(MACHINE, *parallel_pose(MACHINE), [], **dataclasses.asdict(s))
    assert check.feasible


@pytest.mark.parametrize('key', ['max_cylinder_force_n', 'hold_force_n', 'min_engaged',
                                 'retract_speed_m_s', 'approach_speed_m_s', 'clearance_m'])
def test_default_file_marks_the_force_and_ring_build_values_as_assumption(key):
    with open(default_config_path(), encoding='utf-8') as f:
        lines = [line for line in f if re.match(rf'\s*{key}\s*:', line)]
    assert len(lines) == 1 and 'ASSUMPTION' in lines[0]


def defaults(**overrides):
    params = {name: spec.default for name, spec in MACHINE_PARAMETERS.items()}
    params.update(overrides)
    return params


@pytest.mark.parametrize('overrides, parameter, expected', [
    ({'thrust.max_cylinder_force_n': 0.0}, 'thrust.max_cylinder_force_n', r'number in \[1000'),
    ({'thrust.max_cylinder_force_n': 'big'}, 'thrust.max_cylinder_force_n', 'number'),
    ({'ring_build.hold_force_n': -5.0}, 'ring_build.hold_force_n', r'number in \[0, 1e\+10\]'),
    ({'ring_build.min_engaged': 2.5}, 'ring_build.min_engaged', 'integer'),
    ({'ring_build.min_engaged': 28}, 'ring_build.min_engaged', 'at most the 27 cylinders'),
    ({'ring_build.hold_force_n': 36e6}, 'ring_build.hold_force_n',
     r'at most 27 x thrust.max_cylinder_force_n = 3.591e\+07 N'),
])
def test_bad_hold_parameters_are_refused_naming_them(overrides, parameter, expected):
    params = defaults(**overrides)
    with pytest.raises(ConfigError) as info:
        hold_settings_from_parameters(params, MACHINE)
    assert info.value.parameter == parameter
    assert re.search(expected, str(info.value)), str(info.value)


def test_hold_settings_without_a_machine_skip_the_cross_checks():
    s = hold_settings_from_parameters(defaults(**{'ring_build.min_engaged': 28}))
    assert s == HoldSettings(hold_force_n=6.76e6, max_force_n=1.33e6, min_engaged=28)


@pytest.mark.parametrize('name', ['thrust.max_force_n', 'ring_build.hold_force',
                                  'ring_build.clearance'])
def test_unknown_thrust_or_ring_build_names_are_refused(name):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(defaults(**{name: 1.0}))
    assert info.value.parameter == name
    section = name.split('.')[0]
    assert f'a known {section} parameter' in str(info.value)


def test_the_docstring_examples_run():
    result = doctest.testmod(shield_ik_core.statics)
    assert result.attempted >= 4 and result.failed == 0


@pytest.mark.parametrize('name', sorted(n for n in MACHINE_PARAMETERS
                                        if n.startswith(('thrust.', 'ring_build.'))))
def test_a_machine_file_with_an_out_of_range_force_or_ring_build_value_is_refused(name):
    spec = MACHINE_PARAMETERS[name]
    beyond = spec.high + 1 if spec.is_integer else spec.high * 1.5 + 1.0
    with pytest.raises(ConfigError) as info:
        machine_from_parameters({name: beyond})
    assert info.value.parameter == name
    machine_from_parameters({name: spec.low})
