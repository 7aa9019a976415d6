"""The setpoint decision of each tick: extrapolate, solve, guard, and a motion-safe stream.

:class:`SetpointDecider` takes the held target and the tick's grid stamp, decides what the
cylinders should do (follow the exact IK solution, or stop), and feeds that to the core's
:class:`~shield_ik_core.SetpointGenerator`, which makes the stream safe: every consecutive
pair of setpoints within max_speed x dt and max_accel x dt, all cylinders on one time scaling,
the exact IK solution whenever the target is reachable within the limits. It writes the
setpoint into its output block (strokes, velocities and accelerations as the rows of one
(3, n) array: the node's, copied into its messages) and says why in
:attr:`SetpointDecider.state`, a :class:`TickState`. No rclpy.
"""

import enum

import numpy as np
from shield_ik_core import extrapolate, solve, solve_ahead
from shield_ik_core.stream import SetpointGenerator, StreamMode, time_scale

from .guard import OutputGuard

__all__ = ['SetpointDecider', 'TickState']


class TickState(enum.Enum):
    """What the last tick did, and why; ``text`` is what diagnostics and the log say."""

    WAITING_FEEDBACK = ('waiting for joint_states (require_feedback): publishing nothing until '
                        'the measured strokes are known')
    WAITING = 'waiting for the first valid target_pose (holding the start strokes at rest)'
    TRACKING = 'tracking'
    TRANSITION = 'moving toward the target within the speed and acceleration limits'
    SCALED = ('tracking at reduced speed: the target is faster than the limits '
              '(scale_speed)')
    HOLD_UNREACHABLE = 'controlled stop: target unreachable'
    HOLD_STALE = 'controlled stop: guidance stale'
    HOLD_GUARD = 'controlled stop: output guard refused the solution'
    HOLD_FAULT = 'controlled stop: internal error in the tick'
    HOLD_FEEDBACK = 'controlled stop: joint_states stale'
    HOLD_FOLLOWING = 'controlled stop: following error beyond following_error_max_m'
    INACTIVE = 'deactivated: controlled stop, then silence'
    RING_BUILD = ('ring build: the shield held by the engaged cylinders, the released ones '
                  'moving on the stream rules (guidance does not move the shield)')

    @property
    def text(self):
        """Human-readable description."""
        return self.value

    @property
    def is_hold(self):
        """True for the states that bring the cylinders to a controlled stop (ERROR)."""
        return self in _HOLDS


_HOLDS = frozenset((TickState.HOLD_UNREACHABLE, TickState.HOLD_STALE, TickState.HOLD_GUARD,
                    TickState.HOLD_FAULT, TickState.HOLD_FEEDBACK, TickState.HOLD_FOLLOWING))
_MOVING = {StreamMode.TRACKING: TickState.TRACKING, StreamMode.TRANSITION: TickState.TRANSITION}


