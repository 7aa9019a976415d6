"""The node's output messages, serialized once: each tick only copies numbers into their bytes."""

import struct

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
import numpy as np
from rclpy.serialization import serialize_message
from shield_ik_core import quaternion_from_matrix
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .diagnostics import Level

_LEVEL_BYTES = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
                Level.ERROR: DiagnosticStatus.ERROR}

__all__ = ['diagnostic_array', 'ring_transform', 'SerializedMessage', 'SetpointMessages']


class SerializedMessage:
    """One output message kept serialized (CDR, as rclpy's own serializer makes it), its stamp
    and float arrays written in place each tick.

    Publishing these bytes (:meth:`publish`) skips the conversion of the Python message into C,
    its 27 joint names included, on every tick: about a tenth of the cost of ``publish(msg)``.
    What subscribers receive is the same message.

    Parameters
    ----------
    msg : a rosidl message
        The template: every other field as published.
    stamp : builtin_interfaces.msg.Time or None
        ``msg``'s header stamp (the one :meth:`stamp` writes), or None for a message without.
    sequences : list of (object, str)
        Its float64 sequences, each of length ``n``, as (owner, field name), in message order;
        in the bytes they are the rows of :meth:`write`'s values.
    n : int
        Their length.
    """

    def __init__(self, msg, stamp, sequences, n):
        # Markers, found in the bytes: where the serializer put the stamp and each array.
        marks = [(np.arange(n) + 1.0 + 1000.0 * k) * _ARRAY_MARK for k in range(len(sequences))]
        for (owner, name), mark in zip(sequences, marks):
            setattr(owner, name, mark.tolist())
        if stamp is not None:
            stamp.sec, stamp.nanosec = _STAMP_MARK
        data = bytearray(serialize_message(msg))
        for owner, name in sequences:
            setattr(owner, name, [])
        if stamp is not None:
            stamp.sec = stamp.nanosec = 0
        # Little-endian CDR (XCDR1 or XCDR2 encapsulation ids 0x0001, 0x0003, 0x0007 ...).
        if data[0] != 0 or not data[1] & 1:
            raise RuntimeError(f'{type(msg).__name__} serialized with encapsulation '
                               f'{bytes(data[:4])!r}: expected little-endian CDR')
        self._stamp_at = None
        if stamp is not None:
            self._stamp_at = _find(data, _STAMP.pack(*_STAMP_MARK), 'the stamp')
            data[self._stamp_at:self._stamp_at + 8] = bytes(8)
        offsets = [_find(data, mark.astype('<f8').tobytes(), f'{name}') for mark, (_, name)
                   in zip(marks, sequences)]
        for at in offsets:
            data[at:at + 8 * n] = bytes(8 * n)
        self.data = data
        # One strided (k, n) view when the arrays are evenly spaced (each one's length field
        # and padding between them), so that a tick copies all rows in one call.
        steps = set(np.diff(offsets).tolist()) or {8 * n}
        self._values = np.ndarray((len(offsets), n), '<f8', data, offsets[0],
                                  (steps.pop(), 8)) if len(steps) == 1 else None
        self._rows = [np.ndarray((n,), '<f8', data, at) for at in offsets]

    @property
    def values(self):
        """The arrays' values in the bytes, a list of (n,) views (read them, do not keep)."""
        return self._rows

    def write(self, values):
        """Copy ``values`` (k, n), one row per sequence, into the bytes."""
        if self._values is not None:
            np.copyto(self._values, values)
        else:
            for row, value in zip(self._rows, values):
                np.copyto(row, value)

    def stamp(self, stamp_ns):
        """The header stamp, ``stamp_ns`` ns."""
        _STAMP.pack_into(self.data, self._stamp_at, *divmod(stamp_ns, 1_000_000_000))

    def publish(self, publisher):
        """Publish the bytes as they are: rclpy's ``publish(bytes)`` without the copy into a
        new bytes object per tick (the publisher's handle takes the bytearray)."""
        handle = publisher.handle
        with handle:
            handle.publish_raw(self.data)


_STAMP = struct.Struct('<iI')
_STAMP_MARK = (0x5A17C0DE, 0x3B9AC9F1)          # sec, nanosec (1e9 - 7): no real stamp
_ARRAY_MARK = 1.234567890123e77


def _find(data, pattern, what):
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise RuntimeError(f'{what} not found once in the serialized message')
    return at


class SetpointMessages:
    """cylinder_setpoints, cylinder_joint_states and commands, serialized once.

    :attr:`values`, shape (3, n), is the setpoint block the controller writes (strokes,
    velocities, accelerations as its rows); :meth:`fill` copies it and the stamps into the bytes
    of the messages the node publishes (``settings.output``; cylinder_joint_states always).
    """

    def __init__(self, joint_names, settings):
        self._names = list(joint_names)
        self._lead_ns = settings.lead_ns
        self._trajectory = settings.output in ('trajectory', 'both')
        self._commands = settings.output in ('commands', 'both')
        self.values = np.zeros((3, len(self._names)))
        self._position_velocity, self._position = self.values[:2], self.values[:1]
        self._estimate = PoseWithCovarianceStamped()
        self._frame_id = None
        self.set_frame_id(settings.ring_frame_id)

    def set_frame_id(self, frame_id):
        """The ring frame of the outputs (a new one: the messages are serialized anew)."""
        if frame_id == self._frame_id:
            return
        n, names = len(self._names), self._names
        lead_s, lead_ns = divmod(self._lead_ns, 1_000_000_000)
        point = JointTrajectoryPoint(time_from_start=Duration(sec=lead_s, nanosec=lead_ns))
        msg = JointTrajectory(joint_names=names, points=[point])
        msg.header.frame_id = frame_id
        setpoints = SerializedMessage(msg, msg.header.stamp, [
            (point, 'positions'), (point, 'velocities'), (point, 'accelerations')], n)
        msg = JointState(name=names)
        msg.header.frame_id = frame_id
        joint_states = SerializedMessage(msg, msg.header.stamp,
                                         [(msg, 'position'), (msg, 'velocity')], n)
        msg = Float64MultiArray()
        commands = SerializedMessage(msg, None, [(msg, 'data')], n)
        self.setpoints, self.joint_states, self.commands = setpoints, joint_states, commands
        self._estimate.header.frame_id = self._frame_id = frame_id

    def fill(self, stamp_ns, for_ns):
        """The values of :attr:`arrays` into the published messages; the trajectory stamped
        on the grid (its point due at for_ns), the joint states for the time their values are
        for."""
        if self._trajectory:
            self.setpoints.write(self.values)
            self.setpoints.stamp(stamp_ns)
        self.joint_states.write(self._position_velocity)
        self.joint_states.stamp(for_ns)
        if self._commands:
            self.commands.write(self._position)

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
