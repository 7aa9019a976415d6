"""SetpointDecider: every TickState transition, the start, the stream rules, the stops. No rclpy.

Every stream below is checked pair by pair with the core's rules
(:func:`shield_ik_core.stream.stream_violations`: stroke step <= max_speed dt, velocity step <=
max_accel dt, the velocities and accelerations describe the strokes, every value within its
limit) through jumps, unreachable targets, stale guidance, faults and deactivation; while the
target is reachable the published setpoint is the core's solution of the extrapolated target.
"""

import math
import types

import numpy as np
import pytest
from shield_ik_core import extrapolate, solve, Target
from shield_ik_core.stream import StreamMode

from logic_harness import (feasible_position, MACHINE, machine_with, make_decider, MS, N, SEC,
                           started_decider, StreamRecord, T0)
import shield_ik_ros.setpoints as setpoints
from shield_ik_ros.guard import OutputGuard
from shield_ik_ros.settings import NodeSettings
from shield_ik_core.stream import TIME_SCALE_MARGIN
from shield_ik_ros.setpoints import TickState

PERIOD = NodeSettings().period_ns
DT = PERIOD * 1e-9
ZERO = np.zeros(3)
BOUNDS = MACHINE.limit_bounds
VMAX, AMAX = float(BOUNDS.max_speed[0]), float(BOUNDS.max_accel[0])     # 0.1 m/s, 0.02 m/s^2
NO_FEEDBACK = NodeSettings(require_feedback=False)


def target(advance=0.5, v=(0.01, 0.002, 0.0), w=(0.0, 1e-4, -2e-4), a=(1e-3, 0.0, 0.0),
           alpha=(0.0, 0.0, 1e-5), lateral=0.0, pitch=0.0):
    """A target of the default machine (feasible for the defaults), as GuidanceInputs holds it."""
    yaw = 2e-3
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0],
                   [0.0, 0.0, 1.0]])
    ry = np.array([[np.cos(pitch), 0.0, np.sin(pitch)], [0.0, 1.0, 0.0],
                   [-np.sin(pitch), 0.0, np.cos(pitch)]])
    return Target(np.array(feasible_position(advance, lateral)), rz @ ry, np.array(v, float),
                  np.array(w, float), np.array(a, float), np.array(alpha, float))


def at_rest(advance=0.5, **kwargs):
    return target(advance, v=ZERO, w=ZERO, a=ZERO, alpha=ZERO, **kwargs)


#: A steady advance at 10 mm/s turning in pitch and yaw (so the cylinders' velocities differ).
STEADY = target(v=(0.01, 0.0, 0.0), w=(0.0, 1e-4, -2e-4), a=ZERO, alpha=ZERO)


def guidance(base, t_s):
    """The guidance's target ``t_s`` seconds along ``base`` (its constant twist and accel)."""
    return extrapolate(base, t_s)


def expected(tgt, dt):
    """shield_ik_core.solve of the target extrapolated by ``dt`` s (what a tick must publish)."""
    return solve(MACHINE, extrapolate(tgt, dt))


def strokes_of(tgt):
    return expected(tgt, 0.0).strokes


def assert_at_rest(decider, strokes=None):
    if strokes is not None:
        np.testing.assert_array_equal(decider.strokes, strokes)
    assert not decider.velocities.any() and not decider.accelerations.any()


def run(record, base, ticks, start_tick=0, age_ns=0, stop=None, period=PERIOD):
    """Tick ``ticks`` times along ``base``, stamped ``age_ns`` before each tick."""
    for k in range(start_tick, start_tick + ticks):
        tick = T0 + k * period
        record.tick(tick, guidance(base, (tick - age_ns - T0) * 1e-9), tick - age_ns, period,
                    stop)
    return start_tick + ticks


def tracked(base=STEADY, ticks=400, settings=None):
    """A decider that started at rest on ``base`` at T0 and tracks it (ticks 0 .. ticks-1)."""
    d = started_decider(settings, strokes_of(base))
    record = StreamRecord(d)
    run(record, base, ticks)
    assert d.state is TickState.TRACKING, record.states[-1]
    return d, record


def check_tracking_rows(record, base, age_ns=0, start=0):
    """Every TRACKING row from ``start`` on is solve(extrapolate(held target, age)) to 1e-9."""
    rows = [k for k in record.where(TickState.TRACKING) if k >= start]
    assert rows
    for k in rows:
        tick, s, v, a, _ = record.rows[k]
        sol = expected(guidance(base, (tick - age_ns - T0) * 1e-9), age_ns * 1e-9)
        np.testing.assert_allclose(s, sol.strokes, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v, sol.velocities, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a, sol.accelerations, rtol=0, atol=1e-9)
    return rows


