"""The node's messages: target_pose, target_twist and target_accel in, the setpoints out (the
core's solution for the extrapolated target, 1e-9 m, in a JointTrajectory as docs/node.md
describes it), joint states for the same times, reliable and best-effort subscribers and
publishers. How the target is extrapolated, bounded, rotated or derived is tested on the
controller without DDS (src/shield_ik_ros/test/test_setpoints.py, test_inputs.py,
test_controller.py).

Without feedback (the launch fixture's require_feedback false) the stream starts at rest at the
first target's strokes: a moving target is reached after a limited transition, so the values are
compared from the first 'tracking' report on. Each setpoint is for its stamp + time_from_start
(trajectory_lead_s), and that is the time the target is extrapolated to.
"""

import math

from geometry_msgs.msg import Accel, Twist
import numpy as np
from shield_ik_core import (default_machine, extrapolate, matrix_from_euler_zyx,
                            matrix_from_quaternion, quaternion_from_matrix, solve, Target)

from node_harness import (arrays, pose_msg, setpoint_time_ns, stamp_ns, stream_faults, values,
                          vector_msg)

MACHINE = default_machine()
P0 = MACHINE.retracted_position()
#: A mid-advance pose with pitch and yaw, and a twist/accel inside the default limits.
POSITION = P0 + np.array([0.8, 0.012, -0.01])
ROTATION = matrix_from_euler_zyx(0.0, math.radians(-0.4), math.radians(0.5))
QUATERNION = quaternion_from_matrix(ROTATION)
VELOCITY = np.array([0.03, 0.002, -0.001])
ANGULAR_VELOCITY = np.array([0.0, -0.0004, 0.0005])
ACCELERATION = np.array([0.004, 0.0, 0.0005])
ANGULAR_ACCELERATION = np.array([0.0, 0.00002, -0.00001])
TOLERANCE_M = 1e-9
PARAMS = {'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0, 'max_extrapolation_s': 0.25,
          'max_future_stamp_s': 1.0}
#: One pose extrapolated through the start transition (several seconds from rest at the default
#: 0.02 m/s^2) and the tracking after it.
LONG = {**PARAMS, 'input_timeout_s': 20.0, 'max_extrapolation_s': 20.0}
LEAD_NS = 20_000_000          # trajectory_lead_s default


def expected(target, msg, target_stamp_ns, max_extrapolation_s, machine=MACHINE):
    """The core's solution for the time the setpoint is for: dt = (stamp + time_from_start) -
    target stamp, clipped to [0, horizon]."""
    dt = min(max((setpoint_time_ns(msg) - target_stamp_ns) * 1e-9, 0.0), max_extrapolation_s)
    x = extrapolate(target, dt)
    return solve(machine, x)


