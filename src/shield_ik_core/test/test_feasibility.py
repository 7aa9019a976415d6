"""Feasibility: every limit is reported for the right cylinder, with its value and bound."""

import json
import math

import numpy as np
import pytest

from core_reference import rot_x, rot_y, rot_z
from shield_ik_core import (default_machine, Machine, paper_stroke_accelerations, QuaternionError,
                            solve, strokes, TailClearance, Target)
from shield_ik_core.kinematics import LIMITS

N = 10


def machine(**overrides):
    """Ten cylinders, R0 = 2 m, closed length 2 m, stroke 0..1 m, with per-cylinder overrides."""
    kwargs = dict(stroke_min=np.zeros(N), stroke_max=np.ones(N), max_speed=np.full(N, 0.1),
                  max_accel=np.full(N, 0.02), max_sway_angle_deg=5.0, max_condition_number=100.0)
    for key, value in overrides.items():
        if isinstance(value, dict):         # {cylinder number: value}
            arr = np.array(kwargs[key], float)
            for cyl, x in value.items():
                arr[cyl - 1] = x
            value = arr
        kwargs[key] = value
    smin, smax = kwargs.pop('stroke_min'), kwargs.pop('stroke_max')
    return Machine.uniform(N, 2.0, 2.0, smin, smax, **kwargs)


def only(sol, limit):
    return [v for v in sol.violations if v.limit == limit]


def test_feasible_at_retracted_pose_of_paper_machine():
    m = default_machine()
    sol = solve(m, m.retracted_position(), [0, 0, 0, 1])
    assert sol.feasible is True
    assert sol.violations == []
    assert sol.to_dict()['feasible'] is True


def test_stroke_max_reported_for_the_cylinder_that_exceeds_it():
    m = machine(stroke_max={4: 0.45})
    sol = solve(m, [2.5, 0, 0], [0, 0, 0, 1])        # every stroke 0.5 m
    assert sol.feasible is False
    (v,) = sol.violations
    assert (v.limit, v.cylinder, v.sample) == ('stroke_max', 4, None)
    assert v.value == pytest.approx(0.5, abs=1e-12) and v.bound == 0.45
    assert v.excess == pytest.approx(0.05, abs=1e-12)
    assert 'cylinder 4' in str(v) and 'stroke_max' in str(v)


def test_stroke_min_reported_for_the_cylinder_below_it():
    m = machine(stroke_min={7: 0.2})
    sol = solve(m, [2.1, 0, 0], np.eye(3))
    (v,) = sol.violations
    assert (v.limit, v.cylinder, v.bound) == ('stroke_min', 7, 0.2)
    assert v.value == pytest.approx(0.1, abs=1e-12)


def test_stroke_limits_tolerate_rounding_at_the_limit():
    m = machine()
    sol = solve(m, [2.0 - 5e-10, 0, 0], np.eye(3))     # 0.5 nm below stroke_min
    assert sol.feasible and not sol.violations
    assert not solve(m, [2.0 - 5e-9, 0, 0], np.eye(3)).feasible


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_speed_limit_reported_with_signed_value_and_bound(sign):
    m = machine(max_speed={2: 0.04})
    sol = solve(m, [2.5, 0, 0], np.eye(3), velocity=[sign * 0.05, 0, 0])
    (v,) = sol.violations
    assert (v.limit, v.cylinder) == ('speed', 2)
    assert v.value == pytest.approx(sign * 0.05) and v.bound == pytest.approx(sign * 0.04)
    assert v.excess == pytest.approx(0.01)


def test_acceleration_limit_reported_for_the_cylinder_that_exceeds_it():
    m = machine(max_accel={9: 0.01})
    sol = solve(m, [2.5, 0, 0], np.eye(3), acceleration=[0.015, 0, 0])
    (v,) = sol.violations
    assert (v.limit, v.cylinder, v.bound) == ('acceleration', 9, 0.01)
    assert v.value == pytest.approx(0.015)