def check_stop(record, first, state):
    """Rows first.. are a controlled stop in ``state``: within max_accel, one common scaling.

    The velocities stay proportional to the half-tick velocity v0 + a0 dt / 2 of the last row
    before the stop (stream.py's common scaling), shrink every tick by at most max_accel dt,
    reach zero at the same tick for every cylinder, after which the strokes are held at rest.
    Returns the number of rows until standstill.
    """
    _, s, v, a = record.arrays()
    half = v[first - 1] + 0.5 * DT * a[first - 1]
    assert np.abs(half).max() > 1e-6, 'not moving before the stop'
    assert all(row[4] is state for row in record.rows[first:])
    moving = np.abs(half) > 1e-9 * np.abs(half).max()
    at_rest_rows = [k for k in range(first, len(s)) if not v[k].any() and not a[k].any()]
    assert at_rest_rows, 'never reached standstill'
    end = at_rest_rows[0]
    for k in range(first, end):
        ratio = v[k][moving] / half[moving]
        np.testing.assert_allclose(ratio, ratio[0], rtol=0, atol=1e-9)
        assert 0.0 <= ratio[0] < 1.0
        # Every cylinder still moving (the common scaling: none stops before the others).
        assert (np.abs(v[k][moving]) > 0).all()
        assert np.abs(a[k]).max() <= AMAX and np.abs(v[k] - v[k - 1]).max() <= AMAX * DT + 1e-12
    # Near-minimal: the cylinder that needs it most brakes at max_accel.
    assert end - first <= math.ceil(np.abs(half).max() / (AMAX * DT)) + 1
    assert end - first >= np.abs(half).max() / (AMAX * DT) - 1
    # Standstill is held: the same strokes at rest, the stream STOPPED.
    for k in range(end, len(s)):
        np.testing.assert_array_equal(s[k], s[end])
        assert not v[k].any() and not a[k].any()
    assert record.decider.stopped and record.decider.sample.mode is StreamMode.STOPPED
    return end - first


# ---------------------------------------------------------------- the states
def test_states_and_their_hold_flags():
    holds = {TickState.HOLD_UNREACHABLE, TickState.HOLD_STALE, TickState.HOLD_GUARD,
             TickState.HOLD_FAULT, TickState.HOLD_FEEDBACK, TickState.HOLD_FOLLOWING}
    assert {s for s in TickState if s.is_hold} == holds
    assert all(s.text == s.value and s.text for s in TickState)
    assert all(s.text.startswith('controlled stop: ') for s in holds)
    assert not TickState.INACTIVE.is_hold and 'controlled stop' in TickState.INACTIVE.text


def test_every_state_is_reached_in_one_walk_and_the_stream_stays_safe(monkeypatch):
    """WAITING_FEEDBACK, the start, every stop and its recovery, SCALED, INACTIVE, restart."""
    d = make_decider(NodeSettings(unreachable_policy='scale_speed'))
    record = StreamRecord(d)
    tick = [T0]

    def step(tgt, stamp=None, stop=None, n=1):
        for _ in range(n):
            tick[0] += PERIOD
            record.tick(tick[0], tgt, tick[0] if stamp is None else stamp, PERIOD, stop)
        return d.state

    assert step(at_rest()) is TickState.WAITING_FEEDBACK and not record.rows
    d.start(np.full(N, 0.45))
    assert step(None) is TickState.WAITING
    assert step(at_rest(), n=2) is TickState.TRANSITION
    assert step(at_rest(), n=400) is TickState.TRACKING
    # A ring build: cylinder 1 retracts 20 mm within 0.05 m/s, the others stay exactly; then
    # back, and tracking again.
    held = d.held.copy()
    for back in (False, True):
        targets = held.copy()
        targets[0] -= 0.0 if back else 0.02
        for _ in range(300):
            tick[0] += PERIOD
            record.build_tick(tick[0], PERIOD, targets, np.full(N, 0.05))
        assert d.state is TickState.RING_BUILD
        np.testing.assert_array_equal(d.strokes, targets)
        assert not d.velocities.any()
    d.end_build()
    assert step(at_rest(), n=2) is TickState.TRACKING
    assert step(at_rest(), stamp=tick[0] - SEC) is TickState.HOLD_STALE
    assert step(at_rest(advance=3.0)) is TickState.HOLD_UNREACHABLE
    assert step(target(v=(0.3, 0.0, 0.0), w=ZERO, a=ZERO, alpha=ZERO)) is TickState.SCALED
    monkeypatch.setattr(d, 'guard', OutputGuard(machine_with(max_speed_m_s=1e-4)))
    assert step(target(v=(0.01, 0.0, 0.0), w=ZERO, a=ZERO, alpha=ZERO)) is TickState.HOLD_GUARD
    monkeypatch.undo()
    monkeypatch.setattr(setpoints, 'solve_ahead', lambda *a, **k: 1 / 0)
    assert step(at_rest()) is TickState.HOLD_FAULT
    monkeypatch.undo()
    assert step(at_rest(), stop=TickState.HOLD_FEEDBACK) is TickState.HOLD_FEEDBACK
    assert step(at_rest(), stop=TickState.HOLD_FOLLOWING) is TickState.HOLD_FOLLOWING
    assert step(at_rest(), stop=TickState.INACTIVE, n=600) is TickState.INACTIVE
    assert d.stopped
    assert record.violations() == []
    d.restart()
    assert d.state is TickState.WAITING_FEEDBACK and not d.started
    published = len(record.rows)
    assert step(at_rest()) is TickState.WAITING_FEEDBACK and len(record.rows) == published
    assert set(record.states) == set(TickState)


