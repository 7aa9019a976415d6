"""Stale guidance and unreachable targets hold the last valid strokes and report ERROR."""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist
import numpy as np
from shield_ik_core import default_machine, solve

from node_harness import arrays, pose_msg, stamp_ns, values, vector_msg

MACHINE = default_machine()
P0 = MACHINE.retracted_position()
IDENTITY = (0.0, 0.0, 0.0, 1.0)
REACHABLE = P0 + np.array([0.5, 0.0, 0.0])
#: 2.5 m beyond the retracted pose: every stroke past the 2.15 m maximum.
UNREACHABLE = P0 + np.array([2.5, 0.0, 0.0])


def publish_until(probe, msg, condition, twist=None):
    """Publish ``msg`` (a message, or a function making one) and a twist every 50 ms until
    ``condition()``."""
    def publish():
        if twist is not None:
            probe.twist_pub.publish(vector_msg(Twist, twist, (0.0, 0.0, 0.0)))
        probe.pose_pub.publish(msg() if callable(msg) else msg)
    result = probe.spin_until(condition, every=publish)
    assert result, 'condition not reached'
    return result


def track(probe, position, velocity=(0.0, 0.0, 0.0)):
    """Publish a pose (fresh stamp) until setpoints for it arrive; returns the last one."""
    def msg():
        # Freshly stamped each time: a slow discovery must not age it past input_timeout_s.
        return pose_msg(position, IDENTITY, probe.now_ns())
    expected = solve(MACHINE, position, IDENTITY, velocity=velocity)
    start = len(probe.setpoints)

    def tracked():
        # The pose and the twist arrive separately: wait for a setpoint that uses both.
        return next((m for m in probe.setpoints[start:]
                     if np.allclose(arrays(m)[0], expected.strokes, atol=1e-3)
                     and np.allclose(arrays(m)[1], expected.velocities, atol=1e-9)), None)
    return publish_until(probe, msg, tracked, twist=velocity)


def test_stale_guidance_holds_and_reports_error_then_recovers(launch):
    proc, probe = launch({'input_timeout_s': 0.3, 'diagnostics_period_s': 0.1})
    # Tracking with a twist, which keeps coming while the poses stop: a node that went on
    # extrapolating the stale pose would publish moving strokes and non-zero velocities.
    advance = (0.01, 0.0, 0.0)
    track(probe, REACHABLE, velocity=advance)

    def twist_only():
        probe.twist_pub.publish(vector_msg(Twist, advance, (0.0, 0.0, 0.0)))
    assert probe.spin_until(lambda: (s := probe.latest_status('feasibility')) is not None
                            and s.level == DiagnosticStatus.ERROR
                            and 'guidance stale' in s.message, every=twist_only)
    status = probe.wait_for_status('inputs', lambda s: s.level == DiagnosticStatus.ERROR)
    assert status and 'stale' in status.message
    start = len(probe.setpoints)
    assert probe.spin_until(lambda: len(probe.setpoints) >= start + 10, every=twist_only)
    held = probe.spin_for_messages(probe.setpoints, 10)
    first = arrays(held[0])[0]
    # Held where tracking stopped: at most 0.3 s of 0.01 m/s beyond the tracked pose.
    np.testing.assert_allclose(first, solve(MACHINE, REACHABLE, IDENTITY).strokes, atol=4e-3)
    for msg in held:
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_array_equal(strokes, first)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)
    # Recovery by itself when a valid target returns.
    moved = REACHABLE + np.array([0.1, 0.0, 0.0])
    track(probe, moved)
    assert probe.wait_for_status('inputs', lambda s: s.level == DiagnosticStatus.OK)
    assert probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.OK)


