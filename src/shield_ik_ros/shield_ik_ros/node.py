"""``shield_ik_node``: fixed-rate stroke, velocity and acceleration setpoints from guidance.

The ROS wiring only: lifecycle, parameter declarations, the timer or the deadline thread,
publishing the setpoints; the topics and services of a configuration, and the conversion of
their messages, are :class:`~.node_io.NodeIO`. Every decision is the ROS-free
:class:`~.controller.TickController` (docs/architecture.md). Topics, parameters, QoS and
semantics: docs/node.md.

Two tick modes (``tick_mode``): 'timer', an rclpy timer whose callbacks share the executor with
the input subscriptions; 'deadline', a tick thread that sleeps to absolute deadlines, takes the
inputs itself and publishes, while the executor serves only parameters, lifecycle and
joint_states. One node in the graph either way: in 'deadline' mode the guidance subscriptions
belong to a callback group that no executor runs (:class:`TakenByTickThread`).
"""

import gc
import sys
import time

from rcl_interfaces.msg import SetParametersResult
import rclpy
import rclpy.logging
from rclpy.callback_groups import CallbackGroup
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from shield_ik_core import hold_check, machine_from_parameters, NODE_NAME
from shield_ik_core.schema import ParameterError, ParameterSpec

from .changes import ParameterChanges
from .controller import PendingStep, TickController
from .deadline import DeadlineLoop
from .declare import current_values, declare_schema
from .messages import SetpointMessages
from .node_io import NodeIO
from .parameters import PARAMETERS
from .process import init_with_stop_signals, spin_until_stopped
from .realtime import lock_memory
from .ring_build import build_config
from .settings import NodeSettings
from .throttle import LogThrottle, suppressed_text
from .timing import InjectedPause, TickGrid, TickStats

__all__ = ['ShieldIkNode', 'TakenByTickThread', 'main', 'EXIT_CONFIG_ERROR']

#: Exit status for an invalid start-up configuration.
EXIT_CONFIG_ERROR = 2


class TakenByTickThread(CallbackGroup):
    """Entities no executor runs: the deadline thread takes their messages itself."""

    def can_execute(self, entity):
        """Never: executors then leave the entity out of their wait sets."""
        return False

    def beginning_execution(self, entity):
        """Never starts (see :meth:`can_execute`)."""
        return False

    def ending_execution(self, entity):
        """Nothing to release."""


def _groups(values):
    return {f'groups.{g}': ParameterSpec(None, f'1-based cylinder numbers of pressure zone {g}',
                                         array='integer_array')
            for g in values['groups.names'] or []}


