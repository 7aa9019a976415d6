"""The node's output messages, allocated once: each tick only copies numbers into them."""

import array

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
import numpy as np
from shield_ik_core import quaternion_from_matrix
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .diagnostics import Level

_LEVEL_BYTES = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
                Level.ERROR: DiagnosticStatus.ERROR}

__all__ = ['diagnostic_array', 'ring_transform', 'SetpointMessages']


class SetpointMessages:
    """cylinder_setpoints, cylinder_joint_states and commands sharing three buffers.

    :attr:`arrays` are numpy views of the buffers: writing them updates every message.
    """

    def __init__(self, joint_names, settings):
        n = len(joint_names)

        def buffer():
            arr = array.array('d', bytes(8 * n))
            return arr, np.frombuffer(arr, dtype=np.float64)

        positions, p_view = buffer()
        velocities, v_view = buffer()
        accelerations, a_view = buffer()
        self.arrays = (p_view, v_view, a_view)
        # check_fields=True makes the array setters keep our array.array objects (by
        # reference) instead of copying them, so writing the numpy views updates the message.
        lead_s, lead_ns = divmod(settings.lead_ns, 1_000_000_000)
        point = JointTrajectoryPoint(time_from_start=Duration(sec=lead_s, nanosec=lead_ns),
                                     check_fields=True)
        point.positions, point.velocities, point.accelerations = \
            positions, velocities, accelerations
        self.setpoints = JointTrajectory(joint_names=list(joint_names), points=[point])
        self.joint_states = JointState(name=list(joint_names), check_fields=True)
        self.joint_states.position = positions
        self.joint_states.velocity = velocities
        self.commands = Float64MultiArray(check_fields=True)
        self.commands.data = positions
        self._stamp_setpoints = self.setpoints.header.stamp
        self._stamp_joint_states = self.joint_states.header.stamp
        self._estimate = PoseWithCovarianceStamped()
        self.set_frame_id(settings.ring_frame_id)
        if point.positions is not positions or self.commands.data is not positions \
                or self.joint_states.velocity is not velocities:
            raise RuntimeError('message buffers are not shared: rosidl setters copied them')

    def set_frame_id(self, frame_id):
        """The ring frame of the outputs."""
        self.setpoints.header.frame_id = frame_id
        self.joint_states.header.frame_id = frame_id
        self._estimate.header.frame_id = frame_id

    def stamp(self, stamp_ns, for_ns):
        """The trajectory stamped on the grid (its point due at for_ns); the joint states (and
        commands) for the time their values are for."""
        stamp = self._stamp_setpoints
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        stamp = self._stamp_joint_states
        stamp.sec, stamp.nanosec = divmod(for_ns, 1_000_000_000)

    def estimate(self, result, stamp):
        """The estimated_pose message of a ForwardResult, stamped ``stamp`` (a Time msg)."""
        out = self._estimate
        out.header.stamp = stamp
        pose = out.pose.pose
        pose.position.x, pose.position.y, pose.position.z = (float(x) for x in result.position)
        o = pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in result.quaternion)
        out.pose.covariance = result.covariance.reshape(36).tolist()
        return out


def diagnostic_array(reports, stamp, name, fqn, hardware_id):
    """The /diagnostics message of :class:`~.diagnostics.Report` objects, one status each."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [DiagnosticStatus(
        level=_LEVEL_BYTES[r.level], name=f'{name}: {r.part}', message=r.message,
        hardware_id=hardware_id, values=[KeyValue(key='node', value=fqn)]
        + [KeyValue(key=k, value=v) for k, v in r.values]) for r in reports]
    return msg


def ring_transform(change, base_frame_id):
    """The ring_transforms message of a :class:`~.controller.RingChange`: ring N's frame in
    ring N-1's (header.frame_id ``<base>_<N-1>``, child_frame_id ``<base>_<N>``)."""
    msg = TransformStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(change.stamp_ns, 1_000_000_000)
    msg.header.frame_id = f'{base_frame_id}_{change.number - 1}'
    msg.child_frame_id = f'{base_frame_id}_{change.number}'
    t = msg.transform.translation
    t.x, t.y, t.z = (float(x) for x in change.origin)
    q = msg.transform.rotation
    q.x, q.y, q.z, q.w = (float(x) for x in quaternion_from_matrix(change.rotation))
    return msg
