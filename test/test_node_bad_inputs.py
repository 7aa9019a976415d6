"""Each bad input is rejected with its reason; the held target and the setpoints are unchanged."""

import math

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Accel, Twist
import numpy as np
import pytest
from shield_ik_core import default_machine, extrapolate, solve, Target

from node_harness import arrays, pose_msg, setpoint_time_ns, stamp_ns, values, vector_msg

MACHINE = default_machine()
POSITION = MACHINE.retracted_position() + np.array([0.6, 0.0, 0.0])
IDENTITY = (0.0, 0.0, 0.0, 1.0)
NAN, INF = math.nan, math.inf


def bad_poses(now_ns):
    """(reason counter, message): one bad target_pose per reason, the wiring of each counter.

    Every variant of each reason (NaN and inf in each field, zero and non-unit quaternions, an
    empty frame_id, ...) is covered without DDS in src/shield_ik_ros/test/test_inputs.py.
    """
    far = POSITION + [0.3, 0.0, 0.0]     # valid geometry: only the defect may cause rejection
    return [
        ('non_finite', pose_msg(far, (0.0, 0.0, NAN, 1.0), now_ns)),
        ('bad_quaternion', pose_msg(far, (0.0, 0.0, 0.0, 1.5), now_ns)),
        ('wrong_frame_id', pose_msg(far, IDENTITY, now_ns, frame_id='map')),
        ('future_stamp', pose_msg(far, IDENTITY, now_ns + int(10e9))),
        ('older_than_held', pose_msg(far, IDENTITY, now_ns - int(1e9))),
    ]


@pytest.fixture
def tracking(launch):
    """A node holding a valid static target (zero twist), setpoints flowing."""
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 30.0,
                          'max_future_stamp_s': 1.0})
    held_stamp = probe.now_ns() - int(0.5e9)
    msg = pose_msg(POSITION, IDENTITY, held_stamp)
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(msg))
    return proc, probe, held_stamp + int(0.5e9)


def rejected(probe, reason):
    status = probe.latest_status('inputs')
    return -1 if status is None else int(values(status)[f'rejected {reason}'])


def send_bad(probe, publisher, msg, reason):
    """Publish until the node counts one more rejection for ``reason``; returns the status."""
    assert probe.spin_until(lambda: probe.latest_status('inputs') is not None)
    before = rejected(probe, reason)
    assert probe.spin_until(lambda: rejected(probe, reason) > before,
                            every=lambda: publisher.publish(msg), period_s=0.5), reason
    return probe.latest_status('inputs')


def assert_setpoints_unchanged(probe, count=5):
    expected = solve(MACHINE, POSITION, IDENTITY)
    for msg in probe.spin_for_messages(probe.setpoints, count):
        strokes, velocities, accelerations = arrays(msg)
        np.testing.assert_allclose(strokes, expected.strokes, atol=1e-9)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)


def test_each_bad_pose_is_rejected_and_setpoints_stay(tracking):
    proc, probe, now_ns = tracking
    assert_setpoints_unchanged(probe)
    for reason, msg in bad_poses(probe.now_ns()):
        if reason == 'older_than_held':
            # Older than the held stamp, yet younger than input_timeout_s.
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns - int(1.5e9),
                                                                    1_000_000_000)
        status = send_bad(probe, probe.pose_pub, msg, reason)
        assert status.level == DiagnosticStatus.WARN, status.message
        assert f'target_pose: {reason}' in values(status)['last rejected']
        assert_setpoints_unchanged(probe)


def test_non_finite_twist_and_accel_are_rejected_and_the_held_ones_stay(launch):
    # One pose, extrapolated with the held twist and accel (a long horizon): once the stream
    # tracks it, every setpoint is the exact solution of that extrapolation, which shows which
    # twist and accel are held (a zeroed or non-finite one would make it something else).
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 30.0,
                          'max_extrapolation_s': 30.0})
    stamp = probe.now_ns()
    twist, accel = ((0.01, 0.0, 0.0), (0.0, 0.0, 0.002)), ((0.001, 0.0, 0.0), (0.0, 0.0, 0.0))
    target = Target(POSITION, np.eye(3), *(np.array(v, dtype=float) for v in twist + accel))

    def valid_inputs():
        probe.twist_pub.publish(vector_msg(Twist, *twist))
        probe.accel_pub.publish(vector_msg(Accel, *accel))
        probe.pose_pub.publish(pose_msg(POSITION, IDENTITY, stamp))

    def as_expected(msg):
        expected = solve(MACHINE, extrapolate(target, (setpoint_time_ns(msg) - stamp) * 1e-9))
        strokes, velocities, accelerations = arrays(msg)
        return (np.allclose(strokes, expected.strokes, rtol=0, atol=1e-9)
                and np.allclose(velocities, expected.velocities, rtol=0, atol=1e-12)
                and np.allclose(accelerations, expected.accelerations, rtol=0, atol=1e-12))
    # The pose, twist and accel arrive separately, and the stream starts at rest: wait until
    # it is on the target.
    assert probe.spin_until(lambda: probe.setpoints and as_expected(probe.setpoints[-1]),
                            every=valid_inputs)
    status = send_bad(probe, probe.twist_pub,
                      vector_msg(Twist, (0.01, NAN, 0.0), (0.0, 0.0, 0.0)), 'non_finite')
    assert 'target_twist: non_finite' in values(status)['last rejected']
    status = send_bad(probe, probe.accel_pub,
                      vector_msg(Accel, (0.0, 0.0, 0.0), (INF, 0.0, 0.0)), 'non_finite')
    assert 'target_accel: non_finite' in values(status)['last rejected']
    since = probe.now_ns()
    assert probe.spin_until(lambda: sum(stamp_ns(m) > since for m in probe.setpoints) >= 5)
    late = [m for m in probe.setpoints if stamp_ns(m) > since]
    for msg in late:
        assert as_expected(msg), arrays(msg)
    # The held rates moved the strokes along.
    assert np.max(np.abs(arrays(late[-1])[0] - solve(MACHINE, target).strokes)) > 1e-3


def test_rejection_is_logged_with_its_reason(tracking):
    proc, probe, _ = tracking
    send_bad(probe, probe.pose_pub, pose_msg(POSITION, IDENTITY, probe.now_ns(), 'map'),
             'wrong_frame_id')
    assert probe.spin_until(lambda: "rejected target_pose: wrong_frame_id: frame_id 'map'"
                            in proc.output())


def test_pose_older_than_input_timeout_is_rejected_before_any_target(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 0.5})
    status = send_bad(probe, probe.pose_pub,
                      pose_msg(POSITION, IDENTITY, probe.now_ns() - int(3e9)), 'too_old')
    assert 'target_pose: too_old' in values(status)['last rejected']
    # An unstamped message (stamp 0, a common driver mistake) has its own reason.
    status = send_bad(probe, probe.pose_pub, pose_msg(POSITION, IDENTITY, 0), 'zero_stamp')
    assert 'target_pose: zero_stamp' in values(status)['last rejected']
    probe.spin_for_messages(probe.diagnostics, 2)
    assert probe.setpoints == []
