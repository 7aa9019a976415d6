"""The pose estimated from measured strokes (joint_states) on a live node, against the core.

The probe publishes joint_states as a ros2_control joint_state_broadcaster would (joints in its
own order, an extra joint) and a guidance pose; the node publishes estimated_pose (values,
covariance, frame) and a 'stroke sensors' status: a disagreement with guidance, consistent,
and a refused measurement. Sensor faults (an isolated bias, two that cannot be isolated) and
every refusal reason are tested without DDS (src/shield_ik_ros/test/test_feedback.py,
test_diagnostics.py).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, forward, matrix_from_euler_zyx, solve

from node_harness import pose_msg, values

MACHINE = default_machine()
POSITION = MACHINE.retracted_position() + np.array([0.8, 0.004, -0.003])
ROTATION = matrix_from_euler_zyx(0.0, 0.002, -0.003)
STROKES = solve(MACHINE, POSITION, ROTATION).strokes
ORDER = np.random.default_rng(3).permutation(MACHINE.cylinder_count)


def joint_state(probe, strokes):
    msg = JointState()
    msg.header.stamp = probe.node.get_clock().now().to_msg()
    msg.name = [MACHINE.cylinder_names[i] for i in ORDER] + ['cutterhead']
    msg.position = [float(strokes[i]) for i in ORDER] + [12.0]
    return msg


def quaternion(rotation):
    from shield_ik_core import quaternion_from_matrix
    return quaternion_from_matrix(rotation)


def test_estimated_pose_matches_the_core_and_the_sensor_status_follows(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 60.0})
    estimates = []
    probe.node.create_subscription(PoseWithCovarianceStamped, 'estimated_pose', estimates.append,
                                   QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    js_pub = probe.node.create_publisher(JointState, 'joint_states', 10)
    # Guidance 20 mm ahead of where the strokes put the shield (its y, z, roll are the prior).
    guidance = POSITION + [0.02, 0.0, 0.0]
    guide = pose_msg(guidance, quaternion(ROTATION), probe.now_ns())
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(guide))

    def measure(strokes):
        return lambda: js_pub.publish(joint_state(probe, strokes))
    assert probe.spin_until(lambda: estimates, every=measure(STROKES))
    msg = estimates[-1]
    p = msg.pose.pose.position
    expected = forward(MACHINE, STROKES, guidance, ROTATION)
    np.testing.assert_allclose([p.x, p.y, p.z], expected.position, atol=1e-9)
    assert abs(p.x - POSITION[0]) < 1e-9                 # x from the strokes, not guidance
    np.testing.assert_allclose(np.reshape(msg.pose.covariance, (6, 6)), expected.covariance,
                               rtol=1e-6, atol=1e-18)
    assert msg.header.frame_id == 'ring'
    status = probe.spin_until(lambda: (s := probe.latest_status('stroke sensors'))
                              and 'disagree' in s.message and s, every=measure(STROKES))
    assert status.level == DiagnosticStatus.WARN
    assert abs(float(values(status)['guidance disagreement m']) - 0.02) < 1e-4

    # Guidance agrees: consistent.
    guide = pose_msg(POSITION, quaternion(ROTATION), probe.now_ns())
    probe.pose_pub.publish(guide)
    assert probe.spin_until(lambda: (s := probe.latest_status('stroke sensors'))
                            and s.level == DiagnosticStatus.OK, every=measure(STROKES))

    # A message without cylinder 5 is refused, counted, named.
    missing = joint_state(probe, STROKES)
    k = list(missing.name).index('cylinder_05')
    missing.name = [n for i, n in enumerate(missing.name) if i != k]
    missing.position = [x for i, x in enumerate(missing.position) if i != k]
    status = probe.spin_until(lambda: (s := probe.latest_status('stroke sensors'))
                              and int(values(s)['rejected missing_cylinder']) > 0 and s,
                              every=lambda: js_pub.publish(missing))
    assert 'cylinder_05' in values(status)['last rejected']
    assert proc.proc.poll() is None
