"""The serialized output messages: the bytes a tick publishes are the messages rclpy would
serialize from the same values (no DDS: rclpy's serializer and deserializer only)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from logic_harness import MACHINE, N, SEC, T0
from shield_ik_ros.messages import SerializedMessage, SetpointMessages
from shield_ik_ros.settings import NodeSettings

NAMES = list(MACHINE.cylinder_names)


def expected_messages(frame_id, values, stamp_ns, for_ns, lead_ns):
    """The three messages built field by field, as the node built them before serializing."""
    point = JointTrajectoryPoint(
        positions=values[0].tolist(), velocities=values[1].tolist(),
        accelerations=values[2].tolist(),
        time_from_start=Duration(sec=lead_ns // SEC, nanosec=lead_ns % SEC))
    trajectory = JointTrajectory(joint_names=NAMES, points=[point])
    trajectory.header.frame_id = frame_id
    trajectory.header.stamp.sec, trajectory.header.stamp.nanosec = divmod(stamp_ns, SEC)
    joint_states = JointState(name=NAMES, position=values[0].tolist(),
                              velocity=values[1].tolist())
    joint_states.header.frame_id = frame_id
    joint_states.header.stamp.sec, joint_states.header.stamp.nanosec = divmod(for_ns, SEC)
    return trajectory, joint_states, Float64MultiArray(data=values[0].tolist())


def written(messages, rng, stamp_ns):
    values = rng.normal(size=(3, N))
    messages.values[:] = values              # as the controller writes its output block
    for_ns = stamp_ns + messages._lead_ns
    messages.fill(stamp_ns, for_ns)
    return values, for_ns


@pytest.mark.parametrize('frame_id', ['ring', 'tunnel/ring_with_a_longer_name'])
def test_the_published_bytes_are_the_messages_rclpy_serializes(frame_id):
    settings = NodeSettings(output='both', ring_frame_id=frame_id, trajectory_lead_s=0.035)
    messages = SetpointMessages(NAMES, settings)
    rng = np.random.default_rng(7)
    for k in range(3):                       # written again in place: no stale value stays
        stamp_ns = T0 + k * 1_234_567 + 999_999_999 * (k == 2)
        values, for_ns = written(messages, rng, stamp_ns)
        want = expected_messages(frame_id, values, stamp_ns, for_ns, settings.lead_ns)
        for got, msg in zip((messages.setpoints, messages.joint_states, messages.commands),
                            want):
            # Equal as messages, and in length: the bytes differ only in CDR's alignment
            # padding, which the serializer leaves as it finds it in memory.
            assert deserialize_message(bytes(got.data), type(msg)) == msg
            assert len(got.data) == len(serialize_message(msg))
    trajectory = deserialize_message(bytes(messages.setpoints.data), JointTrajectory)
    np.testing.assert_array_equal(trajectory.points[0].accelerations, values[2])
    assert trajectory.header.stamp.nanosec == stamp_ns % SEC


def test_a_new_frame_id_serializes_the_messages_anew():
    messages = SetpointMessages(NAMES, NodeSettings())
    rng = np.random.default_rng(3)
    written(messages, rng, T0)
    before = len(messages.joint_states.data)
    messages.set_frame_id('ring_2_of_the_tunnel')
    values, for_ns = written(messages, rng, T0 + SEC)
    assert len(messages.joint_states.data) == before + len('ring_2_of_the_tunnel') - len('ring')
    state = deserialize_message(bytes(messages.joint_states.data), JointState)
    assert state.header.frame_id == 'ring_2_of_the_tunnel'
    assert state.header.stamp.sec * SEC + state.header.stamp.nanosec == for_ns
    np.testing.assert_array_equal(state.velocity, values[1])
    assert list(state.name) == NAMES and len(state.effort) == 0


def test_a_marker_that_is_not_found_once_is_refused():
    msg = Float64MultiArray()
    one = SerializedMessage(msg, None, [(msg, 'data')], 4)
    one.write(np.ones((1, 4)))
    assert deserialize_message(bytes(one.data), Float64MultiArray).data.tolist() == [1.0] * 4
    with pytest.raises(RuntimeError, match='the stamp not found once'):
        # A stamp that is not the message's: the serializer never writes its marker.
        SerializedMessage(JointState(name=NAMES), JointState().header.stamp,
                          [(JointState(), 'position')], N)
