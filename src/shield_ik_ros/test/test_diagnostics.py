"""The /diagnostics report contents: texts, levels and key values in each state. No rclpy."""

import math

import numpy as np
import pytest
from shield_ik_core import rotation_exp, strokes, Target
from shield_ik_core.stream import StreamMode

import shield_ik_ros.setpoints as setpoints
from logic_harness import (feasible_position, IDENTITY, MACHINE, make_decider, MS, N, SEC,
                           started_decider, T0)
from shield_ik_ros.diagnostics import DiagnosticsReporter, Level, Report
from shield_ik_ros.feedback import (FEEDBACK_REJECT_REASONS, FollowingError, PoseFromStrokes,
                                    StrokeFeedback)
from shield_ik_ros.inputs import GuidanceInputs, HeldPose, REJECT_REASONS, TOPICS
from shield_ik_ros.settings import NodeSettings
from shield_ik_ros.setpoints import TickState
from shield_ik_ros.timing import TickStats

P0 = feasible_position()
PERIOD = 10 * MS
TWIST = (0.01, 0.0, 0.0, 0.0, 0.0, 1e-4)


def keys(report):
    return dict(report.values)


def check_report(report, part):
    assert isinstance(report, Report) and report.part == part
    assert isinstance(report.level, Level)
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in report.values)
    assert len(keys(report)) == len(report.values)       # no key twice


def test_levels_are_the_diagnostic_status_bytes():
    assert (Level.OK, Level.WARN, Level.ERROR) == (0, 1, 2)


# ---------------------------------------------------------------- inputs
def test_inputs_no_pose_yet_is_warn_with_never_ages():
    r = DiagnosticsReporter().inputs(GuidanceInputs(NodeSettings()), TickState.WAITING, T0)
    check_report(r, 'inputs')
    assert (r.level, r.message) == (Level.WARN, 'no valid target_pose yet')
    v = keys(r)
    for key in ('target_pose stamp age s', 'target_pose receive age s', 'target_twist age s',
                'target_accel age s'):
        assert v[key] == 'never'
    assert v['twist source'] == 'target_twist' and v['twist frame'] == 'ring'
    assert v['rejected total'] == '0' and v['last rejected'] == 'none'
    assert all(v[f'rejected {reason}'] == '0' for reason in REJECT_REASONS)
    assert all(v[f'received {topic}'] == '0' for topic in TOPICS)


def test_inputs_fresh_is_ok_with_the_ages():
    inputs = GuidanceInputs(NodeSettings())
    inputs.on_pose('ring', T0, P0, IDENTITY, T0 + 2 * MS)
    inputs.on_twist(TWIST, T0 + 5 * MS)
    r = DiagnosticsReporter().inputs(inputs, TickState.TRACKING, T0 + 250 * MS)
    check_report(r, 'inputs')
    assert (r.level, r.message) == (Level.OK, 'inputs fresh')
    v = keys(r)
    assert v['target_pose stamp age s'] == '0.250'
    assert v['target_pose receive age s'] == '0.248'
    assert v['target_twist age s'] == '0.245' and v['target_accel age s'] == 'never'
    assert v['received target_pose'] == '1' and v['received target_twist'] == '1'


def test_inputs_stale_guidance_is_error():
    inputs = GuidanceInputs(NodeSettings())
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    r = DiagnosticsReporter().inputs(inputs, TickState.HOLD_STALE, T0 + 600 * MS)
    assert r.level is Level.ERROR
    assert r.message == 'guidance stale: target_pose 0.600 s old > input_timeout_s 0.5'


def test_inputs_rejections_warn_once_then_ok():
    inputs = GuidanceInputs(NodeSettings())
    reporter = DiagnosticsReporter()
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    assert reporter.inputs(inputs, TickState.TRACKING, T0).level is Level.OK
    inputs.on_pose('map', T0, P0, IDENTITY, T0)
    inputs.on_pose('ring', 0, P0, IDENTITY, T0)
    r = reporter.inputs(inputs, TickState.TRACKING, T0 + MS)
    assert r.level is Level.WARN
    assert r.message == ('2 inputs rejected since the last report; last: target_pose: '
                         'zero_stamp: header.stamp is 0 (the publisher did not stamp the message)')
    v = keys(r)
    assert (v['rejected total'], v['rejected wrong_frame_id'], v['rejected zero_stamp']) == \
        ('2', '1', '1')
    assert v['last rejected'].startswith('target_pose: zero_stamp: ')
    again = reporter.inputs(inputs, TickState.TRACKING, T0 + 2 * MS)
    assert (again.level, again.message) == (Level.OK, 'inputs fresh')
    assert keys(again)['rejected total'] == '2'     # still counted, no longer a warning
    inputs.on_twist((float('nan'),) * 6, T0 + 3 * MS)
    r = reporter.inputs(inputs, TickState.TRACKING, T0 + 4 * MS)
    assert r.level is Level.WARN and r.message.startswith('1 inputs rejected')
    assert 'target_twist: non_finite' in r.message


