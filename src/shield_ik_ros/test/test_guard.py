"""The final output guard: nothing non-finite or beyond a limit is published. No rclpy.

Replaces the node-level test_output_guard.py: the guard is a plain object built from the
machine's :class:`~shield_ik_core.machine.LimitBounds`.
"""

import math

import numpy as np
import pytest

from logic_harness import MACHINE, machine_with, N
from shield_ik_ros.guard import OutputGuard

STROKE, VELOCITY, ACCELERATION = 0, 1, 2
NAMES = ('stroke', 'velocity', 'acceleration')


@pytest.fixture
def guard():
    return OutputGuard(MACHINE)


def valid():
    """A setpoint block (3, n): strokes, velocities, accelerations."""
    return np.array([np.full(N, 0.5), np.full(N, 0.01), np.full(N, 0.001)])


def block(s, v, a):
    return np.array((s, v, a))


def published(guard, setpoint):
    out = np.full((3, N), np.nan)
    guard.clip_into(np.asarray(setpoint), out)
    return out


def test_the_guard_uses_the_machine_limit_bounds(guard):
    b = MACHINE.limit_bounds
    assert guard.bounds is not None
    np.testing.assert_array_equal(guard.bounds.stroke_max, b.stroke_max)
    np.testing.assert_array_equal(guard.bounds.speed_tol, b.speed_tol)


def test_valid_setpoints_are_admitted_and_copied_unchanged(guard):
    setpoint = valid()
    assert guard.admits(setpoint)
    for got, sent in zip(published(guard, setpoint), setpoint):
        np.testing.assert_array_equal(got, sent)


def test_values_exactly_on_the_limits_are_admitted(guard):
    s, v, a = valid()
    s[0], s[1], v[2], v[3], a[4], a[5] = 0.0, 2.15, 0.1, -0.1, 0.02, -0.02
    assert guard.admits(block(s, v, a))


@pytest.mark.parametrize('field, index, value', [
    (STROKE, 3, math.nan), (VELOCITY, 0, math.inf), (ACCELERATION, 26, -math.inf),
    (STROKE, 0, math.inf), (VELOCITY, 4, math.nan), (ACCELERATION, 1, math.nan),
    (STROKE, 5, 2.15 + 2e-9), (STROKE, 5, -2e-9),    # beyond the range and its 1 nm tolerance
    (STROKE, 6, 1e308), (STROKE, 6, -1e308),
    (VELOCITY, 7, 0.1 + 1e-9), (VELOCITY, 7, -0.1000001),   # 0.1 m/s, tolerance 1e-10 m/s
    (ACCELERATION, 9, 0.0200001), (ACCELERATION, 9, -1e308),  # 0.02 m/s^2
])
def test_non_finite_or_beyond_limit_values_are_refused_and_named(guard, field, index, value):
    setpoint = valid()
    setpoint[field][index] = value
    assert not guard.admits(setpoint)
    assert guard.refusal(setpoint) == \
        f'output guard refused cylinder {index + 1} {NAMES[field]} {value:.6g}'


def test_values_within_the_rounding_tolerance_are_clipped_onto_the_limit(guard):
    s, v, a = valid()
    s[0], s[1] = -0.5e-9, 2.15 + 0.5e-9
    v[2], v[3] = -0.1 * (1 + 5e-10), 0.1 * (1 + 5e-10)
    a[4], a[5] = 0.02 * (1 + 5e-10), -0.02 * (1 + 5e-10)
    assert guard.admits(block(s, v, a))
    ps, pv, pa = published(guard, (s, v, a))
    assert (ps[0], ps[1], pv[2], pv[3], pa[4], pa[5]) == (0.0, 2.15, -0.1, 0.1, 0.02, -0.02)
    np.testing.assert_array_equal(ps[2:], s[2:])
    np.testing.assert_array_equal(pv[4:], v[4:])
    # Nothing beyond a limit, not even by one ulp.
    assert (ps >= 0.0).all() and (ps <= 2.15).all()
    assert (np.abs(pv) <= 0.1).all() and (np.abs(pa) <= 0.02).all()


def test_the_tolerance_is_the_machine_one_and_nothing_beyond_it(guard):
    b = MACHINE.limit_bounds
    s, v, a = valid()
    s[0], v[1], a[2] = b.stroke_hi[0], b.speed_tol[1], -b.accel_tol[2]
    assert guard.admits(block(s, v, a))
    for field, index, value in ((STROKE, 0, np.nextafter(b.stroke_hi[0], np.inf)),
                                (STROKE, 0, np.nextafter(b.stroke_lo[0], -np.inf)),
                                (VELOCITY, 1, np.nextafter(b.speed_tol[1], np.inf)),
                                (ACCELERATION, 2, -np.nextafter(b.accel_tol[2], np.inf))):
        setpoint = valid()
        setpoint[field][index] = value
        assert not guard.admits(setpoint), (NAMES[field], value)


def test_refusal_names_every_value_up_to_the_limit(guard):
    s, v, a = valid()
    s[:4] = np.nan
    v[10:14] = 1.0
    a[20:22] = -1.0
    text = guard.refusal(block(s, v, a))
    assert text.startswith('output guard refused cylinder 1 stroke nan; cylinder 2 stroke nan')
    assert 'cylinder 14 velocity 1' in text and 'cylinder 21' not in text
    assert text.endswith('; and 2 more')
    assert guard.refusal(block(s, v, a), limit=100).count('cylinder') == 10


def test_a_disabled_limit_admits_any_finite_rate_but_never_inf_or_nan():
    guard = OutputGuard(machine_with(max_speed_m_s=0.0, max_accel_m_s2=0.0))
    s, v, a = valid()
    v[0], a[0] = 1e300, -1e300
    assert guard.admits(block(s, v, a))
    ps, pv, pa = published(guard, (s, v, a))
    assert pv[0] == 1e300 and pa[0] == -1e300
    for field, value in ((VELOCITY, math.inf), (VELOCITY, -math.inf), (VELOCITY, math.nan),
                         (ACCELERATION, math.inf), (ACCELERATION, math.nan)):
        setpoint = valid()
        setpoint[field][3] = value
        assert not guard.admits(setpoint)
        assert guard.refusal(setpoint) == \
            f'output guard refused cylinder 4 {NAMES[field]} {value:.6g}'


def test_per_cylinder_limits_of_a_changed_machine():
    guard = OutputGuard(machine_with(max_speed_m_s=0.05))
    s, v, a = valid()
    v[8] = 0.06
    assert not guard.admits(block(s, v, a))
    assert 'cylinder 9 velocity 0.06' in guard.refusal(block(s, v, a))


def test_every_feasible_solution_is_admitted():
    """The guard and the solver judge by the same limit_bounds: a feasible solution is never
    refused, including right at the limits."""
    from shield_ik_core import default_machine, solve
    from shield_ik_ros.guard import OutputGuard
    machine = default_machine()
    guard = OutputGuard(machine)
    rng = np.random.default_rng(7)
    p0 = machine.retracted_position()
    admitted = feasible = 0
    for _ in range(3000):
        # Near the stroke, speed and accel limits, so that both sides of each are sampled.
        position = p0 + [rng.uniform(-0.01, 2.16), rng.uniform(-0.02, 0.02), 0.0]
        sol = solve(machine, position, np.eye(3), velocity=[rng.uniform(-0.11, 0.11), 0, 0],
                    acceleration=[rng.uniform(-0.022, 0.022), 0, 0])
        if sol.feasible:
            feasible += 1
            admitted += guard.admits(sol.setpoint)
    assert 500 < feasible < 3000 and admitted == feasible
