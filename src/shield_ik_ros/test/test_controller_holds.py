"""Holds, recoveries, ring-less stops and the following error through TickController.step.

Each case drives the controller as the node does (inputs as plain numbers, one step per tick on
a synthetic clock, parameter requests through ParameterChanges: controller_rig.Rig) and checks
the published stream, the state and the diagnostics the node would publish for it. These were
process tests over DDS; only their wiring stays in test/ (docs/testing.md). No rclpy.
"""

import numpy as np
import pytest
from shield_ik_core import extrapolate, solve, Target

from controller_rig import Rig
from logic_harness import feasible_position, IDENTITY, MACHINE, MS, N
from shield_ik_ros.diagnostics import DiagnosticsReporter, Level
from shield_ik_ros.setpoints import TickState

AMAX = float(MACHINE.limit_bounds.max_accel.max())
#: Ticks a condition may take on the synthetic clock (100 Hz: 30 s), far beyond any here.
LIMIT = 3000


def feasibility(rig):
    """The 'feasibility' report the node would publish now: (Report, {key: value})."""
    report = DiagnosticsReporter.feasibility(rig.c.decider, rig.c.following, rig.c.lifecycle)
    return report, dict(report.values)


def tick_until(rig, predicate, before_tick=None, limit=LIMIT):
    """Tick (calling ``before_tick()`` first each time) until ``predicate()``; fails after
    ``limit`` ticks."""
    for _ in range(limit):
        if predicate():
            return
        if before_tick is not None:
            before_tick()
        rig.tick()
    raise AssertionError(f'not reached in {limit} ticks: {rig.results[-1].status}')


def at_rest_since(rig):
    """Number of published rows at the end that are at rest on the same strokes."""
    k = len(rig.rows)
    while k > 0 and not rig.rows[k - 1][2].any() and not rig.rows[k - 1][3].any() and \
            np.array_equal(rig.rows[k - 1][1], rig.rows[-1][1]):
        k -= 1
    return len(rig.rows) - k


def state(rig):
    """The last tick's TickState (None before the first tick)."""
    return rig.results[-1].status.state if rig.results else None


class Line:
    """Guidance along ``p0 + v t`` (level), its poses stamped now, its twist sent with each."""

    def __init__(self, rig, p0, v):
        self.rig, self.p0, self.v, self.t0 = rig, np.asarray(p0, float), float(v), rig.now_ns

    def at(self, t_ns):
        return self.p0 + [self.v * (t_ns - self.t0) * 1e-9, 0.0, 0.0]

    def send(self, pose=True, twist=True):
        r = self.rig
        if pose:
            assert r.pose(tuple(self.at(r.now_ns))) is None
        if twist:
            assert r.c.on_twist((self.v, 0.0, 0.0, 0.0, 0.0, 0.0), r.now_ns) is None

    def exact(self):
        """The output is the core's solution of the line at the setpoint's time (1e-9)."""
        r = self.rig
        sol = solve(MACHINE, self.at(r.stamp_ns + r.c.settings.lead_ns), IDENTITY,
                    velocity=np.array([self.v, 0.0, 0.0]))
        return bool(np.allclose(r.out[0], sol.strokes, rtol=0, atol=1e-9)
                    and np.allclose(r.out[1], sol.velocities, rtol=0, atol=1e-9))


def tracked_line(v=0.01, **settings):
    """A rig (no feedback) tracking a line moving at ``v`` m/s exactly."""
    rig = Rig(require_feedback=False, **settings)
    line = Line(rig, feasible_position(0.5), v)
    tick_until(rig, lambda: rig.rows and state(rig) is TickState.TRACKING and line.exact(),
               line.send)
    return rig, line


def static(rig, position, twist=False):
    """Send ``position`` (level, at rest) freshly stamped (with ``twist``, a zero twist too)
    until the stream tracks it exactly; returns its strokes."""
    expected = solve(MACHINE, position, IDENTITY).strokes

    def send():
        rig.pose(tuple(position))
        if twist:
            rig.c.on_twist((0.0,) * 6, rig.now_ns)
    tick_until(rig, lambda: rig.rows and state(rig) is TickState.TRACKING
               and np.allclose(rig.out[0], expected, rtol=0, atol=1e-9)
               and not rig.out[1].any(), send)
    return expected


