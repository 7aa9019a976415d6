"""Strokes, Jacobian, stroke velocities and exact accelerations against the stroke equation itself.

Every derivative is compared with central finite differences of ``strokes(machine, P(t), R(t))``
along smooth random paths in which position and attitude both move; omega and alpha come from the
product rule on R(t) = Rz Ry Rx (ring-frame omega, dR/dt = [omega]x R, Eq. 14), not from the
library's Euler-rate maps.
"""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from core_reference import (axis_angle_matrix, central_first, central_second, motion,
                            SmoothPath, stroke_reference, uneven_layout)
from shield_ik_core import (default_machine, Machine, paper_stroke_accelerations, solve,
                            strokes)

SEEDS = st.integers(min_value=0, max_value=2 ** 32 - 1)
#: Central-difference steps (s): fourth-order stencils, truncation and rounding both << tolerance.
H_VELOCITY_S = 1e-3
H_ACCEL_S = 1e-2


def machines():
    """The paper's machine and an uneven explicit one (different radii, axial offsets)."""
    uneven = Machine(*uneven_layout(), 0.0, 2.0)
    return {'paper': default_machine(), 'uneven': uneven}


MACHINES = machines()


def random_path(machine, seed):
    rng = np.random.default_rng(seed)
    start = machine.retracted_position() + [rng.uniform(0.3, 1.5), 0.0, 0.0]
    return SmoothPath(rng, start, position_scale=0.05, angle_scale=0.02, linear_speed=0.05)


def stroke_of(machine, path):
    return lambda t: strokes(machine, path.position(t)[0], path.rotation(t))


@pytest.mark.parametrize('name', sorted(MACHINES))
def test_strokes_match_per_cylinder_transcription_of_eq8(name):
    m = MACHINES[name]
    path = random_path(m, 3)
    p, rot = path.position(0.4)[0], path.rotation(0.4)
    expected = stroke_reference(m.ring_points, m.shield_points, m.closed_lengths, p, rot)
    np.testing.assert_allclose(strokes(m, p, rot), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(solve(m, p, rot).strokes, expected, rtol=0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=SEEDS, name=st.sampled_from(sorted(MACHINES)), t=st.floats(0.0, 5.0))
def test_stroke_velocity_matches_finite_difference(seed, name, t):
    m = MACHINES[name]
    path = random_path(m, seed)
    p, rot, v, w, a, alpha = path.twist_accel(t)
    assert np.linalg.norm(v) > 1e-3 and np.linalg.norm(w) > 1e-4   # both parts really move
    sol = solve(m, p, rot, **motion(v, w, a, alpha))
    fd = central_first(stroke_of(m, path), t, H_VELOCITY_S)
    np.testing.assert_allclose(sol.velocities, fd, rtol=0, atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(seed=SEEDS, name=st.sampled_from(sorted(MACHINES)), t=st.floats(0.0, 5.0))
def test_exact_stroke_acceleration_matches_finite_difference(seed, name, t):
    m = MACHINES[name]
    path = random_path(m, seed)
    p, rot, v, w, a, alpha = path.twist_accel(t)
    sol = solve(m, p, rot, **motion(v, w, a, alpha))
    fd = central_second(stroke_of(m, path), t, H_ACCEL_S)
    np.testing.assert_allclose(sol.accelerations, fd, rtol=0, atol=5e-9)


def test_paper_acceleration_misses_finite_difference_when_cylinders_swing():
    # The tolerance above is sharp enough to see the paper's dropped swing term.
    m = MACHINES['paper']
    path = random_path(m, 11)
    t = 1.3
    p, rot, v, w, a, alpha = path.twist_accel(t)
    fd = central_second(stroke_of(m, path), t, H_ACCEL_S)
    paper = paper_stroke_accelerations(m, p, rot, **motion(v, w, a, alpha))
    assert np.max(np.abs(paper - fd)) > 1e3 * 5e-9


@settings(max_examples=20, deadline=None)
@given(seed=SEEDS, name=st.sampled_from(sorted(MACHINES)))
def test_jacobian_matches_numerical_jacobian_of_stroke_function(seed, name):
    m = MACHINES[name]
    path = random_path(m, seed)
    p, rot = path.position(0.7)[0], path.rotation(0.7)
    eps = 1e-6
    numerical = np.empty((m.cylinder_count, 6))
    for k in range(3):
        dp = eps * np.eye(3)[k]
        numerical[:, k] = (strokes(m, p + dp, rot) - strokes(m, p - dp, rot)) / (2 * eps)
        # Ring-frame rotation increment: R -> Exp(eps e_k) R, the omega of Eq. 14.
        plus = axis_angle_matrix(np.eye(3)[k], eps) @ rot
        minus = axis_angle_matrix(np.eye(3)[k], -eps) @ rot
        numerical[:, 3 + k] = (strokes(m, p, plus) - strokes(m, p, minus)) / (2 * eps)
    sol = solve(m, p, rot)
    np.testing.assert_allclose(sol.jacobian, numerical, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sol.unit_vectors, sol.jacobian[:, :3], rtol=0, atol=0)


@settings(max_examples=10, deadline=None)
@given(seed=SEEDS)
def test_stroke_velocity_is_jacobian_times_twist(seed):
    m = MACHINES['uneven']
    path = random_path(m, seed)
    p, rot, v, w, a, alpha = path.twist_accel(0.2)
    sol = solve(m, p, rot, **motion(v, w, a, alpha))
    np.testing.assert_allclose(sol.velocities, sol.jacobian @ np.concatenate([v, w]),
                               rtol=0, atol=1e-14)


def test_lengths_and_unit_vectors_are_hinge_to_hinge_geometry():
    m = MACHINES['uneven']
    path = random_path(m, 5)
    p, rot = path.position(0.1)[0], path.rotation(0.1)
    sol = solve(m, p, rot)
    d = p + m.shield_points @ rot.T - m.ring_points
    q = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(sol.lengths, q, rtol=1e-14)
    np.testing.assert_allclose(sol.unit_vectors, d / q[:, None], rtol=0, atol=1e-14)
    np.testing.assert_allclose(sol.strokes, q - m.closed_lengths, rtol=0, atol=1e-13)


@pytest.mark.parametrize('name', sorted(MACHINES))
def test_batch_velocities_and_accelerations_match_finite_differences(name):
    # The N-pose path checked against the stroke equation directly, not only against the
    # single-pose path.
    m = MACHINES[name]
    path = random_path(m, 21)
    times = np.linspace(0.0, 4.0, 9)
    samples = [path.twist_accel(t) for t in times]
    p, rot, v, w, a, alpha = (np.array(x) for x in zip(*samples))
    sol = solve(m, p, rot, **motion(v, w, a, alpha))
    stroke = stroke_of(m, path)
    fd_v = np.array([central_first(stroke, t, H_VELOCITY_S) for t in times])
    fd_a = np.array([central_second(stroke, t, H_ACCEL_S) for t in times])
    np.testing.assert_allclose(sol.velocities, fd_v, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.accelerations, fd_a, rtol=0, atol=5e-9)
