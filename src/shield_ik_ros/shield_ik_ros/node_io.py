"""The topics and services of one configuration of ``shield_ik_node`` (docs/node.md).

:class:`NodeIO` is made at configure and destroyed at cleanup, with everything it created. It
converts each inbound message into a call of the ROS-free
:class:`~.controller.TickController` (logging a rejection, throttled) and publishes what is not
the tick's own output: the pose estimate, diagnostics, machine markers and ring_transforms.
The setpoint publishers are created here and published by the node's tick.
"""

import functools

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Accel, PoseStamped, PoseWithCovarianceStamped, TransformStamped, Twist
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from .controller import RING_COMMANDS, RingChange
from .diagnostics import DiagnosticsReporter
from .markers import machine_markers
from .messages import diagnostic_array, ring_transform
from .process import stamp_ns as _ns
from .qos import INPUT_QOS, RING_QOS, SETPOINT_QOS
from .throttle import suppressed_text

__all__ = ['NodeIO']


class NodeIO:
    """Publishers, subscriptions, services and the markers timer of one configured node.

    ``group``: the callback group of the guidance subscriptions (the deadline tick's
    :class:`~.node.TakenByTickThread`, or None for the executor's default). ``on_ring_step(step,
    request, response)`` serves ``~/ring_build/<step>``. The logs share the node's ``throttle``.
    """

    def __init__(self, node, controller, messages, throttle, group, on_ring_step):
        self._node, self._c, self._messages, self._throttle = node, controller, messages, throttle
        self._logger, self._clock = node.get_logger(), node.get_clock()
        self._reporter = DiagnosticsReporter()
        s = controller.settings
        #: (publisher, the SetpointMessages attribute holding its serialized message)
        self.outputs = []
        if s.output in ('trajectory', 'both'):
            self.outputs.append((node.create_publisher(
                JointTrajectory, 'cylinder_setpoints', SETPOINT_QOS), 'setpoints'))
        if s.output in ('commands', 'both'):
            self.outputs.append((node.create_publisher(
                Float64MultiArray, 'commands', SETPOINT_QOS), 'commands'))
        self.outputs.append((node.create_publisher(
            JointState, 'cylinder_joint_states', SETPOINT_QOS), 'joint_states'))
        self._pub_diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._pub_estimate = node.create_publisher(PoseWithCovarianceStamped, 'estimated_pose',
                                                   SETPOINT_QOS)
        #: (subscription, callback) of the guidance topics, for the deadline tick to take
        self.takes = [
            (node.create_subscription(PoseStamped, 'target_pose', self.on_target_pose,
                                      INPUT_QOS, callback_group=group), self.on_target_pose),
            (node.create_subscription(Twist, 'target_twist', self.on_target_twist,
                                      INPUT_QOS, callback_group=group), self.on_target_twist),
            (node.create_subscription(Accel, 'target_accel', self.on_target_accel,
                                      INPUT_QOS, callback_group=group), self.on_target_accel)]
        # Feedback runs in the executor (both modes), off the tick's path: the tick reads only
        # the latest Measurement, one atomic reference.
        self._sub_feedback = node.create_subscription(JointState, 'joint_states',
                                                      self.on_joint_states, INPUT_QOS)
        self._pub_rings = node.create_publisher(TransformStamped, 'ring_transforms', RING_QOS)
        self._pub_markers = node.create_publisher(MarkerArray, 'machine_markers', 10)
        self._markers_timer = None
        self.set_markers_period(s.markers_period_s)
        self._ring_services = [node.create_service(
            Trigger, f'~/ring_build/{step}', functools.partial(on_ring_step, step))
            for step in RING_COMMANDS]

    def destroy(self):
        """Destroy every entity made here."""
        node = self._node
        self.set_markers_period(0.0)
        for sub, _ in self.takes:
            node.destroy_subscription(sub)
        node.destroy_subscription(self._sub_feedback)
        for service in self._ring_services:
            node.destroy_service(service)
        for pub in [p for p, _ in self.outputs] + [self._pub_diagnostics, self._pub_estimate,
                                                     self._pub_rings, self._pub_markers]:
            node.destroy_publisher(pub)

    # ------------------------------------------------------------------ inputs
    def _rejected(self, rejection):
        if rejection is not None:
            key = ('rejected', rejection.topic, rejection.reason)
            if (n := self._throttle(key)) is not None:
                self._logger.warning(f'rejected {rejection}{suppressed_text(n)}')

    def on_target_pose(self, msg):
        """A target pose: validated and held (see docs/node.md, bad input)."""
        p, q = msg.pose.position, msg.pose.orientation
        self._rejected(self._c.on_pose(
            msg.header.frame_id, _ns(msg.header.stamp), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
            self._clock.now().nanoseconds))

    def on_target_twist(self, msg):
        """v and omega (frame per ``twist_frame``)."""
        v, w = msg.linear, msg.angular
        self._rejected(self._c.on_twist((v.x, v.y, v.z, w.x, w.y, w.z),
                                        self._clock.now().nanoseconds))

    def on_target_accel(self, msg):
        """a and alpha (frame per ``twist_frame``)."""
        a, b = msg.linear, msg.angular
        self._rejected(self._c.on_accel((a.x, a.y, a.z, b.x, b.y, b.z),
                                        self._clock.now().nanoseconds))

    def on_joint_states(self, msg):
        """Measured strokes: validated, held; the pose estimated from them and published."""
        c = self._c
        rejection = c.on_joint_state(msg.name, msg.position, msg.velocity,
                                     _ns(msg.header.stamp), self._clock.now().nanoseconds)
        self._rejected(rejection)
        if rejection is not None or c.estimate is None:
            return
        result = c.estimate_pose()
        if result is None:
            if (n := self._throttle('no pose estimate')) is not None:
                self._logger.warning(f'no pose estimate: {c.estimate.error}{suppressed_text(n)}')
            return
        stamp = msg.header.stamp if c.feedback.latest.stamp_ns else self._clock.now().to_msg()
        self._pub_estimate.publish(self._messages.estimate(result, stamp))

    # ------------------------------------------------------------------ outputs
    def drain_events(self):
        """Log the ring build's steps; publish each change of reference on ring_transforms."""
        events, frame_id = self._c.events, self._c.settings.ring_frame_id
        while events:
            event = events.popleft()
            if isinstance(event, RingChange):
                self._pub_rings.publish(ring_transform(event, frame_id))
                self._logger.info(
                    f'reference changed to ring {event.number}: target_pose in frame '
                    f"{frame_id!r} now means ring {event.number} "
                    f'(frame {frame_id}_{event.number})')
            elif 'refused' in event:
                self._logger.warning(event)
            else:
                self._logger.info(event)

    def set_markers_period(self, period_s):
        """The machine_markers timer (none for 0), in the executor: the picture takes about
        1.5 ms, never in the tick thread. Made anew at a change: the period counts from it."""
        if self._markers_timer is not None:
            self._node.destroy_timer(self._markers_timer)
            self._markers_timer = None
        if period_s:
            self._markers_timer = self._node.create_timer(period_s, self.on_markers_timer)

    def on_markers_timer(self):
        """Publish machine_markers."""
        self._pub_markers.publish(machine_markers(
            self._c.picture(), self._c.settings.ring_frame_id, self._clock.now().to_msg()))

    def publish_diagnostics(self, stats):
        """Publish the five status reports: inputs, feasibility, timing, stroke sensors, ring
        build (``stats``: the node's TickStats)."""
        now = self._clock.now()
        c, reporter, node = self._c, self._reporter, self._node
        s = c.settings
        reports = (reporter.inputs(c.inputs, c.decider.state, now.nanoseconds),
                   reporter.feasibility(c.decider, c.following, c.lifecycle),
                   reporter.timing(stats, s.rate_hz,
                                   s.trajectory_lead_s if s.output != 'commands' else None,
                                   c.in_force()),
                   reporter.sensors(c.feedback, c.estimate, s, now.nanoseconds),
                   reporter.ring_build(c.picture()))
        msg = diagnostic_array(reports, now.to_msg(), node.get_name(),
                               node.get_fully_qualified_name(),
                               f'shield thrust mechanism ({c.machine.cylinder_count} cylinders)')
        self._pub_diagnostics.publish(msg)