# ---------------------------------------------------------------- stale guidance
def test_stale_guidance_stops_under_control_while_the_twist_keeps_coming_then_recovers():
    """Was test/test_node_holds.py::test_stale_guidance_holds_and_reports_error_then_recovers."""
    rig, line = tracked_line(input_timeout_s=0.3)
    last_pose_ns = rig.now_ns
    line.send()
    first = len(rig.rows)
    # The poses stop, the twist keeps coming: a controller that went on extrapolating the
    # stale pose would publish moving strokes and non-zero velocities.
    tick_until(rig, lambda: state(rig) is TickState.HOLD_STALE and at_rest_since(rig) >= 10,
               lambda: line.send(pose=False))
    report, _ = feasibility(rig)
    assert report.level is Level.ERROR and 'guidance stale' in report.message
    inputs = DiagnosticsReporter().inputs(rig.c.inputs, state(rig), rig.now_ns)
    assert inputs.level is Level.ERROR and 'stale' in inputs.message
    assert {r.status.state for r in rig.results[-10:]} == {TickState.HOLD_STALE}
    # Held where the stop from tracking ends: the line's strokes when it went stale
    # (input_timeout_s after the last pose) plus the braking distance v^2 / (2 max_accel)
    # of the common stop (every cylinder moves at about the same speed here).
    stale = solve(MACHINE, line.at(last_pose_ns + int(0.3e9)), IDENTITY,
                  velocity=np.array([line.v, 0.0, 0.0]))
    braking = stale.velocities * (np.abs(stale.velocities).max() / AMAX) / 2
    np.testing.assert_allclose(rig.out[0], stale.strokes + braking, rtol=0, atol=2e-4)
    assert np.abs(rig.rows[first][2]).max() > 0.009          # it was moving when it went stale
    # Recovery by itself when a valid target returns (and a zero twist), through a limited
    # transition.
    static(rig, feasible_position(0.6), twist=True)
    assert feasibility(rig)[0].level is Level.OK
    assert DiagnosticsReporter().inputs(rig.c.inputs, state(rig), rig.now_ns).level is Level.OK
    assert rig.violations() == []


def test_a_twist_stream_that_stops_counts_as_zero_and_the_poses_are_tracked_at_rest():
    """Was test/test_node_holds.py::test_a_twist_stream_that_stops_is_reported_stale_and_
    counts_as_zero."""
    rig, line = tracked_line(input_timeout_s=0.3)
    assert np.all(rig.out[1] > 0.009)
    here = tuple(line.at(rig.now_ns))
    reporter = DiagnosticsReporter()
    reporter.inputs(rig.c.inputs, state(rig), rig.now_ns)       # nothing rejected so far
    expired = []

    def pose_only():
        rig.pose(here)
        expired.extend(rig.c.expired)
    tick_until(rig, lambda: expired, pose_only)
    assert expired == ['target_twist'] and rig.c.inputs.twist is None
    report = reporter.inputs(rig.c.inputs, state(rig), rig.now_ns)
    assert report.level is Level.WARN and 'target_twist stale' in report.message
    # The stale twist counts as zero: the stream comes to rest on the poses (a limited
    # transition, not a stop), then tracks them exactly, at rest. A controller that kept the
    # stale twist would extrapolate every fresh pose with it and never track.
    since = len(rig.results)
    rest = static(rig, here)
    rig.tick(5, guidance=False)
    assert not any(r.status.state.is_hold for r in rig.results[since:])
    for _, strokes, velocities, accelerations, _ in rig.rows[-5:]:
        np.testing.assert_allclose(strokes, rest, rtol=0, atol=1e-9)
        assert not velocities.any() and not accelerations.any()
    assert feasibility(rig)[0].level is Level.OK
    assert rig.violations() == []


# ---------------------------------------------------------------- unreachable targets
UNREACHABLE = feasible_position(2.5)       # every stroke past the 2.15 m maximum


