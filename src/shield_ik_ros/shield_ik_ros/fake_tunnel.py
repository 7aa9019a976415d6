"""``fake_tunnel``: the simulated drive's world -- the shield's true pose and a guidance system.

Subscribes fake_hydraulics' ``joint_states`` and shield_ik_node's ``ring_transforms``, keeps
the shield's true pose with :class:`shield_ik_ros.tunnel_world.TunnelWorld` (rings where the
ring geometry puts them, the ground's drift) and publishes:

- ``guidance_pose`` (geometry_msgs/PoseStamped in ``tunnel``): B as a guidance system measures
  it, with noise, at about ``guidance_rate_hz`` (irregular by ``guidance_jitter``), stamped
  with the strokes' time, silent for ``outage_s`` in the middle of ring ``outage_ring``'s push;
- ``drive/true_pose`` (PoseStamped in ``tunnel``): the true B at each fix;
- ``drive/tail_gaps`` (std_msgs/Float64MultiArray, labelled ``ring``, ``gap_01`` ...): the true
  tail gaps at each fix, m;
- ``drive/ground`` (Float64MultiArray ``ring, drift_h_mm_per_m, drift_v_mm_per_m``, transient
  local): each ring's drift, when it becomes the reference.

The model and its parameters: docs/demo.md ("The drive").
"""

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, quaternion_from_matrix
from shield_ik_core.schema import ParameterError, ParameterSpec
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .declare import declare_schema
from .process import run_node, stamp_ns
from .qos import RING_QOS, SETPOINT_QOS
from .steering_logic import pose7
from .tunnel_world import Ground, GuidanceNoise, TunnelWorld

__all__ = ['FakeTunnel', 'PARAMETERS', 'main']

NODE_NAME = 'fake_tunnel'

#: The parameter schema (all read at start-up).
PARAMETERS = {
    'first_ring_pose': ParameterSpec(
        None, "ring 1's frame in tunnel: x y z qx qy qz qw (as shield_steering's "
        'steering.first_ring_pose)', array='double_array'),
    'first_ring_number': ParameterSpec(1, "the first ring's number (the IK node's "
                                       'ring.number)', 0, 10**9),
    'initial_stroke_m': ParameterSpec(0.1, "every cylinder's stroke at the start (as "
                                      "fake_hydraulics'): the shield square in ring 1", 0.0, 10.0),
    'guidance_rate_hz': ParameterSpec(10.0, 'mean rate of the guidance fixes, Hz', 0.1, 1000.0),
    'guidance_jitter': ParameterSpec(0.3, 'each fix interval is the mean times 1 + U(-j, j)',
                                     0.0, 0.9),
    'position_noise_m': ParameterSpec(0.001, "standard deviation of the guidance's position, "
                                      'per axis, m', 0.0, 1.0),
    'attitude_noise_rad': ParameterSpec(2e-4, "standard deviation of the guidance's attitude, "
                                        'per axis, rad', 0.0, 1.0),
    'drift_bias_h_mm_per_m': ParameterSpec(0.5, "the ground's mean horizontal drift of the "
                                           'shield (positive right), mm per m advanced',
                                           -100.0, 100.0),
    'drift_bias_v_mm_per_m': ParameterSpec(-1.0, "the ground's mean vertical drift (positive "
                                           'up), mm per m advanced', -100.0, 100.0),
    'drift_sigma_mm_per_m': ParameterSpec(1.0, "standard deviation of each ring's drift about "
                                          'the mean, mm per m', 0.0, 100.0),
    'seed': ParameterSpec(1, 'seed of the ground (the guidance noise uses seed + 1)', 0, 2**31),
    'outage_ring': ParameterSpec(0, 'ring in whose push the guidance falls silent; 0 = never',
                                 0, 10**9),
    'outage_s': ParameterSpec(3.0, 'length of that outage, s', 0.0, 3600.0),
    'outage_after_m': ParameterSpec(0.75, 'advance in that ring at which the outage starts, m',
                                    0.0, 100.0),
}

_GROUND_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _labelled(labels, values):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    msg.data = [float(v) for v in values]
    return msg


