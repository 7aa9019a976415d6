"""The guidance inputs: validation with a rejection reason, the held target, its expiry.

Plain numbers in, no messages: the node converts each message into the arguments of
:meth:`GuidanceInputs.on_pose`, :meth:`~GuidanceInputs.on_twist` or
:meth:`~GuidanceInputs.on_accel`. A rejected input changes nothing but the counters; the last
valid target stays in force (docs/node.md, bad input). No rclpy.
"""

from dataclasses import dataclass
import math

import numpy as np
from shield_ik_core import (matrix_from_quaternion, QuaternionError, ring_from_shield, Target,
                            twist_from_poses)

__all__ = ['GuidanceInputs', 'HeldPose', 'RingFrames', 'HeldVectors', 'Rejection', 'REJECT_REASONS', 'TOPICS']

#: Why a target input is refused, each counted separately (docs/node.md lists them).
REJECT_REASONS = ('non_finite', 'out_of_bounds', 'bad_quaternion', 'wrong_frame_id',
                  'zero_stamp', 'future_stamp', 'older_than_held', 'too_old', 'internal_error')
TOPICS = ('target_pose', 'target_twist', 'target_accel')
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


@dataclass(frozen=True)
class Rejection:
    """One refused input: its topic, the reason (one of REJECT_REASONS) and the values."""

    topic: str
    reason: str
    detail: str

    def __str__(self):
        return f'{self.topic}: {self.reason}: {self.detail}'


@dataclass(frozen=True)
class HeldPose:
    """The last valid target_pose: stamp (ns), position (3,) m and rotation (3, 3), in {A}.

    ``frame`` is the rotation from the frame the pose was given in (``ring_<N>``, or ``ring``
    before a change of reference) into the current ring's, or None when it was the current
    ring's: target_twist and target_accel are taken in the pose's frame and rotated with it.
    """

    stamp_ns: int
    position: np.ndarray
    rotation: np.ndarray
    receive_ns: int
    frame: np.ndarray = None


class RingFrames:
    """The rings the node knows: each one's frame in the current ring's, exact.

    Ring ``number`` is the current one (frame id ``ring``, or ``ring_<number>``); each change
    of reference (:meth:`advance`) adds the next ring. ``lookup(frame_id, stamp_ns)`` gives the
    transform ``(rotation, origin)`` of a known frame into the current ring (None for the
    current ring itself), or raises KeyError: a ``ring`` pose stamped before the last change
    meant the ring that was current then.
    """

    def __init__(self, base_frame_id, number):
        self.base = base_frame_id
        self.number = number
        self.change_ns = None               # when the current ring became the reference
        self._in_current = {number: None}   # N -> (R, p) of ring N in the current ring

    def known(self):
        """The frame ids accepted, as text for a refusal."""
        numbers = sorted(self._in_current)
        span = (f'{self.base}_{numbers[0]}' if len(numbers) == 1
                else f'{self.base}_{numbers[0]} .. {self.base}_{numbers[-1]}')
        return f'{self.base!r} (ring {self.number}) or {span}'

    def lookup(self, frame_id, stamp_ns):
        """``(R, p)`` of ``frame_id`` in the current ring, None for the current ring."""
        if not isinstance(frame_id, str):
            raise TypeError(f'frame_id must be a str, got {type(frame_id).__name__}')
        if frame_id == self.base:
            if self.change_ns is not None and stamp_ns < self.change_ns:
                return self._in_current[self.number - 1]
            return None
        prefix = self.base + '_'
        if not frame_id.startswith(prefix) or not frame_id[len(prefix):].isdigit():
            raise KeyError(frame_id)
        return self._in_current[int(frame_id[len(prefix):])]

    def faces(self, count):
        """The last ``count`` known rings, ``(number, (R, p))`` in the current ring's frame."""
        eye = (np.eye(3), np.zeros(3))
        numbers = sorted(self._in_current)[-count:]
        return [(k, self._in_current[k] or eye) for k in numbers]

    def advance(self, origin, rotation, change_ns):
        """Ring ``number + 1`` (frame ``origin``, ``rotation`` in the current) becomes the
        reference."""
        rt = rotation.T
        self._in_current = {k: (rt, -rt @ origin) if t is None else
                            (rt @ t[0], rt @ (t[1] - origin))
                            for k, t in self._in_current.items()}
        self.number += 1
        self._in_current[self.number] = None
        self.change_ns = change_ns


@dataclass(frozen=True)
class HeldVectors:
    """The last valid twist (v, omega) or accel (a, alpha), as received, with receive time."""

    linear: np.ndarray
    angular: np.ndarray
    receive_ns: int


def _numbers(values):
    return ', '.join(f'{x:.6g}' for x in values)