# ---------------------------------------------------------------- the start
def test_waiting_for_feedback_publishes_nothing_whatever_the_target():
    d = make_decider()
    assert d.settings.require_feedback and d.state is TickState.WAITING_FEEDBACK
    d.strokes[:] = 7.0
    for k, tgt in enumerate([None, target(), at_rest(advance=3.0)]):
        for stop in (None, TickState.INACTIVE, TickState.HOLD_FOLLOWING):
            assert d.tick(T0 + k * PERIOD, tgt, T0 + k * PERIOD, PERIOD, stop) is False
            assert d.state is TickState.WAITING_FEEDBACK
    assert not d.started and d.held is None and d.sample is None
    assert (d.strokes == 7.0).all() and not d.velocities.any()


@pytest.mark.parametrize('tgt', [at_rest(0.6), target(0.4), None, at_rest(3.0)])
def test_bumpless_start_publishes_the_measured_strokes_at_rest(tgt):
    measured = np.linspace(0.45, 0.55, N)
    d = make_decider()
    assert d.tick(T0, tgt, T0, PERIOD) is False
    d.start(measured)
    assert d.started
    assert d.tick(T0 + PERIOD, tgt, T0 + PERIOD, PERIOD) is True
    np.testing.assert_array_equal(d.strokes, measured)
    assert_at_rest(d)
    if tgt is None:
        expected_state = TickState.WAITING
    elif expected(tgt, 0.0).feasible:
        expected_state = TickState.TRANSITION
    else:
        expected_state = TickState.HOLD_UNREACHABLE
    assert d.state is expected_state
    # From the next tick on the stream moves toward the target (or holds), within the limits.
    record = StreamRecord(d)
    record.rows.append((T0 + PERIOD, measured.copy(), np.zeros(N), np.zeros(N), d.state))
    for k in range(2, 60):
        record.tick(T0 + k * PERIOD, tgt, T0 + k * PERIOD, PERIOD)
    assert record.violations() == []
    moved = np.abs(record.rows[-1][1] - measured).max()
    if expected_state is TickState.TRANSITION:
        assert moved > 1e-4
    else:
        assert moved == 0.0


def test_bumpless_start_with_measured_velocities_starts_with_them():
    measured = np.full(N, 0.5)
    v = np.linspace(-0.02, 0.03, N)
    d = started_decider(strokes=measured, velocities=v)
    record = StreamRecord(d)
    run(record, at_rest(), 800)
    s0, v0, a0 = record.rows[0][1:4]
    np.testing.assert_array_equal(s0, measured)
    np.testing.assert_array_equal(v0, v)
    assert not a0.any()
    assert record.violations() == []
    assert record.states[-1] is TickState.TRACKING
    np.testing.assert_allclose(record.rows[-1][1], strokes_of(at_rest()), rtol=0, atol=1e-9)


def test_bumpless_start_on_the_target_tracks_from_the_second_tick():
    tgt = at_rest()
    d = started_decider(strokes=strokes_of(tgt))
    record = StreamRecord(d)
    run(record, tgt, 5)
    assert record.states == [TickState.TRANSITION] + [TickState.TRACKING] * 4
    for row in record.rows:
        np.testing.assert_allclose(row[1], strokes_of(tgt), rtol=0, atol=1e-12)
        assert not row[2].any()


def test_without_feedback_the_stream_starts_at_rest_at_the_first_reachable_target():
    d = make_decider(NO_FEEDBACK)
    assert d.state is TickState.WAITING
    assert d.tick(T0, None, 0, PERIOD) is False and d.state is TickState.WAITING
    # An unreachable first target publishes nothing (and names why).
    assert d.tick(T0 + PERIOD, at_rest(advance=3.0), T0 + PERIOD, PERIOD) is False
    assert d.state is TickState.HOLD_UNREACHABLE and d.held is None and not d.started
    assert d.state_text().startswith(TickState.HOLD_UNREACHABLE.text + ': cylinder 1: stroke_max')
    # Too fast for the limits under the 'hold' policy: unreachable too.
    fast = target(v=(0.3, 0.0, 0.0), w=ZERO, a=ZERO, alpha=ZERO)
    assert d.tick(T0 + 2 * PERIOD, fast, T0 + 2 * PERIOD, PERIOD) is False
    assert d.state is TickState.HOLD_UNREACHABLE and not d.started
    # A stale one: no start at a stale target's strokes.
    assert d.tick(T0 + 3 * PERIOD + SEC, at_rest(), T0 + 3 * PERIOD, PERIOD) is False
    assert d.state is TickState.HOLD_STALE and not d.started
    # The first reachable one: its strokes (at its own stamp), at rest, then toward it.
    first = target(advance=0.52)
    tick = T0 + 5 * PERIOD
    assert d.tick(tick, first, tick - 30 * MS, PERIOD) is True
    np.testing.assert_array_equal(d.strokes, strokes_of(first))
    assert_at_rest(d)
    assert d.state is TickState.TRANSITION and d.started


