"""``fake_guidance``: publishes mutually consistent target_pose, target_twist and target_accel.

The source is the paper's Eq. 37 run (:func:`shield_ik_core.paper_trajectory`, with the core's
stated attitude assumption) from the machine's retracted pose, or a trajectory CSV in the core's
format (``t,x,y,z,qx,qy,qz,qw[,vx,vy,vz,wx,wy,wz[,ax,ay,az,bx,by,bz]]``), read by
:func:`shield_ik_core.trajectory_csv.load_trajectory_csv` exactly as ``shield-ik batch`` reads
it: missing twist and accel are derived from the poses by the same rule. Between file samples the
last sample is extrapolated with :func:`shield_ik_core.extrapolate`.

``time_scale`` k plays the trajectory k times faster: trajectory time = k * elapsed time,
velocities times k, accelerations times k^2. Poses are stamped with the node clock in the ring
frame. At the end it loops, or keeps publishing the final pose at rest, or exits (exit_at_end).

``mode: ring_cycle`` drives a ring cycle instead (:mod:`shield_ik_ros.ring_cycle`): from the
pose ``start_advance_m`` ahead of the retracted one it pushes one ring (``ring_width_m``, along
the curve of rings tapered by ``ring_taper_m``) at ``push_speed_m_s``, rests while the ring is
built, and on ``ring_transforms`` re-expresses its pose in the new ring and pushes again, for
``ring_cycles`` cycles. Its poses are in ``<ring_frame_id>_<N>``, N the ring it knows current.
"""

import dataclasses
import sys
import time

from geometry_msgs.msg import Accel, PoseStamped, TransformStamped, Twist
import numpy as np
import rclpy
import rclpy.logging
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from shield_ik_core import (extrapolate, load_machine, matrix_from_quaternion, paper_trajectory,
                            quaternion_from_matrix, rotation_log)
from shield_ik_core.schema import ParameterSpec
from shield_ik_core.trajectories import PAPER_DURATION_S
from shield_ik_core.trajectory_csv import load_trajectory_csv

from .declare import declare_schema
from .qos import RING_QOS
from .ring_cycle import CyclePhase, ring_step, RingCycle, RingPush

__all__ = ['FakeGuidance', 'load_file', 'main']

MODES = ('trajectory', 'ring_cycle')

#: The parameter schema (declared with shield_ik_ros.declare).
PARAMETERS = {
    'rate_hz': ParameterSpec(10.0, 'publishing rate (wall clock), Hz'),
    'time_scale': ParameterSpec(1.0, 'k: trajectory time runs k times faster than the clock '
                                '(v * k, a * k^2)'),
    'trajectory_file': ParameterSpec('', "trajectory CSV in the core CLI's format; '' = the "
                                     "paper's Eq. 37 run"),
    'machine_file': ParameterSpec('', "parameters YAML whose retracted pose starts the Eq. 37 "
                                  "run; '' = the paper's machine"),
    'duration_s': ParameterSpec(0.0, 'trajectory time to play, s; 0 = the whole trajectory '
                                '(50 s for Eq. 37)'),
    'loop': ParameterSpec(False, 'start again at the end'),
    'exit_at_end': ParameterSpec(False, 'exit (status 0) after publishing the last sample'),
    'publish_twist': ParameterSpec(True, 'publish target_twist'),
    'publish_accel': ParameterSpec(True, 'publish target_accel'),
    'ring_frame_id': ParameterSpec('ring', 'header.frame_id of target_pose'),
    'wait_for_subscribers': ParameterSpec(0, 'start the trajectory only once target_pose has '
                                          'this many subscribers (e.g. 1: the node)'),
    'mode': ParameterSpec('trajectory', "'trajectory' (Eq. 37 or trajectory_file) or "
                          "'ring_cycle' (pushes of one ring, waiting for each ring build)",
                          choices=MODES),
    'ring_cycles': ParameterSpec(1, 'ring_cycle: pushes to make, each followed by its ring '
                                 'build; 0 = no end', 0, 100000),
    'ring_number': ParameterSpec(1, "ring_cycle: the first ring's number (the node's "
                                 'ring.number); poses are in <ring_frame_id>_<N>', 0, 1_000_000),
    'ring_width_m': ParameterSpec(1.5, "ring_cycle: the rings' mean width, m (as the node's "
                                  'ring.width_m): the length of a push'),
    'ring_taper_m': ParameterSpec(0.0, "ring_cycle: the rings' taper, m (ring.taper_m): the push "
                                  'turns with the rings'),
    'ring_widest_angle_deg': ParameterSpec(0.0, "ring_cycle: clock angle of the rings' widest "
                                           'side, deg (ring.widest_angle_deg)'),
    'ring_outer_diameter_m': ParameterSpec(6.2, "ring_cycle: the rings' outer diameter, m "
                                           '(ring.outer_diameter_m)'),
    'start_advance_m': ParameterSpec(0.0, 'ring_cycle: the start pose is this far ahead of the '
                                     'retracted pose along the axis, m (the stroke of '
                                     'cylinders parallel to it)'),
    'push_speed_m_s': ParameterSpec(0.02, 'ring_cycle: peak advance speed of a push, m/s (real '
                                    'drives: 20-80 mm/min; faster is a time-compressed demo)'),
    'push_accel_m_s2': ParameterSpec(0.01, 'ring_cycle: acceleration of the advance at the '
                                     'start and end of a push, m/s^2'),
    'push_pause_s': ParameterSpec(1.0, 'ring_cycle: rest before each push, s', 0.0, 3600.0),
}


