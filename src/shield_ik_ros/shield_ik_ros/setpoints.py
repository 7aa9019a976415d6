"""The setpoint decision of each tick: extrapolate, solve, scale or hold, guard.

:class:`SetpointDecider` takes the held target and the tick's time and writes the setpoint to
publish into its three output arrays (the node hands it views of its preallocated message
buffers). It says why in :attr:`SetpointDecider.state`, a :class:`TickState`. No rclpy.
"""

import enum
import math

import numpy as np
from shield_ik_core import extrapolate, solve

from .guard import OutputGuard

__all__ = ['SetpointDecider', 'TickState', 'SCALE_MARGIN']

#: Margin below a limit for time-scaled setpoints, so rounding cannot put them on the wrong side.
SCALE_MARGIN = 1.0 - 1e-9


class TickState(enum.Enum):
    """What the last tick published, and why; ``text`` is what diagnostics and the log say."""

    WAITING = 'waiting for the first valid target_pose (publishing nothing)'
    TRACKING = 'tracking'
    SCALED = ('tracking at reduced speed: setpoints scaled to the speed and acceleration limits '
              '(scale_speed)')
    HOLD_UNREACHABLE = 'holding the last valid strokes: target unreachable'
    HOLD_STALE = 'holding the last valid strokes: guidance stale'
    HOLD_GUARD = 'holding the last valid strokes: output guard refused the solution'
    HOLD_FAULT = 'holding the last valid strokes: internal error in the tick'

    @property
    def text(self):
        """Human-readable description."""
        return self.value

    @property
    def is_hold(self):
        """True for the states that hold the last valid strokes."""
        return self in _HOLDS


_HOLDS = frozenset((TickState.HOLD_UNREACHABLE, TickState.HOLD_STALE, TickState.HOLD_GUARD,
                    TickState.HOLD_FAULT))


