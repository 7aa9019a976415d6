"""``fake_erector``: a segment erector that runs ring builds through shield_ik_node's services.

It calls ``<node>/ring_build/start``, then per segment ``release_next``, waits for the node's
'ring build' diagnostics to report the released cylinders retracted (or, ``wait_retracted``
false, polls ``segment_placed`` until accepted), takes ``place_time_s`` to place the segment
and calls ``segment_placed``, until the node publishes the change to the new
ring on ``ring_transforms``; ``rings`` times, then it exits (status 0; 1 when a wait exceeded
``timeout_s``, after calling ``abort``). A refused call is retried every ``poll_period_s``: start
is refused while the shield moves or has not advanced far enough, so a build starts when the
push has ended. Every step and every refusal is logged. The decisions: :mod:`.erector`.

With ``taper_rule: attitude`` it keys each ring first: it follows the node's ``estimated_pose``
and, once the shield has been at rest for ``rest_time_s``, sets the node's
``ring.widest_angle_deg`` (``<node>/set_parameters``) to the key position of
:func:`shield_ik_core.key_position` for the shield's attitude (``key_positions`` clock angles;
the ring's ``ring_taper_m`` and ``ring_outer_diameter_m``, which must match the node's).
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
import rclpy.logging
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from shield_ik_core import key_position, matrix_from_quaternion, Ring
from shield_ik_core.schema import ParameterError, ParameterSpec
from std_srvs.srv import Trigger

from .declare import declare_schema
from .erector import ErectorLogic, KEY, Step
from .process import init_with_stop_signals, stamp_ns, stop_requested
from .qos import RING_QOS, SETPOINT_QOS

__all__ = ['FakeErector', 'PARAMETERS', 'main']

NODE_NAME = 'fake_erector'
STEPS = ('start', 'release_next', 'segment_placed', 'abort')
TAPER_RULES = ('', 'attitude', 'aim')
#: The node parameter a key sets.
KEY_PARAMETER = 'ring.widest_angle_deg'

#: The parameter schema (read at start-up).
PARAMETERS = {
    'node': ParameterSpec('shield_ik_node', 'name of the shield_ik_node to drive (its services '
                          '<node>/ring_build/..., relative names in this node\'s namespace)'),
    'rings': ParameterSpec(1, 'ring builds to run; then exit', 1, 100000),
    'place_time_s': ParameterSpec(1.0, 'time to place a segment once its cylinders are '
                                  'retracted, s (time-compressed: a real erector takes minutes)',
                                  0.0, 3600.0),
    'poll_period_s': ParameterSpec(0.2, 'wait after a refused call before the next try, s',
                                   0.01, 60.0),
    'wait_retracted': ParameterSpec(True, "start the placing time when the node's 'ring build' "
                                    'diagnostics report the cylinders retracted; false: at the '
                                    'release, then poll segment_placed until it is accepted'),
    'timeout_s': ParameterSpec(300.0, 'longest wait for any step (start included) before the '
                               'build is aborted and the erector exits with status 1, s; '
                               '0 = no limit', 0.0, 1e6),
    'taper_rule': ParameterSpec('', "the widest side of each ring: '' keeps the node's "
                                "ring.widest_angle_deg; 'attitude' sets it before each build, at "
                                'rest, to the key position that squares the ring to the '
                                "shield's axis; 'aim' to the one that aims the ring at where "
                                'the shield gets in the next push (shield_ik_core.key_position)',
                                choices=TAPER_RULES),
    'key_positions': ParameterSpec(16, 'attitude: equally spaced clock angles the widest side '
                                   'can take, the first at 12 o\'clock', 1, 360),
    'ring_width_m': ParameterSpec(1.5, "aim: the rings' width, m (must match the node's "
                                  'ring.width_m)', 0.1, 100.0),
    'ring_taper_m': ParameterSpec(0.04, "attitude: the rings' taper, m (must match the node's "
                                  'ring.taper_m)', 0.0, 1.0),
    'ring_outer_diameter_m': ParameterSpec(6.3, "attitude: the rings' outer diameter, m (must "
                                           "match the node's ring.outer_diameter_m)",
                                           0.1, 100.0),
    'rest_tolerance_m': ParameterSpec(1e-4, 'attitude: at rest when every estimated position of '
                                      'the last rest_time_s is within this of the newest, m',
                                      1e-9, 1.0),
    'rest_time_s': ParameterSpec(0.5, 'attitude: how long the estimates must show the shield '
                                 'still before the key is set, s', 0.0, 60.0),
}


def _node_fqn(namespace, name):
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


class FakeErector(Node):
    """The ROS side of :class:`~shield_ik_ros.erector.ErectorLogic`."""

    def __init__(self):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        values = declare_schema(self, PARAMETERS, doc='docs/tools.md')
        self._logger = self.get_logger()
        self._clock = self.get_clock()
        self._target = values['node']
        self._fqn = _node_fqn(self.get_namespace(), self._target)
        keyed = values['taper_rule'] != ''
        key_rule = None
        self._position = None          # the latest estimated B in the ring ('aim')
        if keyed:
            ring = Ring(values['ring_width_m'], values['ring_taper_m'], 0.0,
                        values['ring_outer_diameter_m'])
            positions = values['key_positions']
            aim = values['taper_rule'] == 'aim'

            def key_rule(rotation):
                # At rest the latest position is the rest's (ErectorLogic keys only at rest).
                return key_position(ring, rotation, positions,
                                    self._position if aim else None)
        self.logic = ErectorLogic(values['rings'], values['place_time_s'],
                                  values['poll_period_s'], values['timeout_s'],
                                  wait_retracted=values['wait_retracted'], keyed=keyed,
                                  key_rule=key_rule,
                                  rest_tolerance_m=values['rest_tolerance_m'],
                                  rest_time_s=values['rest_time_s'])
        self._trigger_clients = {
            step: self.create_client(Trigger, f'{self._target}/ring_build/{step}')
            for step in STEPS}
        if keyed:
            self._trigger_clients[KEY] = self.create_client(
                SetParameters, f'{self._target}/set_parameters')
            self.create_subscription(PoseWithCovarianceStamped, 'estimated_pose',
                                     self.on_estimated_pose, SETPOINT_QOS)
        self._bad_estimate_logged = None
        self._waiting_logged = 0.0
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)
        self.create_subscription(TransformStamped, 'ring_transforms', self.on_ring_transform,
                                 RING_QOS)
        self._timer = self.create_timer(min(0.05, values['poll_period_s']), self.on_timer)
        keying = (f'; keying each ring at rest ({values["key_positions"]} key positions, taper '
                  f'{values["ring_taper_m"]:g} m on {values["ring_outer_diameter_m"]:g} m)'
                  if keyed else '')
        self._logger.info(
            f'driving {self._fqn}: {values["rings"]} ring build(s), placing time '
            f'{values["place_time_s"]:g} s, poll period {values["poll_period_s"]:g} s{keying}')

    def _now_s(self):
        return self._clock.now().nanoseconds * 1e-9

    def _flush(self):
        # One call site per severity: rclpy refuses another severity from the same line.
        for level, text in self.logic.log:
            if level == 'error':
                self._logger.error(text)
            elif level == 'warning':
                self._logger.warning(text)
            else:
                self._logger.info(text)
        self.logic.log.clear()

    @property
    def done(self):
        """True once every build is complete or the run failed."""
        return self.logic.finished

    def on_timer(self):
        """Make the call that is due, if its service is there."""
        now = self._now_s()
        call = self.logic.due(now)
        if call is not None:
            client = self._trigger_clients[call]
            if not client.service_is_ready():
                # Said here once in a few seconds, not at every poll.
                self.logic.on_no_response(call, f'service {client.srv_name} not available', now,
                                          quiet=True)
                if now - self._waiting_logged > 5.0:
                    self._logger.info(f'waiting for the service {client.srv_name}')
                    self._waiting_logged = now
            else:
                future = client.call_async(self._request(call))
                future.add_done_callback(lambda f, c=call: self._answered(c, f))
        self._flush()

    def _request(self, call):
        if call != KEY:
            return Trigger.Request()
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                               double_value=float(self.logic.key_angle_deg))
        return SetParameters.Request(parameters=[Parameter(name=KEY_PARAMETER, value=value)])

    def _answered(self, call, future):
        now = self._now_s()
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 - a failed call is retried
            self.logic.on_no_response(call, str(exc), now)
        else:
            if response is None:
                self.logic.on_no_response(call, 'no response', now)
            elif call == KEY:
                result = response.results[0] if response.results else None
                if result is None:
                    self.logic.on_response(call, False, 'set_parameters returned no result', now)
                else:
                    self.logic.on_response(call, result.successful, result.reason, now)
            else:
                self.logic.on_response(call, response.success, response.message, now)
        self._flush()

    def on_estimated_pose(self, msg):
        """The node's estimate of the shield in the current ring: for rest and the key."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        try:
            rotation = matrix_from_quaternion([q.x, q.y, q.z, q.w])
        except ValueError as exc:
            # Said once per kind of fault, not at the estimate rate.
            if str(exc) != self._bad_estimate_logged:
                self._logger.warning(f'estimated_pose ignored: {exc}')
                self._bad_estimate_logged = str(exc)
            return
        self._position = [p.x, p.y, p.z]
        self.logic.on_estimate([p.x, p.y, p.z], rotation, stamp_ns(msg.header.stamp) * 1e-9)

    def on_diagnostics(self, msg):
        """The phase of the node's 'ring build' status (identified by its 'node' value)."""
        for status in msg.status:
            if not status.name.endswith(': ring build'):
                continue
            values = {kv.key: kv.value for kv in status.values}
            if values.get('node', self._fqn) != self._fqn:
                continue
            phase = values.get('phase')
            released = values.get('segments released', '').split(' of ')[0]
            ring = values.get('ring', '')
            if phase is not None:
                self.logic.on_phase(phase, stamp_ns(msg.header.stamp) * 1e-9, self._now_s(),
                                    int(released) if released.isdigit() else None,
                                    int(ring) if ring.isdigit() else None)
        self._flush()

    def on_ring_transform(self, msg):
        """A change of reference: ``child_frame_id`` ``<base>_<N>``."""
        child = msg.child_frame_id.rsplit('_', 1)[-1]
        if not child.isdigit():
            self._logger.warning(f'ring_transforms child_frame_id {msg.child_frame_id!r}: '
                                 'expected <ring frame>_<N>')
            return
        self.logic.on_ring_transform(int(child), stamp_ns(msg.header.stamp) * 1e-9,
                                     self._now_s())
        self._flush()


def main(args=None):
    """Run the builds; exit 0 when all are done, 1 on a timeout, 2 for a bad parameter."""
    init_with_stop_signals(args)
    try:
        node = FakeErector()
    except (ParameterError, ValueError) as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(2)
    status = 0
    try:
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop_requested() and not node.done:
            executor.spin_once(timeout_sec=0.1)
        if node.logic.step == Step.FAILED:
            status = 1
        elif node.done:
            node.get_logger().info(f'every ring built: rings {node.logic.new_rings}')
            # Let the last log lines and DDS acknowledgements out before the node goes.
            linger = time.monotonic() + 0.2
            while rclpy.ok() and time.monotonic() < linger:
                executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(status)


if __name__ == '__main__':
    main()