def test_an_unreachable_pose_holds_naming_every_cylinder_and_the_limit_then_recovers():
    """Was test/test_node_holds.py::test_unreachable_pose_holds_naming_cylinders_and_limits."""
    rig = Rig(require_feedback=False, input_timeout_s=5.0)
    reachable = static(rig, feasible_position(0.5))
    first = len(rig.rows)
    for _ in range(20):
        rig.pose(UNREACHABLE)
        assert rig.tick().publish
    assert state(rig) is TickState.HOLD_UNREACHABLE
    report, kv = feasibility(rig)
    assert report.level is Level.ERROR and 'unreachable' in report.message
    assert kv['cylinders at fault'].split() == [str(i) for i in range(1, N + 1)]
    assert 'stroke_max' in kv['limits at fault'].split()
    assert 'cylinder 1: stroke_max' in kv['violations']
    assert f'cylinder {N}: stroke_max' in kv['violations']
    # At rest on the target, the hold is where the stream stood: nothing moves.
    for _, strokes, velocities, accelerations, _ in rig.rows[first:]:
        np.testing.assert_allclose(strokes, reachable, rtol=0, atol=1e-9)
        assert not velocities.any() and not accelerations.any()
    # Back to a reachable target: tracking again, after a limited transition.
    static(rig, feasible_position(0.55))
    assert feasibility(rig)[0].level is Level.OK
    assert rig.violations() == []


def test_an_unreachable_first_target_publishes_nothing():
    """Was test/test_node_holds.py::test_unreachable_first_target_publishes_nothing."""
    rig = Rig(require_feedback=False)
    for _ in range(30):
        rig.pose(UNREACHABLE)
        rig.tick()
    assert not any(r.publish for r in rig.results) and not rig.rows
    assert state(rig) is TickState.HOLD_UNREACHABLE
    assert feasibility(rig)[0].level is Level.ERROR


def test_a_speed_limit_breach_holds_or_is_time_scaled_by_the_policy():
    """Was test/test_node_holds.py::test_speed_limit_breach_holds_or_scales_by_policy."""
    # One pose extrapolated with its twist (no new poses): a long timeout and horizon.
    rig = Rig(require_feedback=False, input_timeout_s=60.0, max_extrapolation_s=60.0)
    start = feasible_position(0.2)          # low in the stroke range: reachable for ~6 s
    at_start = static(rig, start)
    # 0.3 m/s advance, three times the 0.1 m/s stroke speed limit, and a yaw rate that gives
    # each cylinder its own speed (0.285 .. 0.315 m/s).
    v, w = np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 0.005])
    stamp = rig.now_ns
    assert rig.pose(start, stamp_ns=stamp) is None
    target = Target(np.array(start), np.eye(3), v, w, np.zeros(3), np.zeros(3))

    def twist():
        assert rig.c.on_twist((*v, *w), rig.now_ns) is None
    first = len(rig.rows)
    for _ in range(10):
        twist()
        rig.tick()
    # The hold policy: the cylinders (at rest on the start) do not move toward it.
    assert state(rig) is TickState.HOLD_UNREACHABLE
    report, kv = feasibility(rig)
    assert report.level is Level.ERROR and 'speed' in kv['limits at fault'].split()
    for _, strokes, velocities, accelerations, _ in rig.rows[first:]:
        np.testing.assert_allclose(strokes, at_start, rtol=0, atol=1e-9)
        assert not velocities.any() and not accelerations.any()
    # scale_speed: the target time-scaled onto the limits (k ~ 1/3), WARN; the stream moves
    # toward it within the limits, every cylinder on one time scaling: its velocities are one
    # common fraction (<= k) of the full target's.
    assert rig.set(unreachable_policy='scale_speed') == {}
    scaled = []
    for _ in range(30):
        twist()
        rig.tick()
        scaled.append((rig.stamp_ns + rig.c.settings.lead_ns, rig.out[0].copy(),
                       rig.out[1].copy()))
    assert state(rig) is TickState.SCALED
    report, kv = feasibility(rig)
    assert report.level is Level.WARN and 'scale' in report.message
    k = float(kv['scale factor'])
    assert 0.3 < k < 0.34
    for for_ns, _, velocities in scaled[10:]:
        full = solve(MACHINE, extrapolate(target, (for_ns - stamp) * 1e-9))
        ratio = velocities / full.velocities
        assert 0.0 < ratio.min() and ratio.max() <= k * (1 + 1e-6), ratio
        assert np.ptp(ratio) <= 1e-4 * ratio.max(), ratio
    assert np.all(scaled[-1][1] > scaled[10][1])
    assert rig.violations() == []


