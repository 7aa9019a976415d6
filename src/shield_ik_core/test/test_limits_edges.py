"""Limits at their edges: tolerances, each limit alone on both batch paths, bad rotations.

The batch path has two feasibility checks: min/max over cylinders when every cylinder has the
same bounds ('uniform'), and per-cylinder comparisons otherwise. Each limit is broken alone on
both, so a check dropped from either one fails here.
"""

import math
import warnings

import numpy as np
import pytest

from core_reference import motion, rot_y, rot_z
from shield_ik_core import (default_machine, Machine, matrix_from_quaternion,
                            quaternion_from_matrix, rotation_exp, solve, strokes, TailClearance,
                            twist_from_poses)
from shield_ik_core.kinematics import LIMITS, RATE_TOLERANCE, Violation

N = 10


def machine(per_cylinder, **limits):
    """Ten cylinders, R0 = 2 m, closed 2 m, stroke 0..1 m; per-cylinder speed limits if asked.

    The per-cylinder machine has one cylinder with a higher speed limit, which is never
    reached here; it only makes the bounds differ between cylinders.
    """
    speed = np.full(N, 0.1)
    if per_cylinder:
        speed[6] = 0.2
    kwargs = dict(max_speed=speed, max_accel=0.02, max_sway_angle_deg=5.0,
                  max_condition_number=100.0)
    kwargs.update(limits)
    return Machine.uniform(N, 2.0, 2.0, 0.0, 1.0, **kwargs)


def batch_and_singles(m, position, rotation, *twist):
    """Solve the pose alone and in a batch next to a feasible pose (mid-stroke, at rest)."""
    rest = ([2.5, 0.0, 0.0], np.eye(3)) + tuple(np.zeros(3) for _ in twist)
    assert solve(m, rest[0], rest[1], **motion(*rest[2:])).feasible
    stack = [np.stack([np.asarray(x, float), np.asarray(r, float)])
             for x, r in zip((position, rotation) + twist, rest)]
    return (solve(m, stack[0], stack[1], **motion(*stack[2:])),
            solve(m, position, rotation, **motion(*twist)))


# (limits of the machine, pose) that break exactly one limit.
ONE_LIMIT = {
    # The steering condition number is sqrt(2) at zero attitude (the feasible pose next to it,
    # see test_feasibility) and 1.4188 at 0.08 rad pitch.
    'condition': (dict(max_condition_number=1.415), ([2.5, 0.0, 0.0], rot_y(0.08))),
    # Yaw plus a lateral shift: only some ring joints swing beyond 1.84 deg.
    'ring_sway': (dict(max_sway_angle_deg=1.84), ([2.5, 0.08, 0.0], rot_z(np.radians(2.0)))),
    # Only the shield joints swing beyond 2 deg.
    'shield_sway': (dict(max_sway_angle_deg=2.0), ([2.5, 0.03, 0.0], rot_z(np.radians(3.0)))),
    # A 4.4 m ring in a 4.5 m skin (nominal gap 0.05 m): lifted 0.04 m, 0.01 m at the bottom.
    'tail_gap': (dict(tail_clearance=TailClearance(4.6, 0.05, 4.0, 4.4, min_gap_m=0.02)),
                 ([2.5, 0.0, 0.04], np.eye(3))),
}


@pytest.mark.parametrize('per_cylinder', [False, True], ids=['uniform', 'per_cylinder'])
@pytest.mark.parametrize('limit', sorted(ONE_LIMIT))
def test_one_broken_limit_makes_the_batch_pose_infeasible(limit, per_cylinder):
    limits, (position, rotation) = ONE_LIMIT[limit]
    m = machine(per_cylinder, **limits)
    batch, single = batch_and_singles(m, position, rotation)
    assert single.feasible is False
    assert {v.limit for v in single.violations} == {limit}
    assert batch.feasible.tolist() == [False, True]
    assert {v.limit for v in batch.violations} == {limit}
    assert all(v.sample == 0 for v in batch.violations)


@pytest.mark.parametrize('per_cylinder', [False, True], ids=['uniform', 'per_cylinder'])
def test_both_batch_paths_are_exercised(per_cylinder):
    from shield_ik_core.kinematics import _tables
    assert _tables(machine(per_cylinder))['uniform'] is (not per_cylinder)