@pytest.mark.parametrize('yaw_deg, y_m, limit_deg, ring_set, shield_set', [
    (3.0, 0.03, 2.0, set(), set(range(1, N + 1))),     # only the shield joints swing too far
    (2.0, 0.08, 1.84, {2, 3, 4, 5}, set()),            # only some ring joints do
])
def test_sway_limits_report_each_joint_with_its_own_angle(yaw_deg, y_m, limit_deg, ring_set,
                                                          shield_set):
    # A yaw plus a lateral shift swings the cylinders differently at the ring joint (angle of d_i
    # to x_A) and at the shield joint (angle of d_i to R x_B). Angles computed here directly.
    m = machine(max_sway_angle_deg=limit_deg, max_speed=0, max_accel=0, max_condition_number=0)
    rot = rot_z(np.radians(yaw_deg))
    p = np.array([2.5, y_m, 0.0])
    d = p + m.shield_points @ rot.T - m.ring_points
    u = d / np.linalg.norm(d, axis=1)[:, None]
    ring_deg = np.degrees(np.arccos(u[:, 0]))
    shield_deg = np.degrees(np.arccos(u @ rot[:, 0]))
    sol = solve(m, p, rot)
    np.testing.assert_allclose(sol.ring_sway_deg, ring_deg, atol=1e-9)
    np.testing.assert_allclose(sol.shield_sway_deg, shield_deg, atol=1e-9)
    ring = {v.cylinder: v for v in only(sol, 'ring_sway')}
    shield = {v.cylinder: v for v in only(sol, 'shield_sway')}
    assert set(ring) == ring_set == {i + 1 for i in np.flatnonzero(ring_deg > limit_deg)}
    assert set(shield) == shield_set == {i + 1 for i in np.flatnonzero(shield_deg > limit_deg)}
    for cyl, v in ring.items():
        assert v.value == pytest.approx(ring_deg[cyl - 1], abs=1e-9) and v.bound == limit_deg
    for cyl, v in shield.items():
        assert v.value == pytest.approx(shield_deg[cyl - 1], abs=1e-9) and v.bound == limit_deg
    assert sol.feasible is False
    assert len(sol.violations) == len(ring) + len(shield)


def test_steering_condition_of_uniform_layout_at_zero_attitude_is_sqrt2():
    # J_s columns at zero attitude: u = x, r x u = (0, R0 cos b, -R0 sin b); divided by R0 the
    # Gram matrix is diag(n, n/2, n/2), so the condition number is sqrt(2).
    sol = solve(machine(), [2.5, 0, 0], np.eye(3))
    assert sol.steering_condition == pytest.approx(math.sqrt(2), rel=1e-12)
    assert default_machine().cylinder_count == 27
    sol27 = solve(default_machine(), [3.0, 0, 0], np.eye(3))
    assert sol27.steering_condition == pytest.approx(math.sqrt(2), rel=1e-12)


@pytest.mark.parametrize('seed', range(8))
def test_steering_condition_matches_svd_of_steering_jacobian(seed):
    # Independent reference: singular values (LAPACK SVD) of the advance, pitch and yaw columns
    # of the Jacobian, the angular ones divided by the mean shield-point radius.
    rng = np.random.default_rng(seed)
    m = default_machine() if seed % 2 else machine()
    yaw, pitch, roll = rng.uniform(-0.1, 0.1, 3)
    rot = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    p = m.retracted_position() + [rng.uniform(0.1, 1.0), *rng.uniform(-0.1, 0.1, 2)]
    sol = solve(m, p, rot)
    radius = np.mean(np.linalg.norm(m.shield_points[:, 1:], axis=1))
    js = np.stack([sol.jacobian[:, 0], sol.jacobian[:, 4] / radius,
                   sol.jacobian[:, 5] / radius], 1)
    sv = np.linalg.svd(js, compute_uv=False)
    assert sol.steering_condition == pytest.approx(sv[0] / sv[-1], rel=1e-7)
    batch = solve(m, np.stack([p, p]), np.stack([rot, rot]))
    np.testing.assert_allclose(batch.steering_condition, sv[0] / sv[-1], rtol=1e-7)


def test_condition_limit_reported_for_the_mechanism():
    sol = solve(machine(max_condition_number=1.2), [2.5, 0, 0], np.eye(3))
    (v,) = sol.violations
    assert (v.limit, v.cylinder, v.bound) == ('condition', None, 1.2)
    assert v.value == pytest.approx(math.sqrt(2))
    assert 'mechanism' in str(v)
    assert solve(machine(max_condition_number=0), [2.5, 0, 0], np.eye(3)).feasible


def test_singular_steering_jacobian_is_infeasible_even_without_condition_limit():
    # All hinges in the plane y = 0: the cylinders cannot yaw the shield (r x u has no z part).
    z = np.array([-2.0, -1.0, 1.0, 2.0])
    pts = np.stack([np.zeros(4), np.zeros(4), z], 1)
    m = Machine(pts, pts, 2.0, 0.0, 1.0, groups={'A': [1, 2], 'B': [3, 4]})
    sol = solve(m, [2.5, 0, 0], np.eye(3))
    assert sol.steering_condition == math.inf
    assert sol.feasible is False
    (v,) = sol.violations
    assert v.limit == 'condition' and v.value == math.inf


@pytest.mark.parametrize('where', ['position', 'velocity', 'angular_velocity', 'acceleration',
                                   'angular_acceleration'])