def test_inputs_stale_beats_rejections_and_no_pose_beats_everything():
    inputs = GuidanceInputs(NodeSettings())
    inputs.on_pose('ring', 0, P0, IDENTITY, T0)
    reporter = DiagnosticsReporter()
    assert reporter.inputs(inputs, TickState.WAITING, T0).message == 'no valid target_pose yet'
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    inputs.on_pose('map', T0, P0, IDENTITY, T0)
    assert reporter.inputs(inputs, TickState.HOLD_STALE, T0 + SEC).level is Level.ERROR


@pytest.mark.parametrize('streams, text', [
    (('twist',), 'target_twist stale'), (('accel',), 'target_accel stale'),
    (('twist', 'accel'), 'target_twist and target_accel stale')])
def test_inputs_stopped_twist_or_accel_stream_is_warn(streams, text):
    inputs = GuidanceInputs(NodeSettings())
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    for stream in streams:
        getattr(inputs, f'on_{stream}')(TWIST, T0)
    reporter = DiagnosticsReporter()
    assert reporter.inputs(inputs, TickState.TRACKING, T0 + 100 * MS).level is Level.OK
    inputs.on_pose('ring', T0 + 600 * MS, P0, IDENTITY, T0 + 600 * MS)
    inputs.expire(T0 + 600 * MS)
    r = reporter.inputs(inputs, TickState.TRACKING, T0 + 600 * MS)
    assert r.level is Level.WARN
    assert r.message == f'{text} (older than input_timeout_s 0.5): using zero'
    assert keys(r)['target_twist age s'] == ('0.600' if 'twist' in streams else 'never')


def test_inputs_stale_twist_is_not_reported_when_twists_are_derived_from_poses():
    inputs = GuidanceInputs(NodeSettings(derive_twist_from_poses=True))
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    inputs.on_twist(TWIST, T0)
    inputs.on_pose('ring', T0 + 600 * MS, P0, IDENTITY, T0 + 600 * MS)
    inputs.expire(T0 + 600 * MS)
    r = DiagnosticsReporter().inputs(inputs, TickState.TRACKING, T0 + 600 * MS)
    assert (r.level, r.message) == (Level.OK, 'inputs fresh')
    assert keys(r)['twist source'] == 'derived from poses'


# ---------------------------------------------------------------- feasibility
def target(advance=0.5, v=(0.0, 0.0, 0.0), lateral=0.0):
    z = np.zeros(3)
    return Target(np.array(feasible_position(advance, lateral)), np.eye(3), np.array(v, float),
                  z, z, z)


def tracking(settings=None):
    """A decider started at rest on target() (as on the first joint_states), then tracking."""
    d = started_decider(settings, strokes(MACHINE, P0, IDENTITY))
    assert d.tick(T0, target(), T0, PERIOD) and d.state is TickState.TRANSITION   # the start
    assert d.tick(T0 + PERIOD, target(), T0 + PERIOD, PERIOD)
    assert d.state is TickState.TRACKING
    return d


def feasibility(decider, following=None, lifecycle='active'):
    r = DiagnosticsReporter.feasibility(decider, following, lifecycle)
    check_report(r, 'feasibility')
    return r, keys(r)


def _moved(d, tgt=None, stop=None):
    """``d`` after one more tick (the third) toward ``tgt`` (default target()), or ``stop``."""
    d.tick(T0 + 2 * PERIOD, target() if tgt is None else tgt, T0 + 2 * PERIOD, PERIOD, stop)
    return d


def _ring_build(d):
    """``d`` one ring-build tick on: cylinder 1 retracting 10 mm, the others held."""
    targets = d.held.copy()
    targets[0] -= 0.01
    d.hold_strokes(T0 + 2 * PERIOD, PERIOD, targets, np.full(len(targets), 0.05))
    return d


def _stale(d):
    """``d`` a second on with no newer target than the one it had at T0."""
    d.tick(T0 + SEC, target(), T0, PERIOD)
    return d


