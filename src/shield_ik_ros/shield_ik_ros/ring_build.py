"""The ring build: a sector of cylinders retracts, a segment is placed, they extend onto it.

:class:`RingBuild` is the build's state for one machine: which cylinders bear on which ring,
what each one does (:class:`CylinderState`), the strokes the stream must go to, and the checks
that refuse a step (the hold check, the order of the steps). The controller asks it for the
tick's target strokes and speed limits and reports the stream back after each tick
(:meth:`RingBuild.update`); the services only call :meth:`RingBuild.start`,
:meth:`~RingBuild.release_next`, :meth:`~RingBuild.segment_placed` and :meth:`~RingBuild.abort`,
each of which returns a refusal (one sentence) or None and changes nothing when it refuses.
The cycle and its rules: docs/ring_build.md. No rclpy.
"""

from dataclasses import dataclass
import enum
from typing import NamedTuple

import numpy as np
from shield_ik_core import forward, MACHINE_PARAMETERS
from shield_ik_core.config import hold_settings_from_parameters, ring_from_parameters
from shield_ik_core.rings import attached_machine, contact_strokes, next_ring_pose
from shield_ik_core.schema import ParameterError
from shield_ik_core.statics import hold_check

__all__ = ['CylinderState', 'RingBuild', 'BuildSettings', 'build_config', 'default_segments',
           'parse_segments', 'MachinePicture', 'REACHED_TOLERANCE_M', 'BuildConfig']

#: A moving cylinder has reached its target when the stream is this close to it, at rest (the
#: generator rejoins its target exactly; this only absorbs rounding).
REACHED_TOLERANCE_M = 1e-9


class CylinderState(enum.Enum):
    """What one cylinder does in the ring cycle."""

    ENGAGED = 'engaged'          # bears on the current ring k
    RETRACTING = 'retracting'    # released, moving back to clearance_m short of the new face
    RETRACTED = 'retracted'      # released, waiting for its segment
    SEATING = 'seating'          # extending onto its face (the new segment, or ring k on abort)
    SEATED = 'seated'            # bears on the new ring k+1


#: Parameter sections of the next ring and its build.
BUILD_PREFIXES = ('ring.', 'ring_build.', 'thrust.')
#: States of a cylinder that bears on a ring (holds the shield, enters the pose estimate).
BEARING = (CylinderState.ENGAGED, CylinderState.SEATED)


@dataclass(frozen=True)
class BuildSettings:
    """The ring-build parameters (names as the node's, docs/node.md)."""

    segments: tuple              # erection order: tuples of 1-based cylinder numbers
    retract_speed_m_s: float
    approach_speed_m_s: float
    clearance_m: float
    hold_force_n: float
    max_cylinder_force_n: float
    min_engaged: int


@dataclass(frozen=True)
class MachinePicture:
    """The machine as the reports show it (diagnostics 'ring build', machine_markers).

    Attributes
    ----------
    machine : shield_ik_core.Machine
        With every shoe on its own ring (ring points in the current ring's frame).
    number : int
        The current ring (the reference).
    phase : str
        :attr:`RingBuild.phase`.
    states : tuple of str
        Each cylinder's :class:`CylinderState` value.
    segment, segments : int
        Segments released so far in this build, and per ring.
    pose : tuple or None
        ``(P, R)`` of {B} in the current ring, and ``pose_source`` says from what.
    tail_gaps : ndarray or None
        Delta r_i (m) at that pose, cylinder order.
    faces : tuple
        Ring faces to draw: ``(number, rotation, origin, outer_diameter_m)`` in the current
        ring's frame, oldest first (the new ring's face during a build last).
    estimate : str
        What the pose estimate uses and observes.
    min_tail_gap_m : float or None
        The limit (None when disabled).
    """

    machine: object
    number: int
    phase: str
    states: tuple
    segment: int
    segments: int
    pose: object
    pose_source: str
    tail_gaps: object
    faces: tuple
    estimate: str
    min_tail_gap_m: object

    def smallest_gap(self):
        """``(gap m, cylinder 1-based, clock angle deg)`` of the smallest tail gap, or None."""
        gaps = self.tail_gaps
        if gaps is None or not np.all(np.isfinite(gaps)):
            return None
        i = int(np.argmin(gaps))
        return float(gaps[i]), i + 1, float(self.machine.clock_angles_deg[i])


