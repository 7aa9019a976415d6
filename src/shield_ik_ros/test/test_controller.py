"""The tick policy through TickController.step on a synthetic clock, and every writable
parameter's effect at run time. No rclpy, no DDS."""

import math
from pathlib import Path

import numpy as np
import pytest

from controller_rig import Rig
from logic_harness import feasible_position, IDENTITY, MACHINE, MS, N, yaw_quaternion
from shield_ik_ros.diagnostics import DiagnosticsReporter, Level
from shield_ik_core import matrix_from_quaternion, solve
from shield_ik_ros.parameters import CLOCK_PARAMETERS, PARAMETERS
from shield_ik_ros.ring_build import RingBuild
from shield_ik_ros.setpoints import TickState

RETRACTED = np.full(N, MACHINE.stroke_min[0])


def started(**settings):
    """A rig tracking a target at rest (feedback off unless asked for)."""
    rig = Rig(**{'require_feedback': False, **settings})
    rig.tick(200, guidance=True)
    return rig


# ---------------------------------------------------------------- the tick policy
def test_inactive_controller_publishes_nothing():
    rig = Rig(active=False, require_feedback=False)
    rig.tick(5, guidance=True)
    assert not any(r.publish for r in rig.results)


def test_with_feedback_the_first_setpoint_is_the_measured_strokes():
    rig = Rig()
    rig.pose()
    assert not rig.tick().publish                           # no joint_states yet
    assert rig.results[-1].status.state is TickState.WAITING_FEEDBACK
    measured = np.linspace(0.40, 0.46, N)
    assert rig.joint_state(measured) is None
    assert rig.tick().publish
    np.testing.assert_array_equal(rig.out[0], measured)
    np.testing.assert_array_equal(rig.out[1], 0.0)


def test_stale_feedback_stops_under_control_and_says_how_old():
    rig = Rig(feedback_timeout_s=0.1)
    rig.joint_state(RETRACTED + 0.5)
    rig.tick(5, guidance=True)
    rig.tick(20, guidance=True)                            # 0.2 s without joint_states
    status = rig.results[-1].status
    assert status.state is TickState.HOLD_FEEDBACK
    assert 'joint_states 0.2' in status.detail and 'feedback_timeout_s 0.1' in status.detail
    assert rig.violations() == []


def test_following_error_latches_a_stop_until_reactivated():
    rig = Rig(following_error_max_m=0.003, following_error_warn_m=0.001)
    rig.joint_state(RETRACTED + 0.5)
    rig.tick(3, guidance=True)
    rig.joint_state(rig.out[0] + 0.004)                     # 4 mm behind on every cylinder
    rig.tick(3, guidance=True)
    assert rig.results[-1].status.state is TickState.HOLD_FOLLOWING
    assert 'cylinder_01 -4.00 mm' in rig.results[-1].status.detail
    rig.joint_state(rig.out[0])
    rig.tick(3, guidance=True)
    assert rig.results[-1].status.state is TickState.HOLD_FOLLOWING      # latched
    rig.c.deactivate()
    rig.tick(50)
    rig.c.activate()
    rig.joint_state(rig.out[0])
    rig.tick(3, guidance=True)
    assert rig.results[-1].status.state is not TickState.HOLD_FOLLOWING
    assert rig.violations() == []


def test_a_stale_twist_is_named_once_and_counts_as_zero():
    rig = started()
    rig.c.on_twist((0.001, 0.0, 0.0, 0.0, 0.0, 0.0), rig.now_ns)
    rig.tick(10, guidance=True)
    assert rig.c.inputs.twist is not None
    expired = []
    for _ in range(60):
        rig.tick(guidance=True)
        expired += rig.c.expired
    assert expired == ['target_twist']
    assert rig.c.inputs.twist is None