def test_without_feedback_under_scale_speed_a_too_fast_first_target_starts_at_its_strokes():
    d = make_decider(NodeSettings(require_feedback=False, unreachable_policy='scale_speed'))
    fast = target(v=(0.2, 0.0, 0.0), w=ZERO, a=ZERO, alpha=ZERO)
    assert d.tick(T0, fast, T0, PERIOD) is True and d.state is TickState.SCALED
    np.testing.assert_array_equal(d.strokes, strokes_of(fast))
    assert_at_rest(d)
    assert d.scale == pytest.approx(0.5 * TIME_SCALE_MARGIN, rel=1e-6)


def test_restart_forgets_the_stream_and_waits_for_a_new_start():
    d, record = tracked(ticks=200)
    d.restart()
    assert not d.started and d.sample is None and d.state is TickState.WAITING_FEEDBACK
    assert d.tick(T0 + 210 * PERIOD, STEADY, T0 + 210 * PERIOD, PERIOD) is False
    d.start(np.full(N, 0.4))
    assert d.tick(T0 + 211 * PERIOD, STEADY, T0 + 211 * PERIOD, PERIOD) is True
    np.testing.assert_array_equal(d.strokes, np.full(N, 0.4))
    n = make_decider(NO_FEEDBACK)
    n.start(np.full(N, 0.5))
    n.restart()
    assert n.state is TickState.WAITING and not n.started


# ---------------------------------------------------------------- tracking
@pytest.mark.parametrize('age_ns', [0, 1, 3 * MS, 250 * MS, 500 * MS])
def test_tracking_publishes_the_core_solution_of_the_extrapolated_target(age_ns):
    d = started_decider(strokes=strokes_of(STEADY) - 0.002)
    record = StreamRecord(d)
    run(record, STEADY, 700, age_ns=age_ns)
    assert record.violations() == []
    rows = check_tracking_rows(record, STEADY, age_ns)
    # Rejoined once, for good: the transition first, then tracking to the end.
    first = rows[0]
    assert rows == list(range(first, len(record.rows))) and first > 1
    assert {row[4] for row in record.rows[:first]} == {TickState.TRANSITION}
    np.testing.assert_array_equal(d.held, d.strokes)
    assert d.held is not d.strokes                   # a copy: later writes do not move it


def test_extrapolation_is_clipped_to_zero_and_to_max_extrapolation_s(monkeypatch):
    horizons = []
    real = setpoints.solve_ahead

    def recording(machine, tgt, dt):
        horizons.append(dt)
        return real(machine, tgt, dt)

    d = started_decider(NodeSettings(max_extrapolation_s=0.1, input_timeout_s=1.0),
                        strokes=strokes_of(STEADY))
    monkeypatch.setattr(setpoints, 'solve_ahead', recording)
    d.tick(T0 - 200 * MS, STEADY, T0, PERIOD)        # a stamp ahead of the tick: 0
    d.tick(T0 + 700 * MS, STEADY, T0, PERIOD)        # 0.7 s old: extrapolated by 0.1 s only
    d.tick(T0 + 705 * MS, STEADY, T0 + 700 * MS, PERIOD)
    assert horizons == [0.0, 0.1, pytest.approx(0.005, abs=1e-15)]
    assert d.state in (TickState.TRANSITION, TickState.TRACKING)


def test_beyond_the_horizon_the_stream_comes_to_rest_on_the_horizon_pose():
    s = NodeSettings(max_extrapolation_s=0.1, input_timeout_s=5.0)
    d, record = tracked(ticks=300, settings=s)
    stamp = T0 + 299 * PERIOD
    held = guidance(STEADY, 299 * DT)                       # the guidance stops sending
    for k in range(300, 700):
        record.tick(T0 + k * PERIOD, held, stamp, PERIOD)
    assert record.violations() == []
    horizon = expected(held, 0.1)
    np.testing.assert_allclose(d.strokes, horizon.strokes, rtol=0, atol=1e-9)
    assert_at_rest(d)
    assert d.state is TickState.TRACKING                    # exactly on it, at rest


# ---------------------------------------------------------------- transitions
def test_a_50_mm_target_jump_moves_under_the_limits_and_rejoins_exact_tracking():
    d, record = tracked()
    before = len(record.rows)
    jumped = extrapolate(STEADY, 0.0)
    jumped = Target(jumped.position + [0.05, 0.0, 0.0], jumped.rotation, jumped.velocity,
                    jumped.angular_velocity, jumped.acceleration, jumped.angular_acceleration)
    run(record, jumped, 600, start_tick=400)
    assert record.violations() == []
    states = [row[4] for row in record.rows[before:]]
    assert states[0] is TickState.TRANSITION
    k = states.index(TickState.TRACKING)
    assert set(states[:k]) == {TickState.TRANSITION} and set(states[k:]) == {TickState.TRACKING}
    # Near-minimal time: 50 mm from the target's speed at 0.02 m/s^2 (bang-bang: 2 sqrt(d/a)).
    assert 2 * math.sqrt(0.05 / AMAX) - 0.1 < k * DT < 1.2 * 2 * math.sqrt(0.05 / AMAX)
    # No overshoot: the strokes approach the jumped target's from below.
    _, s, _, _ = record.arrays(before)
    goal = np.array([expected(guidance(jumped, (400 + i) * DT), 0.0).strokes
                     for i in range(len(s))])
    assert (s[:k] <= goal[:k] + 1e-9).all()
    for i in range(k, len(s)):
        np.testing.assert_allclose(s[i], goal[i], rtol=0, atol=1e-9)


