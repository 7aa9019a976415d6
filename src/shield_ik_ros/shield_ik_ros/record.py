"""``record_setpoints``: records cylinder_setpoints, the measured joint_states and the node's
diagnostics to a .npz file.

Used by scripts/demo.sh and to record the output examples in msg_examples/. It writes on
shutdown (SIGINT/SIGTERM) or after ``stop_after_s``. The file holds, for the setpoints,
``stamp_ns`` (N,), ``time_from_start_ns`` (N,; a point is for ``stamp_ns + time_from_start_ns``),
``receive_ns`` (N,), ``positions``/``velocities``/``accelerations`` (N, n), ``joint_names``; for
the measured strokes on ``joint_states`` (the hydraulic layer's sensors, e.g. fake_hydraulics),
``measured_stamp_ns`` (M,), ``measured_receive_ns`` (M,), ``measured_positions`` and
``measured_velocities`` (M, m; velocities NaN when a message has none), ``measured_joint_names``
(m; a message with other names is skipped and counted in ``measured_skipped``); and
``diagnostics`` (JSON of the last DiagnosticArray from shield_ik_node).
"""

import json
import os
import signal
import sys

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
import rclpy.logging
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from shield_ik_core.schema import ParameterError, ParameterSpec

from .declare import declare_schema
from .msg_yaml import message_to_dict
from .qos import INPUT_QOS, SETPOINT_QOS

__all__ = ['SetpointRecorder', 'main']

#: The parameter schema (declared with shield_ik_ros.declare).
PARAMETERS = {
    'output': ParameterSpec('setpoints.npz', 'file to write (.npz)'),
    'examples_dir': ParameterSpec('', 'if set, also write one JointTrajectory, JointState and '
                     'DiagnosticArray as YAML here (msg_examples/)'),
    'stop_after_s': ParameterSpec(0.0, 'stop after this long (0 = at SIGINT/SIGTERM)'),
}