def test_open_loop_reactivation_starts_at_the_last_published_setpoint_at_rest():
    """The restart after a deactivation mid-move starts where the cylinders were left."""
    rig = started(max_target_speed_m_s=2.0)
    far = feasible_position(0.8)
    for _ in range(100):                                  # moving toward a target 0.3 m away
        rig.pose(far)
        rig.tick()
    assert rig.results[-1].status.state is TickState.TRANSITION
    rig.c.deactivate()
    rig.tick(400)
    assert not rig.results[-1].publish                    # stopped, then silent
    left = rig.rows[-1][1]
    assert np.all(np.abs(rig.rows[-1][2]) < 1e-12)        # at rest where it stopped
    rig.c.activate()
    rig.pose(far)
    assert rig.tick().publish
    np.testing.assert_array_equal(rig.out[0], left)       # not the target's strokes
    np.testing.assert_array_equal(rig.out[1], 0.0)
    rig.tick(50, guidance=False)
    assert rig.violations() == []


def test_activation_during_the_deactivation_stop_goes_on_without_a_jump():
    rig = started()
    far = feasible_position(0.8)
    for _ in range(100):
        rig.pose(far)
        rig.tick()
    rig.c.deactivate()
    rig.tick(5)
    assert rig.c.deactivating
    rig.c.activate()
    for _ in range(50):
        rig.pose(far)
        rig.tick()
    assert rig.violations() == []


def test_the_result_is_one_frozen_status_and_kept_while_nothing_changes():
    rig = started()
    a, b = rig.tick(guidance=True), rig.tick(guidance=True)
    assert a is b                                          # no allocation per tick
    assert a.status.state is TickState.TRACKING and str(a.status) == 'tracking'
    with pytest.raises(AttributeError):
        a.status.state = TickState.HOLD_STALE


def test_lifecycle_requests_are_applied_in_order_at_the_next_tick():
    """The deadline tick takes activate/deactivate from the queue, so they never interleave
    with a tick or a settings change."""
    rig = started()
    rig.c.request(lifecycle='deactivate')
    assert rig.c.active                                    # queued, not applied yet
    rig.tick()
    assert not rig.c.active                                # at rest: stopped at once, silent
    rig.tick(5)
    assert not rig.results[-1].publish
    rig.c.request(lifecycle='activate')
    rig.set(input_timeout_s=0.7)
    rig.tick(50, guidance=True)
    assert rig.c.active and rig.c.settings.input_timeout_s == 0.7
    assert rig.violations() == []


# ---------------------------------------------------------------- parameter changes
def test_changes_in_one_request_take_effect_together_at_the_next_tick():
    rig = started()
    rig.set(max_target_distance_m=0.1, input_timeout_s=0.6)
    rig.tick()
    assert rig.c.settings.max_target_distance_m == 0.1 and rig.c.settings.input_timeout_s == 0.6
    assert rig.pose(feasible_position(0.5)).reason == 'out_of_bounds'


def test_two_requests_before_a_tick_are_both_applied_in_order():
    """The lost update: the second change was built from the settings in force, not the
    first change's."""
    rig = started()
    rig.set(rate_hz=1.0)
    rig.set(input_timeout_s=0.7)
    rig.set(rate_hz=100.0)
    rig.tick()
    assert rig.c.settings.rate_hz == 100.0 and rig.c.settings.input_timeout_s == 0.7


def test_a_refused_value_changes_nothing_and_names_itself():
    rig = started()
    before = rig.c.settings
    refused = rig.set(rate_hz=5000.0)
    rig.tick()
    assert refused['rate_hz'] == 'refused: rate_hz = 5000.0: expected a number in [1, 2000]'
    assert rig.c.settings == before


def test_the_frame_is_refused_while_active_and_writable_while_inactive():
    rig = Rig(require_feedback=False)
    assert "ring_frame_id = 'ring_2': refused while the node is active" in \
        rig.set(ring_frame_id='ring_2')['ring_frame_id']
    rig.c.deactivate()
    assert rig.set(ring_frame_id='ring_2') == {}