def default_segments(machine, count):
    """The default erection order: ``count`` equal segments, the invert (bottom) first.

    Segment j spans 360/count degrees; with an even count one segment is centred at the
    bottom (the invert, erected first) and the key sits at the top (last). In between the
    erector alternates left and right, bottom to top. Each segment's cylinders are those whose
    clock angle lies in its span.

    Returns
    -------
    tuple of tuple of int
        Per segment, in erection order, the 1-based cylinder numbers behind it.
    """
    span = 360.0 / count
    angles = machine.clock_angles_deg
    # Segment centres from the bottom (180 deg) toward the top, left (+) and right (-) in turn.
    centres = [180.0]
    for step in range(1, count):
        k = (step + 1) // 2
        centres.append(180.0 + (-k if step % 2 else k) * span)
    # Each cylinder behind the segment whose centre is nearest (one on a joint between two
    # goes to the earlier): every cylinder in exactly one segment, whatever the rounding.
    offsets = np.abs((angles[None, :] - np.array(centres)[:, None] + 180.0) % 360.0 - 180.0)
    nearest = np.argmin(np.round(offsets, 9), axis=0)
    segments = [tuple(int(i) + 1 for i in np.flatnonzero(nearest == j)) for j in range(count)]
    return tuple(s for s in segments if s)


def parse_segments(entries, n, name='ring.segment_cylinders'):
    """``['1,2,3', '4,5']`` -> ((1, 2, 3), (4, 5)); a ValueError names the bad entry.

    Every cylinder 1..n must appear exactly once over all segments.
    """
    segments = []
    seen = {}
    for j, entry in enumerate(entries):
        try:
            members = tuple(int(x) for x in str(entry).replace(' ', '').split(',') if x)
        except ValueError:
            raise ValueError(f'{name}[{j}] = {entry!r}: expected comma-separated 1-based '
                             'cylinder numbers, e.g. "1,2,27"') from None
        if not members:
            raise ValueError(f'{name}[{j}] = {entry!r}: expected at least one cylinder')
        for m in members:
            if not 1 <= m <= n:
                raise ValueError(f'{name}[{j}] = {entry!r}: cylinder {m} does not exist '
                                 f'(1..{n})')
            if m in seen:
                raise ValueError(f'{name}[{j}] = {entry!r}: cylinder {m} is named twice '
                                 f'(also in segment {seen[m] + 1})')
            seen[m] = j
        segments.append(members)
    missing = [i for i in range(1, n + 1) if i not in seen]
    if missing:
        raise ValueError(f'{name}: cylinders {_numbers(missing)} are behind no segment '
                         '(every cylinder must be in exactly one)')
    return tuple(segments)


class BuildConfig(NamedTuple):
    """The next ring, the build settings, and the parameter values they come from."""

    ring: object
    settings: BuildSettings
    values: dict