# ---------------------------------------------------------------- bad inputs
def test_each_bad_pose_is_rejected_and_the_setpoints_stay():
    """Was the policy half of test/test_node_bad_inputs.py::test_each_bad_pose_is_rejected_and_
    setpoints_stay (every variant of each reason: test_inputs.py)."""
    rig = Rig(require_feedback=False, input_timeout_s=30.0, max_future_stamp_s=1.0)
    position = feasible_position(0.6)
    held = static(rig, position)
    held_stamp = rig.now_ns
    rig.tick(50, guidance=False)            # the held pose ages 0.5 s
    reporter = DiagnosticsReporter()
    far = tuple(np.array(position) + [0.3, 0.0, 0.0])   # valid geometry: only the defect
    now = rig.now_ns
    cases = [('non_finite', dict(position=far, quaternion=(0.0, 0.0, np.nan, 1.0))),
             ('bad_quaternion', dict(position=far, quaternion=(0.0, 0.0, 0.0, 1.5))),
             ('wrong_frame_id', dict(position=far, frame_id='map')),
             ('future_stamp', dict(position=far, stamp_ns=now + 10_000 * MS)),
             ('older_than_held', dict(position=far, stamp_ns=held_stamp - 100 * MS)),
             ('out_of_bounds', dict(position=(1e300, 0.0, 0.0)))]
    for reason, kwargs in cases:
        rejection = rig.pose(**kwargs)
        assert rejection is not None and rejection.reason == reason, (reason, rejection)
        report = reporter.inputs(rig.c.inputs, state(rig), rig.now_ns)
        assert report.level is Level.WARN, report.message
        assert f'target_pose: {reason}' in dict(report.values)['last rejected']
        rig.tick(5, guidance=False)
        for _, strokes, velocities, accelerations, _ in rig.rows[-5:]:
            np.testing.assert_allclose(strokes, held, rtol=0, atol=1e-9)
            assert not velocities.any() and not accelerations.any()
    assert state(rig) is TickState.TRACKING


def test_non_finite_twist_and_accel_are_rejected_and_the_held_ones_stay():
    """Was test/test_node_bad_inputs.py::test_non_finite_twist_and_accel_are_rejected_and_the_
    held_ones_stay."""
    # One pose, extrapolated with the held twist and accel (a long horizon): once the stream
    # tracks it, every setpoint is the exact solution of that extrapolation, which shows which
    # twist and accel are held (a zeroed or non-finite one would make it something else).
    rig = Rig(require_feedback=False, input_timeout_s=30.0, max_extrapolation_s=30.0)
    position = feasible_position(0.6)
    twist, accel = (0.01, 0.0, 0.0, 0.0, 0.0, 0.002), (0.001, 0.0, 0.0, 0.0, 0.0, 0.0)
    stamp = rig.now_ns
    target = Target(np.array(position), np.eye(3), *(np.array(x, float) for x in (
        twist[:3], twist[3:], accel[:3], accel[3:])))

    def inputs():
        rig.c.on_twist(twist, rig.now_ns)
        rig.c.on_accel(accel, rig.now_ns)

    def as_expected():
        sol = solve(MACHINE, extrapolate(target, (rig.stamp_ns + rig.c.settings.lead_ns
                                                  - stamp) * 1e-9))
        return (np.allclose(rig.out[0], sol.strokes, rtol=0, atol=1e-9)
                and np.allclose(rig.out[1], sol.velocities, rtol=0, atol=1e-12)
                and np.allclose(rig.out[2], sol.accelerations, rtol=0, atol=1e-12))
    assert rig.pose(position, stamp_ns=stamp) is None
    tick_until(rig, lambda: rig.rows and state(rig) is TickState.TRACKING and as_expected(),
               inputs)
    bad_twist = rig.c.on_twist((0.01, np.nan, 0.0, 0.0, 0.0, 0.0), rig.now_ns)
    bad_accel = rig.c.on_accel((0.0, 0.0, 0.0, np.inf, 0.0, 0.0), rig.now_ns)
    assert (bad_twist.reason, bad_accel.reason) == ('non_finite', 'non_finite')
    assert 'target_accel: non_finite' in str(rig.c.inputs.last_rejection)
    for _ in range(200):
        rig.tick()
        assert as_expected(), rig.out
    # The held rates moved the strokes along.
    assert np.max(np.abs(rig.out[0] - solve(MACHINE, target).strokes)) > 1e-3


