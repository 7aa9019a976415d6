"""``fake_hydraulics``: a simulated displacement-controlled hydraulic layer for shield_ik_node.

Subscribes the node's setpoints, ``cylinder_setpoints`` (trajectory_msgs/JointTrajectory, by
joint name) or ``commands`` (std_msgs/Float64MultiArray strokes, in cylinder order), moves every
cylinder with :class:`shield_ik_ros.hydraulics.HydraulicCylinders` and publishes the measured
strokes and velocities on ``joint_states`` (sensor_msgs/JointState, as a ros2_control
``joint_state_broadcaster`` does) at ``rate_hz``, from start-up on: the node needs feedback
before it publishes its first setpoint.

A trajectory point is due at ``header.stamp + time_from_start``, or, with a zero stamp, at its
arrival + ``time_from_start`` (the joint_trajectory_controller's meaning); the cylinders follow
the point extrapolated with its velocity and acceleration. Parameters and faults: docs/tools.md.
"""

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from shield_ik_core.schema import ParameterError, ParameterSpec
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from .declare import declare_schema
from .hydraulics import Fault, FaultKind, HydraulicCylinders
from .process import EXIT_CONFIG_ERROR, run_node, stamp_ns as _ns
from .qos import SETPOINT_QOS
from .throttle import LogThrottle, suppressed_text

__all__ = ['FakeHydraulics', 'PARAMETERS', 'main', 'EXIT_CONFIG_ERROR']

NODE_NAME = 'fake_hydraulics'
INPUTS = ('trajectory', 'commands')

#: The parameter schema (all read at start-up); HydraulicCylinders checks the model's values.
PARAMETERS = {
    'input': ParameterSpec('trajectory', "setpoints to follow: 'trajectory' (cylinder_setpoints, "
                           "JointTrajectory) or 'commands' (Float64MultiArray strokes)",
                           choices=INPUTS),
    'rate_hz': ParameterSpec(100.0, 'integration and joint_states publishing rate, Hz',
                             1.0, 2000.0),
    'position_gain_per_s': ParameterSpec(10.0, 'k of the first-order position loop (time '
                                         'constant 1/k), 1/s'),
    'max_speed_m_s': ParameterSpec(0.15, 'physical speed limit of every cylinder, m/s (default '
                                   "1.5x the paper machine's assumed limits.max_speed_m_s)"),
    'max_extrapolation_s': ParameterSpec(0.1, 'a setpoint is extrapolated with its velocity and '
                                         'acceleration for at most this before/after its due '
                                         'time, s'),
    'cylinder_count': ParameterSpec(27, 'number of cylinders (joint names cylinder_01 ...) until '
                                    'the first setpoint names them', 1, 1000),
    'initial_stroke_m': ParameterSpec(0.0, 'initial stroke of every cylinder, m (the paper '
                                      'machine is retracted at limits.stroke_min_m = 0)'),
    'initial_strokes_m': ParameterSpec(None, 'initial stroke of each cylinder, m (overrides '
                                       'initial_stroke_m; its length must be cylinder_count)',
                                       array='double_array'),
    'noise_m': ParameterSpec(0.0, 'standard deviation of the Gaussian noise on every stroke '
                             'reading, m'),
    'seed': ParameterSpec(0, 'seed of the sensor noise'),
    'fault': ParameterSpec('none', "'none', 'bias' (sensor reads stroke + fault_value), 'stuck' "
                           "(sensor frozen), 'lag' (position gain / fault_value) or 'stall' "
                           '(cylinder stops)', choices=tuple(k.value for k in FaultKind)),
    'fault_cylinder': ParameterSpec(0, 'the faulty cylinder, 1-based; 0 = none', 0, 1000),
    'fault_value': ParameterSpec(0.0, 'bias, m (bias), or time-constant factor >= 1 (lag)'),
    'fault_start_s': ParameterSpec(0.0, 'time after start at which the fault begins, s'),
}


def cylinder_names(count):
    """``cylinder_01`` ... (the width grows past 99, as the core's machine names them)."""
    width = max(2, len(str(count)))
    return [f'cylinder_{i + 1:0{width}d}' for i in range(count)]