def _guard_refuses(patch):
    d = tracking()
    patch.setattr(setpoints, 'solve_ahead', lambda *a, **k: type('S', (), dict(
        feasible=True, violations=[], setpoint=np.array((np.full(N, np.inf), np.zeros(N),
                                                         np.zeros(N)))))())
    return _moved(d)


def _tick_raises(patch):
    def boom(*args, **kwargs):
        raise ValueError('math domain error')
    d = tracking()
    patch.setattr(setpoints, 'solve_ahead', boom)
    return _moved(d)


def _stopped_from_outside(stop, reason):
    def reach(patch):
        d = tracking()
        d.stop_reason = reason
        return _moved(d, stop=stop)
    return reach


EXTERNAL_STOPS = {
    TickState.HOLD_FOLLOWING: 'following error cylinder_03 +25.00 mm (max 0.02 m)',
    TickState.HOLD_FEEDBACK: 'joint_states 0.600 s old > feedback_timeout_s 0.5'}

#: A decider in each state, reached as the node's tick reaches it (``patch`` is a monkeypatch
#: for the two states only a broken solve or extrapolation reaches). The tests below start from
#: these; test_feasibility_covers_every_state runs them all itself, so it holds in any order.
IN_STATE = {
    TickState.WAITING_FEEDBACK: lambda patch: make_decider(),
    TickState.WAITING: lambda patch: make_decider(NodeSettings(require_feedback=False)),
    TickState.TRACKING: lambda patch: tracking(),
    TickState.TRANSITION: lambda patch: _moved(tracking(), target(advance=0.55)),
    TickState.HOLD_UNREACHABLE: lambda patch: _moved(tracking(), target(advance=3.0)),
    TickState.HOLD_STALE: lambda patch: _stale(tracking()),
    TickState.SCALED: lambda patch: _moved(tracking(NodeSettings(
        unreachable_policy='scale_speed')), target(advance=0.55, v=(0.3, 0.0, 0.0))),
    TickState.HOLD_GUARD: _guard_refuses,
    TickState.HOLD_FAULT: _tick_raises,
    **{stop: _stopped_from_outside(stop, reason) for stop, reason in EXTERNAL_STOPS.items()},
    TickState.INACTIVE: lambda patch: _moved(tracking(), stop=TickState.INACTIVE),
    TickState.RING_BUILD: lambda patch: _ring_build(tracking()),
}


def test_feasibility_during_a_ring_build_is_ok_saying_so():
    d = IN_STATE[TickState.RING_BUILD](None)
    assert d.state is TickState.RING_BUILD
    r, v = feasibility(d)
    assert r.level is Level.OK and 'ring build' in r.message
    assert v['state'] == TickState.RING_BUILD.text
    assert d.velocities[0] < 0.0 and not d.velocities[1:].any()    # only cylinder 1 moves


def test_feasibility_waiting_for_feedback_is_warn():
    r, v = feasibility(IN_STATE[TickState.WAITING_FEEDBACK](None))
    assert (r.level, r.message) == (Level.WARN, TickState.WAITING_FEEDBACK.text)
    assert v == {'lifecycle': 'active', 'state': TickState.WAITING_FEEDBACK.text,
                 'unreachable_policy': 'hold'}


def test_feasibility_waiting_for_a_target_is_warn():
    d = IN_STATE[TickState.WAITING](None)
    r, v = feasibility(d)
    assert (r.level, r.message) == (Level.WARN, TickState.WAITING.text)
    assert v == {'lifecycle': 'active', 'state': TickState.WAITING.text,
                 'unreachable_policy': 'hold'}
    # Started at the measured strokes, no target yet: holding them at rest, said so.
    d = started_decider()
    assert d.tick(T0, None, 0, PERIOD)
    r, v = feasibility(d)
    assert (r.level, r.message) == (Level.WARN, TickState.WAITING.text)
    assert v['stream'] == StreamMode.STOPPED.value and v['strokes m'].split() == ['0.5000'] * N


def test_feasibility_tracking_is_ok_with_the_strokes():
    d = IN_STATE[TickState.TRACKING](None)
    r, v = feasibility(d)
    assert (r.level, r.message) == (Level.OK, 'all limits hold')
    assert v['state'] == 'tracking' and v['lifecycle'] == 'active'
    assert v['stream'] == StreamMode.TRACKING.value
    assert v['strokes m'] == ' '.join(f'{x:.4f}' for x in d.strokes)
    assert v['strokes m'].split() == ['0.5000'] * N
    assert 'violations' not in v and 'held strokes m' not in v
    assert 'stream time to go s' not in v and 'following error max m' not in v