class SetpointDecider:
    """Per-tick decision for one machine under the node's settings.

    Parameters
    ----------
    machine : shield_ik_core.Machine
        Its speed and acceleration limits must be finite (the stream needs them).
    settings : NodeSettings
    setpoint : ndarray, shape (3, n)
        The output block: strokes (m), velocities (m/s) and accelerations (m/s^2) as its rows
        (also :attr:`strokes` etc.), the setpoint to publish after a tick that returns True.

    Notes
    -----
    The stream starts with :meth:`start` (the measured strokes: bumpless) or, when
    ``require_feedback`` is false, at the last published strokes at rest (after a
    deactivation), or before anything was published at the first target's strokes at rest.
    Every stop (stale guidance, unreachable target, guard refusal, internal error, stale
    feedback, following error, deactivation) is the generator's controlled stop: all
    cylinders decelerate within max_accel on one common scaling, then hold at rest.
    """

    def __init__(self, machine, settings, setpoint):
        self.settings = settings
        self.setpoint = setpoint
        self.strokes, self.velocities, self.accelerations = setpoint
        self.state = TickState.WAITING_FEEDBACK if settings.require_feedback \
            else TickState.WAITING
        self.held = None              # last published strokes, (n,)
        self.infeasible = None        # last infeasible IKSolution (violations built on demand)
        self.guard_reason = ''        # what the output guard refused
        self.fault = ''               # the exception of the last HOLD_FAULT tick
        self.stop_reason = ''         # an external stop's reason (following error, feedback)
        self.scale = 1.0
        self.sample = None            # the generator's last StreamSample
        self.generator = None
        self._last_stamp_ns = None
        self._last_dt = None
        self._start_unsent = False    # the start sample is the next setpoint (bumpless)
        # A target at rest: row 0 written per tick, rows 1 and 2 zero for ever (no per-tick
        # allocation on the ring-build and frozen paths).
        self._at_rest = np.zeros(setpoint.shape)
        self.machine = machine
        self.restart()

    @property
    def started(self):
        """True once the stream has a start (measured strokes, or the first target's)."""
        return self.generator.strokes is not None

    def set_machine(self, machine):
        """Use a new machine (same cylinders, new limits); the stream goes on from where it is.

        Targets are judged by the new limits at once. A stream moving faster than a new speed
        limit (or accelerating beyond a new max_accel) cannot meet it without a velocity jump:
        the generator keeps its previous limits while it brakes onto the new ones
        (:attr:`limits_pending`, ``SetpointGenerator.set_limits``), and the output guard judges
        by the limits the stream is on.
        """
        self.machine = machine
        b = machine.limit_bounds
        self.generator.set_limits(b.max_speed, b.max_accel)
        self._follow_limits()

    @property
    def limits_pending(self):
        """True while the stream still runs on the previous limits (see :meth:`set_machine`)."""
        return self.generator.limits_pending

    def _follow_limits(self):
        """One guard, of the limits the stream is on: the new machine's once the generator
        runs on them (an identity check per tick otherwise)."""
        if self._guard_for is not self.machine and not self.generator.limits_pending:
            self.guard, self._guard_for = OutputGuard(self.machine), self.machine

    def start(self, strokes, velocities=None):
        """Bumpless start at the measured strokes (and velocities); the next setpoint is them."""
        self.sample = self.generator.reset(strokes, velocities)
        self._last_stamp_ns = None
        self._start_unsent = True

    def restart(self):
        """Forget the stream (deactivated and silent): the next activation starts anew."""
        self.guard, self._guard_for = OutputGuard(self.machine), self.machine
        b = self.guard.bounds
        self.generator = SetpointGenerator(b.max_speed, b.max_accel, b.stroke_min, b.stroke_max)
        self.sample = None
        self._last_stamp_ns = None
        self._start_unsent = False
        self.state = TickState.WAITING_FEEDBACK if self.settings.require_feedback \
            else TickState.WAITING

    # ------------------------------------------------------------------ the tick
    def tick(self, tick_ns, target, target_stamp_ns, period_ns, stop=None):
        """Decide tick ``tick_ns``'s setpoint for the held ``target`` (or None).

        ``stop`` is a TickState (HOLD_FEEDBACK, HOLD_FOLLOWING, INACTIVE) that makes this a
        controlled-stop tick whatever the target. Returns True if the output arrays hold a
        setpoint to publish. Never raises: an unexpected exception stops the cylinders under
        control (HOLD_FAULT), kept in :attr:`fault`; the next valid tick recovers.
        """
        try:
            return self._tick(tick_ns, target, target_stamp_ns, period_ns, stop)
        except Exception as exc:  # noqa: BLE001 - the cylinders must get a setpoint regardless
            self.fault = f'{type(exc).__name__}: {exc}'
            try:
                return self._stop(TickState.HOLD_FAULT, self._dt(tick_ns, period_ns))
            except Exception:  # noqa: BLE001 - the generator itself failed: hold what was sent
                self.state = TickState.HOLD_FAULT
                return self._hold_last()

    def _dt(self, tick_ns, period_ns):
        last = self._last_stamp_ns
        if last is not None and tick_ns == last:
            return self._last_dt      # the same tick again (the fault path): the same step
        self._last_stamp_ns = tick_ns
        dt = period_ns * 1e-9 if last is None or tick_ns < last else (tick_ns - last) * 1e-9
        self._last_dt = dt
        return dt

    def _tick(self, tick_ns, target, target_stamp_ns, period_ns, stop):
        s = self.settings
        if not self.started:
            if target is None or s.require_feedback:
                self.state = TickState.WAITING_FEEDBACK if s.require_feedback \
                    else TickState.WAITING
                return False
            if self.held is not None:
                # A displacement-controlled cylinder stands where it was last commanded: after
                # a silence (deactivation) the stream goes on from there, at rest.
                self.start(self.held)
            elif tick_ns - target_stamp_ns > s.timeout_ns:
                self.state = TickState.HOLD_STALE       # no start at a stale target's strokes
                return False
            else:
                # No feedback by choice, nothing published yet: assume the cylinders rest at
                # the first target's strokes, once there is a reachable one; under scale_speed
                # one too fast for the limits will do (its strokes are reachable).
                first = solve(self.machine, extrapolate(target, 0.0))
                if not (first.feasible or (s.scale_speed and not {
                        v.limit for v in first.violations} - {'speed', 'acceleration'})):
                    self.infeasible = first
                    self.state = TickState.HOLD_UNREACHABLE
                    return False
                self.start(first.strokes)
        dt = self._dt(tick_ns, period_ns)
        self._follow_limits()
        if stop is not None:
            return self._stop(stop, dt)
        if target is None:
            return self._stop(TickState.WAITING, dt)
        age_ns = tick_ns - target_stamp_ns
        if age_ns > s.timeout_ns:
            return self._stop(TickState.HOLD_STALE, dt)
        horizon = age_ns * 1e-9
        # Beyond the horizon the target is held at the horizon pose, at rest: strokes frozen
        # with the target's rates are no motion a stream can follow (it would settle beyond
        # them, forever "moving toward the target"). The limits still judge its twist.
        frozen = horizon > s.max_extrapolation_s
        horizon = 0.0 if horizon < 0.0 else min(horizon, s.max_extrapolation_s)
        sol = solve_ahead(self.machine, target, horizon)
        if sol.feasible:
            return self._follow(sol.setpoint, dt, None, frozen)
        self.infeasible = sol
        if s.scale_speed and not {v.limit for v in sol.violations} - {'speed', 'acceleration'}:
            return self._scaled(extrapolate(target, horizon), sol, dt, frozen)
        return self._stop(TickState.HOLD_UNREACHABLE, dt)

    def hold_strokes(self, tick_ns, period_ns, targets, speeds, stop=None):
        """A ring-build tick: the stream goes to ``targets`` (n,) at rest, each cylinder
        within its ``speeds`` (n,) limit, on one common time scaling; cylinders already at
        their target stay exactly there. ``stop`` as in :meth:`tick`. Returns True to publish.
        """
        try:
            if not self.started:
                if self.held is None or self.settings.require_feedback:
                    return False
                self.start(self.held)
            dt = self._dt(tick_ns, period_ns)
            gen = self.generator
            if not np.array_equal(gen.new_limits.max_speed, speeds):
                gen.set_limits(speeds, self.machine.limit_bounds.max_accel)
            if stop is not None:
                return self._stop(stop, dt)
            self._at_rest[0] = targets
            return self._follow(self._at_rest, dt, TickState.RING_BUILD)
        except Exception as exc:  # noqa: BLE001 - as tick(): the cylinders get a setpoint
            self.fault = f'{type(exc).__name__}: {exc}'
            self.state = TickState.HOLD_FAULT
            return self._hold_last()

    def end_build(self):
        """Back to the machine's own speed limits (the stream is at rest after a build)."""
        b = self.machine.limit_bounds
        self.generator.set_limits(b.max_speed, b.max_accel)

    def _scaled(self, x, sol, dt, frozen):
        """scale_speed: time-scale v, omega by k and a, alpha by k^2 onto the limits.

        Only when the strokes, sway, tail gap and condition limits hold at the pose (scaling
        cannot fix those). The generator then moves the strokes toward the scaled target's within the
        limits; they catch up with the target once it slows down.
        """
        bounds = self.machine.limit_bounds                    # the new limits, if pending
        k = time_scale(sol.velocities, sol.accelerations, bounds.max_speed, bounds.max_accel)
        scaled = solve(self.machine, x.position, x.rotation, velocity=x.velocity * k,
                       angular_velocity=x.angular_velocity * k,
                       acceleration=x.acceleration * (k * k),
                       angular_acceleration=x.angular_acceleration * (k * k))
        if not scaled.feasible:
            return self._stop(TickState.HOLD_UNREACHABLE, dt)
        self.scale = k
        return self._follow(scaled.setpoint, dt, TickState.SCALED, frozen)

    def _follow(self, setpoint, dt, state, frozen=False):
        """Stream toward ``setpoint`` (3, n) (``frozen``: its strokes, at rest)."""
        if frozen:
            self._at_rest[0] = setpoint[0]
            setpoint = self._at_rest
        guard = self.guard
        if not guard.admits(setpoint):
            self.infeasible = None
            self.guard_reason = guard.refusal(setpoint)
            return self._stop(TickState.HOLD_GUARD, dt)
        if self._start_unsent:
            return self._emit_start(state or TickState.TRANSITION)
        sample = self.generator.step_setpoint(dt, setpoint)
        return self._emit(sample, state or _MOVING[sample.mode])

    def _stop(self, state, dt):
        if self._start_unsent:
            return self._emit_start(state)
        return self._emit(self.generator.stop(dt), state)

    def _emit_start(self, state):
        # The first setpoint after a start is the start itself (the measured strokes, or the
        # first target's): the stream moves from the next tick on.
        self._start_unsent = False
        return self._emit(self.sample, state)

    def _emit(self, sample, state):
        self.sample = sample
        self.state = state
        guard = self.guard
        setpoint = sample.setpoint
        if not guard.admits(setpoint):
            # The generator's output beyond a limit would be a defect of the generator: never
            # published; the last published strokes are held instead.
            self.guard_reason = 'stream ' + guard.refusal(setpoint)
            return self._hold_last()
        guard.clip_into(setpoint, self.setpoint)
        if self.held is None:
            self.held = self.strokes.copy()
        else:
            self.held[:] = self.strokes                      # no allocation per tick
        return True

    def _hold_last(self):
        if self.held is None:
            return False
        self.strokes[:] = self.held
        self.velocities[:] = 0.0
        self.accelerations[:] = 0.0
        return True

    # ------------------------------------------------------------------ reporting
    @property
    def stopped(self):
        """True when the stream is at standstill after a stop (nothing left to decelerate)."""
        return self.sample is not None and self.sample.mode is StreamMode.STOPPED

    def violation_text(self, limit=8):
        """The reason of the current stop or scaling: violations, guard refusal, fault, cause."""
        state = self.state
        if state is TickState.HOLD_FAULT:
            return self.fault
        if state in (TickState.HOLD_FOLLOWING, TickState.HOLD_FEEDBACK):
            return self.stop_reason
        if state is TickState.HOLD_STALE:
            return ''                 # its text says it all (not an earlier stop's reasons)
        if self.infeasible is None:
            return self.guard_reason
        violations = self.infeasible.violations
        text = '; '.join(str(v) for v in violations[:limit])
        if len(violations) > limit:
            text += f'; and {len(violations) - limit} more'
        return text

    def detail(self):
        """Why the current state (a stop's cause), or '' where its text says it all."""
        state = self.state
        if state in (TickState.HOLD_GUARD, TickState.HOLD_FAULT, TickState.HOLD_FOLLOWING,
                     TickState.HOLD_FEEDBACK) or (
                state is TickState.HOLD_UNREACHABLE and self.infeasible is not None):
            return self.violation_text()
        return ''

    def state_text(self):
        """The log line for the current state."""
        detail = self.detail()
        return self.state.text + (f': {detail}' if detail else '')