@pytest.mark.parametrize('per_cylinder', [False, True], ids=['uniform', 'per_cylinder'])
@pytest.mark.parametrize('beyond_m, feasible', [(5e-10, True), (1e-8, False), (1e-7, False)])
def test_stroke_beyond_max_by_more_than_the_1nm_tolerance_is_infeasible(per_cylinder, beyond_m,
                                                                         feasible):
    m = machine(per_cylinder)
    position = [2.0 + 1.0 + beyond_m, 0.0, 0.0]       # every stroke 1 m + beyond_m
    batch, single = batch_and_singles(m, position, np.eye(3))
    assert single.feasible is feasible
    assert batch.feasible.tolist() == [feasible, True]
    position = [2.0 - beyond_m, 0.0, 0.0]             # below stroke_min by as much
    batch, single = batch_and_singles(m, position, np.eye(3))
    assert single.feasible is feasible and batch.feasible.tolist() == [feasible, True]


@pytest.mark.parametrize('per_cylinder', [False, True], ids=['uniform', 'per_cylinder'])
@pytest.mark.parametrize('limit, twist_index', [('speed', 0), ('acceleration', 2)])
@pytest.mark.parametrize('relative, feasible', [(0.5 * RATE_TOLERANCE, True),
                                                (10 * RATE_TOLERANCE, False)])
def test_rates_have_a_relative_rounding_tolerance(per_cylinder, limit, twist_index, relative,
                                                  feasible):
    m = machine(per_cylinder)
    bound = 0.1 if limit == 'speed' else 0.02
    twist = [np.zeros(3), np.zeros(3), np.zeros(3)]
    twist[twist_index] = np.array([-bound * (1 + relative), 0.0, 0.0])
    batch, single = batch_and_singles(m, [2.5, 0.0, 0.0], np.eye(3), *twist)
    assert single.feasible is feasible
    assert batch.feasible.tolist() == [feasible, True]
    if not feasible:
        assert {v.limit for v in single.violations} == {limit}
        assert all(v.bound == -bound for v in single.violations)   # the nominal limit


def test_advance_at_the_speed_limit_derived_from_poses_is_feasible():
    m = default_machine()
    p0 = m.retracted_position() + [0.3, 0.0, 0.0]
    dt = 0.001                                        # poses at 1 kHz
    p1 = p0 + [0.1 * dt, 0.0, 0.0]                    # 0.1 m/s, the limit
    v, w = twist_from_poses(p0, np.eye(3), p1, np.eye(3), dt)
    assert v[0] > 0.1                                 # rounding puts it above the limit
    sol = solve(m, p1, np.eye(3), velocity=v, angular_velocity=w)
    assert sol.feasible, [str(x) for x in sol.violations]


@pytest.mark.parametrize('matrix, message', [
    (2.0 * np.eye(3), 'not orthonormal'),
    (5e-4 * np.eye(3), 'not orthonormal'),
    (np.diag([1.0, 1.0005, 1.0]), 'not orthonormal'),
    (np.diag([1.0, 1.0, -1.0]), 'reflection'),
    (-np.eye(3), 'reflection'),
    (np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.5, 1.0]]), 'not orthonormal'),
])
def test_rotation_matrix_that_is_not_a_rotation_is_refused(matrix, message):
    m = default_machine()
    p = m.retracted_position() + [0.5, 0.0, 0.0]
    with pytest.raises(ValueError, match=message):
        solve(m, p, matrix)
    with pytest.raises(ValueError, match=message):
        solve(m, np.stack([p, p]), np.stack([np.eye(3), matrix]))
    with pytest.raises(ValueError, match=message):
        strokes(m, p, matrix)


@pytest.mark.parametrize('error', [1e-12, 1e-9, 3e-7])
def test_rotation_matrix_within_the_tolerance_is_accepted(error):
    m = default_machine()
    p = m.retracted_position() + [0.5, 0.0, 0.0]
    rot = rotation_exp([0.01, -0.02, 0.03]) @ np.diag([1.0 + error, 1.0, 1.0 - error])
    single = solve(m, p, rot)
    batch = solve(m, np.stack([p, p]), np.stack([rot, rot]))
    np.testing.assert_allclose(batch.strokes[0], single.strokes, rtol=0, atol=1e-12)


