"""SetpointDecider: every TickState transition, the published values, holds. No rclpy."""

import types

import numpy as np
import pytest
from shield_ik_core import extrapolate, solve, Target

from logic_harness import (feasible_position, MACHINE, machine_with, make_decider, MS, N, SEC,
                           T0)
import shield_ik_ros.setpoints as setpoints
from shield_ik_ros.guard import OutputGuard
from shield_ik_ros.settings import NodeSettings
from shield_ik_ros.setpoints import SCALE_MARGIN, TickState

PERIOD = NodeSettings().period_ns
ZERO = np.zeros(3)


def target(advance=0.5, v=(0.01, 0.002, 0.0), w=(0.0, 1e-4, -2e-4), a=(1e-3, 0.0, 0.0),
           alpha=(0.0, 0.0, 1e-5), lateral=0.0):
    """A target of the default machine (feasible for the defaults), as GuidanceInputs holds it."""
    yaw = 2e-3
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0],
                    [0.0, 0.0, 1.0]])
    return Target(np.array(feasible_position(advance, lateral)), rot, np.array(v, float),
                  np.array(w, float), np.array(a, float), np.array(alpha, float))


def expected(tgt, dt):
    """shield_ik_core.solve of the target extrapolated by ``dt`` s (what a tick must publish)."""
    x = extrapolate(tgt, dt)
    return solve(MACHINE, x.position, x.rotation, velocity=x.velocity,
                 angular_velocity=x.angular_velocity, acceleration=x.acceleration,
                 angular_acceleration=x.angular_acceleration)


def assert_holding(decider, strokes):
    np.testing.assert_array_equal(decider.strokes, strokes)
    assert not decider.velocities.any() and not decider.accelerations.any()
    assert decider.state.is_hold


def test_states_and_their_hold_flags():
    holds = {TickState.HOLD_UNREACHABLE, TickState.HOLD_STALE, TickState.HOLD_GUARD,
             TickState.HOLD_FAULT}
    assert {s for s in TickState if s.is_hold} == holds
    assert all(s.text == s.value and s.text for s in TickState)


def test_waiting_publishes_nothing_and_leaves_the_outputs_alone():
    d = make_decider()
    d.strokes[:] = 7.0
    assert d.tick(T0, None, 0, PERIOD) is False
    assert d.state is TickState.WAITING and d.held is None
    assert (d.strokes == 7.0).all()


@pytest.mark.parametrize('age_ns', [0, 1, 3 * MS, 250 * MS, 500 * MS])
def test_tracking_publishes_the_core_solution_of_the_extrapolated_target(age_ns):
    d, tgt = make_decider(), target()
    assert d.tick(T0 + age_ns, tgt, T0, PERIOD) is True
    assert d.state is TickState.TRACKING
    sol = expected(tgt, age_ns * 1e-9)
    assert sol.feasible
    np.testing.assert_allclose(d.strokes, sol.strokes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.velocities, sol.velocities, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.accelerations, sol.accelerations, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.held, d.strokes)
    assert d.held is not d.strokes                   # a copy: later writes do not move it


def test_extrapolation_is_clipped_to_zero_and_to_max_extrapolation_s():
    d = make_decider(NodeSettings(max_extrapolation_s=0.1, input_timeout_s=1.0))
    tgt = target()
    d.tick(T0 - 200 * MS, tgt, T0, PERIOD)           # a stamp ahead of the tick: dt = 0
    np.testing.assert_allclose(d.strokes, expected(tgt, 0.0).strokes, rtol=0, atol=1e-12)
    d.tick(T0 + 700 * MS, tgt, T0, PERIOD)           # 0.7 s old: extrapolated by 0.1 s only
    assert d.state is TickState.TRACKING
    np.testing.assert_allclose(d.strokes, expected(tgt, 0.1).strokes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.velocities, expected(tgt, 0.1).velocities, rtol=0, atol=1e-12)


