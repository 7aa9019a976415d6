"""One tick in one place: the ROS-free controller of shield_ik_node.

:class:`TickController` owns everything a tick decides with: the guidance inputs, the stroke
feedback, the pose estimate, the setpoint history, the following error, the stops, the stream
and the output guard (in :class:`~.setpoints.SetpointDecider`). The node converts messages into
the input handlers' plain numbers, calls :meth:`TickController.step` once per tick and
publishes the output block when the result says so. Settings reach the consumers in one place,
:meth:`TickController.apply`; changes requested from another thread are queued
(:meth:`TickController.request`) and applied in order at the start of the next tick. Tested on
a synthetic clock (src/shield_ik_ros/test/test_controller.py). No rclpy.
"""

import collections
from dataclasses import dataclass
import threading

import numpy as np
from shield_ik_core import DOF_NAMES, tail_gaps

from .feedback import FollowingError, PoseFromStrokes, SetpointHistory, StrokeFeedback
from .inputs import GuidanceInputs, RingFrames
from .parameters import NODE_PARAMETERS
from .ring_build import MachinePicture, RingBuild
from .setpoints import SetpointDecider, TickState

__all__ = ['Status', 'StepResult', 'TickController', 'RingChange', 'RING_COMMANDS', 'PendingStep']

#: The ring-build services' steps (``~/ring_build/<step>``).
RING_COMMANDS = ('start', 'release_next', 'segment_placed', 'abort')
#: States in which the machine counts as faulted: no ring-build step starts.
_FAULTS = (TickState.HOLD_FAULT, TickState.HOLD_GUARD, TickState.HOLD_FEEDBACK,
           TickState.HOLD_FOLLOWING)


@dataclass(frozen=True)
class RingChange:
    """A change of reference: ring ``number`` (frame ``origin``, ``rotation`` in ring
    ``number - 1``'s) became the reference at ``stamp_ns``."""

    number: int
    origin: object
    rotation: object
    stamp_ns: int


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
    """One tick's outcome: publish the output block (for stamp + lead) or not, and why."""

    publish: bool
    status: Status


class PendingStep:
    """A ring-build step handed to the tick thread: taken and answered there, or given up by
    the service after its wait, in which case it is never taken (a refusal changes nothing)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._state = 'pending'
        self._done = threading.Event()
        self._answer = None

    def take(self):
        """Tick thread: True if the step is to be taken (the caller still waits)."""
        with self._lock:
            if self._state == 'given up':
                return False
            self._state = 'taken'
            return True

    def answer(self, ok, message):
        """Tick thread: the step's outcome."""
        self._answer = (ok, message)
        self._done.set()

    def wait(self, timeout_s):
        """Service: the outcome, or a refusal if the tick thread did not take it in time."""
        if not self._done.wait(timeout_s):
            with self._lock:
                if self._state == 'pending':
                    self._state = 'given up'
                    return False, (f'not taken: the tick thread did not come to it within '
                                   f'{timeout_s:g} s (nothing changed)')
            self._done.wait()                  # taken: it is being answered now
        return self._answer