class FakeHydraulics(Node):
    """The ROS wiring of :class:`HydraulicCylinders`; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        self._logger = self.get_logger()
        self._throttle = LogThrottle(1.0)
        self._clock = self.get_clock()
        values = declare_schema(self, PARAMETERS, doc='docs/tools.md')
        self._input = values['input']
        rate_hz = values['rate_hz']
        count = values['cylinder_count']
        strokes = values['initial_strokes_m']
        self._explicit_strokes = strokes is not None
        if strokes is None:
            strokes = [values['initial_stroke_m']] * count
        elif len(strokes) != count:
            raise ParameterError('initial_strokes_m', f'initial_strokes_m = {strokes}: '
                                 f'expected cylinder_count = {count} values')
        kind = FaultKind(values['fault'])
        self._settings = dict(
            position_gain_per_s=values['position_gain_per_s'],
            max_speed_m_s=values['max_speed_m_s'], max_step_s=1.0 / rate_hz,
            max_extrapolation_s=values['max_extrapolation_s'], noise_m=values['noise_m'],
            seed=values['seed'],
            fault=Fault(kind, values['fault_cylinder'] - 1, values['fault_value'],
                        values['fault_start_s']))
        self._initial_stroke = values['initial_stroke_m']
        if kind is FaultKind.NONE and values['fault_cylinder'] != 0:
            self._logger.warning(f"fault_cylinder = {values['fault_cylinder']} has no effect "
                                 "with fault = 'none'")
        self._make_cylinders(cylinder_names(count), strokes)
        self._applied = 0
        self._rejected = 0
        self._start_ns = self._clock.now().nanoseconds

        self._pub = self.create_publisher(JointState, 'joint_states', SETPOINT_QOS)
        if self._input == 'trajectory':
            self.create_subscription(JointTrajectory, 'cylinder_setpoints',
                                     self.on_trajectory, SETPOINT_QOS)
        else:
            self.create_subscription(Float64MultiArray, 'commands', self.on_commands,
                                     SETPOINT_QOS)
        self._timer = self.create_timer(1.0 / rate_hz, self.on_timer)
        fault = self._settings['fault']
        fault_text = 'no fault' if kind is FaultKind.NONE else (
            f'fault {kind.value} on cylinder {fault.cylinder + 1} from {fault.start_s:g} s'
            + (f' (value {fault.value:g})' if kind in (FaultKind.BIAS, FaultKind.LAG) else ''))
        self._logger.info(
            f'{self._cylinders.cylinder_count} cylinders, following {self._input}, '
            f'{rate_hz:g} Hz, gain {values["position_gain_per_s"]:g}/s, max speed '
            f'{values["max_speed_m_s"]:g} m/s, {fault_text}')

    # ------------------------------------------------------------------ parameters
    def _make_cylinders(self, names, strokes):
        self._cylinders = HydraulicCylinders(strokes, **self._settings)
        self._names = list(names)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._msg = JointState()
        self._msg.name = self._names

    # ------------------------------------------------------------------ setpoints
    def _now_s(self, now_ns=None):
        now_ns = self._clock.now().nanoseconds if now_ns is None else now_ns
        return (now_ns - self._start_ns) * 1e-9

    def _refuse(self, reason):
        self._rejected += 1
        if self._throttle('refused') is not None:     # its count is in the line already
            self._logger.warning(f'setpoint refused: {reason} ({self._rejected} so far)')

    def _adopt(self, names):
        """The first setpoint names other joints than cylinder_count gave: take its names."""
        if self._applied or self._explicit_strokes:
            return False
        previous = (self._cylinders, self._names, self._index, self._msg)
        try:
            self._make_cylinders(names, [self._initial_stroke] * len(names))
        except ParameterError as exc:        # e.g. fault_cylinder beyond the new count
            self._cylinders, self._names, self._index, self._msg = previous
            if (n := self._throttle('cylinders')) is not None:
                self._logger.error(f'cannot take {len(names)} cylinders from the first '
                                   f'setpoint: {exc}{suppressed_text(n)}')
            return False
        self._logger.info(f'{len(names)} cylinders named by the first setpoint '
                          f'({names[0]} ...)')
        return True

    def on_trajectory(self, msg):
        """Take the first point of a JointTrajectory, matched to the cylinders by joint name."""
        now_ns = self._clock.now().nanoseconds
        self._cylinders.advance(self._now_s(now_ns))
        if not msg.points:
            return self._refuse('no points')
        names = list(msg.joint_names)
        if len(set(names)) != len(names):
            return self._refuse('duplicate joint names')
        if set(names) != set(self._names) and not (set(names) and self._adopt(names)):
            missing = sorted(set(self._names) - set(names))
            extra = sorted(set(names) - set(self._names))
            return self._refuse(f'joint names do not match the cylinders (missing {missing[:3]}'
                                f'{"..." if len(missing) > 3 else ""}, unknown {extra[:3]}'
                                f'{"..." if len(extra) > 3 else ""})')
        point = msg.points[0]
        n = len(names)
        order = [self._index[name] for name in names]

        def ordered(values, what):
            if len(values) == 0 and what != 'positions':
                return None
            if len(values) != n:
                raise ValueError(f'{len(values)} {what} for {n} joint names')
            out = np.empty(n)
            out[order] = values
            return out
        try:
            arrays = [ordered(point.positions, 'positions'),
                      ordered(point.velocities, 'velocities'),
                      ordered(point.accelerations, 'accelerations')]
        except ValueError as exc:
            return self._refuse(str(exc))
        stamp_ns = _ns(msg.header.stamp)
        due_ns = (stamp_ns if stamp_ns != 0 else now_ns) + _ns(point.time_from_start)
        reason = self._cylinders.set_setpoint(*arrays, due_s=self._now_s(due_ns))
        if reason:
            return self._refuse(reason)
        self._applied += 1

    def on_commands(self, msg):
        """Take a Float64MultiArray of strokes in cylinder order (no feed-forward)."""
        self._cylinders.advance(self._now_s())
        data = list(msg.data)
        if len(data) != len(self._names) and not (data and self._adopt(cylinder_names(
                len(data)))):
            return self._refuse(f'{len(data)} strokes for {len(self._names)} cylinders')
        reason = self._cylinders.set_setpoint(data)
        if reason:
            return self._refuse(reason)
        self._applied += 1

    # ------------------------------------------------------------------ output
    def on_timer(self):
        """Integrate to now and publish the sensor readings."""
        now = self._clock.now()
        self._cylinders.advance(self._now_s(now.nanoseconds))
        positions, velocities = self._cylinders.measure()
        msg = self._msg
        msg.header.stamp = now.to_msg()
        msg.position = positions.tolist()
        msg.velocity = velocities.tolist()
        self._pub.publish(msg)


def main(args=None):
    """Run until SIGINT/SIGTERM; exit status 2 for an invalid parameter."""
    run_node(FakeHydraulics, NODE_NAME, args)


if __name__ == '__main__':
    main()