class SetpointDecider:
    """Per-tick decision for one machine under the node's settings.

    Parameters
    ----------
    machine : shield_ik_core.Machine
    settings : NodeSettings
    strokes, velocities, accelerations : ndarray, shape (n,)
        Output arrays (m, m/s, m/s^2): the setpoint to publish after a tick that returns True.
    """

    def __init__(self, machine, settings, strokes, velocities, accelerations):
        self.settings = settings
        self.strokes, self.velocities, self.accelerations = strokes, velocities, accelerations
        self.state = TickState.WAITING
        self.held = None              # last published valid strokes, (n,)
        self.infeasible = None        # last infeasible IKSolution (violations built on demand)
        self.guard_reason = ''        # what the output guard refused
        self.fault = ''               # the exception of the last HOLD_FAULT tick
        self.scale = 1.0
        self.set_machine(machine)

    def set_machine(self, machine):
        """Use a new machine (same cylinders, new limits)."""
        self.machine = machine
        self.guard = OutputGuard(machine)

    # ------------------------------------------------------------------ the tick
    def tick(self, tick_ns, target, target_stamp_ns, period_ns):
        """Decide tick ``tick_ns``'s setpoint for the held ``target`` (or None).

        Returns True if the output arrays hold a setpoint to publish. Never raises: an
        unexpected exception holds the last valid strokes (HOLD_FAULT) and is kept in
        :attr:`fault`; the next valid tick recovers.
        """
        try:
            return self._tick(tick_ns, target, target_stamp_ns, period_ns)
        except Exception as exc:  # noqa: BLE001 - the cylinders must get a setpoint regardless
            self.fault = f'{type(exc).__name__}: {exc}'
            return self._hold(TickState.HOLD_FAULT)

    def _tick(self, tick_ns, target, target_stamp_ns, period_ns):
        if target is None:
            self.state = TickState.WAITING
            return False
        s = self.settings
        age_ns = tick_ns - target_stamp_ns
        if age_ns > s.timeout_ns:
            return self._hold(TickState.HOLD_STALE)
        dt = age_ns * 1e-9
        dt = 0.0 if dt < 0.0 else (s.max_extrapolation_s if dt > s.max_extrapolation_s else dt)
        x = extrapolate(target, dt)
        sol = solve(self.machine, x.position, x.rotation, velocity=x.velocity,
                    angular_velocity=x.angular_velocity, acceleration=x.acceleration,
                    angular_acceleration=x.angular_acceleration)
        if sol.feasible:
            return self._publish(sol.strokes, sol.velocities, sol.accelerations,
                                 TickState.TRACKING)
        self.infeasible = sol
        if s.scale_speed:
            return self._scaled(x, sol, period_ns)
        return self._hold(TickState.HOLD_UNREACHABLE)

    def _scaled(self, x, sol, period_ns):
        """scale_speed policy: time-scale v, omega by k and a, alpha by k^2 to meet the limits.

        Only when the strokes, sway and condition limits hold at the pose (scaling cannot fix
        those); the scaled solution is solved by the core and guarded like any other. The
        strokes move from the last published ones toward the target's by at most what the
        speed limit allows in one tick (one common fraction for all cylinders), so the
        positions, not only the velocity fields, respect the limit; they catch up with the
        target once it slows down.
        """
        if {v.limit for v in sol.violations} - {'speed', 'acceleration'}:
            return self._hold(TickState.HOLD_UNREACHABLE)
        bounds = self.guard.bounds
        with np.errstate(divide='ignore', invalid='ignore'):
            k_v = np.min(bounds.max_speed / np.abs(sol.velocities))
            k_a = math.sqrt(np.min(bounds.max_accel / np.abs(sol.accelerations)))
        k = min(1.0, float(k_v), k_a) * SCALE_MARGIN
        scaled = solve(self.machine, x.position, x.rotation, velocity=x.velocity * k,
                       angular_velocity=x.angular_velocity * k,
                       acceleration=x.acceleration * (k * k),
                       angular_acceleration=x.angular_acceleration * (k * k))
        if not scaled.feasible:
            return self._hold(TickState.HOLD_UNREACHABLE)
        self.scale = k
        strokes = scaled.strokes
        if self.held is not None:
            step = strokes - self.held
            with np.errstate(divide='ignore', invalid='ignore'):
                room = np.min(bounds.max_speed * (period_ns * 1e-9) / np.abs(step))
            if room < 1.0:
                strokes = self.held + room * step
        return self._publish(strokes, scaled.velocities, scaled.accelerations, TickState.SCALED)

    def _publish(self, strokes, velocities, accelerations, state):
        guard = self.guard
        if not guard.admits(strokes, velocities, accelerations):
            self.infeasible = None
            self.guard_reason = guard.refusal(strokes, velocities, accelerations)
            return self._hold(TickState.HOLD_GUARD)
        guard.clip_into(strokes, velocities, accelerations,
                        self.strokes, self.velocities, self.accelerations)
        self.held = self.strokes.copy()
        self.state = state
        return True

    def _hold(self, state):
        self.state = state
        if self.held is None:
            return False          # nothing valid was ever published: nothing to hold
        self.strokes[:] = self.held
        self.velocities[:] = 0.0
        self.accelerations[:] = 0.0
        return True

    # ------------------------------------------------------------------ reporting
    def violation_text(self, limit=8):
        """The reason of the current hold or scaling: the violations, guard refusal or fault."""
        if self.state is TickState.HOLD_FAULT:
            return self.fault
        if self.infeasible is None:
            return self.guard_reason
        violations = self.infeasible.violations
        text = '; '.join(str(v) for v in violations[:limit])
        if len(violations) > limit:
            text += f'; and {len(violations) - limit} more'
        return text

    def state_text(self):
        """The log line for the current state."""
        state = self.state
        text = state.text
        if state in (TickState.HOLD_GUARD, TickState.HOLD_FAULT) or (
                state is TickState.HOLD_UNREACHABLE and self.infeasible is not None):
            text += ': ' + self.violation_text()
        return text
