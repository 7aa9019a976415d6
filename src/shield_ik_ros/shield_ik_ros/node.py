"""``shield_ik_node``: fixed-rate stroke, velocity and acceleration setpoints from guidance.

The ROS wiring only: parameters, publishers, subscriptions, timers and the conversion between
messages and plain numbers. What the node decides lives in ROS-free modules it owns:
:mod:`.settings` (validated parameters), :mod:`.inputs` (guidance validation and the held
target), :mod:`.setpoints` (each tick's decision), :mod:`.guard` (the output guard),
:mod:`.timing` (the stamp grid and tick statistics) and :mod:`.diagnostics` (report content).
Topics, parameters, QoS and semantics: docs/node.md.

Two tick modes (``tick_mode``): 'timer', an rclpy timer whose callbacks share the executor with
the input subscriptions; 'deadline', a tick thread that sleeps to absolute deadlines, takes the
inputs itself and publishes, while the executor serves only the parameter services. In
'deadline' mode the topics belong to a second node, ``shield_ik_node_io``, which no executor
spins: the tick thread is the only reader of its subscriptions.
"""

import array
import collections
import gc
import sys
import threading
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Accel, PoseStamped, PoseWithCovarianceStamped, Twist
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
import rclpy.logging
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from shield_ik_core import ConfigError, MACHINE_PARAMETERS, machine_from_parameters, NODE_NAME
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .diagnostics import DiagnosticsReporter, Level
from .feedback import FollowingError, PoseFromStrokes, SetpointHistory, StrokeFeedback
from .inputs import GuidanceInputs
from .parameters import (ARRAY_MACHINE_PARAMETERS, coerce_parameter, FLOAT_PARAMETERS,
                         MACHINE_PARAMETER_RANGES, NODE_PARAMETERS, RUNTIME_MACHINE_PARAMETERS,
                         validate_machine_parameter_range)
from .process import init_with_stop_signals, spin_until_stopped, stamp_ns as _ns, \
    StartupError
from .qos import INPUT_QOS, SETPOINT_QOS
from .realtime import lock_memory, set_fifo_priority, sleep_until_realtime_ns
from .settings import NodeSettings, SettingsError
from .setpoints import SetpointDecider, TickState
from .throttle import LogThrottle, suppressed_text
from .timing import TickGrid, TickStats

__all__ = ['ShieldIkNode', 'StartupError', 'main', 'EXIT_CONFIG_ERROR']

#: Exit status for an invalid start-up configuration.
EXIT_CONFIG_ERROR = 2
_LEVEL_BYTES = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
                Level.ERROR: DiagnosticStatus.ERROR}


