"""``shield_ik_node``: fixed-rate stroke, velocity and acceleration setpoints from guidance.

Each tick (``rate_hz``) evaluates the latest valid target at the tick's time (extrapolated with its
twist and accel, at most ``max_extrapolation_s``), solves the exact inverse kinematics with
:func:`shield_ik_core.solve` and publishes one setpoint per cylinder. Bad inputs are rejected with
a reason; stale or unreachable targets hold the last valid strokes with zero velocity and
acceleration and report ERROR. Topics, parameters, QoS and semantics: docs/node.md.
"""

import array
import gc
import math
import signal
import sys
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Accel, PoseStamped, Twist
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                               SetParametersResult)
import rclpy
import rclpy.logging
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from shield_ik_core import (ConfigError, extrapolate, MACHINE_PARAMETERS,
                            machine_from_parameters, matrix_from_quaternion, NODE_NAME,
                            QuaternionError, ring_from_shield, solve, Target, twist_from_poses)
from shield_ik_core.machine import RATE_TOLERANCE, STROKE_TOLERANCE_M
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .parameters import (ARRAY_MACHINE_PARAMETERS, MACHINE_PARAMETER_RANGES, NODE_PARAMETERS,
                         RUNTIME_MACHINE_PARAMETERS, validate_node_parameter)

__all__ = ['ShieldIkNode', 'StartupError', 'main', 'INPUT_QOS', 'SETPOINT_QOS',
           'REJECT_REASONS', 'EXIT_CONFIG_ERROR']

#: Exit status for an invalid start-up configuration.
EXIT_CONFIG_ERROR = 2

#: Inputs: best effort accepts publishers of either reliability; guidance is a stream where the
#: newest sample matters, so a lost one is replaced by the next.
INPUT_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=10, durability=DurabilityPolicy.VOLATILE)
#: Outputs: reliable (a reliable subscriber matches; best-effort ones match too), keep last 10,
#: volatile (a late joiner must not act on an old setpoint).
SETPOINT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, depth=10,
                          durability=DurabilityPolicy.VOLATILE)

#: Reasons a target input is rejected (counted separately, see diagnostics).
REJECT_REASONS = ('non_finite', 'bad_quaternion', 'wrong_frame_id', 'future_stamp',
                  'older_than_held', 'too_old')

# Tick states.
WAITING, TRACKING, SCALED, HOLD_UNREACHABLE, HOLD_STALE, HOLD_GUARD = range(6)
STATE_TEXT = {
    WAITING: 'waiting for the first valid target_pose (publishing nothing)',
    TRACKING: 'tracking',
    SCALED: 'tracking at reduced speed: setpoints scaled to the speed and acceleration limits '
            '(scale_speed)',
    HOLD_UNREACHABLE: 'holding the last valid strokes: target unreachable',
    HOLD_STALE: 'holding the last valid strokes: guidance stale',
    HOLD_GUARD: 'holding the last valid strokes: output guard refused the solution',
}
#: Per-tick timing kept for statistics (and the optional stats file): 2**17 ticks, 131 s at 1 kHz.
STATS_CAPACITY = 1 << 17
#: Margin below a limit for time-scaled setpoints, so rounding cannot put them on the wrong side.
SCALE_MARGIN = 1.0 - 1e-9


class StartupError(ValueError):
    """An invalid start-up configuration that is not a machine parameter."""

    def __init__(self, parameter, message):
        self.parameter = parameter
        super().__init__(f'{parameter}: {message}')


def _kind_of(default):
    if isinstance(default, bool):
        return bool
    if isinstance(default, float):
        return float
    return type(default)