#: Seconds spent spinning after the last sample when exit_at_end is set.
END_LINGER_S = 0.3


def load_file(path):
    """The trajectory a CSV file plays: the core's reading, with time starting at 0.

    Parameters
    ----------
    path : str
        Trajectory CSV (see :mod:`shield_ik_core.trajectory_csv`).

    Returns
    -------
    Trajectory
        Samples in the ring frame {A}, ``times`` shifted so that the first is 0 s; missing
        twist and accel derived as ``shield-ik batch`` derives them.

    Raises
    ------
    ValueError
        :class:`~shield_ik_core.trajectory_csv.TrajectoryFileError` naming the file and line.
    """
    trajectory, _ = load_trajectory_csv(path)
    return dataclasses.replace(trajectory, times=trajectory.times - trajectory.times[0])


class FakeGuidance(Node):
    """Plays a target trajectory on target_pose/target_twist/target_accel."""

    def __init__(self):
        super().__init__('fake_guidance',
                         automatically_declare_parameters_from_overrides=True)
        declare_schema(self, PARAMETERS, doc='docs/tools.md')
        get = self.get_parameter
        self._scale = get('time_scale').value
        if not self._scale > 0:
            raise ValueError(f'time_scale = {self._scale}: expected a positive factor')
        rate_hz = get('rate_hz').value
        if not rate_hz > 0:
            raise ValueError(f'rate_hz = {rate_hz}: expected a positive rate')
        self._loop = get('loop').value
        self._exit_at_end = get('exit_at_end').value
        self._publish_twist = get('publish_twist').value
        self._publish_accel = get('publish_accel').value
        self._frame_id = get('ring_frame_id').value
        self._wait_for_subscribers = get('wait_for_subscribers').value
        self._cycle = None
        self.done = False
        self._finished = False
        self._pub_pose = self.create_publisher(PoseStamped, 'target_pose', 10)
        self._pub_twist = self.create_publisher(Twist, 'target_twist', 10)
        self._pub_accel = self.create_publisher(Accel, 'target_accel', 10)
        self._t0_ns = None
        if get('mode').value == 'ring_cycle':
            self._start_ring_cycle(get)
            self._timer = self.create_timer(1.0 / rate_hz, self.on_cycle_timer)
            return
        path = get('trajectory_file').value
        self._trajectory = None
        if path:
            self._trajectory = load_file(path)
            self._duration = float(self._trajectory.times[-1])
        else:
            machine = load_machine(get('machine_file').value or None)
            self._start = machine.retracted_position()
            self._duration = PAPER_DURATION_S
        if get('duration_s').value > 0:
            self._duration = min(self._duration, get('duration_s').value)
        self._timer = self.create_timer(1.0 / rate_hz, self.on_timer)
        self.get_logger().info(
            f'playing {path or "Eq. 37"} ({self._duration:g} s) at {rate_hz:g} Hz, '
            f'time_scale {self._scale:g}')

    def _start_ring_cycle(self, get):
        origin, rotation = ring_step(get('ring_width_m').value, get('ring_taper_m').value,
                                     get('ring_widest_angle_deg').value,
                                     get('ring_outer_diameter_m').value)
        push = RingPush(origin, rotation, get('push_speed_m_s').value,
                        get('push_accel_m_s2').value)
        machine = load_machine(get('machine_file').value or None)
        start = machine.retracted_position() + np.array([get('start_advance_m').value, 0, 0])
        self._cycle = RingCycle(start, np.eye(3), push, get('ring_number').value,
                                get('ring_cycles').value, get('push_pause_s').value)
        self._ring_base = self._frame_id
        self.create_subscription(TransformStamped, 'ring_transforms', self.on_ring_transform,
                                 RING_QOS)
        turn_deg = np.degrees(np.linalg.norm(rotation_log(rotation)))
        self.get_logger().info(
            f'ring cycle: {get("ring_cycles").value or "endless"} push(es) of '
            f'{push.length_m:.4f} m in {push.duration_s:.2f} s from ring {self._cycle.number}, '
            f'turning {turn_deg:.4f} deg per ring, at {get("rate_hz").value:g} Hz')
        if self._scale != 1.0 or get('trajectory_file').value:
            self.get_logger().warning('ring_cycle mode: time_scale and trajectory_file have no '
                                      'effect (push_speed_m_s sets the pace)')

    def on_cycle_timer(self):
        """Ring-cycle mode: the pose, twist and accel of the cycle now, in ring_<N>."""
        now = self.get_clock().now()
        if self._t0_ns is None:
            if self._pub_pose.get_subscription_count() < self._wait_for_subscribers:
                return
            self._t0_ns = now.nanoseconds
        target, event = self._cycle.sample(now.nanoseconds * 1e-9)
        if event:
            self.get_logger().info(event)
        self._send(now.to_msg(), target, 1.0, self._cycle.frame_id(self._ring_base))
        if self._cycle.phase == CyclePhase.DONE and self._exit_at_end:
            self.done = True

    def on_ring_transform(self, msg):
        """A change of reference (``<base>_<N-1>`` -> ``<base>_<N>``): follow it."""
        try:
            parent, child = (int(f.rsplit('_', 1)[-1]) for f in (msg.header.frame_id,
                                                                  msg.child_frame_id))
        except ValueError:
            self.get_logger().warning(f'ring_transforms {msg.header.frame_id!r} -> '
                                      f'{msg.child_frame_id!r}: expected <ring frame>_<N>')
            return
        t, q = msg.transform.translation, msg.transform.rotation
        try:
            event = self._cycle.on_ring_transform(
                parent, child, (t.x, t.y, t.z), matrix_from_quaternion((q.x, q.y, q.z, q.w)),
                self.get_clock().now().nanoseconds * 1e-9)
        except ValueError as exc:
            self.get_logger().error(str(exc))
            return
        if event:
            self.get_logger().info(event)

    def sample(self, tau):
        """Target at trajectory time ``tau`` (s), in trajectory time units (unscaled)."""
        if self._trajectory is None:
            return paper_trajectory([tau], self._start).target(0)
        times = self._trajectory.times
        k = max(0, int(np.searchsorted(times, tau, side='right')) - 1)
        return extrapolate(self._trajectory.target(k), tau - times[k])

    def on_timer(self):
        """Publish twist, accel, then the pose, all for the same instant."""
        now = self.get_clock().now()
        if self._t0_ns is None:
            if self._pub_pose.get_subscription_count() < self._wait_for_subscribers:
                return
            self._t0_ns = now.nanoseconds
        tau = (now.nanoseconds - self._t0_ns) * 1e-9 * self._scale
        at_rest = False
        if tau >= self._duration:
            if self._loop:
                tau %= self._duration
            else:
                tau = self._duration
                at_rest = True
        target = self.sample(tau)
        k = 0.0 if at_rest else self._scale
        self._send(now.to_msg(), target, k)
        if at_rest:
            if self._exit_at_end:
                self.done = True
            elif not self._finished:
                self.get_logger().info('end of trajectory: holding the final pose at rest')
        self._finished = at_rest

    def _send(self, stamp, target, k, frame_id=None):
        if self._publish_twist:
            msg = Twist()
            (msg.linear.x, msg.linear.y, msg.linear.z) = (float(x) for x in target.velocity * k)
            (msg.angular.x, msg.angular.y, msg.angular.z) = (
                float(x) for x in target.angular_velocity * k)
            self._pub_twist.publish(msg)
        if self._publish_accel:
            msg = Accel()
            (msg.linear.x, msg.linear.y, msg.linear.z) = (
                float(x) for x in target.acceleration * (k * k))
            (msg.angular.x, msg.angular.y, msg.angular.z) = (
                float(x) for x in target.angular_acceleration * (k * k))
            self._pub_accel.publish(msg)
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id or self._frame_id
        p = msg.pose.position
        p.x, p.y, p.z = (float(x) for x in target.position)
        q = msg.pose.orientation
        q.x, q.y, q.z, q.w = (float(x) for x in quaternion_from_matrix(target.rotation))
        self._pub_pose.publish(msg)


def main(args=None):
    """Run until the end (exit_at_end), SIGINT or SIGTERM."""
    rclpy.init(args=args)
    try:
        node = FakeGuidance()
    except (ValueError, ParameterException) as exc:
        # ParameterError (a ValueError): a bad or unknown parameter, named.
        rclpy.logging.get_logger('fake_guidance').fatal(str(exc))
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
        # At the end, give DDS a moment to deliver the final sample before the writer goes.
        linger_until = time.monotonic() + END_LINGER_S
        while rclpy.ok() and node.done and time.monotonic() < linger_until:
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
