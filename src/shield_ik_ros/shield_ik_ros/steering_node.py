"""``shield_steering``: guidance fixes in the tunnel frame -> IK targets for shield_ik_node.

Subscribes ``guidance_pose`` (geometry_msgs/PoseStamped of {B} in ``tunnel``),
``ring_transforms`` (the IK node's changes of reference, transient local) and ``estimated_pose``
(the IK node's pose from strokes); publishes ``target_pose`` (frame ``ring_<N>``, the current
ring), ``target_twist`` and ``target_accel`` at ``rate_hz``, the deviations on
``steering/deviations`` (std_msgs/Float64MultiArray, labelled layout) and a 'steering'
diagnostics status. The logic is :class:`shield_ik_ros.steering_logic.SteeringController`;
topics, parameters and behaviour: docs/steering_node.md.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Accel, PoseStamped, PoseWithCovarianceStamped, Twist
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from shield_ik_core import quaternion_from_matrix
from shield_ik_core.alignment import demo_alignment_path, load_alignment
from shield_ik_core.config import MACHINE_PARAMETERS
from shield_ik_core.schema import ParameterError, ParameterSpec
from shield_ik_core.steering import STEERING_PARAMETERS
from shield_ik_core.steering.settings import RING_WIDTH_PARAMETER, STEERING_NODE_NAME
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .declare import declare_schema
from .process import EXIT_CONFIG_ERROR, run_node, stamp_ns
from .qos import GUIDANCE_QOS, INPUT_QOS, RING_QOS, SETPOINT_QOS
from .steering_logic import DEVIATION_LABELS, NODE_STEERING_PARAMETERS, SteeringController
from .throttle import LogThrottle, suppressed_text

__all__ = ['PARAMETERS', 'SteeringNode', 'main', 'EXIT_CONFIG_ERROR']

NODE_NAME = STEERING_NODE_NAME

#: The parameter schema (all read at start-up).
PARAMETERS = {
    'alignment_file': ParameterSpec('', "the designed tunnel axis, LandXML 1.2 or a "
                                    "chainage,x,y,z table; '' = the installed demo drive"),
    'alignment_name': ParameterSpec('', "LandXML Alignment name; '' = the first"),
    'rate_hz': ParameterSpec(10.0, 'target publish rate, Hz', 0.1, 1000.0),
    'diagnostics_period_s': ParameterSpec(1.0, "period of the 'steering' status, s", 0.01,
                                          3600.0),
    # The ring width as the IK node's (the machine schema's): the trend-change window.
    RING_WIDTH_PARAMETER: MACHINE_PARAMETERS[RING_WIDTH_PARAMETER],
    **STEERING_PARAMETERS,
    **NODE_STEERING_PARAMETERS,
}


class SteeringNode(Node):
    """The ROS side of :class:`~shield_ik_ros.steering_logic.SteeringController`."""

    def __init__(self):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        values = declare_schema(self, PARAMETERS, doc='docs/steering_node.md')
        path = values['alignment_file'] or demo_alignment_path()
        try:
            alignment = load_alignment(path, name=values['alignment_name'] or None)
        except (OSError, ValueError) as exc:
            raise ParameterError('alignment_file', f'alignment_file = {path!r}: {exc}') from exc
        params = {k: v for k, v in values.items() if k.startswith(('steering.', 'ring.'))}
        self.logic = SteeringController(alignment, params)   # ConfigError names the parameter
        self._clock = self.get_clock()
        self._logger = self.get_logger()
        self._throttle = LogThrottle(2.0)
        self._pub_pose = self.create_publisher(PoseStamped, 'target_pose', SETPOINT_QOS)
        self._pub_twist = self.create_publisher(Twist, 'target_twist', SETPOINT_QOS)
        self._pub_accel = self.create_publisher(Accel, 'target_accel', SETPOINT_QOS)
        self._pub_dev = self.create_publisher(Float64MultiArray, 'steering/deviations', 10)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # Only the newest fix: each one replans, and a fix queued behind a slow replan is
        # already old (a deeper queue kept the steering up to a queue's length behind).
        self.create_subscription(PoseStamped, 'guidance_pose', self.on_guidance, GUIDANCE_QOS)
        self.create_subscription(TransformStamped, 'ring_transforms', self.on_ring, RING_QOS)
        self.create_subscription(PoseWithCovarianceStamped, 'estimated_pose', self.on_estimate,
                                 INPUT_QOS)
        self.create_timer(1.0 / values['rate_hz'], self.on_timer)
        self.create_timer(values['diagnostics_period_s'], self.on_diagnostics)
        self._was_holding = None
        self._logger.info(f'steering on {alignment.label} ({path}), ring pose: {self.logic.ring_pose_source}, targets at '
                          f"{values['rate_hz']:g} Hz")

    # ------------------------------------------------------------------ inputs
    def on_guidance(self, msg):
        """A guidance fix: replan, or log the refusal (throttled per reason)."""
        p, q = msg.pose.position, msg.pose.orientation
        refusal = self.logic.on_guidance(msg.header.frame_id, stamp_ns(msg.header.stamp),
                                         (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
                                         self._clock.now().nanoseconds)
        if refusal is None:
            self._publish_deviations()
            return
        suppressed = self._throttle(('refused', refusal.reason))
        if suppressed is not None:
            self._logger.warning(f'refused {refusal}{suppressed_text(suppressed)}')

    def on_ring(self, msg):
        """A change of reference from shield_ik_node."""
        t, r = msg.transform.translation, msg.transform.rotation
        problem = self.logic.on_ring_transform(msg.header.frame_id, msg.child_frame_id,
                                               (t.x, t.y, t.z), (r.x, r.y, r.z, r.w))
        if problem:
            self._logger.warning(problem)
        else:
            self._logger.info(f'ring {self.logic.current_ring}: targets now in '
                              f'{self.logic.ring_frame_id}')

    def on_estimate(self, msg):
        """The IK node's pose from strokes, in the current ring."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.logic.on_estimated_pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
                                     stamp_ns(msg.header.stamp))

    # ------------------------------------------------------------------ outputs
    def on_timer(self):
        """Publish the target now (twist, accel, then the pose), or nothing while holding."""
        now = self._clock.now()
        target = self.logic.step(now.nanoseconds)
        holding = target is None
        if holding != self._was_holding:
            self._logger.info(f'holding: {self.logic.hold_reason}' if holding
                              else f'publishing targets in {self.logic.ring_frame_id}')
            self._was_holding = holding
        if holding:
            return
        twist = Twist()
        (twist.linear.x, twist.linear.y, twist.linear.z) = (float(x) for x in target.velocity)
        (twist.angular.x, twist.angular.y, twist.angular.z) = (
            float(x) for x in target.angular_velocity)
        accel = Accel()
        (accel.linear.x, accel.linear.y, accel.linear.z) = (
            float(x) for x in target.acceleration)
        (accel.angular.x, accel.angular.y, accel.angular.z) = (
            float(x) for x in target.angular_acceleration)
        pose = PoseStamped()
        pose.header.stamp = now.to_msg()
        pose.header.frame_id = self.logic.ring_frame_id
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            float(x) for x in target.position)
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in quaternion_from_matrix(target.rotation))
        self._pub_twist.publish(twist)
        self._pub_accel.publish(accel)
        self._pub_pose.publish(pose)

    def _publish_deviations(self):
        deviation = self.logic.deviations()
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1)
                          for label in DEVIATION_LABELS]
        msg.data = [float(x) for x in deviation.as_list()]
        self._pub_dev.publish(msg)

    def on_diagnostics(self):
        """The 'steering' status: OK while publishing, WARN while holding."""
        values = self.logic.status()
        holding = values['holding'] != 'no'
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if holding else DiagnosticStatus.OK,
            name=f'{self.get_fully_qualified_name()}: steering',
            message=f'holding: {self.logic.hold_reason}' if holding else
            f'steering in {self.logic.ring_frame_id}', hardware_id='shield_steering',
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray()
        msg.header.stamp = self._clock.now().to_msg()
        msg.status = [status]
        self._pub_diag.publish(msg)


def main(args=None):
    """Run until SIGINT/SIGTERM; exit status 2 for an invalid parameter."""
    run_node(SteeringNode, NODE_NAME, args)


if __name__ == '__main__':
    main()