def test_unreachable_pose_holds_naming_cylinders_and_limits(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0})
    track(probe, REACHABLE)
    bad = pose_msg(UNREACHABLE, IDENTITY, probe.now_ns())
    status = publish_until(probe, bad, lambda: (s := probe.latest_status('feasibility'))
                           is not None and s.level == DiagnosticStatus.ERROR and s)
    kv = values(status)
    assert 'unreachable' in status.message
    assert kv['cylinders at fault'].split() == [str(i) for i in range(1, 28)]
    assert 'stroke_max' in kv['limits at fault']
    assert 'cylinder 1: stroke_max' in kv['violations']
    assert 'cylinder 27: stroke_max' in kv['violations']
    held = probe.spin_for_messages(probe.setpoints, 10)
    reachable = solve(MACHINE, REACHABLE, IDENTITY).strokes
    for msg in held:
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_allclose(strokes, reachable, atol=1e-9)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)
    # Back to a reachable target: tracking again.
    track(probe, REACHABLE + np.array([0.05, 0.0, 0.0]))
    assert probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.OK)


def test_unreachable_first_target_publishes_nothing(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0})
    bad = pose_msg(UNREACHABLE, IDENTITY, probe.now_ns())
    publish_until(probe, bad, lambda: (s := probe.latest_status('feasibility')) is not None
                  and s.level == DiagnosticStatus.ERROR)
    # Two more reports (>= 0.2 s of ticks) and still nothing published.
    probe.spin_for_messages(probe.diagnostics, 2)
    assert probe.setpoints == []


def test_speed_limit_breach_holds_or_scales_by_policy(launch):
    # A long input timeout: the pose and twist are not republished during the scale phase.
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 60.0,
                          'max_extrapolation_s': 0.0})
    # 0.3 m/s advance: three times the default 0.1 m/s stroke speed limit.
    track(probe, REACHABLE)
    too_fast = (0.3, 0.0, 0.0)
    status = publish_until(
        probe, pose_msg(REACHABLE, IDENTITY, probe.now_ns()),
        lambda: (s := probe.latest_status('feasibility')) is not None
        and s.level == DiagnosticStatus.ERROR and s, twist=too_fast)
    assert 'speed' in values(status)['limits at fault']
    held = probe.spin_for_messages(probe.setpoints, 5)
    assert all(np.all(arrays(m)[1] == 0.0) for m in held)

    # scale_speed: velocities scaled to the limit, strokes follow the pose, WARN.
    from rclpy.parameter import Parameter
    from test_node_parameters import set_parameters
    result = set_parameters(probe, [Parameter('unreachable_policy', value='scale_speed')])
    assert result[0].successful, result[0].reason
    status = probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.WARN)
    assert status and 'scale' in status.message
    k = float(values(status)['scale factor'])
    assert 0.3 < k < 0.34
    scaled = probe.spin_for_messages(probe.setpoints, 5)
    full = solve(MACHINE, REACHABLE, IDENTITY, velocity=too_fast)
    for msg in scaled:
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_allclose(strokes, full.strokes, atol=1e-9)
        assert np.max(np.abs(velocities)) <= 0.1
        np.testing.assert_allclose(velocities, k * full.velocities, rtol=1e-4, atol=1e-12)
    assert stamp_ns(scaled[-1]) > stamp_ns(scaled[0])


def test_a_twist_stream_that_stops_is_reported_stale_and_counts_as_zero(launch):
    proc, probe = launch({'input_timeout_s': 0.3, 'diagnostics_period_s': 0.1,
                          'max_extrapolation_s': 0.0})
    assert np.all(arrays(track(probe, REACHABLE, velocity=(0.01, 0.0, 0.0)))[1] > 0.009)

    def pose_only():
        probe.pose_pub.publish(pose_msg(REACHABLE, IDENTITY, probe.now_ns()))
    assert probe.spin_until(lambda: (s := probe.latest_status('inputs')) is not None
                            and s.level == DiagnosticStatus.WARN
                            and 'target_twist stale' in s.message, every=pose_only)
    start = len(probe.setpoints)
    assert probe.spin_until(lambda: len(probe.setpoints) >= start + 5, every=pose_only)
    for msg in probe.setpoints[start:]:
        assert np.all(arrays(msg)[1] == 0.0)
    assert probe.latest_status('feasibility').level == DiagnosticStatus.OK