def test_stale_or_unstamped_poses_before_any_target_are_rejected_and_nothing_is_published():
    """Was test/test_node_bad_inputs.py::test_pose_older_than_input_timeout_is_rejected_before_
    any_target."""
    rig = Rig(require_feedback=False, input_timeout_s=0.5)
    assert rig.pose(stamp_ns=rig.now_ns - 3000 * MS).reason == 'too_old'
    assert rig.pose(stamp_ns=0).reason == 'zero_stamp'
    rig.tick(30)
    assert not rig.rows and state(rig) is TickState.WAITING
    report = DiagnosticsReporter().inputs(rig.c.inputs, state(rig), rig.now_ns)
    assert report.level is Level.WARN and 'target_pose: zero_stamp' in dict(
        report.values)['last rejected']


# ---------------------------------------------------------------- with feedback
class Follower:
    """Perfect cylinders: joint_states are the last setpoint, except ``stuck`` (index) ones,
    which stay where they were."""

    def __init__(self, rig, strokes, stuck=()):
        self.rig, self.strokes, self.stuck = rig, np.array(strokes, float), list(stuck)

    def measure(self):
        if self.rig.rows:
            moved = self.rig.out[0].copy()
            moved[self.stuck] = self.strokes[self.stuck]
            self.strokes = moved
        assert self.rig.joint_state(self.strokes) is None


def test_a_stalled_cylinder_trips_the_following_error_stop_naming_it_latched():
    """Was test/test_node_stream.py::test_a_stalled_cylinder_trips_the_following_error_stop_
    named."""
    rig = Rig(following_error_warn_m=0.005, following_error_max_m=0.01)
    base = feasible_position(0.6)
    cylinders = Follower(rig, solve(MACHINE, base, IDENTITY).strokes, stuck=[4])
    target = tuple(np.array(base) + [0.1, 0.0, 0.0])

    def step():
        rig.pose(target)
        cylinders.measure()
    tick_until(rig, lambda: state(rig) is TickState.HOLD_FOLLOWING, step)
    report, kv = feasibility(rig)
    assert report.level is Level.ERROR and 'following error' in report.message
    assert 'cylinder_05' in report.message
    assert 'cylinder_05' in kv['stop reason'] and 'cylinder_04' not in kv['stop reason']
    # The stop is controlled and stays latched while the guidance goes on.
    tick_until(rig, lambda: at_rest_since(rig) >= 10, step)
    assert state(rig) is TickState.HOLD_FOLLOWING
    assert feasibility(rig)[1]['state'] == \
        'controlled stop: following error beyond following_error_max_m'
    assert rig.violations() == []


def test_jump_unreachable_recovery_and_stale_guidance_keep_the_closed_loop_stream_safe():
    """Was test/test_node_stream.py::test_jump_unreachable_recovery_and_stale_guidance_keep_the_
    stream_safe (fake_hydraulics here: a perfect follower)."""
    rig = Rig(input_timeout_s=1.0)
    base = np.array(feasible_position(0.6))
    start = solve(MACHINE, base, IDENTITY).strokes
    cylinders = Follower(rig, start)

    def exact_on(position):
        expected = solve(MACHINE, position, IDENTITY).strokes

        def step():
            rig.pose(tuple(position))
            cylinders.measure()
        tick_until(rig, lambda: rig.rows and np.allclose(rig.out[0], expected, rtol=0,
                                                         atol=1e-9), step)
    exact_on(base)
    np.testing.assert_array_equal(rig.rows[0][1], start)   # the first setpoint: measured
    # A 50 mm jump of the target (a re-initialised guidance system).
    jumped = base + [0.05, 0.0, 0.0]
    exact_on(jumped)
    # An unreachable target (beyond the sway limit): controlled stop, ERROR naming it.
    unreachable = jumped + [0.0, 0.4, 0.0]

    def push_unreachable():
        rig.pose(tuple(unreachable))
        cylinders.measure()
    tick_until(rig, lambda: state(rig) is TickState.HOLD_UNREACHABLE, push_unreachable)
    report, _ = feasibility(rig)
    assert report.level is Level.ERROR and 'unreachable' in report.message
    # Recovery to a reachable target 80 mm from where the stream stopped.
    exact_on(jumped + [0.08, 0.0, 0.0])
    # Stale guidance (input_timeout_s 1 s): a controlled stop, at rest, ERROR.
    tick_until(rig, lambda: state(rig) is TickState.HOLD_STALE and at_rest_since(rig) >= 5,
               cylinders.measure)
    report, _ = feasibility(rig)
    assert report.level is Level.ERROR and 'guidance stale' in report.message
    assert rig.violations() == []