def build_config(values, machine):
    """The next ring and the build settings from flat parameters (missing: defaults).

    Returns a :class:`BuildConfig`; raises ParameterError (or the core's ConfigError) naming
    the parameter.
    """
    def get(name):
        value = values.get(name)
        return MACHINE_PARAMETERS[name].default if value is None else value

    ring = ring_from_parameters(values, machine)
    n = machine.cylinder_count
    entries = values.get('ring.segment_cylinders')
    try:
        segments = parse_segments(entries, n) if entries else \
            default_segments(machine, get('ring.segment_count'))
    except ValueError as exc:
        raise ParameterError('ring.segment_cylinders', str(exc)) from None
    hold = hold_settings_from_parameters(values, machine)
    min_engaged = hold.min_engaged
    largest = max(segments, key=len)
    if n - len(largest) < min_engaged:
        raise ParameterError('ring.segment_cylinders', (
            f'ring.segment_cylinders: releasing the segment of cylinders {_numbers(largest)} '
            f'leaves {n - len(largest)} engaged, ring_build.min_engaged = {min_engaged}'))
    settings = BuildSettings(
        segments, get('ring_build.retract_speed_m_s'), get('ring_build.approach_speed_m_s'),
        get('ring_build.clearance_m'), hold.hold_force_n, hold.max_force_n, min_engaged)
    used = {name: get(name) for name in MACHINE_PARAMETERS
            if name.startswith(BUILD_PREFIXES) and name != 'ring.number'}
    return BuildConfig(ring, settings, used)


def _numbers(indices):
    return ', '.join(str(i) for i in indices)