def test_feasibility_transition_is_ok_with_the_time_to_go():
    d = IN_STATE[TickState.TRANSITION](None)
    assert d.state is TickState.TRANSITION
    go = d.sample.remaining_s
    assert 2.0 < go < 4.0                       # 50 mm at 0.02 m/s^2: about 3.2 s
    r, v = feasibility(d)
    assert (r.level, r.message) == (Level.OK, f'{TickState.TRANSITION.text} ({go:.2f} s to go)')
    assert v['stream'] == StreamMode.TRANSITION.value
    assert v['stream time to go s'] == f'{go:.3f}'
    assert 'strokes m' in v


def test_feasibility_unreachable_is_error_naming_cylinders_and_limits():
    d = IN_STATE[TickState.HOLD_UNREACHABLE](None)
    r, v = feasibility(d)
    assert r.level is Level.ERROR
    assert r.message.startswith(TickState.HOLD_UNREACHABLE.text + ': cylinder 1: stroke_max 3 m '
                                'beyond 2.15 m by 0.85; cylinder 2:')
    assert r.message.endswith(f'; and {N - 4} more')
    assert v['held strokes m'].split() == ['0.5000'] * N
    assert v['stream'] == StreamMode.STOPPED.value       # it was at rest: stopped at once
    assert v['cylinders at fault'] == ' '.join(str(i) for i in range(1, N + 1))
    assert v['limits at fault'] == 'stroke_max'
    assert v['violations'].count('stroke_max') == N and 'more' not in v['violations']
    d.tick(T0 + 3 * PERIOD, target(lateral=0.3), T0 + 3 * PERIOD, PERIOD)
    r, v = feasibility(d)
    assert v['limits at fault'] == 'ring_sway shield_sway'


def test_feasibility_stopping_reports_the_time_to_standstill():
    d = tracking()
    for k in range(2, 100):                          # moving at about 0.02 m/s
        d.tick(T0 + k * PERIOD, target(advance=0.6), T0 + k * PERIOD, PERIOD)
    assert d.state is TickState.TRANSITION
    d.tick(T0 + 100 * PERIOD, target(advance=3.0), T0 + 100 * PERIOD, PERIOD)
    r, v = feasibility(d)
    assert r.level is Level.ERROR and d.state is TickState.HOLD_UNREACHABLE
    assert v['stream'] == StreamMode.STOPPING.value
    assert 0.5 < float(v['stream time to go s']) < 1.1   # v / max_accel
    assert 'held strokes m' in v


def test_feasibility_stale_is_error_without_an_earlier_stops_reasons():
    d = tracking()
    d.tick(T0 + 2 * PERIOD, target(lateral=0.3), T0 + 2 * PERIOD, PERIOD)
    assert d.state is TickState.HOLD_UNREACHABLE
    r, v = feasibility(_stale(d))
    assert (r.level, r.message) == (Level.ERROR, TickState.HOLD_STALE.text)
    assert 'held strokes m' in v and 'violations' not in v


def test_feasibility_scaled_is_warn_with_the_factor():
    d = IN_STATE[TickState.SCALED](None)
    assert d.state is TickState.SCALED
    r, v = feasibility(d)
    assert r.level is Level.WARN
    # 0.3 m/s against 0.1 m/s, onto the time scaling's margin 0.95 of the limit: 0.95 / 3.
    assert r.message.startswith(TickState.SCALED.text + ' by 0.3167: cylinder 1: speed 0.3 m/s')
    assert v['scale factor'] == f'{d.scale:.6g}' and v['unreachable_policy'] == 'scale_speed'
    assert v['limits at fault'] == 'speed'
    assert 'strokes m' in v


def test_feasibility_guard_is_error_with_the_refusal(monkeypatch):
    d = IN_STATE[TickState.HOLD_GUARD](monkeypatch)
    assert d.state is TickState.HOLD_GUARD
    r, v = feasibility(d)
    assert r.level is Level.ERROR
    assert r.message.startswith(TickState.HOLD_GUARD.text + ': output guard refused cylinder 1 '
                                'stroke inf; cylinder 2 stroke inf')
    assert v['output guard'] == d.guard_reason and v['output guard'].endswith('and 19 more')
    assert 'violations' not in v


def test_feasibility_fault_is_error_with_the_exception(monkeypatch):
    d = IN_STATE[TickState.HOLD_FAULT](monkeypatch)
    r, v = feasibility(d)
    assert (r.level, r.message) == (
        Level.ERROR, TickState.HOLD_FAULT.text + ': ValueError: math domain error')
    assert v['internal error'] == 'ValueError: math domain error'
    assert 'held strokes m' in v