def test_waiting_tracking_stale_and_tracking_again():
    d, tgt = make_decider(), target()
    assert d.tick(T0, None, 0, PERIOD) is False and d.state is TickState.WAITING
    assert d.tick(T0 + PERIOD, tgt, T0, PERIOD) and d.state is TickState.TRACKING
    # Stale once the held stamp is more than input_timeout_s old at the tick.
    assert d.tick(T0 + 500 * MS, tgt, T0, PERIOD) and d.state is TickState.TRACKING
    published = d.strokes.copy()
    assert d.tick(T0 + 500 * MS + 1, tgt, T0, PERIOD) is True
    assert d.state is TickState.HOLD_STALE
    assert_holding(d, published)
    assert d.state_text() == TickState.HOLD_STALE.text
    assert d.tick(T0 + 10 * SEC, tgt, T0, PERIOD) and d.state is TickState.HOLD_STALE
    assert_holding(d, published)
    # A fresh target recovers on the next tick.
    fresh = target(advance=0.52)
    assert d.tick(T0 + 10 * SEC + PERIOD, fresh, T0 + 10 * SEC, PERIOD)
    assert d.state is TickState.TRACKING
    np.testing.assert_allclose(d.strokes, expected(fresh, 0.01).strokes, rtol=0, atol=1e-12)


def test_stale_before_anything_was_published_publishes_nothing():
    d = make_decider()
    assert d.tick(T0 + SEC, target(), T0, PERIOD) is False
    assert d.state is TickState.HOLD_STALE and d.held is None