class RingBuild:
    """The ring cycle of one machine, on the ring ``number`` (the reference frame).

    Parameters
    ----------
    machine : shield_ik_core.Machine
        The plain layout (every shoe on the current ring).
    number : int
        The current ring's number (``ring.number`` at start).
    """

    def __init__(self, machine, number):
        self.machine = machine
        self.number = number
        n = machine.cylinder_count
        self.states = [CylinderState.ENGAGED] * n
        self.on_next = np.zeros(n, dtype=bool)   # bearing on (or bound for) ring k+1
        self.building = False
        self.ring = None              # the new ring's geometry (shield_ik_core.rings.Ring)
        self.settings = None
        self.segment = 0              # next segment of the erection order
        self.released = ()            # 0-based indices of the segment now released
        self.targets = None           # (n,) strokes the stream goes to
        self.held = None              # (n,) strokes at start (ring k)
        self.contact = None           # (n,) strokes at which each shoe touches ring k+1
        self.pose = None              # (P, R) of {B} in {A_k} during the build
        self.speeds = None            # (n,) speed limits of the stream during the build
        self.hold = None              # the last HoldCheck
        self.aborting = False         # an abort with nothing seated: ends when all are back
        self._attached = None         # (key, machine) of the last attachment()
        self.last_event = ''

    # ------------------------------------------------------------------ queries
    @property
    def phase(self):
        """'pushing', 'holding' (between steps), 'retracting', 'retracted', 'seating'."""
        if not self.building:
            return 'pushing'
        states = {self.states[i] for i in self.released} if self.released else set()
        seating = any(s is CylinderState.SEATING for s in self.states)
        if CylinderState.RETRACTING in states:
            return 'retracting'
        if seating:
            return 'seating'
        if CylinderState.RETRACTED in states:
            return 'retracted'
        return 'holding'

    @property
    def bearing(self):
        """(n,) bool: cylinders bearing on a ring (engaged on k or seated on k+1)."""
        return np.array([s in BEARING for s in self.states])

    def attachment(self):
        """The machine with every shoe on its own ring (ring points in {A_k}); the same object
        while the attachment stays (the pose estimate keeps its window)."""
        if not self.on_next.any():
            return self.machine
        key = (self.machine, self.ring, self.on_next.tobytes())
        if self._attached is None or self._attached[0] != key:
            self._attached = (key, attached_machine(self.machine, self.ring, self.on_next))
        return self._attached[1]

    def state_names(self):
        """Each cylinder's state, as text, in cylinder order."""
        return [s.value for s in self.states]

    # ------------------------------------------------------------------ steps
    def start(self, strokes, prior_position, prior_rotation, ring, settings):
        """Begin the build of ring ``number + 1`` with the shield where ``strokes`` put it.

        ``strokes`` (n,) are the published (held) strokes, at rest; the prior supplies the
        DOFs the strokes do not observe (lateral offset, roll). Returns a refusal or None.
        """
        if self.building:
            return (f'ring build of ring {self.number + 1} already started (segment '
                    f'{self.segment} of {len(settings.segments)} released)')
        m = self.machine
        try:
            est = forward(m, strokes, prior_position, prior_rotation)
        except ValueError as exc:
            return f'the shield pose cannot be found from the held strokes: {exc}'
        contact = contact_strokes(m, ring, est.position, est.rotation)
        retract = contact - settings.clearance_m
        short = np.flatnonzero(retract < m.stroke_min)
        if short.size:
            i = int(short[0])
            return (f'the shield has not advanced far enough for ring {self.number + 1}: '
                    f'cylinder {i + 1} would retract to {retract[i]:.4f} m (contact '
                    f'{contact[i]:.4f} m - ring_build.clearance_m {settings.clearance_m:g}), '
                    f'below stroke_min {m.stroke_min[i]:g} m'
                    + (f' (and {short.size - 1} more)' if short.size > 1 else ''))
        over = np.flatnonzero(contact > m.stroke_max)
        if over.size:
            i = int(over[0])
            return (f'cylinder {i + 1} would touch ring {self.number + 1} at {contact[i]:.4f} m, '
                    f'beyond stroke_max {m.stroke_max[i]:g} m')
        self.building, self.ring, self.settings = True, ring, settings
        self.segment, self.released = 0, ()
        self.held = np.array(strokes, dtype=float)
        self.targets = self.held.copy()
        self.contact = contact
        self.pose = (est.position, est.rotation)
        self.speeds = np.broadcast_to(m.limit_bounds.max_speed, (m.cylinder_count,)).copy()
        self.on_next[:] = False
        self.states = [CylinderState.ENGAGED] * m.cylinder_count
        self.last_event = f'ring build of ring {self.number + 1} started'
        return None

    def release_next(self):
        """Retract the cylinders behind the next segment, if the others hold the shield."""
        refusal = self._not_building('release_next')
        if refusal:
            return refusal
        s = self.settings
        if self.released:
            what = self.states[self.released[0]].value
            return (f'segment {self.segment} (cylinders {_numbers(i + 1 for i in self.released)}) '
                    f'is {what}: call segment_placed and let it seat before the next release')
        if any(st is CylinderState.SEATING for st in self.states):
            return 'cylinders are still seating: wait until they are seated'
        if self.segment >= len(s.segments):
            return 'every segment is placed'
        members = [m - 1 for m in s.segments[self.segment]]
        release = set(members)
        staying = [i for i in range(self.machine.cylinder_count)
                   if i not in release and self.states[i] in BEARING]
        if len(staying) < s.min_engaged:
            return (f'releasing segment {self.segment + 1} (cylinders '
                    f'{_numbers(i + 1 for i in members)}) would leave {len(staying)} cylinders '
                    f'engaged, ring_build.min_engaged = {s.min_engaged}')
        released = [i + 1 for i in range(self.machine.cylinder_count) if i not in staying]
        check = hold_check(self.attachment(), self.pose[0], self.pose[1], released,
                           s.hold_force_n, s.max_cylinder_force_n)
        self.hold = check
        if not check.feasible:
            return (f'releasing segment {self.segment + 1} (cylinders '
                    f'{_numbers(i + 1 for i in members)}) refused: {check.reason}')
        self.segment += 1
        self.released = tuple(members)
        for i in members:
            self.states[i] = CylinderState.RETRACTING
            self.targets[i] = self.contact[i] - s.clearance_m
            self.speeds[i] = self._speed(i, s.retract_speed_m_s)
        self.last_event = (f'segment {self.segment} released: cylinders '
                           f'{_numbers(i + 1 for i in members)} retracting')
        return None

    def segment_placed(self):
        """The segment is in place: extend its cylinders onto it."""
        refusal = self._not_building('segment_placed')
        if refusal:
            return refusal
        if not self.released:
            return 'no segment is released: call release_next first'
        moving = [i + 1 for i in self.released if self.states[i] is CylinderState.RETRACTING]
        if moving:
            return (f'segment {self.segment}: cylinders {_numbers(moving)} not yet retracted '
                    '(the segment cannot be in place)')
        for i in self.released:
            self.states[i] = CylinderState.SEATING
            self.on_next[i] = True
            self.targets[i] = self.contact[i]
            self.speeds[i] = self._speed(i, self.settings.approach_speed_m_s)
        self.last_event = (f'segment {self.segment} placed: cylinders '
                           f'{_numbers(i + 1 for i in self.released)} seating on ring '
                           f'{self.number + 1}')
        self.released = ()
        return None

    def abort(self):
        """Extend the released cylinders back onto ring k, which stays the reference.

        Cylinders already seated on placed segments stay there; with none seated the build
        ends, otherwise it stays open (no push against a half-built ring) until the next
        release_next.
        """
        refusal = self._not_building('abort')
        if refusal:
            return refusal
        if not self.released:
            if self.on_next.any():
                return ('nothing released to abort; segments already placed stay (release the '
                        'next segment to go on with the build)')
            self._end()
            self.last_event = f'ring build of ring {self.number + 1} aborted: nothing was released'
            return None
        for i in self.released:
            self.states[i] = CylinderState.SEATING
            self.targets[i] = self.held[i]
            self.speeds[i] = self._speed(i, self.settings.approach_speed_m_s)
        self.last_event = (f'segment {self.segment} aborted: cylinders '
                           f'{_numbers(i + 1 for i in self.released)} back onto ring {self.number}')
        self.segment -= 1
        self.released = ()
        self.aborting = not self.on_next.any()      # nothing seated: the build ends once back
        return None

    def _not_building(self, step):
        if not self.building:
            return f'{step}: no ring build in progress (call ring_build/start first)'
        return None

    def _speed(self, i, limit):
        return min(float(np.broadcast_to(self.machine.limit_bounds.max_speed,
                                         (self.machine.cylinder_count,))[i]), limit)

    # ------------------------------------------------------------------ the tick
    def update(self, strokes, velocities):
        """After a build tick: the stream is at ``strokes`` and ``velocities`` (n,).

        Moves cylinders on to their next state once they rest at their target. Returns
        'changed' when the last segment's cylinders are seated (the caller changes the
        reference, :meth:`change_reference`), 'ended' when an abort has brought every
        released cylinder back with nothing seated, else None.
        """
        if not self.building:
            return None
        for i, state in enumerate(self.states):
            if state not in (CylinderState.RETRACTING, CylinderState.SEATING):
                continue
            if abs(strokes[i] - self.targets[i]) > REACHED_TOLERANCE_M or velocities[i] != 0.0:
                continue
            if state is CylinderState.RETRACTING:
                self.states[i] = CylinderState.RETRACTED
            elif self.on_next[i]:
                self.states[i] = CylinderState.SEATED
            else:
                self.states[i] = CylinderState.ENGAGED
        if any(s not in BEARING for s in self.states):
            return None
        if self.on_next.all():
            return 'changed'
        if self.aborting and not self.on_next.any():
            self._end()
            return 'ended'
        return None

    def change_reference(self):
        """Every shoe bears on ring k+1: it becomes the reference. Returns the new ring's
        frame in the old one's, ``(origin (3,), rotation (3, 3))``, and the shield pose in it."""
        origin, rotation = self.ring.transform()
        pose = next_ring_pose(self.ring, *self.pose)
        self.number += 1
        self._end()
        self.last_event = f'reference changed to ring {self.number}'
        return origin, rotation, pose

    def _end(self):
        n = self.machine.cylinder_count
        self.building = self.aborting = False
        self.states = [CylinderState.ENGAGED] * n
        self.on_next[:] = False
        self.released = ()
        self.targets = self.contact = self.held = self.speeds = None