@pytest.mark.parametrize('stop, reason', list(EXTERNAL_STOPS.items()))
def test_feasibility_external_stop_is_error_with_its_reason(stop, reason):
    d = IN_STATE[stop](None)
    r, v = feasibility(d)
    assert (r.level, r.message) == (Level.ERROR, f'{stop.text}: {reason}')
    assert v['stop reason'] == reason and 'held strokes m' in v


def test_feasibility_deactivating_is_ok_then_the_lifecycle_state_is_reported():
    d = IN_STATE[TickState.INACTIVE](None)
    r, v = feasibility(d, lifecycle='deactivating')
    assert (r.level, r.message) == (Level.OK, TickState.INACTIVE.text)
    assert v['lifecycle'] == 'deactivating' and v['state'] == TickState.INACTIVE.text
    # Inactive (or unconfigured): OK, publishing nothing, whatever the decider last did.
    for lifecycle in ('inactive', 'unconfigured'):
        r, v = feasibility(d, lifecycle=lifecycle)
        assert (r.level, r.message) == (
            Level.OK, f'{lifecycle} (lifecycle): publishing no setpoints')
        assert v['lifecycle'] == lifecycle
    d.tick(T0 + 3 * PERIOD, target(advance=3.0), T0 + 3 * PERIOD, PERIOD)
    assert feasibility(d, lifecycle='inactive')[0].level is Level.OK
    assert feasibility(d)[0].level is Level.ERROR


def test_feasibility_reports_the_following_error_and_warns_beyond_the_warn_level():
    d = tracking()
    following = FollowingError(MACHINE.cylinder_names)
    r, v = feasibility(d, following)
    assert 'following error max m' not in v            # no measurement compared yet
    measured_strokes = d.held.copy()
    measured_strokes[4] -= 0.001
    following.update(d.held, measured_strokes, 0.005, 0.02)
    r, v = feasibility(d, following)
    assert (r.level, r.message) == (Level.OK, 'all limits hold')
    assert v['following error max m'] == '0.001000'
    assert v['following error m'].split() == ['0.00000'] * 4 + ['0.00100'] + ['0.00000'] * 22
    assert 'following error beyond warn' not in v
    measured_strokes[4] = d.held[4] + 0.0075
    following.update(d.held, measured_strokes, 0.005, 0.02)
    r, v = feasibility(d, following)
    assert (r.level, r.message) == (
        Level.WARN, 'following error beyond warn: cylinder_05 -7.50 mm')
    assert v['following error beyond warn'] == 'cylinder_05 -7.50 mm'
    assert v['following error max m'] == '0.007500'
    # A stop beats the warning.
    d.tick(T0 + 2 * PERIOD, target(advance=3.0), T0 + 2 * PERIOD, PERIOD)
    assert feasibility(d, following)[0].level is Level.ERROR


def test_feasibility_covers_every_state(monkeypatch):
    # A new TickState fails here until IN_STATE (and so a test above) reaches it. Each state is
    # reached here, not recorded by the other tests: this holds alone and in any order.
    assert set(IN_STATE) == set(TickState), set(TickState) ^ set(IN_STATE)
    for state, reach in IN_STATE.items():
        with monkeypatch.context() as patch:
            d = reach(patch)
        lifecycle = 'deactivating' if state is TickState.INACTIVE else 'active'
        r, v = feasibility(d, lifecycle=lifecycle)
        assert d.state is state and v['state'] == state.text, (state, d.state)
        assert (r.level is Level.ERROR) == state.is_hold, (state, r.level, r.message)


# ---------------------------------------------------------------- timing
def stats_with(rate_hz, ticks, missed_every=0):
    stats = TickStats()
    period = int(round(SEC / rate_hz))
    for i in range(ticks):
        missed = 1 if missed_every and i % missed_every == 0 and i else 0
        stats.tick_started(T0 + i * period, T0 + i * period - 50_000, missed, PERIOD)
        stats.tick_done(120_000)
    return stats


def test_timing_on_time_is_ok_with_the_figures():
    stats = stats_with(100.0, 101)
    r = DiagnosticsReporter.timing(stats, 100.0)
    check_report(r, 'timing')
    assert (r.level, r.message) == (Level.OK, 'on time')
    v = keys(r)
    assert v['rate_hz'] == '100' and v['achieved rate Hz'] == '100.000'
    assert (v['ticks in window'], v['missed ticks in window'], v['late ticks in window']) == \
        ('101', '0', '0')
    assert v['compute p50 us'] == '120.0' and v['start latency max us'] == '50.0'
    assert (v['ticks total'], v['missed ticks total']) == ('101', '0')
    assert 'gc collections in window' in v and 'gc max pause in window us' in v