class ShieldIkNode(LifecycleNode):
    """The fixed-rate IK node; see the module docstring and docs/node.md."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        self._logger = self.get_logger()
        self._throttle = LogThrottle(1.0)    # not rclpy's throttle: ~0.3 ms per call, see there
        self._clock = self.get_clock()
        self._configured = False
        self._loop = None
        self._timer = None
        self.config_error = None
        self._declare_error = None
        try:
            self._values = declare_schema(self, PARAMETERS, extra=_groups)
        except ParameterError as exc:
            self._declare_error = exc        # a start-up value: every configure names it
            self._values = current_values(self, PARAMETERS)
        self.autostart = self._values['autostart']
        self._changes = ParameterChanges()
        self.add_pre_set_parameters_callback(self.on_pre_set_parameters)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self._changes.stage)

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        """Parameters, machine, topics and the tick; a bad configuration fails, named."""
        self.config_error = None
        try:
            if self._declare_error is not None:
                raise self._declare_error
            self._configure()
        except ParameterError as exc:
            self.config_error = exc
            self._logger.error(f'configure failed: invalid configuration: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # noqa: BLE001 - named, not a bare lifecycle ERROR
            self.config_error = ParameterError('configure', f'configure failed: '
                                               f'{type(exc).__name__}: {exc}')
            self._logger.error(str(self.config_error))
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """Bumpless start: the first setpoint is the measured (or last published) strokes."""
        self._lifecycle_change('activate')
        if self._settings.require_feedback:
            self._logger.info('active: waiting for joint_states, then starting at the measured '
                              'strokes')
        else:
            self._logger.warning('active without feedback (require_feedback false): starting '
                                 "at the last published strokes, or the first target's, at rest")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Controlled stop of every cylinder, then silence (the ticks finish the stop)."""
        self._lifecycle_change('deactivate')
        self._logger.info('deactivated: ' + ('stopping the cylinders, then silent'
                                             if self._controller.decider.started else 'silent'))
        return TransitionCallbackReturn.SUCCESS

    def _lifecycle_change(self, change):
        # In the thread that ticks: the deadline thread takes it from the controller's queue.
        if self._loop is not None:
            self._controller.request(lifecycle=change)
            self._loop.wake()
        else:
            getattr(self._controller, change)()

    def on_cleanup(self, state):
        """Back to unconfigured: topics, timers and the tick thread are destroyed."""
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Finalized: as cleanup."""
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _configure(self):
        values = current_values(self, self._values)
        settings = NodeSettings.from_parameters(values)
        if settings.tick_mode == 'deadline' and self.get_parameter('use_sim_time').value:
            raise ParameterError('use_sim_time', "use_sim_time = True: expected false with "
                                 "tick_mode 'deadline', which sleeps on the system clock (use "
                                 "tick_mode 'timer' on simulated time)")
        machine = machine_from_parameters(values)
        self._changes.reset(settings, values)
        self._settings, s = settings, settings
        self._messages = SetpointMessages(machine.cylinder_names, s)
        build = build_config(values, machine)
        # The hold check's first call imports scipy's LP solver (about 0.5 s): here, not in a
        # tick at the first release.
        hold_check(machine, machine.retracted_position(), (0.0, 0.0, 0.0, 1.0), [], 0.0,
                   build.settings.max_cylinder_force_n)
        resume = self._controller.decider.held if getattr(self, '_controller', None) else None
        self._controller = TickController(machine, s, self._messages.values, build=build,
                                          ring_number=values['ring.number'])
        if resume is not None and len(resume) == machine.cylinder_count:
            self._controller.decider.held = resume    # the cylinders stand there still
        self._stats = TickStats()
        self._last_logged_state = self._previous_state = self._controller.decider.state
        self._pause = InjectedPause(s.debug_tick_pause_every, s.debug_tick_pause_s)
        self._io = NodeIO(self, self._controller, self._messages, self._throttle,
                          TakenByTickThread() if s.tick_mode == 'deadline' else None,
                          self.on_ring_step)
        self._publishers_out = self._io.outputs
        if s.lock_memory:
            self._warn_if(lock_memory())
        self.grid = TickGrid(s.period_ns, self._clock.now().nanoseconds)
        self.diagnostics_due_ns = self._diagnostics_last_ns = self.grid.origin_ns
        if s.gc_freeze:
            # Start-up objects (modules, machine, messages) are never garbage; freezing them keeps
            # each collection during ticks short (it only scans what ticks allocate).
            gc.collect()
            gc.freeze()
        gc.callbacks.append(self._stats.on_gc)
        self._configured = True
        self._logger.info(f'{machine.cylinder_count} cylinders, {s.rate_hz:g} Hz ({s.tick_mode} '
                          f'tick), ring frame {s.ring_frame_id!r}, output {s.output}; configured')
        if s.tick_mode == 'deadline':
            # The node clock without sim time (refused above) is the system clock, which
            # time.time_ns reads as rcl does (CLOCK_REALTIME): no Time object per tick.
            self._loop = DeadlineLoop(self, time.time_ns, self._io.takes,
                                      s.realtime_priority, self._warn_if)
            self._loop.start()
        else:
            self._create_tick_timer()

    def _teardown(self):
        """Destroy what configure created (idempotent)."""
        if not self._configured:
            return
        self._controller.active = self._controller.deactivating = False
        self.stop_tick_thread()
        self._configured = False
        if self._stats.on_gc in gc.callbacks:
            gc.callbacks.remove(self._stats.on_gc)
        gc.enable()
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self._io.destroy()

    def _warn_if(self, problem):
        if problem:
            self._logger.warning(problem)

    # ------------------------------------------------------------------ parameters
    def on_pre_set_parameters(self, parameters):
        """Integers for double parameters at run time, as at start-up (``rate_hz:=500``)."""
        out = []
        for p in parameters:
            value = self._changes.coerced(p.name, p.value)
            out.append(p if value is p.value else Parameter(p.name, value=value))
        return out

    def on_set_parameters(self, parameters):
        """Validate a change on top of the last accepted one; a refusal names the value."""
        if not self._configured:
            return SetParametersResult(successful=True)     # read at configure
        build = self._controller.build
        reason = self._changes.refusal([(p.name, p.value) for p in parameters],
                                       self._controller.lifecycle,
                                       build.number + 1 if build.building else None)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def after_callback(self):
        """After each executor callback: hand a completed parameter request to the tick."""
        change = self._changes.take()
        if change is None or not self._configured:
            return
        settings, machine, names, build = change
        self._logger.info(f'parameters changed: {", ".join(sorted(names))}')
        if 'markers_period_s' in names:
            self._io.set_markers_period(settings.markers_period_s)     # (executor thread)
        if self._loop is not None:
            self._controller.request(settings, machine, build=build)
            self._loop.wake()
        else:
            before = self._controller.settings
            try:
                self._controller.apply(settings, machine, build)
                self._settings_changed(before)
            except Exception as exc:  # noqa: BLE001 - the executor must go on
                self.report_tick_error(exc)

    def _settings_changed(self, before):
        """What the node itself owns of a change: the grid, diagnostics period, frame ids."""
        s = self._settings = self._controller.settings
        if s.rate_hz != before.rate_hz:
            self.grid.restart(s.period_ns, self._clock.now().nanoseconds)
            self._stats.reset_window()
            if self._timer is not None:
                self._create_tick_timer()
            self._logger.info(f'rate changed to {s.rate_hz:g} Hz')
        if s.diagnostics_period_s != before.diagnostics_period_s:
            # From the change: the next report one new period after the last one.
            self.diagnostics_due_ns = self._diagnostics_last_ns + int(
                s.diagnostics_period_s * 1e9)
        self._messages.set_frame_id(s.ring_frame_id)

    def apply_requested(self):
        """Deadline mode, on the tick thread: the queued changes, in order; True if the grid
        restarted (the thread then sleeps to its first point: a tick now would serve it a
        whole new period early)."""
        before = self._controller.apply_requested()
        if before is None:
            return False
        self._settings_changed(before)
        return before.rate_hz != self._settings.rate_hz

    def report_tick_error(self, exc):
        """An exception of the tick thread, logged (throttled); the thread carries on."""
        if (n := self._throttle('tick thread')) is not None:
            self._logger.error(f'tick thread: {type(exc).__name__}: {exc}{suppressed_text(n)}')

    def _create_tick_timer(self):
        """The tick timer; rcl schedules its calls at whole periods from its creation, so the
        grid restarts just before it."""
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self.grid.restart(self._settings.period_ns, self._clock.now().nanoseconds)
        self._timer = self.create_timer(self.grid.period_ns * 1e-9, self.on_timer)

    # ------------------------------------------------------------------ the ring build
    def on_ring_step(self, step, request, response):
        """``~/ring_build/<step>``: success, or the refusal's reason (nothing changed)."""
        c = self._controller
        if self._loop is None:
            ok, message = c.ring_command(step, self._clock.now().nanoseconds)
            self._io.drain_events()
        else:
            # The tick thread owns the build: it answers at the start of its next tick.
            pending = PendingStep()
            c.request(command=(step, pending))
            self._loop.wake()
            wait_s = max(2.0, 3 * self._settings.period_ns * 1e-9)
            ok, message = pending.wait(wait_s)
        response.success, response.message = ok, message
        return response

    # ------------------------------------------------------------------ the tick
    def on_timer(self):
        """One tick of the 'timer' mode."""
        start = time.perf_counter_ns()
        self.tick(start, self._clock.now().nanoseconds)

    def tick(self, start, now_ns):
        """One tick: grid stamp, step, publish; returns the stamp (``now_ns``: its clock read)."""
        grid = self.grid
        stamp_ns, missed = grid.next(now_ns)
        self._stats.tick_started(now_ns, stamp_ns, missed, grid.period_ns)
        self._pause()
        result = self._controller.step(now_ns, stamp_ns, grid.period_ns)
        if result.publish:
            for_ns = stamp_ns + self._settings.lead_ns
            messages = self._messages
            messages.fill(stamp_ns, for_ns)
            for publisher, name in self._publishers_out:
                getattr(messages, name).publish(publisher)
            # Write time without a second clock read: now_ns was read just after start.
            self._stats.written(now_ns + time.perf_counter_ns() - start, for_ns)
        if self._controller.events:
            self._io.drain_events()
        for topic in self._controller.expired:
            if (n := self._throttle(('stale', topic))) is not None:
                self._logger.warning(f'{topic} stale: using zero{suppressed_text(n)}')
        state = result.status.state
        changed = state is not self._previous_state
        self._previous_state = state
        if state is not self._last_logged_state:
            self._log_state(result.status, changed)
        self._stats.tick_done(time.perf_counter_ns() - start)
        if self._loop is None and stamp_ns >= self.diagnostics_due_ns:
            self.publish_diagnostics(stamp_ns)
        return stamp_ns

    def _log_state(self, status, changed):
        # Throttled: a target on the edge of a limit can flip the state every tick. A change
        # not logged stays pending (retried each tick, a dict lookup, counted once), so the
        # last line always names the state the node ended in.
        hold = status.state.is_hold
        if (n := self._throttle(('state', hold), count=changed)) is None:
            return
        self._last_logged_state = status.state
        # Two call sites: rclpy refuses one site logging at two severities (ValueError).
        if hold:
            self._logger.error(str(status) + suppressed_text(n))
        else:
            self._logger.info(str(status) + suppressed_text(n))

    def stop_tick_thread(self):
        """Stop and join the deadline tick thread (within one period)."""
        if self._loop is not None:
            self._loop.stop()
            self._loop = None

    # ------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self, stamp_ns):
        """Publish the five status reports (docs/node.md, diagnostics); the next is due one
        diagnostics period on."""
        self._diagnostics_last_ns = stamp_ns
        self.diagnostics_due_ns = stamp_ns + int(self._settings.diagnostics_period_s * 1e9)
        self._io.publish_diagnostics(self._stats)

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self):
        """Tear down what configure made (tick thread, GC hook), then the node."""
        self._teardown()
        return super().destroy_node()

    def write_stats(self):
        """Write the raw tick timing to ``stats_file`` (if set and configured)."""
        if self._configured and self._settings.stats_file:
            self._stats.save(self._settings.stats_file, self.grid.period_ns)


def main(args=None):
    """Run the node until SIGINT/SIGTERM; exit status 2 for an invalid configuration."""
    init_with_stop_signals(args)
    try:
        node = ShieldIkNode()
        if node.autostart:
            # `ros2 run` just runs: configure and activate now; a bad configuration exits 2.
            if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise node.config_error or ParameterError('configure', 'configure failed')
            node.trigger_activate()
    except ParameterError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid configuration: {exc}')
        rclpy.try_shutdown()
        sys.exit(EXIT_CONFIG_ERROR)
    try:
        spin_until_stopped(node, after_each=node.after_callback)
    finally:
        node.stop_tick_thread()
        node.write_stats()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