def test_quaternion_from_matrix_has_non_negative_w_in_every_branch():
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(np.pi - 0.5, np.pi, 200)          # trace < 0: the non-w branches
    angles[:50] = rng.uniform(0.0, np.pi, 50)
    rot = rotation_exp(axes * angles[:, None])
    q = quaternion_from_matrix(rot)
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(matrix_from_quaternion(q), rot, atol=1e-12)
    # -q is the same rotation: it comes back with w >= 0 too.
    q_neg = quaternion_from_matrix(matrix_from_quaternion(-q))
    np.testing.assert_allclose(q_neg, q, atol=1e-12)


@pytest.mark.parametrize('position', [[0.0, 0.0, 0.0], [1e200, 0.0, 0.0], [1e160, 1e160, 0.0],
                                      [1e60, 0.0, 0.0]])
def test_degenerate_and_huge_poses_are_infeasible_without_warnings(position):
    m = default_machine()
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        single = solve(m, position, np.eye(3), velocity=[0.01, 0.0, 0.0])
        batch = solve(m, np.stack([position, position]), np.stack([np.eye(3)] * 2),
                      velocity=[0.01, 0.0, 0.0])
        for sol in (single, batch):
            assert not np.any(sol.feasible)
            assert sol.violations
            sol.ring_sway_deg, sol.shield_sway_deg, sol.group_mean_strokes
    assert batch.feasible.tolist() == [False, False]


def test_coincident_hinges_give_stroke_minus_closed_length():
    m = default_machine()
    sol = solve(m, [0.0, 0.0, 0.0], np.eye(3))      # every A_i = B_i: q = 0
    np.testing.assert_allclose(sol.strokes, -m.closed_lengths, atol=1e-12)
    assert {v.limit for v in sol.violations} >= {'stroke_min', 'condition'}