def test_a_jump_from_rest_is_a_straight_line_in_stroke_space():
    """One common time scaling: every cylinder's share of the jump is the same at every tick."""
    start = at_rest()
    d = started_decider(strokes=strokes_of(start))
    record = StreamRecord(d)
    run(record, start, 5)
    goal = at_rest(advance=0.53, pitch=2e-3)            # each cylinder moves its own distance
    x0, x1 = strokes_of(start), strokes_of(goal)
    span = x1 - x0
    assert span.max() - span.min() > 0.01
    run(record, goal, 400, start_tick=5)
    assert record.violations() == []
    _, s, _, _ = record.arrays(5)
    share = (s - x0) / span
    np.testing.assert_allclose(share, share[:, :1] * np.ones(N), rtol=0, atol=1e-9)
    assert (np.diff(share[:, 0]) >= -1e-12).all() and share[-1, 0] == pytest.approx(1, abs=1e-12)
    assert record.states[-1] is TickState.TRACKING


def test_unreachable_then_a_recovery_80_mm_away_stops_and_moves_under_the_limits():
    d, record = tracked()
    stop_at = len(record.rows)
    far = at_rest(advance=3.0)                          # beyond stroke_max
    for k in range(400, 600):
        tick = T0 + k * PERIOD
        assert record.tick(tick, far, tick, PERIOD) is True
    assert d.state is TickState.HOLD_UNREACHABLE
    check_stop(record, stop_at, TickState.HOLD_UNREACHABLE)
    held = d.strokes.copy()
    text = d.state_text()
    assert text.startswith(TickState.HOLD_UNREACHABLE.text + ': cylinder 1: stroke_max ')
    assert 'cylinder 8: stroke_max' in text and 'cylinder 9:' not in text
    assert text.endswith(f'; and {N - 8} more')
    assert all(f'cylinder {i}: stroke_max' in d.violation_text(limit=N) for i in range(1, N + 1))
    # A reachable target 80 mm from the held strokes.
    recovery = at_rest(advance=float(held.min()) + 0.08)
    back = len(record.rows)
    assert np.abs(strokes_of(recovery) - held).max() == pytest.approx(0.08, abs=1e-3)
    run(record, recovery, 700, start_tick=600)
    assert record.violations() == []
    states = [row[4] for row in record.rows[back:]]
    k = states.index(TickState.TRACKING)
    assert set(states[:k]) == {TickState.TRANSITION}
    assert k * DT < 1.2 * 2 * math.sqrt(0.08 / AMAX)
    check_tracking_rows(record, recovery, start=back)