def test_timing_missed_ticks_are_warn():
    stats = stats_with(100.0, 101, missed_every=50)     # 2 missed of 103 grid points
    r = DiagnosticsReporter.timing(stats, 100.0)
    assert (r.level, r.message) == (Level.WARN, 'achieved 100.00 Hz of 100 Hz, 2 ticks missed')
    # The next window is a new one: on time again.
    stats2 = stats_with(100.0, 101)
    assert DiagnosticsReporter.timing(stats2, 100.0).level is Level.OK


def test_timing_rate_off_by_more_than_one_percent_is_warn():
    r = DiagnosticsReporter.timing(stats_with(98.9, 200), 100.0)
    assert r.level is Level.WARN and r.message.startswith('achieved 98.90 Hz of 100 Hz')
    assert DiagnosticsReporter.timing(stats_with(99.1, 200), 100.0).level is Level.OK


def overdue_text(count, lead_s):
    return (f'{count} setpoints written after stamp + trajectory_lead_s ({lead_s} s): a '
            'joint_trajectory_controller refuses them as ending in the past; raise '
            'trajectory_lead_s')


def test_timing_setpoints_written_after_stamp_plus_lead_are_warn_naming_the_parameter():
    stats = stats_with(100.0, 101)
    due = T0 + 20_000_000
    stats.written(due, due)                      # exactly at the due time: accepted
    stats.written(due + 1, due)                  # one ns after: a controller refuses it
    stats.written(due + 5_000_000, due)
    r = DiagnosticsReporter.timing(stats, 100.0, 0.02)
    assert (r.level, r.message) == (Level.WARN, overdue_text(2, 0.02))
    v = keys(r)
    assert (v['overdue setpoints in window'], v['overdue setpoints total']) == ('2', '2')
    # The next window starts from zero; the total stays.
    stats.tick_started(T0 + 101 * PERIOD, T0 + 101 * PERIOD, 0, PERIOD)
    stats.tick_started(T0 + 102 * PERIOD, T0 + 102 * PERIOD, 0, PERIOD)
    r = DiagnosticsReporter.timing(stats, 100.0, 0.02)
    assert r.level is Level.OK and keys(r)['overdue setpoints total'] == '2'


def test_timing_overdue_setpoints_are_not_a_warn_without_a_trajectory_output():
    stats = stats_with(100.0, 101)
    stats.written(T0 + 1, T0)
    r = DiagnosticsReporter.timing(stats, 100.0, None)      # output 'commands': no stamps
    assert r.level is Level.OK and keys(r)['overdue setpoints in window'] == '1'


def test_timing_missed_ticks_and_overdue_setpoints_are_both_in_the_warn():
    stats = stats_with(100.0, 101, missed_every=50)
    stats.written(T0 + 1, T0)
    r = DiagnosticsReporter.timing(stats, 100.0, 0.02)
    assert (r.level, r.message) == (
        Level.WARN, 'achieved 100.00 Hz of 100 Hz, 2 ticks missed; ' + overdue_text(1, 0.02))


def test_timing_before_the_first_tick_is_ok_without_figures():
    r = DiagnosticsReporter.timing(TickStats(), 100.0)
    assert (r.level, r.message) == (Level.OK, 'on time')
    assert 'achieved rate Hz' not in keys(r) and keys(r)['ticks total'] == '0'


def test_timing_with_fewer_than_two_ticks_after_ticking_is_an_error():
    stats = stats_with(100.0, 1)
    r = DiagnosticsReporter.timing(stats, 100.0)
    assert (r.level, r.message) == (Level.ERROR, '1 ticks since the last report')
    assert 'achieved rate Hz' not in keys(r) and keys(r)['ticks total'] == '1'
    # A window with no tick at all, after ticking: the tick has stopped.
    r = DiagnosticsReporter.timing(stats, 100.0)
    assert (r.level, r.message) == (Level.ERROR, '0 ticks since the last report')


# ---------------------------------------------------------------- stroke sensors
def measured(feedback, s, now_ns=T0, estimate=None, guidance=(P0, np.eye(3))):
    """One valid joint_states message of strokes ``s``, estimated as node.on_joint_states does."""
    assert feedback.on_joint_state(MACHINE.cylinder_names, list(s), [], now_ns, now_ns) is None
    if estimate is not None:
        pose = None if guidance is None else HeldPose(now_ns, np.asarray(guidance[0], float),
                                                      guidance[1], now_ns)
        estimate.update(feedback.latest.strokes, pose)