class GuidanceInputs:
    """Validates and holds target_pose, target_twist and target_accel; assembles the Target.

    ``target`` is the ring-frame :class:`~shield_ik_core.Target` of the held inputs (None before
    the first valid pose) and ``target_stamp_ns`` its pose's stamp. Call :meth:`expire` when a
    tick passes ``expiry_ns``: a twist or accel not refreshed within ``input_timeout_s`` counts
    as zero from then on.
    """

    def __init__(self, settings):
        self._settings = settings
        self.pose = None
        self.twist = None
        self.accel = None
        self.derived_twist = None        # (v, omega) from the last two poses
        self.twist_receive_ns = None     # of the last valid one, kept after it expires
        self.accel_receive_ns = None
        self.target = None
        self.target_stamp_ns = 0
        self.expiry_ns = None
        self.received = dict.fromkeys(TOPICS, 0)
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.last_rejection = None
        self.frames = RingFrames(settings.ring_frame_id, 1)

    @property
    def settings(self):
        """The NodeSettings in force; assigning new ones re-assembles the target."""
        return self._settings

    @settings.setter
    def settings(self, settings):
        old = self._settings
        self._settings = settings
        self.frames.base = settings.ring_frame_id
        if (old.twist_in_shield, old.derive_twist_from_poses, old.timeout_ns) != \
                (settings.twist_in_shield, settings.derive_twist_from_poses, settings.timeout_ns):
            self._rebuild()

    @property
    def rejected_total(self):
        """All rejections so far."""
        return sum(self.rejected.values())

    # ------------------------------------------------------------------ handlers
    def on_pose(self, frame_id, stamp_ns, position, quaternion, now_ns):
        """A target_pose: position (x, y, z) m, quaternion (x, y, z, w), header stamp in ns.

        Returns None if it is held, else the :class:`Rejection`.
        """
        self.received['target_pose'] += 1
        try:
            return self._on_pose(frame_id, stamp_ns, position, quaternion, now_ns)
        except Exception as exc:  # noqa: BLE001 - a bug must not take the node down
            return self._reject('internal_error', 'target_pose', f'{type(exc).__name__}: {exc}')

    def on_twist(self, values, now_ns):
        """A target_twist (vx, vy, vz, wx, wy, wz) in ``twist_frame``; None or the Rejection."""
        self.received['target_twist'] += 1
        try:
            held = self._vectors(values, 'target_twist', now_ns,
                                 self._settings.max_target_speed_m_s,
                                 self._settings.max_target_angular_speed_rad_s, 'm/s', 'rad/s')
            if isinstance(held, Rejection):
                return held
            self.twist, self.twist_receive_ns = held, now_ns
            self._rebuild()
            return None
        except Exception as exc:  # noqa: BLE001
            return self._reject('internal_error', 'target_twist', f'{type(exc).__name__}: {exc}')

    def on_accel(self, values, now_ns):
        """A target_accel (ax, ay, az, bx, by, bz) in ``twist_frame``; None or the Rejection."""
        self.received['target_accel'] += 1
        try:
            held = self._vectors(values, 'target_accel', now_ns,
                                 self._settings.max_target_accel_m_s2,
                                 self._settings.max_target_angular_accel_rad_s2,
                                 'm/s^2', 'rad/s^2')
            if isinstance(held, Rejection):
                return held
            self.accel, self.accel_receive_ns = held, now_ns
            self._rebuild()
            return None
        except Exception as exc:  # noqa: BLE001
            return self._reject('internal_error', 'target_accel', f'{type(exc).__name__}: {exc}')

    def expire(self, now_ns):
        """Drop a twist or accel older than input_timeout_s; returns the topics dropped."""
        timeout = self._settings.timeout_ns
        dropped = []
        if self.twist is not None and now_ns > self.twist.receive_ns + timeout:
            self.twist = None
            dropped.append('target_twist')
        if self.accel is not None and now_ns > self.accel.receive_ns + timeout:
            self.accel = None
            dropped.append('target_accel')
        self._rebuild()
        return dropped

    # ------------------------------------------------------------------ internals
    def _reject(self, reason, topic, detail):
        self.rejected[reason] += 1
        self.last_rejection = Rejection(topic, reason, detail)
        return self.last_rejection

    def _on_pose(self, frame_id, stamp_ns, position, quaternion, now_ns):
        s = self._settings
        if len(position) != 3 or len(quaternion) != 4:
            # A caller's bug (internal_error), which would otherwise be held and fail every tick.
            raise ValueError(f'position needs 3 values and orientation 4, got {len(position)} '
                             f'and {len(quaternion)}')
        frame = None
        if frame_id != s.ring_frame_id or self.frames.change_ns is not None:
            try:
                frame = self.frames.lookup(frame_id, stamp_ns)
            except KeyError:
                shown = frame_id if len(frame_id) <= 40 else frame_id[:40] + '...'
                return self._reject('wrong_frame_id', 'target_pose',
                                    f'frame_id {shown!r}, expected {self.frames.known()}')
        if not all(map(math.isfinite, position)) or not all(map(math.isfinite, quaternion)):
            return self._reject('non_finite', 'target_pose',
                                f'position [{_numbers(position)}], '
                                f'orientation [{_numbers(quaternion)}]')
        if frame is not None:
            # Exactly into the current ring: P = R_f P_N + p_f (the rings are fixed frames).
            position = tuple(frame[0] @ np.asarray(position, dtype=float) + frame[1])
        distance = math.hypot(*position)
        if distance > s.max_target_distance_m:
            return self._reject('out_of_bounds', 'target_pose',
                                f'position [{_numbers(position)}] is {distance:.6g} m from the '
                                f'ring origin (max_target_distance_m {s.max_target_distance_m:g})')
        try:
            rotation = matrix_from_quaternion(quaternion, s.quaternion_tolerance)
        except QuaternionError as exc:
            return self._reject('bad_quaternion', 'target_pose', str(exc))
        if frame is not None:
            rotation = frame[0] @ rotation
        if stamp_ns == 0:
            return self._reject('zero_stamp', 'target_pose',
                                'header.stamp is 0 (the publisher did not stamp the message)')
        if stamp_ns - now_ns > s.max_future_ns:
            return self._reject('future_stamp', 'target_pose',
                                f'stamp {(stamp_ns - now_ns) * 1e-9:.3f} s ahead of the node '
                                f'clock (max_future_stamp_s {s.max_future_stamp_s:g})')
        if now_ns - stamp_ns > s.timeout_ns:
            return self._reject('too_old', 'target_pose',
                                f'stamp {(now_ns - stamp_ns) * 1e-9:.3f} s old (input_timeout_s '
                                f'{s.input_timeout_s:g})')
        held = self.pose
        if held is not None and stamp_ns < held.stamp_ns:
            return self._reject('older_than_held', 'target_pose',
                                f'stamp {(held.stamp_ns - stamp_ns) * 1e-9:.6f} s older than the '
                                'held target')
        position = np.array(position, dtype=float)
        if held is None or not s.derive_twist_from_poses:
            self.derived_twist = None     # only derived while asked for: a pose costs less
        elif stamp_ns > held.stamp_ns:
            self.derived_twist = twist_from_poses(held.position, held.rotation, position,
                                                  rotation, (stamp_ns - held.stamp_ns) * 1e-9)
        self.pose = HeldPose(stamp_ns, position, rotation, now_ns,
                             None if frame is None else frame[0])
        self._rebuild()
        return None

    def change_reference(self, origin, rotation, change_ns):
        """The next ring (frame ``origin``, ``rotation`` in the current ring's) becomes the
        reference at ``change_ns``: the held pose is re-expressed in it exactly, and a
        ``ring`` pose stamped before the change still means the old ring."""
        self.frames.advance(origin, rotation, change_ns)
        pose = self.pose
        if pose is not None:
            rt = rotation.T
            frame = rt if pose.frame is None else rt @ pose.frame
            self.pose = HeldPose(pose.stamp_ns, rt @ (pose.position - origin), rt @ pose.rotation,
                                 pose.receive_ns, frame)
        self.derived_twist = None
        self._rebuild()

    def _vectors(self, values, topic, now_ns, max_linear, max_angular, linear_unit,
                 angular_unit):
        if len(values) != 6:
            raise ValueError(f'{topic} needs 6 values, got {len(values)}')
        if not all(map(math.isfinite, values)):
            return self._reject('non_finite', topic, f'[{_numbers(values)}]')
        linear, angular = math.hypot(*values[:3]), math.hypot(*values[3:])
        if linear > max_linear or angular > max_angular:
            return self._reject('out_of_bounds', topic,
                                f'[{_numbers(values)}]: |linear| {linear:.6g} {linear_unit} '
                                f'(max {max_linear:g}), |angular| {angular:.6g} {angular_unit} '
                                f'(max {max_angular:g})')
        return HeldVectors(np.array(values[:3], dtype=float), np.array(values[3:], dtype=float),
                           now_ns)

    def _rebuild(self):
        """Combine the held pose, twist and accel into one ring-frame Target."""
        pose = self.pose
        if pose is None:
            self.target, self.expiry_ns = None, None
            return
        s = self._settings
        v = w = a = alpha = _ZERO3
        expiry = []
        if not s.derive_twist_from_poses and self.twist is not None:
            v, w = self.twist.linear, self.twist.angular
            expiry.append(self.twist.receive_ns + s.timeout_ns)
        if self.accel is not None:
            a, alpha = self.accel.linear, self.accel.angular
            expiry.append(self.accel.receive_ns + s.timeout_ns)
        if s.twist_in_shield:
            # Body-frame ({B}) vectors expressed in {A} with the held attitude.
            v, w, a, alpha = (ring_from_shield(pose.rotation, x) for x in (v, w, a, alpha))
        elif pose.frame is not None:
            # Given in the pose's ring frame: rotated with it into the current ring.
            v, w, a, alpha = (pose.frame @ x for x in (v, w, a, alpha))
        if s.derive_twist_from_poses and self.derived_twist is not None:
            # Differences of ring-frame poses: already in {A}, whatever twist_frame says.
            v, w = self.derived_twist
        self.expiry_ns = min(expiry) if expiry else None
        self.target = Target(pose.position, pose.rotation, v, w, a, alpha)
        self.target_stamp_ns = pose.stamp_ns