def test_sway_limits_stop_too_and_name_the_limits():
    d, record = tracked(ticks=200)
    assert record.tick(T0 + 200 * PERIOD, at_rest(lateral=0.3), T0 + 200 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE
    assert {v.limit for v in d.infeasible.violations} == {'ring_sway', 'shield_sway'}
    assert record.violations() == []


def test_transition_reports_the_time_to_go():
    d = started_decider(strokes=strokes_of(at_rest()))
    record = StreamRecord(d)
    remaining = []
    for k in range(400):
        record.tick(T0 + k * PERIOD, at_rest(advance=0.52), T0 + k * PERIOD, PERIOD)
        remaining.append(d.sample.remaining_s)
    k = record.states.index(TickState.TRACKING)
    # From the second tick on (the first publishes the start), the plan's time to go is the
    # time until tracking, decreasing by one tick per tick; 0 once tracking.
    for i in range(1, k):
        assert remaining[i] == pytest.approx((k - i) * DT, abs=1.5 * DT), i
    assert remaining[k:] == [0.0] * (400 - k)


# ---------------------------------------------------------------- stops
def test_stale_guidance_stops_within_max_accel_then_holds_and_recovers():
    d, record = tracked(ticks=300)
    stamp = T0 + 299 * PERIOD
    last = guidance(STEADY, 299 * DT)
    first_stale = None
    for k in range(300, 700):
        tick = T0 + k * PERIOD
        record.tick(tick, last, stamp, PERIOD)
        if first_stale is None and d.state is TickState.HOLD_STALE:
            first_stale = len(record.rows) - 1
            # Stale once the held stamp is more than input_timeout_s old at the tick.
            assert tick - stamp == d.settings.timeout_ns + PERIOD
    assert d.state is TickState.HOLD_STALE and d.state_text() == TickState.HOLD_STALE.text
    ticks = check_stop(record, first_stale, TickState.HOLD_STALE)
    assert ticks == pytest.approx(np.abs(record.rows[first_stale - 1][2]).max() / (AMAX * DT),
                                  abs=2)
    # A fresh target recovers: a transition, then exact tracking.
    fresh = target(advance=0.52)
    back = len(record.rows)
    run(record, fresh, 600, start_tick=700)
    assert record.violations() == []
    check_tracking_rows(record, fresh, start=back)


def test_deactivation_stops_every_cylinder_then_the_decider_is_silent_after_restart():
    d, record = tracked(ticks=300)
    first = len(record.rows)
    run(record, STEADY, 200, start_tick=300, stop=TickState.INACTIVE)
    assert d.state is TickState.INACTIVE and not d.state.is_hold
    assert record.violations() == []
    check_stop(record, first, TickState.INACTIVE)
    d.restart()
    assert d.tick(T0 + 600 * PERIOD, STEADY, T0 + 600 * PERIOD, PERIOD) is False


@pytest.mark.parametrize('stop, reason', [
    (TickState.HOLD_FOLLOWING, 'following error cylinder_03 +25.00 mm (max 0.02 m)'),
    (TickState.HOLD_FEEDBACK, 'joint_states 0.600 s old > feedback_timeout_s 0.5')])
def test_external_stops_decelerate_and_say_why(stop, reason):
    d, record = tracked(ticks=300)
    first = len(record.rows)
    d.stop_reason = reason
    run(record, STEADY, 200, start_tick=300, stop=stop)
    assert record.violations() == []
    check_stop(record, first, stop)
    assert d.state_text() == stop.text + ': ' + reason
    assert d.violation_text() == reason
    # When the cause is gone, the next tick moves on toward the target.
    run(record, STEADY, 900, start_tick=500)
    assert record.violations() == [] and d.state is TickState.TRACKING


@pytest.mark.parametrize('gap_ticks, speed', [(2, 2e-4), (142, 0.005)])
def test_a_stop_over_a_longer_tick_does_not_reverse(gap_ticks, speed):
    d, record = tracked(ticks=300)
    jumped = at_rest(advance=0.7)
    run(record, jumped, 100, start_tick=300)                # accelerating toward 0.7
    k = 400
    while np.abs(d.velocities).max() > speed:               # braking at max_accel
        record.tick(T0 + k * PERIOD, jumped, T0 + k * PERIOD, PERIOD, TickState.INACTIVE)
        k += 1
    v0, x0, a0 = d.velocities.copy(), d.strokes.copy(), d.accelerations.copy()
    record.tick(T0 + (k + gap_ticks) * PERIOD, jumped, T0 + (k + gap_ticks) * PERIOD, PERIOD,
                TickState.INACTIVE)
    assert record.violations() == []                        # the stream rules hold: dt is long
    # ... and a stop never reverses: every velocity keeps its sign, none grows, and no stroke
    # moves back by more than the knot model forces on any knot within max_accel after a0
    # (x1 - x0 = v0 dt + (2 a0 + a1) dt^2 / 6 with a1 <= -a0: (|a0| dt^2 / 6 - |v0| dt)+).
    assert (d.velocities * v0 >= 0).all() and (np.abs(d.velocities) <= np.abs(v0)).all()
    dt = (gap_ticks + 1) * PERIOD * 1e-9
    forced = np.maximum(np.abs(a0) * dt * dt / 6 - np.abs(v0) * dt, 0.0)
    assert ((d.strokes - x0) * np.sign(v0) >= -forced - 1e-12).all()
    # Then it comes to rest along v0, without moving back at all.
    for j in range(1, 200):
        x1 = d.strokes.copy()
        record.tick(T0 + (k + gap_ticks + j) * PERIOD, jumped, T0, PERIOD, TickState.INACTIVE)
        assert (d.velocities * v0 >= 0).all() and ((d.strokes - x1) * v0 >= 0).all()
    assert d.stopped and record.violations() == []


def test_speed_violation_with_hold_policy_stops():
    d, record = tracked(ticks=300)
    first = len(record.rows)
    fast = target(v=(0.3, 0.0, 0.0))
    run(record, fast, 100, start_tick=300)
    assert d.state is TickState.HOLD_UNREACHABLE and 'speed' in d.state_text()
    check_stop(record, first, TickState.HOLD_UNREACHABLE)
    assert record.violations() == []


def test_a_stale_stop_after_an_unreachable_one_does_not_repeat_its_reasons():
    d, record = tracked(ticks=200)
    record.tick(T0 + 200 * PERIOD, at_rest(lateral=0.3), T0 + 200 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE and d.violation_text()
    record.tick(T0 + 201 * PERIOD + SEC, STEADY, T0, PERIOD)
    assert d.state is TickState.HOLD_STALE
    assert d.violation_text() == '' and d.state_text() == TickState.HOLD_STALE.text


# ---------------------------------------------------------------- scale_speed
def test_scale_speed_time_scales_the_rates_and_moves_within_the_limits():
    s = NodeSettings(unreachable_policy='scale_speed')
    d = started_decider(s, strokes_of(at_rest()))
    record = StreamRecord(d)
    run(record, at_rest(), 3)
    # Moving at 0.3 m/s and accelerating: three times the 0.1 m/s limit.
    fast = target(advance=0.5, v=(0.3, 0.0, 0.0), w=ZERO, a=(0.01, 0.0, 0.0), alpha=ZERO)
    sol = expected(fast, 0.0)
    assert not sol.feasible and {v.limit for v in sol.violations} == {'speed'}
    assert record.tick(T0 + 3 * PERIOD, fast, T0 + 3 * PERIOD, PERIOD) is True
    assert d.state is TickState.SCALED
    # The one time scaling (the core's time_scale): k |v| <= m V and k^2 |a| <= m A.
    m = TIME_SCALE_MARGIN
    k = min(1.0, float(np.min(m * VMAX / np.abs(sol.velocities))),
            float(np.sqrt(np.min(m * AMAX / np.abs(sol.accelerations)))))
    assert d.scale == pytest.approx(k, rel=1e-12) and d.scale == pytest.approx(m / 3, rel=1e-3)
    assert 'speed' in d.state_text() and d.state_text().startswith(TickState.SCALED.text)
    # The guidance runs away at 0.3 m/s for 2 s: the stream follows within the limits.
    run(record, fast, 200, start_tick=4)
    assert set(record.states[3:]) == {TickState.SCALED}
    assert record.violations() == []
    _, s_, v, a = record.arrays()
    assert (np.diff(s_[3:], axis=0) > 0).all()                  # on its way, never back
    assert v[-1].min() > 0.9 * AMAX * 200 * DT                  # at the acceleration limit
    # Once the target slows down, a transition toward it, then tracking again.
    run(record, at_rest(advance=0.6), 1500, start_tick=204)
    assert record.violations() == [] and d.state is TickState.TRACKING


def test_scale_speed_cannot_fix_strokes_or_sway_and_stops():
    s = NodeSettings(unreachable_policy='scale_speed')
    d, record = tracked(ticks=300, settings=s)
    for i, bad in enumerate((target(advance=3.0, v=(0.3, 0.0, 0.0)), target(lateral=0.3))):
        first = len(record.rows)
        run(record, bad, 200, start_tick=300 + 400 * i)
        assert d.state is TickState.HOLD_UNREACHABLE
        if i == 0:
            check_stop(record, first, TickState.HOLD_UNREACHABLE)
        run(record, STEADY, 200, start_tick=500 + 400 * i)
    assert record.violations() == []


# ---------------------------------------------------------------- guard and faults
class _FakeSolution:
    """What solve returns, flagged feasible, with chosen numbers (for the guard tests)."""

    def __init__(self, strokes, velocities, accelerations):
        self.feasible, self.violations = True, []
        self.setpoint = np.array((strokes, velocities, accelerations))
        self.strokes, self.velocities, self.accelerations = self.setpoint


def test_guard_refusal_stops_and_names_the_value(monkeypatch):
    d, record = tracked(ticks=300)
    first = len(record.rows)
    real = setpoints.solve_ahead

    def nan_velocity(*args, **kwargs):
        sol = real(*args, **kwargs)
        v = sol.velocities.copy()
        v[6] = np.nan
        return _FakeSolution(sol.strokes, v, sol.accelerations)

    monkeypatch.setattr(setpoints, 'solve_ahead', nan_velocity)
    run(record, STEADY, 100, start_tick=300)
    assert d.state is TickState.HOLD_GUARD
    check_stop(record, first, TickState.HOLD_GUARD)
    assert d.guard_reason == 'output guard refused cylinder 7 velocity nan'
    assert d.infeasible is None
    assert d.state_text() == TickState.HOLD_GUARD.text + ': ' + d.guard_reason
    monkeypatch.undo()
    run(record, STEADY, 900, start_tick=400)
    assert d.state is TickState.TRACKING and record.violations() == []


def test_guard_of_stricter_limits_refuses_a_solution_feasible_for_the_solver():
    d, record = tracked(at_rest(), ticks=5)
    d.guard = OutputGuard(machine_with(max_speed_m_s=0.005))   # solve still uses 0.1 m/s
    assert record.tick(T0 + 5 * PERIOD, STEADY, T0 + 5 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_GUARD
    assert d.guard_reason.startswith('output guard refused cylinder ')
    assert ' velocity 0.0' in d.guard_reason
    assert_at_rest(d, strokes_of(at_rest()))               # stopped: it was at rest already


def test_set_machine_applies_new_limits_and_the_stream_goes_on():
    d, record = tracked(ticks=300)
    # Same limits, in the middle of an accelerating transition: the stream goes on as if
    # nothing happened (strokes, velocities and accelerations kept).
    ahead = at_rest(advance=0.6)
    run(record, ahead, 20, start_tick=300)
    assert d.state is TickState.TRANSITION and np.abs(d.accelerations).max() > 0.5 * AMAX
    d.set_machine(machine_with(max_speed_m_s=VMAX, max_accel_m_s2=AMAX))
    run(record, ahead, 20, start_tick=320)
    assert record.violations() == [] and d.state is TickState.TRANSITION
    run(record, STEADY, 1000, start_tick=340)
    assert record.violations() == [] and d.state is TickState.TRACKING
    # A speed limit below the stream's speed: the target is unreachable at once, and the
    # stream decelerates under the limits it runs on (no velocity jump, the pair across the
    # change included) until it is within the new ones, which then take over.
    old = d.machine.limit_bounds
    d.set_machine(machine_with(max_speed_m_s=0.005))
    first = len(record.rows)
    run(record, STEADY, 10, start_tick=1340)
    assert d.state is TickState.HOLD_UNREACHABLE and 'speed' in d.state_text()
    assert d.limits_pending and (d.generator.max_speed == VMAX).all()
    switched = None
    for k in range(1350, 4350):
        run(record, STEADY, 1, start_tick=k)
        if switched is None and not d.limits_pending:
            switched = len(record.rows) - 1
    assert switched is not None
    assert (d.guard.bounds.max_speed == 0.005).all()
    assert (d.generator.max_speed == 0.005).all()
    # The old limits' rules through the change and the deceleration, the new ones after.
    assert d.started and record.violations(bounds=old, start=first - 1) == []
    assert record.violations(start=switched) == []
    assert np.abs(record.arrays(switched)[2]).max() <= 0.005 * (1 + 1e-9)


def test_set_machine_refuses_limits_the_stream_cannot_use():
    d = make_decider()
    with pytest.raises(ValueError, match='max_speed'):
        d.set_machine(machine_with(max_speed_m_s=0.0))       # 0: the core's "no limit"


def test_exception_in_the_tick_stops_with_the_fault_and_the_next_valid_tick_recovers(
        monkeypatch):
    d, record = tracked(ticks=300)
    first = len(record.rows)

    def boom(*args, **kwargs):
        raise RuntimeError('boom')

    monkeypatch.setattr(setpoints, 'solve_ahead', boom)       # extrapolation and IK, one call
    for k in range(300, 400):
        assert record.tick(T0 + k * PERIOD, STEADY, T0 + k * PERIOD, PERIOD) is True  # no raise
    assert d.state is TickState.HOLD_FAULT
    check_stop(record, first, TickState.HOLD_FAULT)
    assert d.fault == 'RuntimeError: boom'
    assert d.state_text() == TickState.HOLD_FAULT.text + ': RuntimeError: boom'
    monkeypatch.undo()
    tgt = at_rest(advance=0.51)
    run(record, tgt, 900, start_tick=400)
    assert d.state is TickState.TRACKING and record.violations() == []
    np.testing.assert_allclose(d.strokes, strokes_of(tgt), rtol=0, atol=1e-9)


def test_a_fault_on_a_late_tick_steps_over_the_real_gap(monkeypatch):
    """The fault path's stop uses the tick's own dt (3 periods here), not one period."""
    d, record = tracked(ticks=300)
    monkeypatch.setattr(setpoints, 'solve_ahead', lambda *a, **k: 1 / 0)
    record.tick(T0 + 302 * PERIOD, STEADY, T0 + 302 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_FAULT
    assert record.violations() == []


def test_a_failing_generator_holds_the_last_published_strokes(monkeypatch):
    d, record = tracked(ticks=200)
    published = d.strokes.copy()

    def broken(*args, **kwargs):
        raise FloatingPointError('generator')

    monkeypatch.setattr(d.generator, 'step_setpoint', broken)
    monkeypatch.setattr(d.generator, 'stop', broken)
    assert d.tick(T0 + 200 * PERIOD, STEADY, T0 + 200 * PERIOD, PERIOD) is True
    assert d.state is TickState.HOLD_FAULT and d.fault == 'FloatingPointError: generator'
    assert_at_rest(d, published)


def test_a_malformed_target_is_a_fault_not_a_crash():
    d, record = tracked(ticks=200)
    bad = types.SimpleNamespace(position=np.zeros(2))
    assert d.tick(T0 + 200 * PERIOD, bad, T0 + 200 * PERIOD, PERIOD) is True
    assert d.state is TickState.HOLD_FAULT and d.fault.startswith('AttributeError')


def test_fault_before_anything_was_published_publishes_nothing(monkeypatch):
    d = make_decider(NO_FEEDBACK)
    monkeypatch.setattr(setpoints, 'solve', lambda *a, **k: 1 / 0)
    assert d.tick(T0, target(), T0, PERIOD) is False
    assert d.state is TickState.HOLD_FAULT and d.fault.startswith('ZeroDivisionError')
    assert d.held is None and not d.started


def test_published_values_never_lie_beyond_a_limit_even_within_the_tolerance(monkeypatch):
    b = BOUNDS
    edge_strokes = strokes_of(at_rest())
    edge_strokes[0], edge_strokes[1] = b.stroke_max[0] + 0.5e-9, b.stroke_min[1] - 0.5e-9
    d = started_decider(strokes=np.clip(edge_strokes, b.stroke_min, b.stroke_max))

    def on_the_edge(*args, **kwargs):
        return _FakeSolution(edge_strokes.copy(), np.zeros(N), np.zeros(N))

    monkeypatch.setattr(setpoints, 'solve_ahead', on_the_edge)
    record = StreamRecord(d)
    run(record, at_rest(), 3)
    assert d.state is TickState.TRACKING
    assert d.strokes[0] == b.stroke_max[0] and d.strokes[1] == b.stroke_min[1]
    np.testing.assert_array_equal(d.held, d.strokes)
    for row in record.rows:
        assert (row[1] <= b.stroke_max).all() and (row[1] >= b.stroke_min).all()
        assert (np.abs(row[2]) <= b.max_speed).all() and (np.abs(row[3]) <= b.max_accel).all()