def assert_matches(msg, sol):
    """All three setpoint arrays equal the solution to TOLERANCE_M."""
    strokes, velocities, accelerations = arrays(msg)
    np.testing.assert_allclose(strokes, sol.strokes, rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(velocities, sol.velocities, rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(accelerations, sol.accelerations, rtol=0, atol=TOLERANCE_M)


def send_twist_and_accel(probe, twist, accel):
    """Publish until the node's diagnostics count both (so the pose that follows uses them)."""
    def sent():
        probe.twist_pub.publish(vector_msg(Twist, *twist))
        probe.accel_pub.publish(vector_msg(Accel, *accel))

    status = probe.spin_until(lambda: (s := probe.latest_status('inputs')) is not None
                              and int(values(s)['received target_twist']) >= 1
                              and int(values(s)['received target_accel']) >= 1, every=sent)
    assert status, 'node never received target_twist/target_accel'


def send_pose_until_setpoints(probe, msg, count=40):
    """Publish one pose (same stamp, repeated until seen) and collect ``count`` setpoints."""
    probe.clear_setpoints()
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(msg))
    return probe.spin_for_messages(probe.setpoints, count)


def send_pose_until_tracking(probe, msg, count=40):
    """Publish one pose (same stamp, repeated) until the node reports tracking; returns the
    ``count`` setpoints stamped after that report (exact, as long as the target stays within
    the limits)."""
    probe.clear_setpoints()
    since = probe.wait_for_tracking(every=lambda: probe.pose_pub.publish(msg))
    assert since, 'the node never reported tracking'
    assert probe.spin_until(lambda: sum(stamp_ns(m) > since for m in probe.setpoints) >= count)
    return [m for m in probe.setpoints if stamp_ns(m) > since][:count]


def test_setpoints_equal_core_solution_of_extrapolated_target(launch):
    proc, probe = launch(LONG)
    send_twist_and_accel(probe, (VELOCITY, ANGULAR_VELOCITY),
                         (ACCELERATION, ANGULAR_ACCELERATION))
    stamp = probe.now_ns()
    received = send_pose_until_tracking(probe, pose_msg(POSITION, QUATERNION, stamp))
    target = Target(POSITION, matrix_from_quaternion(QUATERNION), VELOCITY, ANGULAR_VELOCITY,
                    ACCELERATION, ANGULAR_ACCELERATION)
    for msg in received:
        assert_matches(msg, expected(target, msg, stamp, LONG['max_extrapolation_s']))
    # The extrapolation was exercised: strokes moved between ticks.
    first, last = arrays(received[0])[0], arrays(received[-1])[0]
    assert np.max(np.abs(last - first)) > 1e-4
    # The stream started at rest at the first target's strokes (no feedback), and reached the
    # target within the limits.
    start = probe.setpoints[0]
    strokes, velocities, accelerations = arrays(start)
    np.testing.assert_allclose(strokes, solve(MACHINE, target).strokes, rtol=0, atol=TOLERANCE_M)
    assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)
    assert not stream_faults(probe.setpoints, MACHINE)
    msg = received[0]
    assert msg.header.frame_id == 'ring'
    assert list(msg.joint_names) == [f'cylinder_{i:02d}' for i in range(1, 28)]
    assert len(msg.points) == 1
    # Stamped on the tick grid, due trajectory_lead_s later (its values are for that time).
    assert (msg.points[0].time_from_start.sec, msg.points[0].time_from_start.nanosec) == \
        divmod(LEAD_NS, 1_000_000_000)


def test_joint_states_carry_the_setpoint_strokes_and_velocities(launch):
    proc, probe = launch(LONG)
    send_twist_and_accel(probe, (VELOCITY, ANGULAR_VELOCITY), (np.zeros(3), np.zeros(3)))
    received = send_pose_until_setpoints(probe, pose_msg(POSITION, QUATERNION, probe.now_ns()))
    # A joint state is stamped with the time its values are for: the setpoint's stamp +
    # time_from_start.
    assert probe.spin_until(lambda: any(stamp_ns(j) == setpoint_time_ns(received[-1])
                                        for j in probe.joint_states))
    by_time = {setpoint_time_ns(m): m for m in received}
    matched = []
    for js in probe.joint_states:
        msg = by_time.get(stamp_ns(js))
        if msg is not None:
            matched.append(msg)
            strokes, velocities, _ = arrays(msg)
            assert list(js.name) == list(msg.joint_names)
            np.testing.assert_array_equal(np.array(js.position), strokes)
            np.testing.assert_array_equal(np.array(js.velocity), velocities)
    assert len(matched) >= 10
    # The stream moved over these ticks (the start transition), so a joint state paired with
    # another tick's setpoint would differ.
    assert np.max(np.abs(np.diff([arrays(m)[1] for m in matched], axis=0))) > 1e-5
    # A best-effort subscriber receives the reliable setpoints too.
    assert probe.setpoints_best_effort


def test_best_effort_publisher_feeds_the_inputs(launch):
    proc, probe = launch(PARAMS, reliable_inputs=False)
    stamp = probe.now_ns()
    received = send_pose_until_setpoints(probe, pose_msg(POSITION, QUATERNION, stamp), count=5)
    target = Target(POSITION, matrix_from_quaternion(QUATERNION), np.zeros(3), np.zeros(3),
                    np.zeros(3), np.zeros(3))
    for msg in received:
        assert_matches(msg, expected(target, msg, stamp, PARAMS['max_extrapolation_s']))