class ShieldIkNode(Node):
    """The fixed-rate IK node; see the module docstring and docs/node.md."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._coerce_integer_overrides()
        self._check_unknown_overrides()
        self._declare_node_parameters()
        self._machine = machine_from_parameters(self._declare_machine_parameters())
        self._stats_file = self.get_parameter('stats_file').value

        self._clock = self.get_clock()
        self._logger = self.get_logger()
        self._read_node_parameters()

        # Held inputs. Pose: (stamp_ns, position (3,), rotation (3, 3)); twist/accel: raw vectors
        # as received (in twist_frame) with their receive time on the node clock.
        self._pose = None
        self._derived_twist = None
        self._twist = None
        self._accel = None
        self._twist_rx_ns = self._accel_rx_ns = None
        self._pose_rx_ns = None
        self._input_expiry_ns = None
        self._target = None
        self._target_stamp_ns = 0
        self._counts = {'target_pose': 0, 'target_twist': 0, 'target_accel': 0}
        self._rejected = dict.fromkeys(REJECT_REASONS, 0)
        self._last_reject = ''
        self._rejected_reported = 0

        # Output state.
        self._state = WAITING
        self._last_logged_state = WAITING
        self._held = None            # last published valid strokes, ndarray (n,)
        self._infeasible = None      # last infeasible IKSolution (violations built on demand)
        self._guard_reason = ''      # what the output guard refused (when _infeasible is None)
        self._scale = 1.0
        self._setup_machine(self._machine)

        self._pub_setpoints = self.create_publisher(JointTrajectory, 'cylinder_setpoints',
                                                    SETPOINT_QOS)
        self._pub_joint_states = self.create_publisher(JointState, 'cylinder_joint_states',
                                                       SETPOINT_QOS)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(PoseStamped, 'target_pose', self.on_target_pose, INPUT_QOS)
        self.create_subscription(Twist, 'target_twist', self.on_target_twist, INPUT_QOS)
        self.create_subscription(Accel, 'target_accel', self.on_target_accel, INPUT_QOS)

        self._init_stats()
        self._timer = None
        self._create_tick_timer()
        self._diagnostics_timer = self.create_timer(self._diagnostics_period_s,
                                                    self.on_diagnostics_timer)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self._pending_machine = None

        if self.get_parameter('gc_freeze').value:
            # Start-up objects (modules, machine, messages) are never garbage; freezing them keeps
            # each collection during ticks short (it only scans what ticks allocate).
            gc.collect()
            gc.freeze()
        gc.callbacks.append(self._on_gc)
        self._logger.info(
            f'{self._n} cylinders, {self._rate_hz:g} Hz, ring frame {self._ring_frame_id!r}; '
            f'waiting for target_pose')

    # ------------------------------------------------------------------ parameters
    def _overrides(self):
        # rclpy keeps the --params-file/-p values here; there is no public accessor in Jazzy.
        return getattr(self, '_parameter_overrides', {})

    def _all_float_parameters(self):
        names = {n for n, s in NODE_PARAMETERS.items() if _kind_of(s.default) is float}
        names |= {n for n, (d, _) in MACHINE_PARAMETERS.items() if isinstance(d, float)}
        return names

    def _coerce_integer_overrides(self):
        """Accept ``rate_hz: 1000`` or ``max_speed_m_s: 0`` for float parameters (YAML ints)."""
        overrides = self._overrides()
        for name in self._all_float_parameters():
            p = overrides.get(name)
            if p is not None and p.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
        for name in ARRAY_MACHINE_PARAMETERS:
            p = overrides.get(name)
            if p is not None and p.type_ == Parameter.Type.INTEGER_ARRAY:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                            [float(x) for x in p.value])

    def _check_unknown_overrides(self):
        """A misspelled parameter must not silently leave a default in force."""
        overrides = self._overrides()
        names = overrides.get('groups.names')
        groups = names.value if names is not None else MACHINE_PARAMETERS['groups.names'][0]
        known = set(NODE_PARAMETERS) | set(MACHINE_PARAMETERS) | {'use_sim_time'}
        known |= {f'groups.{g}' for g in (groups or [])}
        for name in overrides:
            if name in known or name.startswith(('qos_overrides.', 'start_type_description')):
                continue
            raise StartupError(name, 'unknown parameter for shield_ik_node (misspelled? see '
                               'docs/node.md for the parameter list)')

    def _declare_node_parameters(self):
        for name, spec in NODE_PARAMETERS.items():
            descriptor = ParameterDescriptor(description=spec.description,
                                             additional_constraints=spec.constraints(),
                                             read_only=spec.read_only)
            if spec.low is not None:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
            try:
                value = self.declare_parameter(name, spec.default, descriptor).value
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise StartupError(name, str(exc)) from None
            reason = validate_node_parameter(name, value)
            if reason:
                raise StartupError(name, reason)

    def _declare_machine_parameters(self):
        """Declare the core's machine parameters; returns them flat for the core."""
        flat = {}
        for name, (default, description) in MACHINE_PARAMETERS.items():
            descriptor = ParameterDescriptor(
                description=description, read_only=name not in RUNTIME_MACHINE_PARAMETERS)
            bounds = MACHINE_PARAMETER_RANGES.get(name)
            if isinstance(default, int) and bounds:
                descriptor.integer_range = [IntegerRange(
                    from_value=bounds[0], to_value=bounds[1], step=1)]
            elif bounds:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
            try:
                if default is None:
                    self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)
                else:
                    self.declare_parameter(name, default, descriptor)
                flat[name] = self.get_parameter(name).value
            except ParameterUninitializedException:
                flat[name] = None
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ConfigError(name, self._overrides().get(name), str(exc)) from None
        for group in flat['groups.names'] or []:
            name = f'groups.{group}'
            descriptor = ParameterDescriptor(
                description=f'1-based cylinder numbers of pressure zone {group}', read_only=True)
            try:
                self.declare_parameter(name, Parameter.Type.INTEGER_ARRAY, descriptor)
                flat[name] = list(self.get_parameter(name).value)
            except ParameterUninitializedException:
                flat[name] = None
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ConfigError(name, self._overrides().get(name), str(exc)) from None
        for name in ARRAY_MACHINE_PARAMETERS:
            if flat.get(name) is not None:
                flat[name] = list(flat[name])
        self._machine_flat = flat
        return flat

    def _read_node_parameters(self):
        get = self.get_parameter
        self._rate_hz = get('rate_hz').value
        self._period_ns = int(round(1e9 / self._rate_hz))
        self._timeout_ns = int(get('input_timeout_s').value * 1e9)
        self._max_extrapolation_s = get('max_extrapolation_s').value
        self._max_future_ns = int(get('max_future_stamp_s').value * 1e9)
        self._twist_in_shield = get('twist_frame').value == 'shield'
        self._derive_twist = get('derive_twist_from_poses').value
        self._scale_speed = get('unreachable_policy').value == 'scale_speed'
        self._ring_frame_id = get('ring_frame_id').value
        self._diagnostics_period_s = get('diagnostics_period_s').value
        self._quaternion_tolerance = get('quaternion_tolerance').value

    def on_set_parameters(self, parameters):
        """Validate run-time changes; a refusal names the bad value and keeps the old one."""
        machine_changes = {}
        for p in parameters:
            if p.name in NODE_PARAMETERS:
                reason = validate_node_parameter(p.name, p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
            elif p.name in RUNTIME_MACHINE_PARAMETERS:
                machine_changes[p.name] = p.value
        if machine_changes:
            try:
                machine = machine_from_parameters({**self._machine_flat, **machine_changes})
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=f'refused: {exc}')
            self._pending_machine = (machine, machine_changes)
        return SetParametersResult(successful=True)

    def on_parameters_set(self, parameters):
        """Apply accepted changes (after rclpy stored them)."""
        names = {p.name for p in parameters}
        if self._pending_machine is not None and names & set(RUNTIME_MACHINE_PARAMETERS):
            machine, changes = self._pending_machine
            self._pending_machine = None
            self._machine_flat.update(changes)
            self._setup_machine(machine)
            self._logger.info(f'limits changed: {changes}')
        if names & set(NODE_PARAMETERS):
            old_rate = self._rate_hz
            old_frames = (self._twist_in_shield, self._derive_twist)
            self._read_node_parameters()
            if self._rate_hz != old_rate:
                self._create_tick_timer()
                self._logger.info(f'rate changed to {self._rate_hz:g} Hz')
            if 'diagnostics_period_s' in names:
                self._diagnostics_timer.destroy()
                self._diagnostics_timer = self.create_timer(self._diagnostics_period_s,
                                                            self.on_diagnostics_timer)
            self._setpoints.header.frame_id = self._ring_frame_id
            self._joint_states.header.frame_id = self._ring_frame_id
            if (self._twist_in_shield, self._derive_twist) != old_frames:
                self._rebuild_target()

    # ------------------------------------------------------------------ setup helpers
    def _setup_machine(self, machine):
        """Cache the machine and its output bounds for the tick (the final output guard)."""
        self._machine = machine
        n = machine.cylinder_count
        self._n = n
        self._stroke_lo = machine.stroke_min - STROKE_TOLERANCE_M
        self._stroke_hi = machine.stroke_max + STROKE_TOLERANCE_M
        self._vmax = np.full(n, np.inf) if machine.max_speed is None else \
            np.broadcast_to(machine.max_speed, (n,)).copy()
        self._amax = np.full(n, np.inf) if machine.max_accel is None else \
            np.broadcast_to(machine.max_accel, (n,)).copy()
        self._stroke_min, self._stroke_max = machine.stroke_min, machine.stroke_max
        self._vmin, self._amin = -self._vmax, -self._amax
        # The core accepts rates up to the limit times (1 + RATE_TOLERANCE) as rounding.
        self._vmax_tol = self._vmax * (1.0 + RATE_TOLERANCE)
        self._amax_tol = self._amax * (1.0 + RATE_TOLERANCE)
        if getattr(self, '_positions', None) is None:
            self._make_messages(machine.cylinder_names)

    def _make_messages(self, joint_names):
        """Preallocate the output messages; each tick only copies numbers into their buffers."""
        n = len(joint_names)

        def buffer():
            arr = array.array('d', bytes(8 * n))
            return arr, np.frombuffer(arr, dtype=np.float64)

        self._positions, self._positions_view = buffer()
        self._velocities, self._velocities_view = buffer()
        self._accelerations, self._accelerations_view = buffer()
        # check_fields=True makes the array setters keep our array.array objects (by
        # reference) instead of copying them, so writing the numpy views updates the message.
        point = JointTrajectoryPoint(time_from_start=Duration(sec=0, nanosec=0),
                                     check_fields=True)
        point.positions = self._positions
        point.velocities = self._velocities
        point.accelerations = self._accelerations
        self._setpoints = JointTrajectory(joint_names=list(joint_names), points=[point])
        self._setpoints.header.frame_id = self._ring_frame_id
        self._joint_states = JointState(name=list(joint_names), check_fields=True)
        self._joint_states.header.frame_id = self._ring_frame_id
        self._joint_states.position = self._positions
        self._joint_states.velocity = self._velocities
        self._stamp_setpoints = self._setpoints.header.stamp
        self._stamp_joint_states = self._joint_states.header.stamp
        if point.positions is not self._positions or \
                self._joint_states.velocity is not self._velocities:
            raise RuntimeError('message buffers are not shared: rosidl setters copied them')

    def _create_tick_timer(self):
        if self._timer is not None:
            self._timer.destroy()
        self._reset_window()
        self._timer = self.create_timer(1.0 / self._rate_hz, self.on_timer)
        self._timer_period_ns = self._timer.timer_period_ns

    # ------------------------------------------------------------------ statistics
    def _init_stats(self):
        self._stat_start_ns = np.zeros(STATS_CAPACITY, np.int64)    # callback start, node clock
        self._stat_latency_ns = np.zeros(STATS_CAPACITY, np.int64)  # start - scheduled time
        self._stat_compute_ns = np.zeros(STATS_CAPACITY, np.int64)  # callback duration
        self._stat_count = 0
        self._gc_start_ns = 0
        self._gc_pauses = []         # (generation, duration ns); GC runs are rare
        self._gc_window_max_ns = 0
        self._gc_window_count = 0
        self._ticks_total = 0
        self._missed_total = 0
        self._late_total = 0
        self._reset_window()

    def _reset_window(self):
        self._window_first = getattr(self, '_stat_count', 0)
        self._window_missed = 0
        self._window_late = 0
        self._last_tick_ns = None

    def _on_gc(self, phase, info):
        if phase == 'start':
            self._gc_start_ns = time.perf_counter_ns()
        else:
            duration = time.perf_counter_ns() - self._gc_start_ns
            if len(self._gc_pauses) < STATS_CAPACITY:
                self._gc_pauses.append((info['generation'], duration))
            self._gc_window_count += 1
            if duration > self._gc_window_max_ns:
                self._gc_window_max_ns = duration

    # ------------------------------------------------------------------ inputs
    def _reject(self, reason, topic, detail):
        self._rejected[reason] += 1
        self._last_reject = f'{topic}: {reason}: {detail}'
        self._logger.warning(f'rejected {self._last_reject}', throttle_duration_sec=1.0)

    def on_target_pose(self, msg):
        """Validate and hold a new target pose (see docs/node.md, bad input)."""
        self._counts['target_pose'] += 1
        header = msg.header
        if header.frame_id != self._ring_frame_id:
            return self._reject('wrong_frame_id', 'target_pose',
                                f'frame_id {header.frame_id!r}, expected {self._ring_frame_id!r}')
        p, q = msg.pose.position, msg.pose.orientation
        position = np.array((p.x, p.y, p.z))
        quaternion = (q.x, q.y, q.z, q.w)
        if not (np.all(np.isfinite(position)) and all(map(math.isfinite, quaternion))):
            return self._reject('non_finite', 'target_pose',
                                f'position {position.tolist()}, orientation {list(quaternion)}')
        try:
            rotation = matrix_from_quaternion(quaternion, self._quaternion_tolerance)
        except QuaternionError as exc:
            return self._reject('bad_quaternion', 'target_pose', str(exc))
        stamp_ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
        now_ns = self._clock.now().nanoseconds
        if stamp_ns - now_ns > self._max_future_ns:
            return self._reject('future_stamp', 'target_pose',
                                f'stamp {(stamp_ns - now_ns) * 1e-9:.3f} s ahead of the node '
                                f'clock (max_future_stamp_s {self._max_future_ns * 1e-9:g})')
        if self._pose is not None and stamp_ns < self._pose[0]:
            return self._reject('older_than_held', 'target_pose',
                                f'stamp {(self._pose[0] - stamp_ns) * 1e-9:.6f} s older than the '
                                'held target')
        if now_ns - stamp_ns > self._timeout_ns:
            return self._reject('too_old', 'target_pose',
                                f'stamp {(now_ns - stamp_ns) * 1e-9:.3f} s old (input_timeout_s '
                                f'{self._timeout_ns * 1e-9:g})')
        if self._derive_twist:
            held = self._pose
            if held is not None and stamp_ns > held[0]:
                self._derived_twist = twist_from_poses(held[1], held[2], position, rotation,
                                                       (stamp_ns - held[0]) * 1e-9)
            elif held is None:
                self._derived_twist = None
        self._pose = (stamp_ns, position, rotation)
        self._pose_rx_ns = now_ns
        self._rebuild_target()

    def _vectors(self, msg, topic):
        values = (msg.linear.x, msg.linear.y, msg.linear.z,
                  msg.angular.x, msg.angular.y, msg.angular.z)
        if not all(map(math.isfinite, values)):
            self._reject('non_finite', topic, f'{list(values)}')
            return None
        return np.array(values[:3]), np.array(values[3:])

    def on_target_twist(self, msg):
        """Hold v and omega (frame per ``twist_frame``)."""
        self._counts['target_twist'] += 1
        vectors = self._vectors(msg, 'target_twist')
        if vectors is not None:
            self._twist = vectors
            self._twist_rx_ns = self._clock.now().nanoseconds
            self._rebuild_target()

    def on_target_accel(self, msg):
        """Hold a and alpha (frame per ``twist_frame``)."""
        self._counts['target_accel'] += 1
        vectors = self._vectors(msg, 'target_accel')
        if vectors is not None:
            self._accel = vectors
            self._accel_rx_ns = self._clock.now().nanoseconds
            self._rebuild_target()

    def _rebuild_target(self):
        """Combine the held pose, twist and accel into one ring-frame Target."""
        if self._pose is None:
            self._target = None
            return
        stamp_ns, position, rotation = self._pose
        zero = np.zeros(3)
        v = w = a = alpha = zero
        expiry = []
        if not self._derive_twist and self._twist is not None:
            v, w = self._twist
            expiry.append(self._twist_rx_ns + self._timeout_ns)
        if self._accel is not None:
            a, alpha = self._accel
            expiry.append(self._accel_rx_ns + self._timeout_ns)
        if self._twist_in_shield:
            # Body-frame ({B}) vectors expressed in {A} with the held attitude.
            v, w, a, alpha = (ring_from_shield(rotation, x) for x in (v, w, a, alpha))
        if self._derive_twist and self._derived_twist is not None:
            # Differences of ring-frame poses: already in {A}, whatever twist_frame says.
            v, w = self._derived_twist
        self._input_expiry_ns = min(expiry) if expiry else None
        self._target = Target(position, rotation, v, w, a, alpha)
        self._target_stamp_ns = stamp_ns

    def _expire_inputs(self, now_ns):
        """Twist/accel not refreshed within input_timeout_s count as zero from now on."""
        if self._twist is not None and now_ns > self._twist_rx_ns + self._timeout_ns:
            self._twist = None
            self._logger.warning('target_twist stale: using zero twist',
                                 throttle_duration_sec=1.0)
        if self._accel is not None and now_ns > self._accel_rx_ns + self._timeout_ns:
            self._accel = None
            self._logger.warning('target_accel stale: using zero accel',
                                 throttle_duration_sec=1.0)
        self._rebuild_target()

    # ------------------------------------------------------------------ the tick
    def on_timer(self):
        """One tick: evaluate, solve, guard, publish (lean: no per-tick message allocation)."""
        start = time.perf_counter_ns()
        now_ns = self._clock.now().nanoseconds
        until = self._timer.time_until_next_call()
        # The scheduled time of this tick: rcl advances the timer by whole periods, so the
        # next call minus one period is the grid point this call serves.
        latency = self._timer_period_ns - until if until is not None else 0
        if latency < 0:
            latency = 0
        tick_ns = now_ns - latency
        self._count_tick(tick_ns, latency)

        if self._input_expiry_ns is not None and tick_ns > self._input_expiry_ns:
            self._expire_inputs(tick_ns)
        target = self._target
        if target is None:
            self._state = WAITING
        else:
            age_ns = tick_ns - self._target_stamp_ns
            if age_ns > self._timeout_ns:
                self._hold(HOLD_STALE, tick_ns)
            else:
                dt = age_ns * 1e-9
                dt = 0.0 if dt < 0.0 else (self._max_extrapolation_s
                                           if dt > self._max_extrapolation_s else dt)
                x = extrapolate(target, dt)
                sol = solve(self._machine, x.position, x.rotation, x.velocity,
                            x.angular_velocity, x.acceleration, x.angular_acceleration)
                if sol.feasible:
                    self._publish(tick_ns, sol.strokes, sol.velocities, sol.accelerations,
                                  TRACKING)
                elif self._scale_speed:
                    self._scaled(tick_ns, x, sol)
                else:
                    self._infeasible = sol
                    self._hold(HOLD_UNREACHABLE, tick_ns)
        if self._state != self._last_logged_state:
            self._log_state()
        i = (self._stat_count - 1) % STATS_CAPACITY
        self._stat_compute_ns[i] = time.perf_counter_ns() - start

    def _count_tick(self, tick_ns, latency):
        i = self._stat_count % STATS_CAPACITY
        self._stat_start_ns[i] = tick_ns + latency
        self._stat_latency_ns[i] = latency
        self._stat_count += 1
        self._ticks_total += 1
        last = self._last_tick_ns
        if last is not None:
            gap = tick_ns - last
            if gap > self._timer_period_ns + (self._timer_period_ns >> 1):
                # Grid points rcl skipped because this callback came more than a period late.
                missed = (gap + (self._timer_period_ns >> 1)) // self._timer_period_ns - 1
                self._window_missed += missed
                self._missed_total += missed
        if latency > (self._timer_period_ns >> 1):
            self._window_late += 1
            self._late_total += 1
        self._last_tick_ns = tick_ns

    def _scaled(self, tick_ns, x, sol):
        """scale_speed policy: time-scale v, omega by k and a, alpha by k^2 to meet the limits.

        Only when the strokes, sway and condition limits hold at the pose (scaling cannot fix
        those); the scaled solution is solved by the core and guarded like any other. The
        strokes move from the last published ones toward the target's by at most what the
        speed limit allows in one tick (one common fraction for all cylinders), so the
        positions, not only the velocity fields, respect the limit; they catch up with the
        target once it slows down.
        """
        bad = {v.limit for v in sol.violations}
        if bad - {'speed', 'acceleration'}:
            self._infeasible = sol
            return self._hold(HOLD_UNREACHABLE, tick_ns)
        with np.errstate(divide='ignore', invalid='ignore'):
            k_v = np.min(self._vmax / np.abs(sol.velocities))
            k_a = math.sqrt(np.min(self._amax / np.abs(sol.accelerations)))
        k = min(1.0, float(k_v), k_a) * SCALE_MARGIN
        scaled = solve(self._machine, x.position, x.rotation, x.velocity * k,
                       x.angular_velocity * k, x.acceleration * (k * k),
                       x.angular_acceleration * (k * k))
        if not scaled.feasible:
            self._infeasible = sol
            return self._hold(HOLD_UNREACHABLE, tick_ns)
        self._scale = k
        self._infeasible = sol
        strokes = scaled.strokes
        if self._held is not None:
            step = strokes - self._held
            with np.errstate(divide='ignore', invalid='ignore'):
                room = np.min(self._vmax * (self._timer_period_ns * 1e-9) / np.abs(step))
            if room < 1.0:
                strokes = self._held + room * step
        self._publish(tick_ns, strokes, scaled.velocities, scaled.accelerations, SCALED)

    def _publish(self, tick_ns, strokes, velocities, accelerations, state):
        # Final output guard: finite (NaN fails every comparison), strokes in range with the
        # core's 1 nm tolerance, speeds and accelerations within their limits.
        if not ((strokes >= self._stroke_lo) & (strokes <= self._stroke_hi)
                & (np.abs(velocities) <= self._vmax_tol)
                & (np.abs(accelerations) <= self._amax_tol)).all():
            self._infeasible = None
            self._guard_reason = self._guard_text(strokes, velocities, accelerations)
            return self._hold(HOLD_GUARD, tick_ns)
        # Values within the core's rounding tolerances of a limit are put on the limit, so
        # that no published number lies beyond it, not even by 1e-9.
        np.clip(strokes, self._stroke_min, self._stroke_max, out=self._positions_view)
        np.clip(velocities, self._vmin, self._vmax, out=self._velocities_view)
        np.clip(accelerations, self._amin, self._amax, out=self._accelerations_view)
        self._held = self._positions_view.copy()
        self._state = state
        self._send(tick_ns)

    def _guard_text(self, strokes, velocities, accelerations, limit=8):
        """Name each value the output guard refused (slow path, only on a refusal)."""
        faults = []
        for name, values, ok in (
                ('stroke', strokes, (strokes >= self._stroke_lo) & (strokes <= self._stroke_hi)),
                ('velocity', velocities, np.abs(velocities) <= self._vmax_tol),
                ('acceleration', accelerations, np.abs(accelerations) <= self._amax_tol)):
            faults += [f'cylinder {i + 1} {name} {values[i]:.6g}' for i in np.flatnonzero(~ok)]
        text = 'output guard refused ' + '; '.join(faults[:limit])
        if len(faults) > limit:
            text += f'; and {len(faults) - limit} more'
        return text

    def _hold(self, state, tick_ns):
        self._state = state
        if self._held is None:
            return          # nothing valid was ever published: nothing to hold
        self._positions_view[:] = self._held
        self._velocities_view[:] = 0.0
        self._accelerations_view[:] = 0.0
        self._send(tick_ns)

    def _send(self, tick_ns):
        sec, nanosec = divmod(tick_ns, 1_000_000_000)
        stamp = self._stamp_setpoints
        stamp.sec, stamp.nanosec = sec, nanosec
        stamp = self._stamp_joint_states
        stamp.sec, stamp.nanosec = sec, nanosec
        self._pub_setpoints.publish(self._setpoints)
        self._pub_joint_states.publish(self._joint_states)

    def _log_state(self):
        state = self._state
        self._last_logged_state = state
        text = STATE_TEXT[state]
        if state == HOLD_GUARD or (state == HOLD_UNREACHABLE and self._infeasible is not None):
            text += ': ' + self._violation_text()
        if state in (HOLD_UNREACHABLE, HOLD_STALE, HOLD_GUARD):
            self._logger.error(text, throttle_duration_sec=1.0)
        else:
            # Throttled too: a target on the edge of a limit can flip the state every tick.
            self._logger.info(text, throttle_duration_sec=1.0)

    def _violation_text(self, limit=8):
        if self._infeasible is None:
            return self._guard_reason
        violations = self._infeasible.violations
        text = '; '.join(str(v) for v in violations[:limit])
        if len(violations) > limit:
            text += f'; and {len(violations) - limit} more'
        return text

    # ------------------------------------------------------------------ diagnostics
    def on_diagnostics_timer(self):
        """Publish the three status reports: inputs, feasibility, timing."""
        now_ns = self._clock.now().nanoseconds
        msg = DiagnosticArray()
        msg.header.stamp = self._clock.now().to_msg()
        msg.status = [self._inputs_status(now_ns), self._feasibility_status(),
                      self._timing_status()]
        self._pub_diagnostics.publish(msg)

    def _status(self, part, level, message, values):
        return DiagnosticStatus(
            level=level, name=f'{self.get_name()}: {part}', message=message,
            hardware_id=f'shield thrust mechanism ({self._n} cylinders)',
            values=[KeyValue(key='node', value=self.get_fully_qualified_name())]
            + [KeyValue(key=k, value=str(v)) for k, v in values])

    def _inputs_status(self, now_ns):
        def age(rx_ns):
            return 'never' if rx_ns is None else f'{(now_ns - rx_ns) * 1e-9:.3f}'

        pose_age = 'never' if self._pose is None else f'{(now_ns - self._pose[0]) * 1e-9:.3f}'
        rejected = sum(self._rejected.values())
        values = [('target_pose stamp age s', pose_age),
                  ('target_pose receive age s', age(self._pose_rx_ns)),
                  ('target_twist age s', age(self._twist_rx_ns)),
                  ('target_accel age s', age(self._accel_rx_ns)),
                  ('twist source', 'derived from poses' if self._derive_twist else 'target_twist'),
                  ('twist frame', 'shield' if self._twist_in_shield else 'ring')]
        values += [(f'received {topic}', count) for topic, count in self._counts.items()]
        values += [('rejected total', rejected)]
        values += [(f'rejected {reason}', count) for reason, count in self._rejected.items()]
        values += [('last rejected', self._last_reject or 'none')]
        if self._pose is None:
            level, message = DiagnosticStatus.WARN, 'no valid target_pose yet'
        elif self._state == HOLD_STALE:
            level, message = DiagnosticStatus.ERROR, (
                f'guidance stale: target_pose {pose_age} s old > input_timeout_s '
                f'{self._timeout_ns * 1e-9:g}')
        elif rejected > self._rejected_reported:
            level, message = DiagnosticStatus.WARN, (
                f'{rejected - self._rejected_reported} inputs rejected since the last report; '
                f'last: {self._last_reject}')
        elif stale_streams := [topic for topic, held, rx_ns in (
                ('target_twist', self._twist, None if self._derive_twist else self._twist_rx_ns),
                ('target_accel', self._accel, self._accel_rx_ns))
                if held is None and rx_ns is not None]:
            level, message = DiagnosticStatus.WARN, (
                ' and '.join(stale_streams) + ' stale (older than input_timeout_s '
                f'{self._timeout_ns * 1e-9:g}): using zero')
        else:
            level, message = DiagnosticStatus.OK, 'inputs fresh'
        self._rejected_reported = rejected
        return self._status('inputs', level, message, values)

    def _feasibility_status(self):
        state = self._state
        policy = 'scale_speed' if self._scale_speed else 'hold'
        values = [('state', STATE_TEXT[state]), ('unreachable_policy', policy)]
        held = self._held
        if held is not None:
            values.append(('held strokes m' if state >= HOLD_UNREACHABLE else 'strokes m',
                           ' '.join(f'{x:.4f}' for x in held)))
        if state in (HOLD_UNREACHABLE, HOLD_GUARD, SCALED) and self._infeasible is not None:
            violations = self._infeasible.violations
            values.append(('violations', self._violation_text(limit=len(violations))))
            values.append(('cylinders at fault', ' '.join(
                sorted({f'{v.cylinder}' for v in violations if v.cylinder is not None},
                       key=int)) or 'mechanism'))
            values.append(('limits at fault', ' '.join(sorted({v.limit for v in violations}))))
        if state == HOLD_GUARD and self._infeasible is None:
            values.append(('output guard', self._guard_reason))
        if state == SCALED:
            values.append(('scale factor', f'{self._scale:.6g}'))
        if state in (HOLD_UNREACHABLE, HOLD_GUARD):
            level, message = DiagnosticStatus.ERROR, STATE_TEXT[state] + ': ' + \
                self._violation_text(limit=4)
        elif state == HOLD_STALE:
            level, message = DiagnosticStatus.ERROR, STATE_TEXT[state]
        elif state == SCALED:
            level, message = DiagnosticStatus.WARN, STATE_TEXT[state] + \
                f' by {self._scale:.4g}: ' + self._violation_text(limit=4)
        elif state == WAITING:
            level, message = DiagnosticStatus.WARN, STATE_TEXT[state]
        else:
            level, message = DiagnosticStatus.OK, 'all limits hold'
        return self._status('feasibility', level, message, values)

    def _timing_status(self):
        first, last = self._window_first, self._stat_count
        first = max(first, last - STATS_CAPACITY)
        idx = np.arange(first, last) % STATS_CAPACITY
        values = [('rate_hz', f'{self._rate_hz:g}')]
        level, message = DiagnosticStatus.OK, 'on time'
        if len(idx) >= 2:
            starts = self._stat_start_ns[idx]
            span = (starts[-1] - starts[0]) * 1e-9
            rate = (len(idx) - 1) / span if span > 0 else float('nan')
            compute = self._stat_compute_ns[idx[:-1]] * 1e-3   # the last may still be running
            latency = self._stat_latency_ns[idx] * 1e-3
            p50, p99 = np.percentile(compute, [50, 99]) if len(compute) else (0.0, 0.0)
            lat50, lat99 = np.percentile(latency, [50, 99])
            values += [('achieved rate Hz', f'{rate:.3f}'),
                       ('ticks in window', len(idx)),
                       ('missed ticks in window', self._window_missed),
                       ('late ticks in window', self._window_late),
                       ('compute p50 us', f'{p50:.1f}'), ('compute p99 us', f'{p99:.1f}'),
                       ('compute max us', f'{compute.max() if len(compute) else 0.0:.1f}'),
                       ('start latency p50 us', f'{lat50:.1f}'),
                       ('start latency p99 us', f'{lat99:.1f}'),
                       ('start latency max us', f'{latency.max():.1f}')]
            missed_share = self._window_missed / (len(idx) + self._window_missed)
            if missed_share > 0.001 or abs(rate - self._rate_hz) > 0.01 * self._rate_hz:
                level = DiagnosticStatus.WARN
                message = (f'achieved {rate:.2f} Hz of {self._rate_hz:g} Hz, '
                           f'{self._window_missed} ticks missed')
        values += [('ticks total', self._ticks_total), ('missed ticks total', self._missed_total),
                   ('late ticks total', self._late_total),
                   ('gc collections in window', self._gc_window_count),
                   ('gc max pause in window us', f'{self._gc_window_max_ns * 1e-3:.1f}')]
        self._window_first = last
        self._window_missed = self._window_late = 0
        self._gc_window_count = self._gc_window_max_ns = 0
        return self._status('timing', level, message, values)

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self):
        """Also unhook the GC callback (it holds a reference to the node)."""
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        return super().destroy_node()

    def write_stats(self):
        """Write the raw tick timing to ``stats_file`` (if set)."""
        if not self._stats_file:
            return
        count = self._stat_count
        idx = np.arange(max(0, count - STATS_CAPACITY), count) % STATS_CAPACITY
        np.savez(self._stats_file, start_ns=self._stat_start_ns[idx],
                 latency_ns=self._stat_latency_ns[idx], compute_ns=self._stat_compute_ns[idx],
                 period_ns=np.int64(self._timer_period_ns),
                 gc_pauses=np.array(self._gc_pauses, dtype=np.int64).reshape(-1, 2),
                 missed_total=np.int64(self._missed_total))


class _StopRequest:
    """SIGINT/SIGTERM only set this flag; the spin loop in :func:`main` ends on it.

    A signal can arrive in the middle of a tick; shutting the context down there would make
    the tick's publish fail. The executor returns at least once per tick, so the stop takes
    about one period, then the node is destroyed and rclpy shut down in order.
    """

    requested = False


def _interrupt(signum, frame):
    _StopRequest.requested = True


def main(args=None):
    """Run the node until SIGINT/SIGTERM; exit status 2 for an invalid configuration."""
    # SIGTERM like SIGINT: a supervisor's stop ends the spin promptly and cleanly. rclpy's own
    # handlers are not installed: they shut the context down at once, possibly in the middle of
    # a tick, whose publish would then fail.
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = ShieldIkNode()
    except (ConfigError, StartupError) as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(EXIT_CONFIG_ERROR)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        # rclpy.spin() with a stop flag: returns within a tick of SIGINT/SIGTERM.
        while not _StopRequest.requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        node.get_logger().info('stopping')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.write_stats()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
