"""Motion helpers (rotation exp/log, extrapolation, twists from poses) and trajectories."""

import doctest
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import axis_angle_matrix, central_first, hat, vee
import shield_ik_core.kinematics
from shield_ik_core import (default_machine, derivatives_from_samples, extrapolate,
                            paper_trajectory, rotation_exp, rotation_log, steering_manoeuvre,
                            Target, twist_from_poses)

VEC = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))


def target(seed=0):
    rng = np.random.default_rng(seed)
    return Target(position=rng.uniform(-1, 1, 3) + [3, 0, 0],
                  rotation=axis_angle_matrix(rng.uniform(-1, 1, 3), 0.3),
                  velocity=rng.uniform(-0.1, 0.1, 3), angular_velocity=rng.uniform(-0.1, 0.1, 3),
                  acceleration=rng.uniform(-0.05, 0.05, 3),
                  angular_acceleration=rng.uniform(-0.05, 0.05, 3))


@settings(max_examples=40, deadline=None)
@given(axis=VEC, angle=st.floats(0.0, 3.1))
def test_rotation_exp_is_rodrigues_and_log_inverts_it(axis, angle):
    axis = np.asarray(axis)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([1.0, 0.0, 0.0])
    unit = axis / np.linalg.norm(axis)
    rot = rotation_exp(unit * angle)
    np.testing.assert_allclose(rot, axis_angle_matrix(unit, angle), atol=1e-13)
    np.testing.assert_allclose(rotation_log(rot), unit * angle, atol=1e-9)


@pytest.mark.parametrize('angle', [0.0, 1e-12, 1e-9, 1e-7, 1e-4])
def test_rotation_exp_and_log_keep_precision_at_small_angles(angle):
    vec = angle * np.array([0.6, -0.8, 0.0])
    rot = rotation_exp(vec)
    np.testing.assert_allclose(rot, np.eye(3) + hat(vec) + hat(vec) @ hat(vec) / 2, rtol=0,
                               atol=1e-15 + angle ** 3 / 6)
    np.testing.assert_allclose(rotation_log(rot), vec, rtol=1e-6, atol=1e-20)


@pytest.mark.parametrize('gap', [1e-1, 1e-3, 1e-6, 1e-9, 1e-12, 0.0])
def test_rotation_log_recovers_the_axis_near_half_a_turn(gap):
    unit = np.array([0.48, -0.6, 0.64])
    angle = math.pi - gap
    back = rotation_log(axis_angle_matrix(unit, angle))
    if gap == 0.0:
        # At exactly pi, +k and -k are the same rotation.
        back = back * np.sign(back @ unit)
    np.testing.assert_allclose(back, unit * angle, atol=1e-9)


@pytest.mark.parametrize('scale', [0.0, 1e-12, 1e-8, 1e-7, 1e-3, 1.0, 3.0])
def test_rotation_exp_of_one_vector_equals_the_batch_path(scale):
    axes = np.array([[0.3, -0.5, 0.8], [1.0, 0.0, 0.0], [-0.2, 0.9, 0.1]])
    vecs = scale * axes
    batch = rotation_exp(vecs)
    for axis, vec, rot in zip(axes, vecs, batch):
        np.testing.assert_allclose(rotation_exp(vec), rot, rtol=0, atol=4e-16)
        np.testing.assert_allclose(rotation_exp(vec), axis_angle_matrix(
            axis, np.linalg.norm(vec)), rtol=0, atol=1e-15)


def test_rotation_exp_log_batches():
    vecs = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [-1.0, 0.5, 2.0]])
    rots = rotation_exp(vecs)
    assert rots.shape == (3, 3, 3)
    np.testing.assert_allclose(rotation_log(rots), vecs, atol=1e-12)


def test_extrapolate_with_zero_dt_is_identity():
    t = target()
    out = extrapolate(t, 0.0)
    for name in ('position', 'rotation', 'velocity', 'angular_velocity', 'acceleration',
                 'angular_acceleration'):
        np.testing.assert_allclose(getattr(out, name), getattr(t, name), rtol=0, atol=1e-16)


