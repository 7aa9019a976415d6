"""Stale guidance and unreachable targets stop the cylinders under control and report ERROR.

A stop is the stream's controlled stop: every cylinder decelerates within max_accel (each
consecutive pair of setpoints obeys the stream rules) to a standstill, which is then held
(velocities and accelerations 0). A moving target is reached after a limited transition, so the
tests publish guidance that is consistent with its twist and wait for the node to track it.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist
import numpy as np
from shield_ik_core import default_machine, extrapolate, solve, Target

from node_harness import (arrays, pose_msg, setpoint_time_ns, standstill_from, stamp_ns,
                          stream_faults, values, vector_msg)

MACHINE = default_machine()
P0 = MACHINE.retracted_position()
IDENTITY = (0.0, 0.0, 0.0, 1.0)
REACHABLE = P0 + np.array([0.5, 0.0, 0.0])
#: 2.5 m beyond the retracted pose: every stroke past the 2.15 m maximum.
UNREACHABLE = P0 + np.array([2.5, 0.0, 0.0])
AMAX = float(MACHINE.limit_bounds.max_accel.max())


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


class Line:
    """Guidance moving along ``position + velocity t`` (identity attitude) from ``t0_ns``."""

    def __init__(self, position, velocity, t0_ns):
        self.position, self.velocity, self.t0_ns = position, np.asarray(velocity, float), t0_ns

    def at(self, t_ns):
        """The position at ``t_ns`` (m)."""
        return self.position + self.velocity * ((t_ns - self.t0_ns) * 1e-9)

    def solution(self, t_ns):
        """The core's solution at ``t_ns`` (with the line's twist)."""
        return solve(MACHINE, self.at(t_ns), IDENTITY, velocity=self.velocity)


def track(probe, position, velocity=(0.0, 0.0, 0.0)):
    """Publish poses along ``position + velocity t``, freshly stamped (each one extrapolated
    with the twist gives the same line), and the twist, until the node tracks them exactly;
    returns (the last setpoint, the Line, the stamp of the last pose published)."""
    line = Line(position, velocity, probe.now_ns())
    last = [None]

    def msg():
        # Freshly stamped each time: a slow discovery must not age it past input_timeout_s.
        last[0] = probe.now_ns()
        return pose_msg(line.at(last[0]), IDENTITY, last[0])

    def tracked():
        # The pose and the twist arrive separately, and a moving target is reached after a
        # transition: wait for a setpoint that is the exact solution with both.
        status = probe.latest_status('feasibility')
        if status is None or values(status)['state'] != 'tracking' or not probe.setpoints:
            return None
        m = probe.setpoints[-1]
        sol = line.solution(setpoint_time_ns(m))
        strokes, velocities, _ = arrays(m)
        exact = (np.allclose(strokes, sol.strokes, rtol=0, atol=1e-9)
                 and np.allclose(velocities, sol.velocities, rtol=0, atol=1e-9))
        return m if exact else None
    return publish_until(probe, msg, tracked, twist=velocity), line, last[0]


def assert_stops_then_holds(messages, at_rest=10):
    """``messages`` come to a standstill within the stream rules and hold it (at least
    ``at_rest`` setpoints at rest at the end); returns the held strokes."""
    faults = stream_faults(messages, MACHINE)
    assert not faults, '\n'.join(faults)
    k = standstill_from(messages)
    assert k is not None and len(messages) - k >= at_rest, (k, len(messages))
    return arrays(messages[-1])[0]


def test_stale_guidance_holds_and_reports_error_then_recovers(launch):
    proc, probe = launch({'input_timeout_s': 0.3, 'diagnostics_period_s': 0.1})
    # Tracking with a twist, which keeps coming while the poses stop: a node that went on
    # extrapolating the stale pose would publish moving strokes and non-zero velocities.
    advance = (0.01, 0.0, 0.0)
    tracked, line, last_pose_ns = track(probe, REACHABLE, velocity=advance)
    start = probe.setpoints.index(tracked)

    def twist_only():
        probe.twist_pub.publish(vector_msg(Twist, advance, (0.0, 0.0, 0.0)))
    assert probe.spin_until(lambda: (s := probe.latest_status('feasibility')) is not None
                            and s.level == DiagnosticStatus.ERROR
                            and 'guidance stale' in s.message, every=twist_only)
    status = probe.wait_for_status('inputs', lambda s: s.level == DiagnosticStatus.ERROR)
    assert status and 'stale' in status.message
    # From tracking to a held standstill, within max_accel (no velocity zeroed at once).
    assert probe.spin_until(lambda: (k := standstill_from(probe.setpoints[start:])) is not None
                            and len(probe.setpoints) - start - k >= 10, every=twist_only)
    held = assert_stops_then_holds(probe.setpoints[start:])
    # Held where the stop from tracking ends: the target's strokes when it went stale
    # (input_timeout_s after the last pose), plus the braking distance v^2 / (2 max_accel) of
    # the common stop (every cylinder moves at about the same speed here).
    stale = line.solution(last_pose_ns + int(0.3e9))
    braking = stale.velocities * (np.abs(stale.velocities).max() / AMAX) / 2
    np.testing.assert_allclose(held, stale.strokes + braking, rtol=0, atol=3e-4)
    # Recovery by itself when a valid target returns, through a limited transition.
    moved = REACHABLE + np.array([0.1, 0.0, 0.0])
    track(probe, moved)
    assert probe.wait_for_status('inputs', lambda s: s.level == DiagnosticStatus.OK)
    assert probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.OK)
    assert not stream_faults(probe.setpoints, MACHINE)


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
    # Back to a reachable target: tracking again, after a limited transition.
    track(probe, REACHABLE + np.array([0.05, 0.0, 0.0]))
    assert probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.OK)
    assert not stream_faults(probe.setpoints, MACHINE)


def test_unreachable_first_target_publishes_nothing(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0})
    bad = pose_msg(UNREACHABLE, IDENTITY, probe.now_ns())
    publish_until(probe, bad, lambda: (s := probe.latest_status('feasibility')) is not None
                  and s.level == DiagnosticStatus.ERROR)
    # Two more reports (>= 0.2 s of ticks) and still nothing published.
    probe.spin_for_messages(probe.diagnostics, 2)
    assert probe.setpoints == []


def test_speed_limit_breach_holds_or_scales_by_policy(launch):
    # One pose extrapolated with its twist (no republishing): a long timeout and horizon.
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 60.0,
                          'max_extrapolation_s': 60.0})
    # Low in the stroke range: the too-fast target stays reachable for about 6 s.
    start = P0 + np.array([0.2, 0.0, 0.0])
    track(probe, start)
    # 0.3 m/s advance, three times the default 0.1 m/s stroke speed limit, and a yaw rate that
    # gives each cylinder its own speed (0.285 .. 0.315 m/s).
    too_fast = (np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 0.005]))
    stamp = probe.now_ns()
    target = Target(start, np.eye(3), *too_fast, np.zeros(3), np.zeros(3))

    def publish_too_fast():
        probe.twist_pub.publish(vector_msg(Twist, *too_fast))
        probe.pose_pub.publish(pose_msg(start, IDENTITY, stamp))
    first = len(probe.setpoints)
    status = probe.spin_until(lambda: (s := probe.latest_status('feasibility')) is not None
                              and s.level == DiagnosticStatus.ERROR and s,
                              every=publish_too_fast)
    assert status, 'no ERROR for the too-fast target'
    assert 'speed' in values(status)['limits at fault']
    # The hold policy: the cylinders (at rest on the start) do not move toward it.
    probe.spin_for_messages(probe.setpoints, 5)
    for msg in probe.setpoints[first:]:
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_allclose(strokes, solve(MACHINE, target).strokes, rtol=0, atol=1e-9)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)

    # scale_speed: the target time-scaled onto the limits (k ~ 1/3), WARN; the stream moves
    # toward it within the limits, every cylinder on one time scaling: its velocities are
    # one common fraction (<= k) of the full target's.
    from rclpy.parameter import Parameter
    from test_node_parameters import set_parameters
    result = set_parameters(probe, [Parameter('unreachable_policy', value='scale_speed')])
    assert result[0].successful, result[0].reason
    status = probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.WARN)
    assert status and 'scale' in status.message
    k = float(values(status)['scale factor'])
    assert 0.3 < k < 0.34
    scaled = probe.spin_for_messages(probe.setpoints, 30)[10:]
    for msg in scaled:
        full = solve(MACHINE, extrapolate(target, (setpoint_time_ns(msg) - stamp) * 1e-9))
        velocities = arrays(msg)[1]
        ratio = velocities / full.velocities
        assert 0.0 < ratio.min() and ratio.max() <= k * (1 + 1e-6), ratio
        assert np.ptp(ratio) <= 1e-4 * ratio.max(), ratio
    assert np.all(arrays(scaled[-1])[0] > arrays(scaled[0])[0])
    assert not stream_faults(probe.setpoints, MACHINE)
    assert stamp_ns(scaled[-1]) > stamp_ns(scaled[0])


def test_a_twist_stream_that_stops_is_reported_stale_and_counts_as_zero(launch):
    proc, probe = launch({'input_timeout_s': 0.3, 'diagnostics_period_s': 0.1})
    tracked, line, last_pose_ns = track(probe, REACHABLE, velocity=(0.01, 0.0, 0.0))
    assert np.all(arrays(tracked)[1] > 0.009)
    # The guidance stops where it was, and its twist stream stops.
    here = line.at(last_pose_ns)

    def pose_only():
        probe.pose_pub.publish(pose_msg(here, IDENTITY, probe.now_ns()))
    assert probe.spin_until(lambda: (s := probe.latest_status('inputs')) is not None
                            and s.level == DiagnosticStatus.WARN
                            and 'target_twist stale' in s.message, every=pose_only)
    # The stale twist counts as zero: the stream comes to rest on the poses (a limited
    # transition, not a stop: no ERROR), then tracks them exactly, at rest. A node that kept
    # the stale twist would extrapolate every fresh pose with it and never track.
    since = probe.wait_for_tracking(every=pose_only)
    assert since, 'the node never reported tracking'
    assert probe.spin_until(lambda: sum(stamp_ns(m) > since for m in probe.setpoints) >= 5,
                            every=pose_only)
    rest = solve(MACHINE, here, IDENTITY).strokes
    for msg in (m for m in probe.setpoints if stamp_ns(m) > since):
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_allclose(strokes, rest, rtol=0, atol=1e-9)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)
    assert probe.latest_status('feasibility').level == DiagnosticStatus.OK
    assert not stream_faults(probe.setpoints, MACHINE)
