"""Properties of the inverse kinematics: symmetry, analytic poses, renumbering and batching."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import motion, rot_y, rot_z
from shield_ik_core import (default_machine, Machine, matrix_from_euler_zyx, paper_trajectory,
                            quaternion_from_matrix, solve, steering_manoeuvre)

PAPER = default_machine()
R0 = 2.990
L0 = 2.600


def clock_angles_rad(count):
    # docs/conventions.md: cylinder i at (i - 1) 360 / n deg from 12 o'clock toward +y.
    return 2 * np.pi * np.arange(count) / count


@settings(max_examples=20, deadline=None)
@given(advance=st.floats(0.0, 2.15), speed=st.floats(-0.1, 0.1), accel=st.floats(-0.02, 0.02))
def test_pure_advance_gives_equal_strokes(advance, speed, accel):
    p = PAPER.retracted_position() + [advance, 0.0, 0.0]
    sol = solve(PAPER, p, [0, 0, 0, 1], velocity=[speed, 0, 0], acceleration=[accel, 0, 0])
    np.testing.assert_allclose(sol.strokes, advance, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.velocities, speed, rtol=0, atol=1e-15)
    np.testing.assert_allclose(sol.accelerations, accel, rtol=0, atol=1e-15)
    np.testing.assert_allclose(sol.group_mean_strokes, advance, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.ring_sway_deg, 0.0, atol=1e-6)


def test_retracted_position_puts_strokes_at_stroke_min():
    assert PAPER.retracted_position()[0] == pytest.approx(L0)
    sol = solve(PAPER, PAPER.retracted_position(), [0, 0, 0, 1])
    np.testing.assert_allclose(sol.strokes, 0.0, atol=1e-12)


@pytest.mark.parametrize('pitch_deg', [-1.5, -0.3, 0.4, 2.0])
def test_pure_pitch_moves_top_and_bottom_oppositely_by_r0_sin_pitch(pitch_deg):
    # B_i = (0, R0 sin b, R0 cos b); Ry(t) B_i = (R0 cos b sin t, R0 sin b, R0 cos b cos t), so
    # d_i = (x + R0 cos b sin t, 0, R0 cos b (cos t - 1)) and l_i = |d_i| - L.
    theta = np.radians(pitch_deg)
    x = L0 + 1.0
    beta = clock_angles_rad(27)
    expected = np.hypot(x + R0 * np.cos(beta) * np.sin(theta),
                        R0 * np.cos(beta) * (np.cos(theta) - 1)) - L0
    sol = solve(PAPER, [x, 0, 0], rot_y(theta))
    np.testing.assert_allclose(sol.strokes, expected, rtol=0, atol=1e-12)
    # Cylinder 1 at 12 o'clock: B_1 = (0, 0, R0).
    assert sol.strokes[0] == pytest.approx(np.hypot(x + R0 * np.sin(theta),
                                                    R0 * (1 - np.cos(theta))) - L0, abs=1e-12)
    means = dict(zip(sol.group_names, sol.group_mean_strokes - 1.0))
    assert np.sign(means['A']) == np.sign(theta) == -np.sign(means['C'])
    # Top group members lie within 45 deg of the top, so their change is at least R0 sin(t) cos 45.
    assert abs(means['A']) > R0 * abs(np.sin(theta)) * np.cos(np.radians(45)) * 0.99
    assert means['B'] == pytest.approx(means['D'], abs=1e-12)   # left/right symmetric


@pytest.mark.parametrize('yaw_deg', [-1.0, 0.7])
def test_pure_yaw_moves_left_and_right_oppositely(yaw_deg):
    # Rz(p) B_i = (-R0 sin b sin p, R0 sin b cos p, R0 cos b): positive yaw shortens the left side.
    psi = np.radians(yaw_deg)
    x = L0 + 1.0
    beta = clock_angles_rad(27)
    expected = np.hypot(x - R0 * np.sin(beta) * np.sin(psi),
                        R0 * np.sin(beta) * (np.cos(psi) - 1)) - L0
    sol = solve(PAPER, [x, 0, 0], rot_z(psi))
    np.testing.assert_allclose(sol.strokes, expected, rtol=0, atol=1e-12)
    means = dict(zip(sol.group_names, sol.group_mean_strokes - 1.0))
    assert np.sign(means['B']) == -np.sign(psi) == -np.sign(means['D'])


def test_pitch_is_linear_in_top_minus_bottom_mean_stroke_difference():
    # The paper's Fig. 9: the A - C mean stroke difference is linear in pitch; the slope is
    # d(l_i)/d(pitch) = R0 cos b_i at zero pitch, averaged over each group.
    beta = clock_angles_rad(27)
    groups = PAPER.groups
    slope = R0 * (np.mean(np.cos(beta[np.array(groups['A']) - 1]))
                  - np.mean(np.cos(beta[np.array(groups['C']) - 1])))
    pitch = np.radians(np.linspace(-1.0, 1.0, 21))
    x = L0 + 1.0
    rot = matrix_from_euler_zyx(0.0, pitch, 0.0)
    sol = solve(PAPER, np.tile([x, 0, 0], (len(pitch), 1)), rot)
    names = PAPER.group_names
    diff = (sol.group_mean_strokes[:, names.index('A')]
            - sol.group_mean_strokes[:, names.index('C')])
    fit = np.polyfit(pitch, diff, 1)
    residual = diff - np.polyval(fit, pitch)
    assert np.max(np.abs(residual)) < 1e-4 * np.max(np.abs(diff))
    assert fit[0] == pytest.approx(slope, rel=1e-4)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_results_are_invariant_under_renumbering(seed):
    rng = np.random.default_rng(seed)
    order = rng.permutation(PAPER.cylinder_count)
    other = PAPER.renumbered(order)
    rot = matrix_from_euler_zyx(*rng.uniform(-0.03, 0.03, 3))
    p = PAPER.retracted_position() + [rng.uniform(0, 2), *rng.uniform(-0.05, 0.05, 2)]
    twist = rng.uniform(-0.05, 0.05, (4, 3))
    a, b = solve(PAPER, p, rot, **motion(*twist)), solve(other, p, rot, **motion(*twist))
    for name in ('strokes', 'velocities', 'accelerations', 'lengths', 'ring_sway_deg',
                 'shield_sway_deg'):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name)[order], rtol=0,
                                   atol=1e-12, err_msg=name)
    np.testing.assert_allclose(b.jacobian, a.jacobian[order], rtol=0, atol=1e-12)
    # The groups follow their cylinders, so the zone means do not change.
    np.testing.assert_allclose(b.group_mean_strokes, a.group_mean_strokes, atol=1e-12)
    np.testing.assert_allclose(b.group_mean_velocities, a.group_mean_velocities, atol=1e-12)
    assert b.steering_condition == pytest.approx(a.steering_condition, rel=1e-9)
    assert b.feasible == a.feasible
    renamed = sorted((v.limit, int(order[v.cylinder - 1]) + 1) for v in b.violations)
    assert renamed == sorted((v.limit, v.cylinder) for v in a.violations)


FIELDS = ('strokes', 'velocities', 'accelerations', 'jacobian', 'unit_vectors', 'lengths',
          'ring_sway_deg', 'shield_sway_deg', 'group_mean_strokes', 'group_mean_velocities',
          'steering_condition')


@pytest.mark.parametrize('make', [paper_trajectory, steering_manoeuvre])
@pytest.mark.parametrize('as_quaternion', [False, True])
def test_batch_results_equal_single_pose_results(make, as_quaternion):
    times = np.linspace(0.0, 50.0, 17)
    traj = make(times, PAPER.retracted_position())
    orientation = quaternion_from_matrix(traj.rotations) if as_quaternion else traj.rotations
    args = (traj.positions, orientation, traj.velocities, traj.angular_velocities,
            traj.accelerations, traj.angular_accelerations)
    batch = solve(PAPER, args[0], args[1], **motion(*args[2:]))
    assert batch.strokes.shape == (17, 27) and batch.jacobian.shape == (17, 27, 6)
    assert batch.feasible.shape == (17,)
    for k in range(len(times)):
        single = solve(PAPER, *(x[k] for x in args[:2]), **motion(*(x[k] for x in args[2:])))
        for name in FIELDS:
            # The closed-form 3x3 eigenvalues behind the condition number lose ~sqrt(eps) near
            # the uniform layout's double (pitch = yaw) eigenvalue; 1e-7 is still far below
            # anything a condition limit can see.
            rtol = 1e-7 if name == 'steering_condition' else 1e-12
            np.testing.assert_allclose(getattr(batch, name)[k], getattr(single, name),
                                       rtol=rtol, atol=1e-15, err_msg=name)
        assert bool(batch.feasible[k]) == single.feasible
        assert isinstance(single.feasible, bool)


def test_batch_violations_equal_single_pose_violations_with_sample_index():
    m = Machine.uniform(8, 2.0, 2.0, 0.0, 1.0, max_speed=0.03, max_accel=0.01,
                        max_sway_angle_deg=1.0)
    n = 5
    p = np.array([[2.0 + 0.3 * k, 0.01 * k, -0.02 * k] for k in range(n)])
    rot = matrix_from_euler_zyx(np.zeros(n), np.linspace(-0.02, 0.02, n), np.zeros(n))
    v = np.tile([0.04, 0.0, 0.0], (n, 1))
    batch = solve(m, p, rot, velocity=v)
    expected = []
    for k in range(n):
        single = solve(m, p[k], rot[k], velocity=v[k])
        assert bool(batch.feasible[k]) == single.feasible
        expected += [(v_.limit, v_.cylinder, v_.value, v_.bound, k) for v_ in single.violations]
    got = [(v_.limit, v_.cylinder, v_.value, v_.bound, v_.sample) for v_ in batch.violations]
    got, expected = sorted(got), sorted(expected)
    assert [g[:2] + g[3:] for g in got] == [e[:2] + e[3:] for e in expected]
    np.testing.assert_allclose([g[2] for g in got], [e[2] for e in expected], rtol=1e-12)
    assert any(v_.limit == 'speed' for v_ in batch.violations)


def test_single_pose_broadcasts_against_a_batch_of_orientations():
    rot = matrix_from_euler_zyx(0.0, np.linspace(-0.01, 0.01, 3), 0.0)
    p = PAPER.retracted_position() + [1.0, 0, 0]
    batch = solve(PAPER, p, rot)
    assert batch.strokes.shape == (3, 27)
    np.testing.assert_allclose(batch.strokes[2], solve(PAPER, p, rot[2]).strokes, atol=1e-14)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), count=st.integers(1, 40))
def test_batch_path_equals_single_path_on_random_machines(seed, count):
    # Explicit layouts with uneven points and per-cylinder limits exercise the general bounds.
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 12))
    beta = 2 * np.pi * np.arange(n) / n + rng.uniform(-0.2, 0.2, n)
    radius = rng.uniform(1.5, 3.5)
    ring = np.stack([rng.uniform(-0.1, 0.1, n), radius * np.sin(beta), radius * np.cos(beta)], 1)
    shield = ring + rng.uniform(-0.05, 0.05, (n, 3))
    m = Machine(ring, shield, rng.uniform(2.0, 2.5, n), 0.0, rng.uniform(1.0, 2.0, n),
                max_speed=rng.uniform(0.05, 0.1, n), max_accel=0.02, max_sway_angle_deg=3.0,
                max_condition_number=50.0,
                groups={'one': list(range(1, n // 2 + 1)),
                        'two': list(range(n // 2 + 1, n + 1))})
    p = np.column_stack([rng.uniform(2.0, 3.5, count), rng.uniform(-0.05, 0.05, (count, 2))])
    rot = matrix_from_euler_zyx(*rng.uniform(-0.04, 0.04, (3, count)))
    twist = rng.uniform(-0.08, 0.08, (4, count, 3))
    batch = solve(m, p, rot, **motion(*twist))
    for k in range(count):
        single = solve(m, p[k], rot[k], **motion(*twist[:, k]))
        for name in FIELDS:
            rtol = 1e-7 if name == 'steering_condition' else 1e-11
            np.testing.assert_allclose(getattr(batch, name)[k], getattr(single, name),
                                       rtol=rtol, atol=1e-14, err_msg=name)
        assert bool(batch.feasible[k]) == single.feasible


def test_batch_keeps_a_multidimensional_sample_shape():
    p = np.broadcast_to(PAPER.retracted_position() + [0.5, 0, 0], (2, 3, 3))
    rot = matrix_from_euler_zyx(0.0, np.linspace(-0.01, 0.01, 6).reshape(2, 3), 0.0)
    sol = solve(PAPER, p, rot, velocity=[0.01, 0, 0])
    assert sol.strokes.shape == (2, 3, 27) and sol.jacobian.shape == (2, 3, 27, 6)
    assert sol.feasible.shape == (2, 3) and sol.group_mean_strokes.shape == (2, 3, 4)
    np.testing.assert_allclose(sol.accelerations[1, 2],
                               solve(PAPER, p[1, 2], rot[1, 2],
                                     velocity=[0.01, 0, 0]).accelerations,
                               atol=1e-15)