def _diag_level(rig):
    return DiagnosticsReporter.sensors(rig.c.feedback, rig.c.estimate, rig.c.settings,
                                       rig.now_ns).level


def _strokes_at(position, quaternion=IDENTITY):
    return solve(MACHINE, position, matrix_from_quaternion(quaternion)).strokes


def _probe_state(rig, position=None, v=0.0, a=0.0, ticks=300):
    """The state after a consistent motion along x from ``position``: x = v t + a t^2 / 2."""
    p0 = np.array(position or feasible_position())
    t0 = rig.now_ns
    for _ in range(ticks):
        t = (rig.now_ns - t0) * 1e-9
        rig.pose(tuple(p0 + [v * t + a * t * t / 2, 0.0, 0.0]))
        rig.c.on_twist((v + a * t, 0.0, 0.0, 0.0, 0.0, 0.0), rig.now_ns)
        rig.c.on_accel((a, 0.0, 0.0, 0.0, 0.0, 0.0), rig.now_ns)
        rig.tick()
    return rig.results[-1].status.state


def _reason(rejection):
    return None if rejection is None else rejection.reason


def _derived_velocity(rig):
    p = np.array(feasible_position(0.5))
    assert rig.pose(tuple(p), stamp_ns=rig.now_ns + 10 * MS) is None
    assert rig.pose(tuple(p + [0.001, 0.0, 0.0]), stamp_ns=rig.now_ns + 110 * MS) is None
    return round(float(rig.c.inputs.target.velocity[0]), 9)


def _extrapolated_speed(rig):
    """Poses that arrive 0.2 s old, moving at 10 mm/s: extrapolated over the 0.2 s the
    strokes are the pose's now (exact); beyond max_extrapolation_s they lag behind it."""
    p0, t0 = np.array(feasible_position()), rig.now_ns
    for _ in range(300):
        stamp = rig.now_ns - 200 * MS
        rig.pose(tuple(p0 + [0.01 * (stamp - t0) * 1e-9, 0.0, 0.0]), stamp_ns=stamp)
        rig.c.on_twist((0.01, 0.0, 0.0, 0.0, 0.0, 0.0), rig.now_ns)
        rig.tick()
    now = tuple(p0 + [0.01 * (rig.now_ns + rig.c.settings.lead_ns - t0) * 1e-9, 0.0, 0.0])
    return bool(np.max(np.abs(rig.out[0] - _strokes_at(now))) < 1e-4)


def _feedback_state(rig):
    rig.joint_state(rig.out[0] if rig.rows else RETRACTED + 0.5)
    rig.tick(20, guidance=True)
    return rig.results[-1].status.state


def _following(rig, offset):
    rig.joint_state(rig.out[0] if rig.rows else RETRACTED + 0.5)
    rig.tick(2, guidance=True)
    rig.joint_state(rig.out[0] + offset)
    rig.tick(2, guidance=True)
    return rig.c.following.warning is not None, rig.c.following.fault is not None


def _covariance(rig):
    rig.joint_state(_strokes_at(feasible_position(0.5)))
    return float(rig.c.estimate_pose().covariance[0, 0])


def _threshold(rig):
    rig.joint_state(_strokes_at(feasible_position(0.5)))
    return round(float(rig.c.estimate_pose().threshold), 6)


def _disagreement(rig, position, quaternion=IDENTITY):
    rig.pose(feasible_position(0.5))
    rig.joint_state(_strokes_at(position, quaternion))
    rig.c.estimate_pose()
    return _diag_level(rig)


def _pitch(deg):
    h = math.radians(deg) / 2
    return (0.0, math.sin(h), 0.0, math.cos(h))