def sensors(feedback, estimate, now_ns, settings=None):
    r = DiagnosticsReporter.sensors(feedback, estimate, settings or NodeSettings(), now_ns)
    check_report(r, 'stroke sensors')
    return r, keys(r)


def pose_from_strokes():
    s = NodeSettings()
    return PoseFromStrokes(MACHINE, s.sensor_sigma_m, s.sensor_alpha)


def stroke_feedback():
    return StrokeFeedback(MACHINE, NodeSettings().feedback_stroke_margin_m)


EXACT = strokes(MACHINE, P0, IDENTITY)          # 0.5 m each


def test_sensors_no_joint_states_yet_is_ok_with_never():
    r, v = sensors(stroke_feedback(), pose_from_strokes(), T0)
    assert (r.level, r.message) == (Level.OK, 'no joint_states received yet')
    assert v['joint_states age s'] == 'never' and v['received joint_states'] == '0'
    assert v['rejected total'] == '0' and v['last rejected'] == 'none'
    assert all(v[f'rejected {reason}'] == '0' for reason in FEEDBACK_REJECT_REASONS)
    assert 'estimated position m' not in v and 'guidance disagreement m' not in v


def test_sensors_joint_states_all_rejected_is_warn_with_the_reason():
    fb = stroke_feedback()
    fb.on_joint_state(['wheel'], [0.0], [], T0, T0)
    fb.on_joint_state(MACHINE.cylinder_names, [float('nan')] * N, [], T0, T0)
    r, v = sensors(fb, pose_from_strokes(), T0)
    assert r.level is Level.WARN
    assert r.message == ('no valid joint_states yet: 2 rejected; last: joint_states: non_finite: '
                         'strokes of cylinder_01, cylinder_02, cylinder_03, cylinder_04, '
                         'cylinder_05')
    assert (v['received joint_states'], v['rejected missing_cylinder'],
            v['rejected non_finite']) == ('2', '1', '1')
    assert v['joint_states age s'] == 'never'


def test_sensors_consistent_is_ok_with_the_estimate():
    fb, est = stroke_feedback(), pose_from_strokes()
    measured(fb, EXACT, T0, est)
    r, v = sensors(fb, est, T0 + 120 * MS)
    assert (r.level, r.message) == (Level.OK, 'stroke measurements consistent')
    assert v['joint_states age s'] == '0.120' and v['received joint_states'] == '1'
    assert v['estimated position m'] == ' '.join(f'{x:.5f}' for x in P0)
    assert v['estimated quaternion xyzw'] == '0.000000 0.000000 0.000000 1.000000'
    assert v['estimated dofs'] == 'x pitch yaw'
    assert float(v['test statistic']) < 1e-6
    assert float(v['test threshold']) == pytest.approx(51.2, abs=0.1)    # chi2 24 dof, 1e-3
    assert float(v['largest residual m']) < 1e-12
    assert (v['guidance disagreement m'], v['guidance disagreement deg']) == ('0.00000', '0.0000')
    assert 'fault' not in v and 'estimate error' not in v


def test_sensors_stale_is_warn_with_the_timeout():
    fb, est = stroke_feedback(), pose_from_strokes()
    measured(fb, EXACT, T0, est)
    assert sensors(fb, est, T0 + 500 * MS)[0].level is Level.OK      # not older than 0.5 s
    r, v = sensors(fb, est, T0 + 600 * MS)
    assert (r.level, r.message) == (
        Level.WARN, 'joint_states stale: 0.600 s old > feedback_timeout_s 0.5')
    assert v['joint_states age s'] == '0.600'
    assert 'estimated position m' in v                               # the last one, shown
    r, _ = sensors(fb, est, T0 + 600 * MS, NodeSettings(feedback_timeout_s=1.0))
    assert r.level is Level.OK


@pytest.mark.parametrize('offset, theta, text', [
    ((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), '20.00 mm, 0.0000 deg'),
    ((0.0, 0.0, 0.0), (0.0, math.radians(0.2), 0.0), '0.00 mm, 0.2000 deg'),
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(-0.15)), '0.00 mm, 0.1500 deg')])
def test_sensors_guidance_disagreement_is_warn_with_the_thresholds(offset, theta, text):
    fb, est = stroke_feedback(), pose_from_strokes()
    measured(fb, EXACT, T0, est, (np.add(P0, offset), rotation_exp(theta)))
    r, v = sensors(fb, est, T0)
    assert r.level is Level.WARN
    assert r.message == (f'guidance and strokes disagree: {text} in the observed DOFs (warn at '
                         '10 mm, 0.1 deg)')
    dp, da = est.disagreement
    assert (v['guidance disagreement m'], v['guidance disagreement deg']) == (
        f'{dp:.5f}', f'{da:.4f}')
    # Thresholds from the settings.
    wide = NodeSettings(estimate_disagreement_warn_m=0.03, estimate_disagreement_warn_deg=0.3)
    assert sensors(fb, est, T0, wide)[0].message == 'stroke measurements consistent'
    tight = NodeSettings(estimate_disagreement_warn_m=0.001, estimate_disagreement_warn_deg=0.01)
    assert sensors(fb, est, T0, tight)[0].message.endswith('(warn at 1 mm, 0.01 deg)')