# ---------------------------------------------------------------- limits at run time
def test_a_lowered_speed_limit_stops_under_control_and_a_raised_one_tracks_again():
    """Was test/test_node_parameters.py::test_limit_change_rebuilds_the_machine."""
    rig = Rig(require_feedback=False, input_timeout_s=60.0, max_extrapolation_s=60.0)
    speed = 0.02
    position = feasible_position(0.5)
    stamp = rig.now_ns
    target = Target(np.array(position), np.eye(3), np.array([speed, 0.0, 0.0]), np.zeros(3),
                    np.zeros(3), np.zeros(3))
    assert rig.pose(position, stamp_ns=stamp) is None

    def twist():
        rig.c.on_twist((speed, 0.0, 0.0, 0.0, 0.0, 0.0), rig.now_ns)

    def exact():
        sol = solve(MACHINE, extrapolate(target, (rig.stamp_ns + rig.c.settings.lead_ns
                                                  - stamp) * 1e-9))
        return (np.allclose(rig.out[0], sol.strokes, rtol=0, atol=1e-9)
                and np.allclose(rig.out[1], sol.velocities, rtol=0, atol=1e-9))
    tick_until(rig, lambda: rig.rows and state(rig) is TickState.TRACKING and exact(), twist)
    assert np.all(rig.out[1] > 0.9 * speed)
    # 0.02 m/s is within the default 0.1 m/s; a 0.01 m/s limit makes it infeasible: a
    # controlled stop (the rig judges each pair by the limits it was on), then a standstill.
    assert rig.set(**{'limits.max_speed_m_s': 0.01}) == {}
    tick_until(rig, lambda: at_rest_since(rig) >= 5, twist)
    assert state(rig) is TickState.HOLD_UNREACHABLE
    assert 'speed' in feasibility(rig)[1]['limits at fault'].split()
    # 0 (the core's "no limit") is refused, the stream needs a finite one: 0.01 stays.
    assert 'limits.max_speed_m_s' in rig.set(**{'limits.max_speed_m_s': 0.0})
    assert rig.in_force()['limits.max_speed_m_s'] == 0.01
    # A higher limit: feasible again; the stream catches up (a limited transition) and tracks
    # it exactly, velocities back.
    assert rig.set(**{'limits.max_speed_m_s': 0.2}) == {}
    tick_until(rig, lambda: state(rig) is TickState.TRACKING and exact(), twist)
    rig.tick(5)
    assert exact() and np.all(rig.out[1] > 0.9 * speed)
    assert rig.violations() == []


@pytest.mark.parametrize('require_feedback', [False, True])
def test_deactivation_mid_move_is_a_controlled_stop_then_silence(require_feedback):
    """Was the policy half of test/test_node_stream.py::test_lifecycle_driven_from_outside_with_
    a_controlled_stop_on_deactivation (the lifecycle services stay there)."""
    rig = Rig(require_feedback=require_feedback)
    base = np.array(feasible_position(0.6))
    cylinders = Follower(rig, solve(MACHINE, base, IDENTITY).strokes)
    far = tuple(base + [0.2, 0.0, 0.0])

    def step():
        rig.pose(far)
        cylinders.measure()
    tick_until(rig, lambda: rig.rows and np.abs(rig.out[1]).max() > 0.05, step)
    rig.c.request(lifecycle='deactivate')
    tick_until(rig, lambda: not rig.results[-1].publish, step)
    assert not rig.rows[-1][2].any() and not rig.rows[-1][3].any()    # stopped at rest
    published = len(rig.rows)
    for _ in range(50):
        step()
        rig.tick()
    assert len(rig.rows) == published                                  # then silent
    assert feasibility(rig)[1]['lifecycle'] == 'inactive'
    assert rig.violations() == []