@pytest.mark.parametrize('bad', [math.nan, math.inf])
@pytest.mark.parametrize('where', [0, 1, 2, 3])
def test_non_finite_twist_lazy_fields_give_no_warnings(where, bad):
    m = default_machine()
    p = m.retracted_position() + [0.5, 0.0, 0.0]
    twist = [np.zeros(3) for _ in range(4)]
    twist[where] = np.array([bad, 0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        for sol in (solve(m, p, np.eye(3), **motion(*twist)),
                    solve(m, np.stack([p, p]), np.eye(3), **motion(*twist))):
            assert not np.any(sol.feasible)
            sol.group_mean_strokes, sol.group_mean_velocities
            sol.ring_sway_deg, sol.shield_sway_deg
            assert sol.violations


def test_empty_batch_is_refused_clearly():
    m = default_machine()
    with pytest.raises(ValueError, match='no poses'):
        solve(m, np.zeros((0, 3)), np.zeros((0, 3, 3)))


@pytest.mark.parametrize('value, bound, excess', [
    (math.nan, math.inf, math.inf), (math.nan, 0.1, math.inf), (math.inf, math.inf, math.inf),
    (math.inf, 1000.0, math.inf), (0.15, 0.1, 0.05), (-0.15, -0.1, 0.05),
])
def test_violation_excess_is_positive_or_inf_never_nan(value, bound, excess):
    v = Violation('speed', 1, value, bound)
    assert v.excess == pytest.approx(excess)
    assert 'nan' not in f'{v.excess:.3g}'


def _reference_violations(sol, inputs=None):
    """The plain loop over sample, cylinder and limit that _violations replaced.

    ``inputs``: {name: values (..., 3)} of the solve call, in the order of its arguments.
    """
    inputs = inputs or {}
    m = sol.machine
    n = m.cylinder_count
    rows = sol._rows.reshape((-1, sol._rows.shape[-2], n))   # 12 rows with a gap limit, or 10
    from shield_ik_core.kinematics import _tables
    tables = _tables(m)
    lo_ok, hi_ok = rows >= tables['lo'], rows <= tables['hi']
    single = np.ndim(sol.strokes) == 1
    strokes_ = np.reshape(sol.strokes, (rows.shape[0], n))
    der = m.derived
    checks = [('stroke_min', 7, lo_ok, strokes_, m.stroke_min),
              ('stroke_max', 7, hi_ok, strokes_, m.stroke_max),
              ('speed', 8, lo_ok & hi_ok, rows[:, 8], der['vmax']),
              ('acceleration', 9, lo_ok & hi_ok, rows[:, 9], der['amax'])]
    if m.max_sway_angle_deg is not None:
        checks += [('ring_sway', 0, lo_ok, np.reshape(sol.ring_sway_deg, strokes_.shape),
                    m.max_sway_angle_deg),
                   ('shield_sway', 6, lo_ok, np.reshape(sol.shield_sway_deg, strokes_.shape),
                    m.max_sway_angle_deg)]
    if m.tail_clearance is not None:
        # The gap itself against the minimum less 1 nm (solve compares squared distances).
        gap = np.reshape(sol.tail_gaps, strokes_.shape)
        bound = m.tail_clearance.min_gap_m or -math.inf
        within = (gap >= bound - 1e-9)[:, None, :]
        checks.append(('tail_gap', 0, within, gap, bound))
    conditions = np.atleast_1d(sol.steering_condition).ravel()
    out = []
    for k in range(rows.shape[0]):
        for name, values in inputs.items():       # the inputs first: NaN or beyond 1e50
            largest = max(abs(float(x)) for x in np.reshape(values, (-1, 3))[k])
            if any(math.isnan(float(x)) for x in np.reshape(values, (-1, 3))[k]):
                largest = math.nan
            if not largest <= 1e50:
                out.append(('input', None, largest, 1e50, None if single else k))
        for i in range(n):
            for limit, row, within, values, bound in checks:
                if not within[k, row, i]:
                    value = float(values[k, i])
                    b = float(np.broadcast_to(bound, (n,))[i])
                    if limit in ('speed', 'acceleration') and value < 0:
                        b = -b
                    out.append((limit, i + 1, value, b, None if single else k))
        cond, c_max = float(conditions[k]), m.max_condition_number
        if not math.isfinite(cond) or (c_max and cond > c_max):
            out.append(('condition', None, cond, c_max or math.inf, None if single else k))
    return out


def _as_tuples(violations):
    return [(v.limit, v.cylinder, v.value, v.bound, v.sample) for v in violations]


@pytest.mark.parametrize('per_cylinder', [False, True], ids=['uniform', 'per_cylinder'])
@pytest.mark.parametrize('sway, condition, gap', [(1.0, 1.2, 0.02), (None, None, None)])
def test_violations_keep_order_and_content_of_the_plain_loop(per_cylinder, sway, condition,
                                                             gap):
    tail = None if gap is None else TailClearance(4.6, 0.05, 4.0, 4.4, min_gap_m=gap)
    m = machine(per_cylinder, max_sway_angle_deg=sway, max_condition_number=condition,
                max_accel=np.linspace(0.01, 0.03, N) if per_cylinder else 0.02,
                tail_clearance=tail)
    rng = np.random.default_rng(11)
    count = 40
    p = np.column_stack([rng.uniform(1.9, 3.1, count), rng.normal(0, 0.05, (count, 2))])
    rot = rotation_exp(rng.normal(0, 0.03, (count, 3)))
    v, w, a = (rng.normal(0, s, (count, 3)) for s in (0.1, 0.02, 0.03))
    p[3, 1] = math.nan
    v[7, 0] = math.nan
    v[9, 2] = 3e50                  # finite, but out of the computed range
    batch = solve(m, p, rot, velocity=v, angular_velocity=w, acceleration=a)
    assert not batch.feasible.all()
    got = _as_tuples(batch.violations)
    want = _reference_violations(batch, {'position': p, 'velocity': v, 'angular_velocity': w,
                                         'acceleration': a})
    assert len(got) == len(want) > 0
    for g, r in zip(got, want):
        assert g[:2] == r[:2] and g[4] == r[4]
        np.testing.assert_equal(g[2:4], r[2:4])
    for k in (0, 3, 7, 9, 12):
        single = solve(m, p[k], rot[k], velocity=v[k], angular_velocity=w[k], acceleration=a[k])
        got = _as_tuples(single.violations)
        want = _reference_violations(single, {'position': p[k], 'velocity': v[k]})
        assert [g[:2] for g in got] == [r[:2] for r in want]
        np.testing.assert_equal([g[2:4] for g in got], [r[2:4] for r in want])
        assert {g[0] for g in got} <= set(LIMITS) | {'input'}
