"""One tick in one place: the ROS-free controller of shield_ik_node.

:class:`TickController` owns everything a tick decides with: the guidance inputs, the stroke
feedback, the pose estimate, the setpoint history, the following error, the stops, the stream
and the output guard (in :class:`~.setpoints.SetpointDecider`). The node converts messages into
the input handlers' plain numbers, calls :meth:`TickController.step` once per tick and
publishes the output arrays when the result says so. Settings reach the consumers in one place,
:meth:`TickController.apply`; changes requested from another thread are queued
(:meth:`TickController.request`) and applied in order at the start of the next tick. Tested on
a synthetic clock (src/shield_ik_ros/test/test_controller.py). No rclpy.
"""

import collections
from dataclasses import dataclass

from .feedback import FollowingError, PoseFromStrokes, SetpointHistory, StrokeFeedback
from .inputs import GuidanceInputs
from .parameters import NODE_PARAMETERS
from .setpoints import SetpointDecider, TickState

__all__ = ['Status', 'StepResult', 'TickController']


@dataclass(frozen=True)
class Status:
    """What the last tick did: its state, the state's text, and the detail (why), if any."""

    state: TickState
    reason: str
    detail: str

    def __str__(self):
        return self.reason + (f': {self.detail}' if self.detail else '')


@dataclass(frozen=True)
class StepResult:
    """One tick's outcome: publish the output arrays (for stamp + lead) or not, and why."""

    publish: bool
    status: Status