@pytest.mark.parametrize('dt', [1e-3, 1e-2])
def test_extrapolate_matches_second_order_taylor_expansion(dt):
    # dR/dt = [w]x R and d2R/dt2 = ([alpha]x + [w]x^2) R at constant alpha (Eq. 14).
    t = target(3)
    out = extrapolate(t, dt)
    w, al = t.angular_velocity, t.angular_acceleration
    taylor = t.rotation + dt * hat(w) @ t.rotation + 0.5 * dt * dt * (hat(al) + hat(w) @ hat(w)) \
        @ t.rotation
    np.testing.assert_allclose(out.rotation, taylor, rtol=0, atol=2 * dt ** 3)
    np.testing.assert_allclose(out.position, t.position + t.velocity * dt
                               + 0.5 * t.acceleration * dt * dt, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.velocity, t.velocity + t.acceleration * dt, atol=1e-16)
    np.testing.assert_allclose(out.angular_velocity, w + al * dt, atol=1e-16)
    np.testing.assert_allclose(out.rotation @ out.rotation.T, np.eye(3), atol=1e-14)


def test_extrapolate_follows_paper_trajectory_to_third_order():
    m = default_machine()
    traj = paper_trajectory(np.array([20.0, 20.5]), m.retracted_position())
    now = Target(traj.positions[0], traj.rotations[0], traj.velocities[0],
                 traj.angular_velocities[0], traj.accelerations[0],
                 traj.angular_accelerations[0])
    later = extrapolate(now, 0.5)
    np.testing.assert_allclose(later.position, traj.positions[1], atol=1.5 * 0.5 ** 3 * 1e-4)
    np.testing.assert_allclose(later.rotation, traj.rotations[1], atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(v=VEC, w=VEC, dt=st.floats(1e-3, 1.0))
def test_twist_from_poses_recovers_constant_twist(v, w, dt):
    p0 = np.array([3.0, 0.1, -0.2])
    r0 = axis_angle_matrix([1, 2, 3], 0.4)
    v, w = np.asarray(v) * 0.1, np.asarray(w) * 0.5
    p1 = p0 + v * dt
    r1 = axis_angle_matrix(w, np.linalg.norm(w) * dt) @ r0 if np.linalg.norm(w) > 0 else r0
    v_out, w_out = twist_from_poses(p0, r0, p1, r1, dt)
    np.testing.assert_allclose(v_out, v, atol=1e-12)
    np.testing.assert_allclose(w_out, w, atol=1e-9)


@pytest.mark.parametrize('dt', [0.0, -0.1, math.nan])
def test_twist_from_poses_refuses_non_increasing_times(dt):
    with pytest.raises(ValueError, match='increasing times'):
        twist_from_poses([0, 0, 0], np.eye(3), [0, 0, 0], np.eye(3), dt)


def test_derivatives_from_samples_match_analytic_paper_trajectory():
    m = default_machine()
    t = np.linspace(0.0, 50.0, 501)
    traj = paper_trajectory(t, m.retracted_position())
    v, w, a, alpha = derivatives_from_samples(t, traj.positions, traj.rotations)
    # Second order everywhere, the one-sided ends included (their error is a few times larger).
    np.testing.assert_allclose(v, traj.velocities, rtol=0, atol=1e-6)
    np.testing.assert_allclose(w, traj.angular_velocities, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a, traj.accelerations, rtol=0, atol=1e-6)
    np.testing.assert_allclose(alpha, traj.angular_accelerations, rtol=0, atol=1e-8)


@pytest.mark.parametrize('make, duration_s', [(paper_trajectory, 50.0),
                                              (steering_manoeuvre, 60.0)])
def test_derivatives_from_samples_are_second_order_at_every_sample(make, duration_s):
    # Halving the step must divide every error by about 4, at the ends as well as inside.
    m = default_machine()
    errors = []
    for count in (121, 241):
        t = np.linspace(0.0, duration_s, count)
        traj = make(t, m.retracted_position())
        got = derivatives_from_samples(t, traj.positions, traj.rotations)
        want = (traj.velocities, traj.angular_velocities, traj.accelerations,
                traj.angular_accelerations)
        errors.append([[np.max(np.abs(g[k] - x[k])) for k in (0, 1, -2, -1)]
                       for g, x in zip(got, want)])
    ratio = np.array(errors[0]) / np.array(errors[1])
    assert np.all(ratio > 3.5), ratio


def test_derivatives_from_samples_with_three_samples_are_exact_for_a_parabola():
    t = np.array([0.0, 0.5, 1.5])
    p = np.outer(1.0 + 2.0 * t - 0.7 * t ** 2, [1.0, -2.0, 0.5])
    rot = np.broadcast_to(np.eye(3), (3, 3, 3))
    v, w, a, alpha = derivatives_from_samples(t, p, rot)
    np.testing.assert_allclose(v, np.outer(2.0 - 1.4 * t, [1.0, -2.0, 0.5]), atol=1e-12)
    np.testing.assert_allclose(a, np.outer(np.full(3, -1.4), [1.0, -2.0, 0.5]), atol=1e-12)
    assert np.all(w == 0.0) and np.all(alpha == 0.0)


def test_derivatives_from_samples_refuses_bad_times():
    rot = np.broadcast_to(np.eye(3), (3, 3, 3))
    with pytest.raises(ValueError, match='strictly increasing'):
        derivatives_from_samples([0.0, 1.0, 1.0], np.zeros((3, 3)), rot)
    with pytest.raises(ValueError, match='at least 3'):
        derivatives_from_samples([0.0, 1.0], np.zeros((2, 3)), rot[:2])


@pytest.mark.parametrize('make', [paper_trajectory, steering_manoeuvre])
def test_trajectory_twist_and_accel_match_finite_differences(make):
    h = 1e-2

    def sample(t):
        return make(np.array([t]))

    for t in (3.0, 17.0, 41.0):
        traj = sample(t)
        np.testing.assert_allclose(
            traj.velocities[0], central_first(lambda s: sample(s).positions[0], t, h), atol=1e-9)
        np.testing.assert_allclose(
            traj.accelerations[0], central_first(lambda s: sample(s).velocities[0], t, h),
            atol=1e-9)

        def omega_fd(s):
            # Ring-frame omega from rotations alone: vee(dR/dt R^T), Eq. 14.
            drot = central_first(lambda x: sample(x).rotations[0], s, h)
            return vee(drot @ sample(s).rotations[0].T)

        np.testing.assert_allclose(traj.angular_velocities[0], omega_fd(t), rtol=0, atol=1e-10)
        np.testing.assert_allclose(traj.angular_accelerations[0],
                                   central_first(omega_fd, t, 0.1), rtol=0, atol=1e-9)


def test_paper_trajectory_is_eq37_relative_to_start_pose():
    m = default_machine()
    start = m.retracted_position()
    traj = paper_trajectory(np.array([0.0, 25.0, 50.0]), start)
    s = np.sin(np.pi * np.array([0.0, 25.0, 50.0]) / 100)
    np.testing.assert_allclose(traj.positions - start, np.outer(s, [1.5, 0.025, 0.025]),
                               atol=1e-15)
    np.testing.assert_allclose(traj.rotations[0], np.eye(3), atol=1e-15)
    sol = traj.solve(m)
    assert sol.strokes.shape == (3, 27)
    assert bool(np.all(sol.feasible))
    # The paper: at the end of the run groups A (top) and B (left) have the smaller strokes.
    means = dict(zip(sol.group_names, sol.group_mean_strokes[-1]))
    assert max(means['A'], means['B']) < min(means['C'], means['D'])


def test_solve_docstring_example_runs():
    result = doctest.testmod(shield_ik_core.kinematics, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0


def test_rotation_log_at_exactly_half_a_turn_gives_no_warning():
    import warnings
    for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.8, 0.0]):
        rot = 2.0 * np.outer(axis, axis) - np.eye(3)        # exactly pi about axis
        with warnings.catch_warnings():
            warnings.simplefilter('error')
            log = rotation_log(rot)
        assert np.linalg.norm(log) == pytest.approx(math.pi)
        np.testing.assert_allclose(rotation_exp(log), rot, atol=1e-12)


def test_rotation_exp_is_exp_of_the_skew_matrix():
    from shield_ik_core.rotations import skew
    th = np.array([0.3, -0.2, 0.5])
    series = np.eye(3)
    term = np.eye(3)
    for k in range(1, 30):
        term = term @ skew(th) / k
        series = series + term
    np.testing.assert_allclose(rotation_exp(th), series, atol=1e-14)