class SetpointRecorder(Node):
    """Subscribes to the node's outputs and keeps everything in memory until written."""

    def __init__(self):
        super().__init__('record_setpoints',
                         automatically_declare_parameters_from_overrides=True)
        declare_schema(self, PARAMETERS, doc='docs/tools.md')
        self._output = self.get_parameter('output').value
        self._examples_dir = self.get_parameter('examples_dir').value
        stop_after_s = self.get_parameter('stop_after_s').value
        self.done = False
        self._stamps, self._leads, self._receive, self._rows = [], [], [], []
        self._joint_names = []
        self._measured_stamps, self._measured_receive, self._measured_rows = [], [], []
        self._measured_names = None
        self._measured_skipped = 0
        self._diagnostics = None
        self._examples = {}
        self.create_subscription(JointTrajectory, 'cylinder_setpoints', self.on_setpoints,
                                 SETPOINT_QOS)
        # Best effort on purpose: shows that such a subscriber matches the node's publisher too.
        self.create_subscription(JointState, 'cylinder_joint_states', self.on_joint_states,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        # The measured strokes, with the node's own subscription QoS (matches publishers of either
        # reliability), deeper so that a slow spin loses none.
        measured_qos = QoSProfile(depth=100, reliability=INPUT_QOS.reliability,
                                  durability=INPUT_QOS.durability)
        self.create_subscription(JointState, 'joint_states', self.on_measured, measured_qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)
        if stop_after_s > 0:
            self.create_timer(stop_after_s, self._stop)

    def _stop(self):
        self.done = True

    def on_setpoints(self, msg):
        """Keep one row per message."""
        point = msg.points[0]
        if not self._stamps:
            # scripts/demo.sh waits for this line: node, feedback and recorder are connected.
            self.get_logger().info('first setpoint received')
        self._stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        self._leads.append(point.time_from_start.sec * 1_000_000_000
                           + point.time_from_start.nanosec)
        self._receive.append(self.get_clock().now().nanoseconds)
        self._rows.append((np.array(point.positions), np.array(point.velocities),
                           np.array(point.accelerations)))
        self._joint_names = list(msg.joint_names)
        # The output example: a moment with motion (non-zero velocities).
        if 'joint_trajectory' not in self._examples and np.any(np.array(point.velocities)):
            self._examples['joint_trajectory'] = msg

    def on_joint_states(self, msg):
        """Keep the joint state example with the same stamp as the setpoint example."""
        example = self._examples.get('joint_trajectory')
        if example is not None and 'joint_state' not in self._examples \
                and msg.header.stamp == example.header.stamp:
            self._examples['joint_state'] = msg

    def on_measured(self, msg):
        """Keep one row per measured joint state (the names of the first one)."""
        names = list(msg.name)
        if self._measured_names is None:
            self._measured_names = names
        n = len(names)
        if names != self._measured_names or len(msg.position) != n \
                or len(msg.velocity) not in (0, n):
            self._measured_skipped += 1
            return
        self._measured_stamps.append(msg.header.stamp.sec * 1_000_000_000
                                     + msg.header.stamp.nanosec)
        self._measured_receive.append(self.get_clock().now().nanoseconds)
        self._measured_rows.append((np.array(msg.position, float),
                                    np.array(msg.velocity, float) if len(msg.velocity)
                                    else np.full(n, np.nan)))

    def on_diagnostics(self, msg):
        """Keep the latest report of shield_ik_node (all four statuses)."""
        ours = [s for s in msg.status if s.name.startswith('shield_ik_node:')]
        if ours:
            self._diagnostics = [message_to_dict(s) for s in ours]
            if 'joint_trajectory' in self._examples:
                self._examples['diagnostic_array'] = msg

    def write(self):
        """Write the .npz (and the examples)."""
        n = len(self._joint_names)
        rows = self._rows
        arrays = [np.array([r[k] for r in rows]).reshape(len(rows), n) for k in range(3)]
        directory = os.path.dirname(self._output)
        if directory:
            os.makedirs(directory, exist_ok=True)
        m = len(self._measured_names or [])
        measured = [np.array([r[k] for r in self._measured_rows]).reshape(
            len(self._measured_rows), m) for k in range(2)]
        np.savez(self._output, stamp_ns=np.array(self._stamps, np.int64),
                 time_from_start_ns=np.array(self._leads, np.int64),
                 receive_ns=np.array(self._receive, np.int64), positions=arrays[0],
                 velocities=arrays[1], accelerations=arrays[2],
                 joint_names=np.array(self._joint_names),
                 measured_stamp_ns=np.array(self._measured_stamps, np.int64),
                 measured_receive_ns=np.array(self._measured_receive, np.int64),
                 measured_positions=measured[0], measured_velocities=measured[1],
                 measured_joint_names=np.array(self._measured_names or [], dtype=str),
                 measured_skipped=self._measured_skipped,
                 diagnostics=json.dumps(self._diagnostics))
        self.get_logger().info(f'wrote {len(rows)} setpoints and {len(self._measured_rows)} '
                               f'measured joint states to {self._output}')
        if self._examples_dir:
            self._write_examples()

    def _write_examples(self):
        import yaml
        os.makedirs(self._examples_dir, exist_ok=True)
        for name, msg in self._examples.items():
            path = os.path.join(self._examples_dir, f'recorded_{name}.yaml')
            with open(path, 'w', encoding='utf-8') as f:
                f.write(f'# Recorded from shield_ik_node by shield_ik_ros.record '
                        f'({type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}).\n')
                yaml.safe_dump(message_to_dict(msg), f, sort_keys=False, width=99)
            self.get_logger().info(f'wrote {path}')


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f'signal {signum}')


def main(args=None):
    """Record until SIGINT/SIGTERM or stop_after_s, then write."""
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init(args=args)
    try:
        node = SetpointRecorder()
    except ParameterError as exc:             # a bad or unknown parameter, named: exit 2
        rclpy.logging.get_logger('record_setpoints').fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.write()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