class TickController:
    """The tick's decisions for one machine under the node's settings.

    Parameters
    ----------
    machine : shield_ik_core.Machine
    settings : NodeSettings
    strokes, velocities, accelerations : ndarray, shape (n,)
        Output arrays (m, m/s, m/s^2), written by :meth:`step` when it says publish (the node
        passes views of its message buffers: no per-tick copy).
    """

    def __init__(self, machine, settings, strokes, velocities, accelerations):
        self.machine, self.settings = machine, settings
        self.inputs = GuidanceInputs(settings)
        self.feedback = StrokeFeedback(machine, settings.feedback_stroke_margin_m)
        self.estimate = PoseFromStrokes(
            machine, settings.sensor_sigma_m, settings.sensor_alpha,
            stroke_margin_m=settings.feedback_stroke_margin_m,
            window=settings.sensor_window) if settings.estimate_pose else None
        self.history = SetpointHistory(machine.cylinder_count)
        self.following = FollowingError(machine.cylinder_names)
        self.decider = SetpointDecider(machine, settings, strokes, velocities, accelerations)
        self.active = False
        self.deactivating = False
        self.expired = ()                 # topics the last tick found stale (zero from then on)
        self._compared = None             # the measurement last compared with the setpoints
        self._changes = collections.deque()
        self._status = None
        self._results = {}
        self._result(False)

    # ------------------------------------------------------------------ inputs
    def on_pose(self, frame_id, stamp_ns, position, quaternion, now_ns):
        """A target_pose (plain numbers); None if held, else the Rejection."""
        return self.inputs.on_pose(frame_id, stamp_ns, position, quaternion, now_ns)

    def on_twist(self, values, now_ns):
        """A target_twist (vx, vy, vz, wx, wy, wz); None or the Rejection."""
        return self.inputs.on_twist(values, now_ns)

    def on_accel(self, values, now_ns):
        """A target_accel (ax, ay, az, bx, by, bz); None or the Rejection."""
        return self.inputs.on_accel(values, now_ns)

    def on_joint_state(self, names, positions, velocities, stamp_ns, now_ns):
        """Measured strokes by joint name; None if held, else the Rejection."""
        return self.feedback.on_joint_state(names, positions, velocities, stamp_ns, now_ns)

    def estimate_pose(self):
        """The pose from the latest measurement (ForwardResult), or None (see estimate.error)."""
        if self.estimate is None or self.feedback.latest is None:
            return None
        return self.estimate.update(self.feedback.latest.strokes, self.inputs.pose)

    # ------------------------------------------------------------------ settings
    def request(self, settings=None, machine=None, lifecycle=None):
        """Queue a change for the next tick (thread-safe: a deque append): new settings and/or
        machine, or a lifecycle change ('activate', 'deactivate'), applied in order."""
        self._changes.append((settings, machine, lifecycle))

    def apply_requested(self):
        """Apply the queued changes in order (in the thread that ticks); returns the settings
        before them if settings changed, else None."""
        before = None
        while self._changes:
            settings, machine, lifecycle = self._changes.popleft()
            if lifecycle is not None:
                getattr(self, lifecycle)()
                continue
            before = before or self.settings
            self.apply(settings, machine)
        return before

    def apply(self, settings=None, machine=None):
        """Put new settings and/or a new machine (same cylinders, new limits) in force.

        The one place where settings reach their consumers; what each change does to the
        stream is in docs/node.md (run-time parameters).
        """
        old = self.settings
        if machine is not None:
            self.machine = machine
            self.decider.set_machine(machine)
        if settings is not None:
            self.settings = settings
            self.inputs.settings = settings
            self.decider.settings = settings
        s = self.settings
        if machine is not None or s.feedback_stroke_margin_m != old.feedback_stroke_margin_m:
            self.feedback.set_margin(self.machine, s.feedback_stroke_margin_m)
        if self.estimate is not None and (
                machine is not None
                or (s.sensor_sigma_m, s.sensor_alpha, s.feedback_stroke_margin_m)
                != (old.sensor_sigma_m, old.sensor_alpha, old.feedback_stroke_margin_m)):
            self.estimate.configure(self.machine, s.sensor_sigma_m, s.sensor_alpha,
                                    s.feedback_stroke_margin_m)

    def in_force(self):
        """The writable parameters the tick runs on, ``{name: value}`` (for diagnostics)."""
        values = {n: v for n, v in self.settings.parameters().items()
                  if not NODE_PARAMETERS[n].read_only}
        m = self.machine
        values.update({'limits.max_speed_m_s': float(m.max_speed[0]),
                       'limits.max_accel_m_s2': float(m.max_accel[0]),
                       'limits.max_sway_angle_deg': m.max_sway_angle_deg or 0.0,   # 0: off
                       'limits.max_condition_number': m.max_condition_number})
        return values

    # ------------------------------------------------------------------ lifecycle
    def activate(self):
        """Start (again): from the measured strokes, or the last published ones at rest.

        During a deactivation's stop the stream goes on from where it is (no restart, which
        would drop its velocities).
        """
        if not self.deactivating:
            self.decider.restart()
        self.following.clear()
        self.active, self.deactivating = True, False

    def deactivate(self):
        """A controlled stop of every cylinder, then silence (the ticks finish the stop)."""
        self.active = False
        self.deactivating = self.decider.started
        if not self.deactivating:
            self.decider.restart()

    @property
    def lifecycle(self):
        """'active', 'deactivating' or 'inactive'."""
        if self.active:
            return 'active'
        return 'deactivating' if self.deactivating else 'inactive'

    # ------------------------------------------------------------------ the tick
    def step(self, now_ns, stamp_ns, period_ns):
        """One tick on grid stamp ``stamp_ns`` (``now_ns``: the tick's clock read).

        The setpoint is for ``stamp_ns + trajectory_lead_s``: a trajectory controller finds it
        ahead on arrival. Returns a :class:`StepResult`; when it says publish, the output
        arrays hold the setpoint.
        """
        if not (self.active or self.deactivating):
            return self._result(False)                      # inactive: silent
        s, inputs, decider = self.settings, self.inputs, self.decider
        for_ns = stamp_ns + s.lead_ns
        self.expired = inputs.expire(for_ns) \
            if inputs.expiry_ns is not None and for_ns > inputs.expiry_ns else ()
        measured = self.feedback.latest
        if measured is not None and now_ns - measured.receive_ns > s.feedback_timeout_ns:
            measured = None                                 # stale
        if not decider.started and measured is not None and not self.deactivating:
            decider.start(measured.strokes, measured.velocities)    # bumpless
        stop = self._stop(measured, now_ns)
        publish = decider.tick(for_ns, inputs.target, inputs.target_stamp_ns, period_ns, stop)
        if publish:
            self.history.record(for_ns, decider.strokes, decider.velocities)
            self._compare(measured, period_ns)
        if self.deactivating and decider.stopped:
            self.deactivating = False                       # stopped: silence from now on
            decider.restart()
        return self._result(publish)

    def _stop(self, measured, now_ns):
        """The stop this tick must make whatever the target (a TickState), or None."""
        s, decider = self.settings, self.decider
        if self.deactivating:
            return TickState.INACTIVE
        if self.following.fault is not None:
            decider.stop_reason = f'following error {self.following.fault}'
            return TickState.HOLD_FOLLOWING
        if measured is None and s.require_feedback and decider.started:
            decider.stop_reason = (f'joint_states {self.feedback.age_s(now_ns):.3f} s old > '
                                   f'feedback_timeout_s {s.feedback_timeout_s:g}')
            return TickState.HOLD_FEEDBACK
        return None

    def _compare(self, measured, period_ns):
        """Following error of a new measurement against the setpoint for its own time."""
        if measured is None or measured is self._compared:
            return
        self._compared = measured
        s = self.settings
        setpoint = self.history.at(measured.stamp_ns or measured.receive_ns,
                                   2 * period_ns + s.lead_ns)
        if setpoint is not None:
            self.following.update(setpoint, measured.strokes, s.following_error_warn_m,
                                  s.following_error_max_m)

    def _result(self, publish):
        """The StepResult, a new object only when the status changes (no per-tick allocation
        while it stays)."""
        d = self.decider
        state = d.state
        status = self._status
        if status is None or status.state is not state or state.is_hold:
            detail = d.detail()
            if status is None or status.state is not state or status.detail != detail:
                self._status = status = Status(state, state.text, detail)
                self._results = {}
        result = self._results.get(publish)
        if result is None:
            result = self._results[publish] = StepResult(publish, status)
        return result