class ShieldIkNode(LifecycleNode):
    """The fixed-rate IK node; see the module docstring and docs/node.md."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._logger = self.get_logger()
        self._throttle = LogThrottle(1.0)    # not rclpy's throttle: ~0.3 ms per call, see there
        self._clock = self.get_clock()
        self._configured = False
        self._active = False
        self._deactivating = False
        self.config_error = None
        self._thread = None
        self._stop_thread = False
        self._coerce_integer_overrides()
        spec = NODE_PARAMETERS['autostart']
        self.autostart = self.declare_parameter(
            'autostart', spec.default, ParameterDescriptor(
                description=spec.description, read_only=True)).value
        self.add_pre_set_parameters_callback(self.on_pre_set_parameters)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        """Parameters, machine, topics and the tick; a bad configuration fails, named."""
        try:
            self._configure()
        except (ConfigError, StartupError) as exc:
            self.config_error = exc
            self._logger.error(f'configure failed: invalid configuration: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.config_error = None
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """Bumpless start: the first setpoint will be the measured strokes, at rest."""
        self._decider.restart()
        self._following.clear()
        self._deactivating = False
        self._active = True
        if self._settings.require_feedback:
            self._logger.info('active: waiting for joint_states, then starting at the measured '
                              'strokes')
        else:
            self._logger.warning('active without feedback (require_feedback false): assuming '
                                 "the cylinders are at rest at the first target's strokes")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Controlled stop of every cylinder, then silence (the ticks finish the stop)."""
        self._active = False
        self._deactivating = self._decider.started
        if not self._deactivating:
            self._decider.restart()
        self._logger.info('deactivated: ' + ('stopping the cylinders, then silent'
                                             if self._deactivating else 'silent'))
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        """Back to unconfigured: topics, timers and the tick thread are destroyed."""
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Finalized: as cleanup."""
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _configure(self):
        self._check_unknown_overrides()
        self._settings = self._declare_node_parameters()
        self._machine_flat = self._declare_machine_parameters()
        self._machine = machine_from_parameters(self._machine_flat)
        self._pending_machine = None
        s = self._settings

        self._make_messages(self._machine.cylinder_names, s.ring_frame_id)
        self._inputs = GuidanceInputs(s)
        self._decider = SetpointDecider(self._machine, s, self._positions_view,
                                        self._velocities_view, self._accelerations_view)
        self._reporter = DiagnosticsReporter()
        self._feedback = StrokeFeedback(self._machine, s.feedback_stroke_margin_m)
        self._following = FollowingError(self._machine.cylinder_names)
        self._history = SetpointHistory(self._machine.cylinder_count)
        self._compared = None         # the measurement last compared with the setpoints
        self._estimate = PoseFromStrokes(self._machine, s.sensor_sigma_m, s.sensor_alpha,
                                         stroke_margin_m=s.feedback_stroke_margin_m,
                                         window=s.sensor_window) \
            if s.estimate_pose else None
        self._stats = TickStats()
        self._last_logged_state = self._previous_state = self._decider.state
        self._pause_countdown = s.debug_tick_pause_every
        self._deadline = s.tick_mode == 'deadline'
        if s.lock_memory:
            self._warn_if(lock_memory())

        # In deadline mode no executor may take the inputs: they live on a node nobody spins.
        io = self if not self._deadline else rclpy.create_node(
            f'{NODE_NAME}_io', namespace=self.get_namespace(), context=self.context,
            start_parameter_services=False)
        self._io = io
        self._publishers_out = []
        if s.output in ('trajectory', 'both'):
            self._pub_setpoints = io.create_publisher(JointTrajectory, 'cylinder_setpoints',
                                                      SETPOINT_QOS)
            self._publishers_out.append((self._pub_setpoints, self._setpoints))
        if s.output in ('commands', 'both'):
            self._pub_commands = io.create_publisher(Float64MultiArray, 'commands',
                                                     SETPOINT_QOS)
            self._publishers_out.append((self._pub_commands, self._commands))
        self._pub_joint_states = io.create_publisher(JointState, 'cylinder_joint_states',
                                                     SETPOINT_QOS)
        self._publishers_out.append((self._pub_joint_states, self._joint_states))
        self._pub_diagnostics = io.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._subscriptions_in = [
            (io.create_subscription(PoseStamped, 'target_pose', self.on_target_pose, INPUT_QOS),
             self.on_target_pose),
            (io.create_subscription(Twist, 'target_twist', self.on_target_twist, INPUT_QOS),
             self.on_target_twist),
            (io.create_subscription(Accel, 'target_accel', self.on_target_accel, INPUT_QOS),
             self.on_target_accel)]

        # Feedback runs in the executor (both modes), off the tick's path: the tick reads only
        # the latest Measurement, one atomic reference.
        self._sub_feedback = self.create_subscription(JointState, 'joint_states',
                                                      self.on_joint_states, INPUT_QOS)
        self._pub_estimate = self.create_publisher(PoseWithCovarianceStamped, 'estimated_pose',
                                                   SETPOINT_QOS)
        self._estimate_msg = PoseWithCovarianceStamped()
        self._estimate_msg.header.frame_id = s.ring_frame_id

        self._timer = None
        self._grid = None
        self._changes = collections.deque()    # (settings, machine) for the tick thread
        self._stop_thread = False
        self._thread = None
        self._diagnostics_timer = None
        self._next_diagnostics_ns = 0
        if self._deadline:
            self._start_grid()
        else:
            self._create_tick_timer()
            self._diagnostics_timer = self.create_timer(s.diagnostics_period_s,
                                                        self.on_diagnostics_timer)

        if s.gc_freeze:
            # Start-up objects (modules, machine, messages) are never garbage; freezing them keeps
            # each collection during ticks short (it only scans what ticks allocate).
            gc.collect()
            gc.freeze()
        gc.callbacks.append(self._stats.on_gc)
        self._configured = True
        self._logger.info(
            f'{self._machine.cylinder_count} cylinders, {s.rate_hz:g} Hz ({s.tick_mode} tick), '
            f'ring frame {s.ring_frame_id!r}, output {s.output}; configured')
        if self._deadline:
            self._thread = threading.Thread(target=self._deadline_loop, name='shield_ik_tick',
                                            daemon=True)
            self._thread.start()

    def _lifecycle(self):
        if self._active:
            return 'active'
        return 'deactivating' if self._deactivating else 'inactive'

    def _teardown(self):
        """Destroy what configure created (idempotent)."""
        if not self._configured:
            return
        self._active = self._deactivating = False
        self.stop_tick_thread()
        self._configured = False
        if self._stats.on_gc in gc.callbacks:
            gc.callbacks.remove(self._stats.on_gc)
        gc.enable()
        for timer in (self._timer, self._diagnostics_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._diagnostics_timer = None
        self.destroy_subscription(self._sub_feedback)
        self.destroy_publisher(self._pub_estimate)
        if self._io is not self:
            self._io.destroy_node()
        else:
            for sub, _ in self._subscriptions_in:
                self.destroy_subscription(sub)
            for pub, _ in self._publishers_out:
                self.destroy_publisher(pub)
            self.destroy_publisher(self._pub_diagnostics)

    def _warn_if(self, problem):
        if problem:
            self._logger.warning(problem)

    # ------------------------------------------------------------------ parameters
    def _overrides(self):
        # rclpy keeps the --params-file/-p values here; there is no public accessor in Jazzy.
        return getattr(self, '_parameter_overrides', {})

    def _coerce_integer_overrides(self):
        """Accept ``rate_hz: 1000`` or ``max_speed_m_s: 0`` for float parameters (YAML ints)."""
        overrides = self._overrides()
        for name in list(FLOAT_PARAMETERS) + list(ARRAY_MACHINE_PARAMETERS):
            p = overrides.get(name)
            if p is not None:
                value = coerce_parameter(name, p.value)
                if value is not p.value:
                    overrides[name] = Parameter(name, value=value)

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
        values = {}
        for name, spec in NODE_PARAMETERS.items():
            descriptor = ParameterDescriptor(description=spec.description,
                                             additional_constraints=spec.constraints(),
                                             read_only=spec.read_only)
            if spec.low is not None and isinstance(spec.default, int):
                descriptor.integer_range = [IntegerRange(
                    from_value=int(spec.low), to_value=int(spec.high), step=1)]
            elif spec.low is not None:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
            if self.has_parameter(name):       # declared before (autostart, or a cleanup)
                values[name] = self.get_parameter(name).value
                continue
            try:
                values[name] = self.declare_parameter(name, spec.default, descriptor).value
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise StartupError(name, str(exc)) from None
        try:
            return NodeSettings.from_parameters(values)
        except SettingsError as exc:
            raise StartupError(exc.parameter, str(exc)) from None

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
                if self.has_parameter(name):
                    pass
                elif default is None:
                    self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)
                else:
                    self.declare_parameter(name, default, descriptor)
                flat[name] = self.get_parameter(name).value
            except ParameterUninitializedException:
                flat[name] = None
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ConfigError(name, self._overrides().get(name), str(exc)) from None
            reason = validate_machine_parameter_range(name, flat[name])
            if reason:
                raise StartupError(name, reason)
        for group in flat['groups.names'] or []:
            name = f'groups.{group}'
            descriptor = ParameterDescriptor(
                description=f'1-based cylinder numbers of pressure zone {group}', read_only=True)
            try:
                if not self.has_parameter(name):
                    self.declare_parameter(name, Parameter.Type.INTEGER_ARRAY, descriptor)
                flat[name] = list(self.get_parameter(name).value)
            except ParameterUninitializedException:
                flat[name] = None
            except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise ConfigError(name, self._overrides().get(name), str(exc)) from None
        for name in ARRAY_MACHINE_PARAMETERS:
            if flat.get(name) is not None:
                flat[name] = list(flat[name])
        return flat

    def on_pre_set_parameters(self, parameters):
        """Integers for double parameters at run time, as at start-up (``rate_hz:=500``)."""
        out = []
        for p in parameters:
            value = coerce_parameter(p.name, p.value)
            out.append(p if value is p.value else Parameter(p.name, value=value))
        return out

    def on_set_parameters(self, parameters):
        """Validate run-time changes; a refusal names the bad value and keeps the old one."""
        if not self._configured:
            return SetParametersResult(successful=True)     # read at configure
        node_changes, machine_changes = {}, {}
        for p in parameters:
            if p.name in NODE_PARAMETERS:
                node_changes[p.name] = p.value
            elif p.name in RUNTIME_MACHINE_PARAMETERS:
                reason = validate_machine_parameter_range(p.name, p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=f'refused: {reason}')
                machine_changes[p.name] = p.value
        if node_changes:
            try:
                self._settings.changed(node_changes)
            except SettingsError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if machine_changes:
            try:
                machine = machine_from_parameters({**self._machine_flat, **machine_changes})
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=f'refused: {exc}')
            self._pending_machine = (machine, machine_changes)
        return SetParametersResult(successful=True)

    def on_parameters_set(self, parameters):
        """Apply accepted changes (after rclpy stored them); the tick thread's at its next tick."""
        if not self._configured:
            return
        names = {p.name for p in parameters}
        machine = None
        if self._pending_machine is not None and names & set(RUNTIME_MACHINE_PARAMETERS):
            machine, changes = self._pending_machine
            self._pending_machine = None
            self._machine_flat.update(changes)
            self._logger.info(f'limits changed: {changes}')
        node_changes = {p.name: p.value for p in parameters if p.name in NODE_PARAMETERS}
        settings = self._settings.changed(node_changes) if node_changes else None
        if settings is not None or machine is not None:
            if self._deadline:
                self._changes.append((settings, machine))     # deque: atomic, no lock
            else:
                self._apply(settings, machine)

    def _apply(self, settings, machine):
        """Put new settings and/or a new machine in force (in the thread that ticks)."""
        if machine is not None:
            self._machine = machine
            self._decider.set_machine(machine)
        if settings is None:
            return
        old, self._settings = self._settings, settings
        self._inputs.settings = settings
        self._decider.settings = settings
        if settings.rate_hz != old.rate_hz:
            if self._deadline:
                self._start_grid()
            else:
                self._create_tick_timer()
            self._logger.info(f'rate changed to {settings.rate_hz:g} Hz')
        if settings.diagnostics_period_s != old.diagnostics_period_s \
                and self._diagnostics_timer is not None:
            self._diagnostics_timer.destroy()
            self._diagnostics_timer = self.create_timer(settings.diagnostics_period_s,
                                                        self.on_diagnostics_timer)
        self._setpoints.header.frame_id = settings.ring_frame_id
        self._joint_states.header.frame_id = settings.ring_frame_id

    # ------------------------------------------------------------------ set-up helpers
    def _make_messages(self, joint_names, frame_id):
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
        lead_s, lead_ns = divmod(self._settings.lead_ns, 1_000_000_000)
        point = JointTrajectoryPoint(time_from_start=Duration(sec=lead_s, nanosec=lead_ns),
                                     check_fields=True)
        point.positions = self._positions
        point.velocities = self._velocities
        point.accelerations = self._accelerations
        self._setpoints = JointTrajectory(joint_names=list(joint_names), points=[point])
        self._setpoints.header.frame_id = frame_id
        self._joint_states = JointState(name=list(joint_names), check_fields=True)
        self._joint_states.header.frame_id = frame_id
        self._joint_states.position = self._positions
        self._joint_states.velocity = self._velocities
        self._commands = Float64MultiArray(check_fields=True)
        self._commands.data = self._positions
        self._stamp_setpoints = self._setpoints.header.stamp
        self._stamp_joint_states = self._joint_states.header.stamp
        if point.positions is not self._positions or self._commands.data is not self._positions \
                or self._joint_states.velocity is not self._velocities:
            raise RuntimeError('message buffers are not shared: rosidl setters copied them')

    def _start_grid(self):
        """A stamp grid starting now (after the last stamp, if any)."""
        period_ns = self._settings.period_ns
        origin_ns = self._clock.now().nanoseconds
        if self._grid is None:
            self._grid = TickGrid(period_ns, origin_ns)
        else:
            self._grid.restart(period_ns, origin_ns)
        self._stats.reset_window()

    def _create_tick_timer(self):
        """The tick timer, on a new grid."""
        if self._timer is not None:
            self._timer.destroy()
        # rcl schedules the timer's calls at whole periods from its creation: the grid's
        # origin is read just before it, so each call serves the grid point just before it.
        self._start_grid()
        self._timer = self.create_timer(self._grid.period_ns * 1e-9, self.on_timer)

    # ------------------------------------------------------------------ inputs
    def _rejected(self, rejection):
        if rejection is not None:
            if (n := self._throttle(('rejected', rejection.topic, rejection.reason))) \
                    is not None:
                self._logger.warning(f'rejected {rejection}{suppressed_text(n)}')

    def on_target_pose(self, msg):
        """A target pose: validated and held (see docs/node.md, bad input)."""
        p, q = msg.pose.position, msg.pose.orientation
        self._rejected(self._inputs.on_pose(
            msg.header.frame_id, _ns(msg.header.stamp), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
            self._clock.now().nanoseconds))

    def on_target_twist(self, msg):
        """v and omega (frame per ``twist_frame``)."""
        v, w = msg.linear, msg.angular
        self._rejected(self._inputs.on_twist((v.x, v.y, v.z, w.x, w.y, w.z),
                                             self._clock.now().nanoseconds))

    def on_target_accel(self, msg):
        """a and alpha (frame per ``twist_frame``)."""
        a, b = msg.linear, msg.angular
        self._rejected(self._inputs.on_accel((a.x, a.y, a.z, b.x, b.y, b.z),
                                             self._clock.now().nanoseconds))

    def on_joint_states(self, msg):
        """Measured strokes: validated, held; the pose estimated from them and published."""
        now_ns = self._clock.now().nanoseconds
        feedback = self._feedback
        problem = feedback.on_joint_state(msg.name, msg.position, msg.velocity,
                                          _ns(msg.header.stamp), now_ns)
        if problem is not None:
            key = ('rejected', 'joint_states', feedback.last_reason)
            if (n := self._throttle(key)) is not None:
                self._logger.warning(f'rejected {problem}{suppressed_text(n)}')
            return
        if self._estimate is None:
            return
        result = self._estimate.update(feedback.latest.strokes, self._inputs.pose)
        if result is None:
            if (n := self._throttle('no pose estimate')) is not None:
                self._logger.warning(f'no pose estimate: {self._estimate.error}'
                                     f'{suppressed_text(n)}')
            return
        out = self._estimate_msg
        out.header.stamp = msg.header.stamp if feedback.latest.stamp_ns else \
            self._clock.now().to_msg()
        out.header.frame_id = self._settings.ring_frame_id
        pose = out.pose.pose
        pose.position.x, pose.position.y, pose.position.z = (float(x) for x in result.position)
        q = result.quaternion
        o = pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in q)
        out.pose.covariance = result.covariance.reshape(36).tolist()
        self._pub_estimate.publish(out)

    # ------------------------------------------------------------------ the tick
    def on_timer(self):
        """One tick of the 'timer' mode."""
        start = time.perf_counter_ns()
        self._tick(start, self._clock.now().nanoseconds)

    def _tick(self, start, now_ns):
        """One tick: grid stamp, decide, publish (lean: no per-tick message allocation).

        ``now_ns`` is the tick's one clock read: the stamp is a grid point, whatever happens
        after it. Returns the stamp.
        """
        grid = self._grid
        stamp_ns, missed = grid.next(now_ns)
        self._stats.tick_started(now_ns, stamp_ns, missed, grid.period_ns)
        if self._pause_countdown:
            self._inject_pause()
        if not (self._active or self._deactivating):
            self._stats.tick_done(time.perf_counter_ns() - start)
            return stamp_ns                          # inactive: silent
        s = self._settings
        # The setpoint is for stamp + lead: a trajectory controller finds it ahead on arrival.
        for_ns = stamp_ns + s.lead_ns
        inputs = self._inputs
        if inputs.expiry_ns is not None and for_ns > inputs.expiry_ns:
            for topic in inputs.expire(for_ns):
                if (n := self._throttle(('stale', topic))) is not None:
                    self._logger.warning(f'{topic} stale: using zero{suppressed_text(n)}')
        decider = self._decider
        measured = self._feedback.latest
        if measured is not None and now_ns - measured.receive_ns > s.feedback_timeout_ns:
            measured = None
        stop = None
        if self._deactivating:
            stop = TickState.INACTIVE
        else:
            if not decider.started and measured is not None:
                decider.start(measured.strokes, measured.velocities)    # bumpless
            if self._following.fault is not None:
                stop = TickState.HOLD_FOLLOWING
                decider.stop_reason = f'following error {self._following.fault}'
            elif measured is None and s.require_feedback and decider.started:
                stop = TickState.HOLD_FEEDBACK
                age = self._feedback.age_s(now_ns)
                decider.stop_reason = (f'joint_states {age:.3f} s old > feedback_timeout_s '
                                       f'{s.feedback_timeout_s:g}')
        if decider.tick(for_ns, inputs.target, inputs.target_stamp_ns, grid.period_ns, stop):
            self._send(stamp_ns, for_ns)
            # Write time without a second clock read: now_ns was read just after start.
            self._stats.written(now_ns + time.perf_counter_ns() - start, for_ns)
            self._history.record(for_ns, decider.strokes, decider.velocities)
            if measured is not None and measured is not self._compared:
                # Against the setpoint for the time the measurement was taken.
                self._compared = measured
                setpoint = self._history.at(measured.stamp_ns or measured.receive_ns,
                                            2 * grid.period_ns + s.lead_ns)
                if setpoint is not None:
                    self._following.update(setpoint, measured.strokes,
                                           s.following_error_warn_m, s.following_error_max_m)
        if self._deactivating and decider.stopped:
            self._deactivating = False               # stopped: silence from now on
            decider.restart()
        changed = decider.state is not self._previous_state
        self._previous_state = decider.state
        if decider.state is not self._last_logged_state:
            self._log_state(changed)
        self._stats.tick_done(time.perf_counter_ns() - start)
        return stamp_ns

    def _deadline_loop(self):
        """The 'deadline' tick: sleep to the next grid point, tick, publish, take the inputs.

        Nothing here waits for the executor: inputs are taken without blocking, parameter
        changes arrive through a deque, diagnostics and garbage collection run in the slack
        after the publish.
        """
        s = self._settings
        if s.realtime_priority:
            self._warn_if(set_fifo_priority(s.realtime_priority))
        # The executor thread is mostly asleep in rcl; when it does run Python, a short switch
        # interval bounds how long the tick waits for the GIL (default 5 ms).
        sys.setswitchinterval(1e-4)
        gc.disable()                   # collected below, in slack time only
        takes = [(sub.handle, sub.msg_type, sub.raw, callback)
                 for sub, callback in self._subscriptions_in]
        while not self._stop_thread:
            grid = self._grid
            deadline = grid.origin_ns + (grid.k + 1) * grid.period_ns
            sleep_until_realtime_ns(deadline)
            start = time.perf_counter_ns()
            now_ns = self._clock.now().nanoseconds
            try:
                while self._changes:
                    self._apply(*self._changes.popleft())
                stamp_ns = self._tick(start, now_ns)
                # After the publish: the inputs (for the next tick; at most one period more of
                # input latency, measured to keep their 0.2-1 ms off the path to the publish),
                # then diagnostics and collection, each only with half a period to spare.
                for handle, msg_type, raw, callback in takes:
                    for _ in range(INPUT_QOS.depth):
                        with handle:
                            taken = handle.take_message(msg_type, raw)
                        if taken is None:
                            break
                        callback(taken[0])
                period_ns = self._grid.period_ns
                next_deadline = deadline + period_ns
                if stamp_ns >= self._next_diagnostics_ns and (
                        time.time_ns() < next_deadline - (period_ns >> 1)
                        or stamp_ns >= self._next_diagnostics_ns + 100_000_000):
                    self._next_diagnostics_ns = stamp_ns + int(
                        self._settings.diagnostics_period_s * 1e9)
                    self.on_diagnostics_timer()
                self._collect_in_slack(next_deadline, period_ns)
            except Exception as exc:  # noqa: BLE001 - the tick thread must not die
                if self._stop_thread or not self.context.ok():
                    break
                if (n := self._throttle('tick thread')) is not None:
                    self._logger.error(f'tick thread: {type(exc).__name__}: {exc}'
                                       f'{suppressed_text(n)}')

    @staticmethod
    def _collect_in_slack(next_deadline_ns, period_ns):
        """A collection when one is due (young generations first) and half a period is left."""
        counts = gc.get_count()
        if counts[0] < 700 or time.time_ns() > next_deadline_ns - (period_ns >> 1):
            return
        gc.collect(0 if counts[1] < 10 else (1 if counts[2] < 10 else 2))

    def stop_tick_thread(self):
        """Stop and join the deadline tick thread (within one period)."""
        self._stop_thread = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _inject_pause(self):
        self._pause_countdown -= 1
        if not self._pause_countdown:
            self._pause_countdown = self._settings.debug_tick_pause_every
            time.sleep(self._settings.debug_tick_pause_s)

    def _send(self, stamp_ns, for_ns):
        """Publish the outputs: the trajectory stamped on the grid, its point due at for_ns;
        the joint states (and commands) for the time their values are for."""
        stamp = self._stamp_setpoints
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        stamp = self._stamp_joint_states
        stamp.sec, stamp.nanosec = divmod(for_ns, 1_000_000_000)
        for publisher, msg in self._publishers_out:
            publisher.publish(msg)

    def _log_state(self, changed):
        decider = self._decider
        # Throttled: a target on the edge of a limit can flip the state every tick. A change
        # not logged stays pending (retried each tick, a dict lookup, counted once), so the
        # last line always names the state the node ended in.
        hold = decider.state.is_hold
        if (n := self._throttle(('state', hold), count=changed)) is None:
            return
        self._last_logged_state = decider.state
        # Two call sites: rclpy refuses one site logging at two severities (ValueError).
        if hold:
            self._logger.error(decider.state_text() + suppressed_text(n))
        else:
            self._logger.info(decider.state_text() + suppressed_text(n))

    # ------------------------------------------------------------------ diagnostics
    def on_diagnostics_timer(self):
        """Publish the three status reports: inputs, feasibility, timing."""
        now = self._clock.now()
        reporter = self._reporter
        reports = (reporter.inputs(self._inputs, self._decider.state, now.nanoseconds),
                   reporter.feasibility(self._decider, self._following, self._lifecycle()),
                   reporter.timing(self._stats, self._settings.rate_hz,
                                   self._settings.trajectory_lead_s
                                   if self._settings.output != 'commands' else None),
                   reporter.sensors(self._feedback, self._estimate, self._settings,
                                    now.nanoseconds))
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        name, fqn = self.get_name(), self.get_fully_qualified_name()
        hardware_id = f'shield thrust mechanism ({self._machine.cylinder_count} cylinders)'
        msg.status = [DiagnosticStatus(
            level=_LEVEL_BYTES[r.level], name=f'{name}: {r.part}', message=r.message,
            hardware_id=hardware_id,
            values=[KeyValue(key='node', value=fqn)]
            + [KeyValue(key=k, value=v) for k, v in r.values]) for r in reports]
        self._pub_diagnostics.publish(msg)

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self):
        """Tear down what configure made (tick thread, io node, GC hook), then the node."""
        self._teardown()
        return super().destroy_node()

    def write_stats(self):
        """Write the raw tick timing to ``stats_file`` (if set and configured)."""
        if self._configured and self._settings.stats_file:
            self._stats.save(self._settings.stats_file, self._grid.period_ns)


def main(args=None):
    """Run the node until SIGINT/SIGTERM; exit status 2 for an invalid configuration."""
    init_with_stop_signals(args)
    try:
        node = ShieldIkNode()
        if node.autostart:
            # `ros2 run` just runs: configure and activate now; a bad configuration exits 2.
            if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise node.config_error or StartupError('configure', 'transition failed')
            node.trigger_activate()
    except (ConfigError, StartupError) as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(EXIT_CONFIG_ERROR)
    try:
        spin_until_stopped(node)
    finally:
        node.stop_tick_thread()
        node.write_stats()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