def test_unreachable_target_holds_and_names_the_cylinders_and_limits():
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()
    far = target(advance=3.0, v=ZERO, w=ZERO, a=ZERO, alpha=ZERO)      # beyond stroke_max
    assert d.tick(T0 + PERIOD, far, T0 + PERIOD, PERIOD) is True
    assert d.state is TickState.HOLD_UNREACHABLE
    assert_holding(d, published)
    text = d.state_text()
    assert text.startswith(TickState.HOLD_UNREACHABLE.text + ': cylinder 1: stroke_max ')
    assert 'cylinder 8: stroke_max' in text and 'cylinder 9:' not in text
    assert text.endswith(f'; and {N - 8} more')
    every = d.violation_text(limit=N)
    assert all(f'cylinder {i}: stroke_max' in every for i in range(1, N + 1))
    # Sway: a lateral offset breaks the joints' angle limits, named as such.
    assert d.tick(T0 + 2 * PERIOD, target(lateral=0.3), T0 + 2 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE
    assert {v.limit for v in d.infeasible.violations} == {'ring_sway', 'shield_sway'}
    assert_holding(d, published)
    # Back to a reachable target: tracking, with its own values.
    tgt = target(advance=0.6)
    assert d.tick(T0 + 3 * PERIOD, tgt, T0 + 3 * PERIOD, PERIOD)
    assert d.state is TickState.TRACKING
    np.testing.assert_allclose(d.strokes, expected(tgt, 0.0).strokes, rtol=0, atol=1e-12)


def test_first_target_unreachable_publishes_nothing():
    d = make_decider()
    assert d.tick(T0, target(advance=3.0), T0, PERIOD) is False
    assert d.state is TickState.HOLD_UNREACHABLE and d.held is None


def test_speed_violation_with_hold_policy_holds():
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()
    assert d.tick(T0 + PERIOD, target(v=(0.3, 0.0, 0.0)), T0 + PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE
    assert 'speed' in d.state_text()
    assert_holding(d, published)


def test_scale_speed_time_scales_the_rates_and_limits_the_stroke_step():
    s = NodeSettings(unreachable_policy='scale_speed')
    d = make_decider(s)
    start = target(v=ZERO, w=ZERO, a=ZERO, alpha=ZERO)
    d.tick(T0, start, T0, s.period_ns)
    held = d.strokes.copy()
    # 50 mm ahead, moving at 0.3 m/s and accelerating: three times the 0.1 m/s limit.
    fast = target(advance=0.55, v=(0.3, 0.0, 0.0), w=ZERO, a=(0.01, 0.0, 0.0), alpha=ZERO)
    sol = expected(fast, 0.0)
    assert not sol.feasible and {v.limit for v in sol.violations} == {'speed'}
    assert d.tick(T0 + PERIOD, fast, T0 + PERIOD, s.period_ns) is True
    assert d.state is TickState.SCALED
    k = min(1.0, float(np.min(0.1 / np.abs(sol.velocities))),
            float(np.sqrt(np.min(0.02 / np.abs(sol.accelerations))))) * SCALE_MARGIN
    assert d.scale == pytest.approx(k, rel=1e-12) and d.scale == pytest.approx(1 / 3, rel=1e-3)
    scaled = solve(MACHINE, fast.position, fast.rotation, velocity=fast.velocity * k,
                   acceleration=fast.acceleration * k * k)
    np.testing.assert_allclose(d.velocities, scaled.velocities, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.accelerations, scaled.accelerations, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.velocities, sol.velocities * k, rtol=1e-9)
    assert np.max(np.abs(d.velocities)) <= 0.1 and np.max(np.abs(d.accelerations)) <= 0.02
    # The strokes advance toward the target's by one period at the speed limit, no further.
    step = d.strokes - held
    np.testing.assert_allclose(step, np.full(N, 0.1 * PERIOD * 1e-9), rtol=1e-9)
    assert (d.strokes < scaled.strokes).all()
    assert 'speed' in d.state_text() and d.state_text().startswith(TickState.SCALED.text)
    # Once the target slows down, tracking again.
    assert d.tick(T0 + 2 * PERIOD, start, T0 + 2 * PERIOD, s.period_ns)
    assert d.state is TickState.TRACKING


def test_scale_speed_with_nothing_held_publishes_the_scaled_solution():
    s = NodeSettings(unreachable_policy='scale_speed')
    d = make_decider(s)
    fast = target(v=(0.2, 0.0, 0.0), w=ZERO, a=ZERO, alpha=ZERO)
    assert d.tick(T0, fast, T0, s.period_ns) and d.state is TickState.SCALED
    scaled = solve(MACHINE, fast.position, fast.rotation,
                   velocity=fast.velocity * d.scale)
    np.testing.assert_allclose(d.strokes, scaled.strokes, rtol=0, atol=1e-12)


def test_scale_speed_cannot_fix_strokes_or_sway_and_holds():
    s = NodeSettings(unreachable_policy='scale_speed')
    d = make_decider(s)
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()
    for bad in (target(advance=3.0, v=(0.3, 0.0, 0.0)), target(lateral=0.3)):
        assert d.tick(T0 + PERIOD, bad, T0 + PERIOD, PERIOD)
        assert d.state is TickState.HOLD_UNREACHABLE
        assert_holding(d, published)


class _FakeSolution:
    """What solve returns, flagged feasible, with chosen numbers (for the guard tests)."""

    def __init__(self, strokes, velocities, accelerations):
        self.feasible, self.violations = True, []
        self.strokes, self.velocities, self.accelerations = strokes, velocities, accelerations


def test_guard_refusal_holds_and_names_the_value(monkeypatch):
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()
    real = setpoints.solve

    def nan_velocity(*args, **kwargs):
        sol = real(*args, **kwargs)
        v = sol.velocities.copy()
        v[6] = np.nan
        return _FakeSolution(sol.strokes, v, sol.accelerations)

    monkeypatch.setattr(setpoints, 'solve', nan_velocity)
    assert d.tick(T0 + PERIOD, target(), T0 + PERIOD, PERIOD) is True
    assert d.state is TickState.HOLD_GUARD
    assert_holding(d, published)
    assert d.guard_reason == 'output guard refused cylinder 7 velocity nan'
    assert d.infeasible is None
    assert d.state_text() == TickState.HOLD_GUARD.text + ': ' + d.guard_reason
    monkeypatch.undo()
    assert d.tick(T0 + 2 * PERIOD, target(), T0 + 2 * PERIOD, PERIOD)
    assert d.state is TickState.TRACKING


def test_guard_of_stricter_limits_refuses_a_solution_feasible_for_the_solver():
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()
    d.guard = OutputGuard(machine_with(max_speed_m_s=0.005))   # solve still uses 0.1 m/s
    assert d.tick(T0 + PERIOD, target(), T0 + PERIOD, PERIOD)
    assert d.state is TickState.HOLD_GUARD
    assert d.guard_reason.startswith('output guard refused cylinder ')
    assert ' velocity 0.0' in d.guard_reason
    assert_holding(d, published)


def test_set_machine_applies_new_limits():
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    assert d.state is TickState.TRACKING
    d.set_machine(machine_with(max_speed_m_s=0.005))
    assert d.tick(T0 + PERIOD, target(), T0 + PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE and 'speed' in d.state_text()
    assert (d.guard.bounds.max_speed == 0.005).all()


@pytest.mark.parametrize('where', ['solve', 'extrapolate'])
def test_exception_in_the_tick_holds_with_the_fault_and_the_next_valid_tick_recovers(
        monkeypatch, where):
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    published = d.strokes.copy()

    def boom(*args, **kwargs):
        raise RuntimeError('boom')

    monkeypatch.setattr(setpoints, where, boom)
    assert d.tick(T0 + PERIOD, target(), T0 + PERIOD, PERIOD) is True   # never raises
    assert d.state is TickState.HOLD_FAULT
    assert_holding(d, published)
    assert d.fault == 'RuntimeError: boom'
    assert d.state_text() == TickState.HOLD_FAULT.text + ': RuntimeError: boom'
    monkeypatch.undo()
    tgt = target(advance=0.51)
    assert d.tick(T0 + 2 * PERIOD, tgt, T0 + 2 * PERIOD, PERIOD)
    assert d.state is TickState.TRACKING
    np.testing.assert_allclose(d.strokes, expected(tgt, 0.0).strokes, rtol=0, atol=1e-12)


def test_a_malformed_target_is_a_fault_not_a_crash():
    d = make_decider()
    d.tick(T0, target(), T0, PERIOD)
    bad = types.SimpleNamespace(position=np.zeros(2))
    assert d.tick(T0 + PERIOD, bad, T0 + PERIOD, PERIOD) is True
    assert d.state is TickState.HOLD_FAULT and d.fault.startswith('AttributeError')


def test_fault_before_anything_was_published_publishes_nothing(monkeypatch):
    d = make_decider()
    monkeypatch.setattr(setpoints, 'solve', lambda *a, **k: 1 / 0)
    assert d.tick(T0, target(), T0, PERIOD) is False
    assert d.state is TickState.HOLD_FAULT and d.fault.startswith('ZeroDivisionError')


def test_published_values_never_lie_beyond_a_limit_even_within_the_tolerance(monkeypatch):
    d = make_decider()
    real = setpoints.solve
    b = MACHINE.limit_bounds

    def on_the_edge(*args, **kwargs):
        sol = real(*args, **kwargs)
        s, v, a = sol.strokes.copy(), sol.velocities.copy(), sol.accelerations.copy()
        s[0], s[1] = b.stroke_max[0] + 0.5e-9, b.stroke_min[1] - 0.5e-9
        v[2], a[3] = -b.max_speed[2] * (1 + 5e-10), b.max_accel[3] * (1 + 5e-10)
        return _FakeSolution(s, v, a)

    monkeypatch.setattr(setpoints, 'solve', on_the_edge)
    assert d.tick(T0, target(), T0, PERIOD) and d.state is TickState.TRACKING
    assert d.strokes[0] == b.stroke_max[0] and d.strokes[1] == b.stroke_min[1]
    assert d.velocities[2] == -b.max_speed[2] and d.accelerations[3] == b.max_accel[3]
    np.testing.assert_array_equal(d.held, d.strokes)