def test_nan_input_is_infeasible_not_an_exception(where):
    m = default_machine()
    args = {'position': m.retracted_position() + [0.5, 0, 0], 'velocity': [0.01, 0, 0],
            'angular_velocity': [0, 0, 0], 'acceleration': [0, 0, 0],
            'angular_acceleration': [0, 0, 0]}
    args[where] = np.array(args[where], float)
    args[where][1] = np.nan
    sol = solve(m, args.pop('position'), [0, 0, 0, 1], **args)
    assert sol.feasible is False
    assert sol.violations
    batch = solve(m, np.tile(m.retracted_position() + [0.5, 0, 0], (3, 1)),
                  np.broadcast_to(np.eye(3), (3, 3, 3)),
                  velocity=[[0.01, 0, 0], [np.nan, 0, 0], [0.01, 0, 0]])
    assert batch.feasible.tolist() == [True, False, True]


def test_nan_velocity_without_speed_limit_is_reported_as_input_and_speed_violation():
    m = machine(max_speed=None, max_accel=None)
    sol = solve(m, [2.5, 0, 0], np.eye(3), velocity=[np.nan, 0, 0])
    assert sol.feasible is False
    first, *rest = sol.violations
    assert (first.limit, first.quantity, first.cylinder) == ('input', 'velocity', None)
    assert math.isnan(first.value) and 'velocity nan is non-finite' in str(first)
    assert {v.limit for v in rest} == {'speed', 'acceleration'}
    assert all(math.isnan(v.value) and v.bound == math.inf for v in rest)


@pytest.mark.parametrize('orientation', [[0, 0, np.nan, 1], np.full((3, 3), np.nan),
                                         [[1, 0, 0], [0, 1, 0], [0, 0, np.inf]]])
def test_non_finite_orientation_is_infeasible_not_an_exception(orientation):
    m = default_machine()
    p = m.retracted_position() + [0.5, 0, 0]
    sol = solve(m, p, orientation)
    assert sol.feasible is False
    assert (sol.violations[0].limit, sol.violations[0].quantity) == ('input', 'orientation')
    batch = solve(m, np.stack([p, p]), np.stack([np.asarray(orientation, float),
                                                 np.eye(3) if np.ndim(orientation) == 2
                                                 else [0.0, 0.0, 0.0, 1.0]]))
    assert batch.feasible.tolist() == [False, True]
    assert {(v.sample, v.limit, v.quantity) for v in batch.violations if v.limit == 'input'} \
        == {(0, 'input', 'orientation')}


def test_wrongly_shaped_inputs_are_refused_with_the_shape_and_what_was_expected():
    m = default_machine()
    p = m.retracted_position() + [0.5, 0, 0]
    transform = np.eye(4)
    transform[:3, 3] = p
    for orientation, positions in ((transform, p),
                                   (np.stack([transform] * 5), np.tile(p, (5, 1)))):
        with pytest.raises(ValueError, match=r'orientation has shape \((5, )?4, 4\): expected a '
                           r'quaternion .*homogeneous transform is not an orientation'):
            solve(m, positions, orientation)
    with pytest.raises(ValueError, match=r'shape \(3,\).*a 3-vector is not an orientation'):
        solve(m, p, [0, 0, 1])
    with pytest.raises(ValueError, match=r'position has shape \(2,\): expected \(3,\) or'):
        solve(m, [3, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match=r'angular_velocity has shape \(2,\): expected'):
        solve(m, p, np.eye(3), angular_velocity=[0, 1])
    with pytest.raises(ValueError, match=r'do not broadcast.*position \(5, 3\), orientation '
                       r'\(4, 3, 3\), velocity \(3,\)'):
        solve(m, np.tile(p, (5, 1)), np.stack([np.eye(3)] * 4), velocity=[0.01, 0, 0])
    # One quaternion per pose is unambiguous, also as a (4, 4) array.
    assert solve(m, np.tile(p, (4, 1)), np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))).strokes.shape \
        == (4, 27)


@pytest.mark.parametrize('function', [strokes, paper_stroke_accelerations])
def test_strokes_and_paper_form_refuse_the_same_shapes(function):
    m = default_machine()
    p = m.retracted_position()
    with pytest.raises(ValueError, match='homogeneous transform'):
        function(m, p, np.eye(4))
    with pytest.raises(ValueError, match='3-vector'):
        function(m, p, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match='do not broadcast'):
        function(m, np.tile(p, (5, 1)), np.stack([np.eye(3)] * 4))