class FakeTunnel(Node):
    """The ROS wiring of :class:`TunnelWorld`; see the module docstring."""

    def __init__(self):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        values = declare_schema(self, PARAMETERS, doc='docs/tools.md')
        if values['first_ring_pose'] is None:
            raise ParameterError('first_ring_pose', 'first_ring_pose is not set: expected '
                                 'x y z qx qy qz qw of ring 1 in tunnel')
        first = pose7(values['first_ring_pose'], 'first_ring_pose')
        machine = default_machine()
        start = machine.retracted_position() + [values['initial_stroke_m'], 0.0, 0.0]
        ground = Ground(values['drift_bias_h_mm_per_m'], values['drift_bias_v_mm_per_m'],
                        values['drift_sigma_mm_per_m'], values['seed'])
        noise = GuidanceNoise(values['position_noise_m'], values['attitude_noise_rad'],
                              values['seed'] + 1)
        self.world = TunnelWorld(machine, first, start, np.eye(3), ground, noise,
                                 first_ring_number=values['first_ring_number'])
        self._gap_labels = ['ring'] + [f'gap_{i + 1:02d}' for i in range(machine.cylinder_count)]
        self._period_s = 1.0 / values['guidance_rate_hz']
        self._jitter = values['guidance_jitter']
        self._rng = np.random.default_rng(values['seed'] + 2)
        self._outage = (values['outage_ring'], values['outage_s'], values['outage_after_m'])
        self._outage_until_ns = None
        self._outage_over = False
        self._stamp_ns = None          # of the strokes the world last moved with
        self._strokes = None           # the latest joint_states not yet taken: (list, stamp)
        self._next_ns = None
        self._clock = self.get_clock()
        self._logger = self.get_logger()
        # Reliable: matches best-effort subscribers (the steering's) and reliable ones (a recorder).
        self._pub_fix = self.create_publisher(PoseStamped, 'guidance_pose', SETPOINT_QOS)
        self._pub_true = self.create_publisher(PoseStamped, 'drive/true_pose', SETPOINT_QOS)
        self._pub_gaps = self.create_publisher(Float64MultiArray, 'drive/tail_gaps',
                                               SETPOINT_QOS)
        self._pub_ground = self.create_publisher(Float64MultiArray, 'drive/ground', _GROUND_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_joint_states, SETPOINT_QOS)
        self.create_subscription(TransformStamped, 'ring_transforms', self.on_ring, RING_QOS)
        self.create_timer(0.02, self.on_timer)
        self._publish_ground()
        drift = self.world.drift
        self._logger.info(
            f'ring {self.world.ring}: ground drift {drift[0]:+.2f} / {drift[1]:+.2f} mm/m '
            f'(h / v); guidance at {values["guidance_rate_hz"]:g} Hz, noise '
            f'{1000 * noise.position_m:g} mm and {1000 * noise.attitude_rad:g} mrad')

    def on_joint_states(self, msg):
        """The latest strokes (the world moves with them on the timer: fewer fits, same path)."""
        if len(msg.position) == self.world.machine.cylinder_count:
            self._strokes = (list(msg.position), stamp_ns(msg.header.stamp))

    def _move(self):
        """The shield moves if every cylinder bears on the current ring."""
        if self._strokes is None:
            return
        strokes, self._stamp_ns = self._strokes
        self._strokes = None
        was = self.world.bearing
        self.world.on_strokes(strokes)
        if self.world.bearing != was:
            self._logger.info(f'ring {self.world.ring}: ' + (
                'every cylinder bears: the shield moves with the strokes' if self.world.bearing
                else 'a cylinder is off the ring: the shield stands still'))

    def on_ring(self, msg):
        """shield_ik_node's change of reference (history before this world's ring ignored)."""
        child = msg.child_frame_id
        if child != f'ring_{self.world.ring + 1}':
            return
        t, r = msg.transform.translation, msg.transform.rotation
        self.world.on_ring_transform((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))
        self._publish_ground()
        gaps = self.world.tail_gaps()
        drift = self.world.drift
        self._logger.info(
            f'ring {self.world.ring}: ground drift {drift[0]:+.2f} / {drift[1]:+.2f} mm/m; '
            f'smallest tail gap {1000 * np.min(gaps):.1f} mm (cylinder {np.argmin(gaps) + 1})')

    def on_timer(self):
        """Move with the latest strokes; a guidance fix when one is due (and not silent)."""
        self._move()
        if self._stamp_ns is None:
            return
        now = self._clock.now().nanoseconds
        if self._next_ns is not None and now < self._next_ns:
            return
        self._next_ns = now + int(self._period_s * 1e9 * (
            1.0 + self._jitter * self._rng.uniform(-1.0, 1.0)))
        if self._silent(now):
            return
        position, rotation = self.world.guidance_fix()
        self._pub_fix.publish(self._pose(position, rotation))
        self._pub_true.publish(self._pose(*self.world.true_pose()))
        self._pub_gaps.publish(_labelled(self._gap_labels,
                                         [self.world.ring, *self.world.tail_gaps()]))

    def _silent(self, now):
        ring, length_s, after_m = self._outage
        if self._outage_until_ns is None and ring and self.world.ring == ring \
                and self.world.advanced_m >= after_m:
            self._outage_until_ns = now + int(length_s * 1e9)
            self._logger.info(f'guidance outage: silent for {length_s:g} s')
        if self._outage_until_ns is None or self._outage_over:
            return False
        if now < self._outage_until_ns:
            return True
        self._outage_over = True
        self._logger.info('guidance back after the outage')
        return False

    def _pose(self, position, rotation):
        msg = PoseStamped()
        msg.header.frame_id = 'tunnel'
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self._stamp_ns, 10**9)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
            float(x) for x in position)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in quaternion_from_matrix(rotation))
        return msg

    def _publish_ground(self):
        self._pub_ground.publish(_labelled(('ring', 'drift_h_mm_per_m', 'drift_v_mm_per_m'),
                                           [self.world.ring, *self.world.drift]))


def main(args=None):
    """Run until SIGINT/SIGTERM; exit status 2 for an invalid parameter."""
    run_node(FakeTunnel, NODE_NAME, args)


if __name__ == '__main__':
    main()