def _at_end_of_push(rig):
    """The rig at rest 1.75 m ahead of the retracted pose: far enough for a ring build."""
    p = feasible_position(1.75)
    rig.c.decider.start(_strokes_at(p))
    for _ in range(3):
        rig.pose(p)
        rig.tick()
    return rig


def _build(rig, *steps):
    """Start a ring build and take ``steps``; returns the build (or the first refusal)."""
    _at_end_of_push(rig)
    for step in ('start',) + steps:
        success, message = rig.c.ring_command(step, rig.now_ns)
        assert 'internal error' not in message, message
        if not success:
            return message
    return rig.c.build


def _released(rig, attribute, *steps):
    """A rounded summary of ``attribute`` of the build over the first released segment."""
    b = _build(rig, 'release_next', *steps)
    first = [m - 1 for m in rig.c.build_config[1].segments[0]]
    return round(float(np.mean(getattr(b, attribute)[first])), 9)


def _release_allowed(rig):
    return isinstance(_build(rig, 'release_next'), RingBuild)


#: name: (rig settings, new value(s) as one request, observable(rig), before, after).
EFFECTS = {
    'input_timeout_s': ({'warm': False}, {'input_timeout_s': 0.2},
                        lambda r: _reason(r.pose(stamp_ns=r.now_ns - 300 * MS)), None, 'too_old'),
    'max_future_stamp_s': ({'warm': False}, {'max_future_stamp_s': 0.1},
                           lambda r: _reason(r.pose(stamp_ns=r.now_ns + 300 * MS)), None,
                           'future_stamp'),
    'max_target_distance_m': ({}, {'max_target_distance_m': 10.0},
                              lambda r: _reason(r.pose((20.0, 0.0, 0.0))), None, 'out_of_bounds'),
    'quaternion_tolerance': ({}, {'quaternion_tolerance': 0.05},
                             lambda r: _reason(r.pose(quaternion=(0.0, 0.0, 0.0, 1.01))),
                             'bad_quaternion', None),
    'max_target_speed_m_s': ({}, {'max_target_speed_m_s': 0.5},
                             lambda r: _reason(r.c.on_twist((1.0, 0, 0, 0, 0, 0), r.now_ns)),
                             None, 'out_of_bounds'),
    'max_target_angular_speed_rad_s': (
        {}, {'max_target_angular_speed_rad_s': 0.1},
        lambda r: _reason(r.c.on_twist((0, 0, 0, 0.3, 0, 0), r.now_ns)), None, 'out_of_bounds'),
    'max_target_accel_m_s2': ({}, {'max_target_accel_m_s2': 1.0},
                              lambda r: _reason(r.c.on_accel((5.0, 0, 0, 0, 0, 0), r.now_ns)),
                              None, 'out_of_bounds'),
    'max_target_angular_accel_rad_s2': (
        {}, {'max_target_angular_accel_rad_s2': 1.0},
        lambda r: _reason(r.c.on_accel((0, 0, 0, 3.0, 0, 0), r.now_ns)), None, 'out_of_bounds'),
    'twist_frame': ({}, {'twist_frame': 'shield'},
                    lambda r: (r.pose(quaternion=yaw_quaternion(math.pi / 2)),
                               r.c.on_twist((0.01, 0, 0, 0, 0, 0), r.now_ns),
                               round(float(r.c.inputs.target.velocity[1]), 9))[-1], 0.0, 0.01),
    'derive_twist_from_poses': ({}, {'derive_twist_from_poses': True}, _derived_velocity,
                                0.0, 0.01),
    'unreachable_policy': ({}, {'unreachable_policy': 'scale_speed'},
                           lambda r: _probe_state(r, v=0.3),
                           TickState.HOLD_UNREACHABLE, TickState.SCALED),
    'max_extrapolation_s': ({}, {'max_extrapolation_s': 0.05}, _extrapolated_speed, True, False),
    'feedback_timeout_s': ({'require_feedback': True}, {'feedback_timeout_s': 0.1},
                           _feedback_state, TickState.TRACKING, TickState.HOLD_FEEDBACK),
    'following_error_warn_m': ({'require_feedback': True}, {'following_error_warn_m': 0.001},
                               lambda r: _following(r, 0.002), (False, False), (True, False)),
    'following_error_max_m': ({'require_feedback': True},
                              {'following_error_warn_m': 0.001, 'following_error_max_m': 0.003},
                              lambda r: _following(r, 0.004), (False, False), (True, True)),
    'feedback_stroke_margin_m': (
        {}, {'feedback_stroke_margin_m': 0.01},
        lambda r: _reason(r.joint_state(np.where(np.arange(N) == 3, -0.03, 0.5))),
        None, 'out_of_range'),
    'sensor_sigma_m': ({}, {'sensor_sigma_m': 1e-3}, _covariance, None, None),
    'sensor_alpha': ({'sensor_window': 1}, {'sensor_alpha': 0.5}, _threshold, None, None),
    'estimate_disagreement_warn_m': (
        {}, {'estimate_disagreement_warn_m': 1e-4},
        lambda r: _disagreement(r, feasible_position(0.501)), Level.OK, Level.WARN),
    'estimate_disagreement_warn_deg': (
        {}, {'estimate_disagreement_warn_deg': 1e-3},
        lambda r: _disagreement(r, feasible_position(0.5), _pitch(0.01)), Level.OK, Level.WARN),
    'limits.max_speed_m_s': ({}, {'limits.max_speed_m_s': 0.005},
                             lambda r: _probe_state(r, v=0.01),
                             TickState.TRACKING, TickState.HOLD_UNREACHABLE),
    'limits.max_accel_m_s2': ({}, {'limits.max_accel_m_s2': 0.001},
                              lambda r: _probe_state(r, a=0.005),
                              TickState.TRACKING, TickState.HOLD_UNREACHABLE),
    'limits.max_sway_angle_deg': ({}, {'limits.max_sway_angle_deg': 0.5},
                                  lambda r: _probe_state(r, feasible_position(0.5, 0.05)),
                                  TickState.TRACKING, TickState.HOLD_UNREACHABLE),
    'limits.max_condition_number': ({}, {'limits.max_condition_number': 1.01},
                                    lambda r: _probe_state(r), TickState.TRACKING,
                                    TickState.HOLD_UNREACHABLE),
    'rate_hz': ({}, {'rate_hz': 250.0}, lambda r: r.c.settings.period_ns, 10 * MS, 4 * MS),
    # The next ring and its build: numbers that must change, or a step allowed then refused.
    'ring.width_m': ({}, {'ring.width_m': 1.4}, lambda r: round(float(np.mean(
        _build(r).contact)), 9), None, None),
    'ring.taper_m': ({}, {'ring.taper_m': 0.01}, lambda r: round(float(np.ptp(
        _build(r).contact)), 9), None, None),
    'ring.widest_angle_deg': ({}, {'ring.widest_angle_deg': 90.0}, lambda r: int(np.argmin(
        _build(r).contact)), None, None),
    'ring.outer_diameter_m': ({}, {'ring.outer_diameter_m': 6.36}, lambda r: round(
        r.c.picture().smallest_gap()[0], 9), None, None),
    'ring.segment_count': ({}, {'ring.segment_count': 3}, lambda r: len(
        _build(r, 'release_next').released), None, None),
    'ring.segment_cylinders': ({}, {'ring.segment_cylinders': ['1,2,3', ','.join(
        str(i) for i in range(4, 16)), ','.join(str(i) for i in range(16, 28))]},
        lambda r: _build(r, 'release_next').released[:4], None, None),
    'ring_build.retract_speed_m_s': ({}, {'ring_build.retract_speed_m_s': 0.02},
                                     lambda r: _released(r, 'speeds'), None, None),
    'ring_build.approach_speed_m_s': ({}, {'ring_build.approach_speed_m_s': 0.005},
                                      lambda r: _released(r, 'speeds', 'abort'), None, None),
    'ring_build.clearance_m': ({}, {'ring_build.clearance_m': 0.1},
                               lambda r: _released(r, 'targets'), None, None),
    'ring_build.hold_force_n': ({}, {'ring_build.hold_force_n': 3.0e7}, _release_allowed,
                                True, False),
    'thrust.max_cylinder_force_n': ({}, {'thrust.max_cylinder_force_n': 3.0e5},
                                    _release_allowed, True, False),
    # A larger minimum leaves no room for an eleven-cylinder segment: the erection order of a
    # later change is checked against it (the default's five-cylinder segments leave 22).
    'ring_build.min_engaged': ({}, {'ring_build.min_engaged': 22}, lambda r: bool(r.set(**{
        'ring.segment_cylinders': [','.join(str(i) for i in range(a, b))
                                   for a, b in ((1, 7), (7, 18), (18, 28))]})), False, True),
    'limits.min_tail_gap_m': ({}, {'limits.min_tail_gap_m': 0.02},
                              lambda r: _probe_state(r, feasible_position(0.5, 0.06)),
                              TickState.TRACKING, TickState.HOLD_UNREACHABLE),
    'ring_frame_id': ({'active': False}, {'ring_frame_id': 'ring_2'},
                      lambda r: _reason(r.pose(frame_id='ring_2')), 'wrong_frame_id', None),
}
#: Writable parameters whose effect only the node shows (its grid, its report schedule), and
#: the process test that checks it.
NODE_EFFECTS = {
    'rate_hz': 'test/test_node_parameters.py::test_ticks_follow_the_rate_and_a_rate_change_at_'
               'run_time, test/test_node_changes.py::test_a_rate_change_takes_effect_from_the_'
               'change_and_the_next_request_is_kept',
    'diagnostics_period_s': 'test/test_node_changes.py::test_a_shorter_diagnostics_period_'
                            'takes_effect_from_the_change',
    'markers_period_s': 'test/test_node_ring_build.py::test_markers_period_takes_effect_from_'
                        'the_change_and_0_stops_them',
}


