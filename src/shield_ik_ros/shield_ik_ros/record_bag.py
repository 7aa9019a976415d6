"""``record_bag``: records the shield_ik topics to an MCAP file in the ROS 2 bag format.

Subscribes each topic of ``topics`` raw (the CDR bytes as they arrive) and writes it with
:class:`shield_ik_ros.bag.BagWriter`, log time = receive time; ``ros2 bag info/play`` and
Foxglove open the file. Topic names are relative (the recorder's namespace), ``/diagnostics``
absolute; the bag holds the resolved names. Every subscription is reliable (each shield_ik
publisher is), ``ring_transforms`` transient local so that a late recorder still gets every
change of reference. It writes the file's summary at SIGINT/SIGTERM or after ``stop_after_s``:
a bag cut off before that (SIGKILL) lacks its index. Needs the ``mcap`` package
(requirements/runtime.txt); without it the recorder exits 2 saying so.
"""

import importlib
import sys

import rclpy
import rclpy.logging
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from shield_ik_core.schema import ParameterError, ParameterSpec

from .bag import BagWriter, MissingPackageError, qos_profile_yaml
from .declare import declare_schema
from .process import init_with_stop_signals, stop_requested

__all__ = ['BagRecorder', 'PARAMETERS', 'TOPICS', 'main']

NODE_NAME = 'record_bag'

#: The topics of a shield_ik graph: name -> (type, durability, depth of the subscription).
TOPICS = {
    'target_pose': ('geometry_msgs/msg/PoseStamped', 'volatile', 100),
    'target_twist': ('geometry_msgs/msg/Twist', 'volatile', 100),
    'target_accel': ('geometry_msgs/msg/Accel', 'volatile', 100),
    'cylinder_setpoints': ('trajectory_msgs/msg/JointTrajectory', 'volatile', 100),
    'cylinder_joint_states': ('sensor_msgs/msg/JointState', 'volatile', 100),
    'joint_states': ('sensor_msgs/msg/JointState', 'volatile', 100),
    'estimated_pose': ('geometry_msgs/msg/PoseWithCovarianceStamped', 'volatile', 100),
    'ring_transforms': ('geometry_msgs/msg/TransformStamped', 'transient_local', 1000),
    'machine_markers': ('visualization_msgs/msg/MarkerArray', 'volatile', 10),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'volatile', 100),
    # shield_steering and the simulated drive's fake_tunnel (docs/steering_node.md, demo.md).
    'guidance_pose': ('geometry_msgs/msg/PoseStamped', 'volatile', 100),
    'steering/deviations': ('std_msgs/msg/Float64MultiArray', 'volatile', 100),
    'drive/true_pose': ('geometry_msgs/msg/PoseStamped', 'volatile', 100),
    'drive/tail_gaps': ('std_msgs/msg/Float64MultiArray', 'volatile', 100),
    'drive/ground': ('std_msgs/msg/Float64MultiArray', 'transient_local', 1000),
}

#: The parameter schema (read at start-up).
PARAMETERS = {
    'output': ParameterSpec('shield_ik.mcap', 'file to write (.mcap, the ROS 2 bag format)'),
    'topics': ParameterSpec(list(TOPICS), 'topics to record, of those the shield_ik nodes '
                            'publish and subscribe (docs/tools.md)', array='string_array'),
    'stop_after_s': ParameterSpec(0.0, 'stop after this long, s (0 = at SIGINT/SIGTERM)', 0.0,
                                  1e7),
}


def _message_class(type_name):
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class BagRecorder(Node):
    """Subscribes raw to the chosen topics and writes every message as it arrives."""

    def __init__(self):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True)
        values = declare_schema(self, PARAMETERS, doc='docs/tools.md')
        unknown = [t for t in values['topics'] if t not in TOPICS]
        if unknown:
            raise ParameterError('topics', f'topics = {values["topics"]}: {unknown} unknown, '
                                 f'expected names of {list(TOPICS)}')
        self._clock = self.get_clock()
        self.done = False
        self.bag = BagWriter(values['output'])
        self._subscriptions_by_topic = {}
        for topic in values['topics']:
            type_name, durability, depth = TOPICS[topic]
            qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL
                             if durability == 'transient_local' else DurabilityPolicy.VOLATILE)
            name = self.resolve_topic_name(topic)          # /<namespace>/<topic>
            self.bag.add_topic(name, type_name, qos_profile_yaml(
                'reliable', durability, 'keep_last', depth))
            self._subscriptions_by_topic[name] = self.create_subscription(
                _message_class(type_name), topic, self._writer_for(name), qos, raw=True)
        if values['stop_after_s'] > 0:
            self.create_timer(values['stop_after_s'], self._stop)
        self.get_logger().info(f'recording {", ".join(self._subscriptions_by_topic)} to '
                               f'{self.bag.path}')

    def _writer_for(self, topic):
        def write(data):
            self.bag.write(topic, data, self._clock.now().nanoseconds)
            if self.bag.counts[topic] == 1:
                self.get_logger().info(f'first message on {topic}')
        return write

    def _stop(self):
        self.done = True

    def close(self):
        """Write the bag's summary; logs the message counts."""
        self.bag.close()
        counts = ', '.join(f'{t} {n}' for t, n in self.bag.counts.items())
        self.get_logger().info(f'wrote {self.bag.path}: {counts}')


def main(args=None):
    """Record until SIGINT/SIGTERM or stop_after_s, then write the summary."""
    init_with_stop_signals(args)
    try:
        node = BagRecorder()
    except (ParameterError, MissingPackageError) as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(2)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop_requested() and not node.done:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