def test_twist_and_accel_are_keyword_only_and_a_target_works_alone():
    m = default_machine()
    p = m.retracted_position() + [0.5, 0, 0]
    v, w = np.array([0.02, 0.0, 0.001]), np.array([0.0, 1e-3, -2e-3])
    with pytest.raises(TypeError, match='positional'):
        solve(m, p, np.eye(3), v)
    target = Target(p, np.eye(3), v, w, np.zeros(3), np.array([1e-4, 0, 0]))
    expected = solve(m, p, np.eye(3), velocity=v, angular_velocity=w,
                     angular_acceleration=[1e-4, 0, 0])
    for got in (solve(m, target), solve(m, position=target)):
        np.testing.assert_array_equal(got.accelerations, expected.accelerations)
    np.testing.assert_array_equal(strokes(m, target), expected.strokes)
    np.testing.assert_array_equal(paper_stroke_accelerations(m, target),
                                  paper_stroke_accelerations(m, p, np.eye(3), velocity=v,
                                                             angular_velocity=w,
                                                             angular_acceleration=[1e-4, 0, 0]))
    with pytest.raises(TypeError, match='takes the twist and accel from the Target'):
        solve(m, target, velocity=v)
    with pytest.raises(TypeError, match='needs an orientation'):
        solve(m, p)


def test_solve_normalises_nearly_unit_quaternion_and_refuses_bad_one():
    m = default_machine()
    p = m.retracted_position() + [0.5, 0.01, 0.0]
    q = np.array([0.0, 0.01, 0.02, 1.0])
    unit = solve(m, p, q / np.linalg.norm(q), velocity=[0.01, 0, 0])
    nearly = solve(m, p, q / np.linalg.norm(q) * (1 + 5e-4), velocity=[0.01, 0, 0])
    np.testing.assert_allclose(nearly.strokes, unit.strokes, rtol=0, atol=1e-15)
    np.testing.assert_allclose(nearly.jacobian, unit.jacobian, rtol=0, atol=1e-15)
    with pytest.raises(QuaternionError, match='norm 1.5 is not 1'):
        solve(m, p, [0.0, 0.0, 0.0, 1.5])
    with pytest.raises(QuaternionError, match='zero'):
        solve(m, p, [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(QuaternionError, match='norm 1.5 is not 1'):
        solve(m, np.stack([p, p]), [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.5]])


def test_disabled_limits_never_trip():
    m = machine(max_speed=0, max_accel=None, max_sway_angle_deg=0, max_condition_number=0)
    sol = solve(m, [2.5, 0.3, 0], rot_z(0.2), velocity=[5.0, 0, 0], acceleration=[3.0, 0, 0])
    assert not [v for v in sol.violations if v.limit != 'stroke_max']


def test_every_violation_names_a_known_limit_and_to_dict_is_json():
    # A 4.4 m ring in a 4.5 m skin: the yawed tail end, 4 m behind, is 0.1 m off centre.
    tail = TailClearance(4.6, 0.05, 4.0, 4.4, min_gap_m=0.02)
    m = machine(max_sway_angle_deg=1.0, max_condition_number=1.2, stroke_min={1: 1.6},
                stroke_max={1: 2.0}, tail_clearance=tail)
    sol = solve(m, [3.5, 0.1, 0], rot_z(0.05), velocity=[0.2, 0, 0], acceleration=[0.1, 0, 0])
    limits = {v.limit for v in sol.violations}
    assert limits == set(LIMITS)
    text = json.dumps(sol.to_dict())
    back = json.loads(text)
    assert back['feasible'] is False
    assert len(back['violations']) == len(sol.violations)
    assert back['strokes'] == pytest.approx(sol.strokes.tolist())


@pytest.mark.parametrize('overrides', [{}, {'stroke_max': {4: 0.45}, 'max_speed': {2: 0.04}}])
def test_batch_feasibility_equals_single_pose_feasibility(overrides):
    # Uniform limits take the min/max shortcut in the batch path, per-cylinder limits do not.
    m = machine(**overrides)
    x = np.linspace(2.0, 2.6, 13)
    p = np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1)
    v = np.outer(np.linspace(-0.13, 0.11, 13), [1.0, 0.0, 0.0])   # no value on a bound
    a = np.outer(np.linspace(0.031, -0.029, 13), [1.0, 0.0, 0.0])
    rot = np.stack([rot_z(t) for t in np.linspace(-0.03, 0.03, 13)])
    p[5, 1] = np.nan
    batch = solve(m, p, rot, velocity=v, acceleration=a)
    singles = [solve(m, p[k], rot[k], velocity=v[k], acceleration=a[k]) for k in range(13)]
    assert batch.feasible.tolist() == [s.feasible for s in singles]
    assert 0 < sum(batch.feasible) < 13
    got = sorted((v_.sample, v_.limit, v_.cylinder) for v_ in batch.violations)
    want = sorted((k, v_.limit, v_.cylinder) for k, s in enumerate(singles)
                  for v_ in s.violations)
    assert got == want