def test_every_writable_parameter_has_a_run_time_effect_test():
    writable = {n for n, spec in {**PARAMETERS, **CLOCK_PARAMETERS}.items()
                if not spec.read_only}
    assert writable == set(EFFECTS) | set(NODE_EFFECTS)


@pytest.mark.parametrize('name', sorted(NODE_EFFECTS))
def test_the_process_tests_named_for_node_effects_exist(name):
    root = Path(__file__).resolve().parents[3]
    for reference in NODE_EFFECTS[name].split(', '):
        path, function = reference.split('::')
        source = (root / path).read_text(encoding='utf-8')
        assert f'\ndef {function}(' in source, reference


@pytest.mark.parametrize('name', sorted(EFFECTS))
def test_each_writable_parameter_takes_effect_at_run_time(name):
    settings, change, observe, before, after = EFFECTS[name]
    settings = dict(settings)
    active = settings.pop('active', True)
    warm = settings.pop('warm', True) and active and not settings.get('require_feedback')

    def rig():
        r = Rig(active=active, **{'require_feedback': False, **settings})
        if warm:
            r.tick(100, guidance=True)          # tracking a target at rest
        return r

    old = rig()
    seen_before = observe(old)
    new = rig()
    assert new.set(**change) == {}
    new.tick() if active else new.c.apply_requested()
    for key, value in change.items():
        assert new.in_force()[key] == value
    seen_after = observe(new)
    if before is None and after is None:       # a number that must change
        assert seen_before != seen_after, (seen_before, seen_after)
        if name == 'sensor_sigma_m':
            assert seen_after == pytest.approx(100 * seen_before, rel=1e-3)
    else:
        assert (seen_before, seen_after) == (before, after)