class TickController:
    """The tick's decisions for one machine under the node's settings.

    Parameters
    ----------
    machine : shield_ik_core.Machine
    settings : NodeSettings
    setpoint : ndarray, shape (3, n)
        The output block, strokes (m), velocities (m/s) and accelerations (m/s^2) as its rows,
        written by :meth:`step` when it says publish (the node's, which it copies into its
        serialized messages).
    """

    def __init__(self, machine, settings, setpoint, build=None, ring_number=1):
        self.machine, self.settings = machine, settings
        self.inputs = GuidanceInputs(settings)
        self.inputs.frames = RingFrames(settings.ring_frame_id, ring_number)
        self.build = RingBuild(machine, ring_number)
        self.build_config = build         # (next Ring, BuildSettings) from the parameters
        self.events = collections.deque()  # ring-build log lines and RingChanges, for the node
        self._estimate_on = (machine, None)  # (machine with each shoe on its ring, bearing mask)
        self._now_ns = None
        self.feedback = StrokeFeedback(machine, settings.feedback_stroke_margin_m)
        self.estimate = PoseFromStrokes(
            machine, settings.sensor_sigma_m, settings.sensor_alpha,
            stroke_margin_m=settings.feedback_stroke_margin_m,
            window=settings.sensor_window) if settings.estimate_pose else None
        self.history = SetpointHistory(machine.cylinder_count)
        self.following = FollowingError(machine.cylinder_names)
        self.decider = SetpointDecider(machine, settings, setpoint)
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
        machine, bearing = self._estimate_on
        return self.estimate.update(self.feedback.latest.strokes, self.inputs.pose,
                                    valid=bearing, machine=machine)

    # ------------------------------------------------------------------ settings
    def request(self, settings=None, machine=None, lifecycle=None, build=None, command=None):
        """Queue a change for the next tick (thread-safe: a deque append): new settings,
        machine and/or build configuration, a lifecycle change ('activate', 'deactivate'), or
        a ring-build ``command`` ``(step, pending)``: if ``pending.take()`` (the caller has not
        given up), the step is taken and ``pending.answer(success, message)`` called, from
        the tick's thread; applied in order."""
        self._changes.append((settings, machine, lifecycle, build, command))

    def apply_requested(self):
        """Apply the queued changes in order (in the thread that ticks); returns the settings
        before them if settings changed, else None."""
        before = None
        while self._changes:
            settings, machine, lifecycle, build, command = self._changes.popleft()
            if lifecycle is not None:
                getattr(self, lifecycle)()
            elif command is not None:
                step, pending = command
                if pending.take():                     # not given up by its caller
                    pending.answer(*self.ring_command(step, self._now_ns))
            else:
                before = before or self.settings
                self.apply(settings, machine, build)
        return before

    def apply(self, settings=None, machine=None, build=None):
        """Put new settings and/or a new machine (same cylinders, new limits) in force.

        The one place where settings reach their consumers; what each change does to the
        stream is in docs/node.md (run-time parameters).
        """
        old = self.settings
        if build is not None:
            self.build_config = build
        if machine is not None:
            self.machine = self.build.machine = machine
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
            self._attachment_changed(force=True)

    def in_force(self):
        """The writable parameters the tick runs on, ``{name: value}`` (for diagnostics)."""
        values = {n: v for n, v in self.settings.parameters().items()
                  if not NODE_PARAMETERS[n].read_only}
        m = self.machine
        values.update({'limits.max_speed_m_s': float(m.max_speed[0]),
                       'limits.max_accel_m_s2': float(m.max_accel[0]),
                       'limits.max_sway_angle_deg': m.max_sway_angle_deg or 0.0,   # 0: off
                       'limits.max_condition_number': m.max_condition_number,
                       'limits.min_tail_gap_m': (m.tail_clearance.min_gap_m or 0.0)
                       if m.tail_clearance is not None else 0.0})
        values.update(self.build_config.values)
        return values

    # ------------------------------------------------------------------ the ring build
    def ring_command(self, step, now_ns=None):
        """A ring-build step (one of RING_COMMANDS) -> ``(success, message)``; a refusal
        changes nothing. In the thread that ticks (:meth:`request` from another)."""
        try:
            refusal = self._refusal(step, now_ns)
            if refusal is None:
                refusal = self._ring_step(step)
        except Exception as exc:  # noqa: BLE001 - a service must answer, the tick go on
            refusal = f'internal error: {type(exc).__name__}: {exc}'
        if refusal is not None:
            self.events.append(f'ring_build/{step} refused: {refusal}')
            return False, refusal
        self._attachment_changed()
        self.events.append(self.build.last_event)
        return True, self.build.last_event

    def _refusal(self, step, now_ns):
        """Why no ring-build step can be taken now (lifecycle, motion, faults), or None."""
        if step not in RING_COMMANDS:
            return f'unknown ring-build step {step!r}, expected one of {", ".join(RING_COMMANDS)}'
        d, s = self.decider, self.settings
        if step == 'abort':
            return None                    # always allowed, also stopped or faulted
        if not self.active:
            return f'the node is {self.lifecycle}: activate it first'
        if not d.started or d.held is None:
            return 'no setpoint published yet: the held strokes are not known'
        if d.state in _FAULTS or self.following.fault is not None:
            return f'faulted: {self.status}'
        latest = self.feedback.latest
        if s.require_feedback and (latest is None or now_ns is None
                                   or now_ns - latest.receive_ns > s.feedback_timeout_ns):
            age = 'never received' if latest is None or now_ns is None else \
                f'{self.feedback.age_s(now_ns):.3f} s old'
            return (f'joint_states stale ({age}, feedback_timeout_s '
                    f'{s.feedback_timeout_s:g}): the build needs the measured strokes')
        if step == 'start':
            speed = float(max(abs(x) for x in d.velocities))
            accel = float(max(abs(x) for x in d.accelerations))
            if speed != 0.0 or accel != 0.0:
                return (f'the shield is moving (largest stroke velocity {speed:.3g} m/s, '
                        f'acceleration {accel:.3g} m/s^2): bring it to rest first')
        return None

    def _ring_step(self, step):
        b = self.build
        if step == 'start':
            ring, settings, _ = self.build_config
            pose = self.inputs.pose
            result = self.estimate.result if self.estimate is not None else None
            prior = pose or result
            return b.start(self.decider.held.copy(), None if prior is None else prior.position,
                           None if prior is None else prior.rotation, ring, settings)
        if step == 'release_next':
            return b.release_next()
        if step == 'segment_placed':
            return b.segment_placed()
        return b.abort()

    def _attachment_changed(self, force=False):
        """The pose estimate on the cylinders bearing on a ring, each on its own ring."""
        b = self.build
        machine = b.attachment()
        bearing = b.bearing
        on = (machine, None if bearing.all() else bearing)
        if not force and on[0] is self._estimate_on[0] and (
                (on[1] is None) == (self._estimate_on[1] is None)) and (
                on[1] is None or (on[1] == self._estimate_on[1]).all()):
            return
        self._estimate_on = on            # one reference: the estimate's thread reads it
        s = self.settings
        if force and self.estimate is not None:
            self.estimate.configure(machine, s.sensor_sigma_m, s.sensor_alpha,
                                    s.feedback_stroke_margin_m)

    def _build_tick(self, for_ns, now_ns, period_ns, stop):
        """A tick during the ring build: the stream to the build's target strokes."""
        b, decider = self.build, self.decider
        publish = decider.hold_strokes(for_ns, period_ns, b.targets, b.speeds, stop)
        if not publish or stop is not None:
            return publish
        event = b.update(decider.strokes, decider.velocities)
        self._attachment_changed()
        if event == 'changed':
            origin, rotation, _ = b.change_reference()
            self.inputs.change_reference(origin, rotation, now_ns)
            self.events.append(RingChange(b.number, origin, rotation, for_ns))
            self.events.append(b.last_event)
            decider.end_build()
            self._attachment_changed()
        elif event == 'ended':
            decider.end_build()
            self.events.append(f'ring build of ring {b.number + 1} ended: every cylinder back '
                               f'on ring {b.number}')
        return publish

    def picture(self):
        """The machine now, for diagnostics and markers (:class:`MachinePicture`)."""
        b = self.build
        machine = b.attachment()
        pose, source = None, ''
        result = self.estimate.result if self.estimate is not None else None
        if b.building:
            pose, source = b.pose, f'held since ring_build/start (ring {b.number})'
        elif result is not None:
            pose, source = (result.position, result.rotation), 'estimated from the strokes'
        elif self.inputs.pose is not None:
            pose, source = (self.inputs.pose.position, self.inputs.pose.rotation), 'target'
        gaps = None if pose is None else tail_gaps(machine, pose[0], pose[1])
        ring = self.build_config[0]
        faces = [(number, t[0], t[1], ring.outer_diameter_m)
                 for number, t in self.inputs.frames.faces(4)]
        if b.building:
            origin, rotation = b.ring.transform()
            faces.append((b.number + 1, rotation, origin, b.ring.outer_diameter_m))
        bearing = b.bearing
        text = 'every cylinder'
        if result is not None:
            prior = [d for d in DOF_NAMES if d not in result.estimated_dofs]
            text = (f'{int(np.sum(result.used))} cylinders bearing on a ring, each on its own '
                    f'(ring {b.number}: {int(np.sum(bearing & ~b.on_next))}, ring {b.number + 1}: '
                    f'{int(np.sum(bearing & b.on_next))}); estimated '
                    f'{", ".join(result.estimated_dofs)}'
                    + (f'; from the prior: {", ".join(prior)}' if prior else '')
                    + '; sd ' + ', '.join(f'{d} {sd:.3g}' for d, sd in
                                          zip(DOF_NAMES, result.standard_deviations)))
        tail = self.machine.tail_clearance
        limit = tail.min_gap_m if tail is not None else None
        return MachinePicture(machine, b.number, b.phase, tuple(b.state_names()), b.segment,
                              len(self.build_config[1].segments), pose, source, gaps,
                              tuple(faces), text, limit)

    @property
    def status(self):
        """The last tick's Status."""
        return self._status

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
        block holds the setpoint.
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
        self._now_ns = now_ns
        if self.build.building:
            publish = self._build_tick(for_ns, now_ns, period_ns, stop)
        else:
            publish = decider.tick(for_ns, inputs.target, inputs.target_stamp_ns, period_ns,
                                   stop)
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