def test_sensors_disagreement_below_the_threshold_or_in_unobserved_dofs_is_ok():
    for offset in ((0.009, 0.0, 0.0), (0.0, 0.03, 0.0), (0.0, 0.0, -0.03)):
        fb, est = stroke_feedback(), pose_from_strokes()
        measured(fb, EXACT, T0, est, (np.add(P0, offset), np.eye(3)))
        assert sensors(fb, est, T0)[0].level is Level.OK


def test_sensors_isolated_fault_is_warn_naming_the_cylinder_and_bias():
    fb, est = stroke_feedback(), pose_from_strokes()
    s = EXACT.copy()
    s[6] -= 0.0025
    measured(fb, s, T0, est)
    r, v = sensors(fb, est, T0)
    assert r.level is Level.WARN
    assert r.message == ('stroke sensor of cylinder 7 isolated as faulty: bias -2.500 mm; '
                         f'estimate from the other {N - 1}')
    assert (v['fault cylinder'], v['fault bias m']) == ('7', '-0.002500')
    assert v['fault'].startswith('cylinder 7 faulty: reads -2.500 mm against the other 26')
    assert v['largest residual m'] == '0.0025'        # the isolated cylinder's entry: its bias
    assert v['estimated position m'] == ' '.join(f'{x:.5f}' for x in P0)


def test_sensors_fault_not_isolated_is_error():
    fb, est = stroke_feedback(), pose_from_strokes()
    s = EXACT.copy()
    s[0] += 0.003
    s[13] += 0.002
    measured(fb, s, T0, est)
    r, v = sensors(fb, est, T0)
    assert r.level is Level.ERROR
    assert r.message.startswith('inconsistent stroke measurements, fault not isolated: '
                                'inconsistent strokes, still inconsistent without cylinder 1')
    assert v['fault'] == est.result.fault.reason
    assert 'fault cylinder' not in v and 'fault bias m' not in v
    # Stale beats the fault: the measurement it came from is old.
    assert sensors(fb, est, T0 + SEC)[0].level is Level.WARN


def test_sensors_failed_estimate_is_warn_even_with_an_older_fault():
    fb, est = stroke_feedback(), pose_from_strokes()
    s = EXACT.copy()
    s[0] += 0.003
    s[13] += 0.002
    measured(fb, s, T0, est)
    assert sensors(fb, est, T0)[0].level is Level.ERROR
    # The next measurement cannot be estimated (guidance 5 m to the side): no estimate now; the
    # held result and its fault are the previous measurement's.
    measured(fb, EXACT, T0 + 10 * MS, est, (np.add(P0, (0.0, 5.0, 0.0)), np.eye(3)))
    assert est.error and est.result.fault is not None
    r, v = sensors(fb, est, T0 + 10 * MS)
    assert r.level is Level.WARN
    assert r.message == f'no pose estimate: {est.error}'
    assert r.message.startswith('no pose estimate: no convergence in max_iterations = 20')
    assert v['estimate error'] == est.error
    # A good one again: consistent.
    measured(fb, EXACT, T0 + 20 * MS, est)
    assert sensors(fb, est, T0 + 20 * MS)[0].message == 'stroke measurements consistent'


def test_sensors_estimation_disabled_reports_the_feedback_only():
    fb = stroke_feedback()
    assert sensors(fb, None, T0)[0].message == 'no joint_states received yet'
    measured(fb, EXACT, T0)
    r, v = sensors(fb, None, T0 + 10 * MS)
    assert (r.level, r.message) == (
        Level.OK, 'joint_states fresh (estimate_pose off: strokes not tested)')
    assert v['joint_states age s'] == '0.010'
    assert not any(k.startswith(('estimated', 'guidance', 'test ', 'fault')) for k in v)
    assert sensors(fb, None, T0 + SEC)[0].level is Level.WARN            # stale still warns
