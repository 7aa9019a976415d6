"""fake_guidance's ring-cycle mode without ROS: pushes of one ring along the curve, rests between.

A drive alternates pushes and ring builds (docs/ring_build.md). :class:`RingPush` is one push:
the rigid motion that carries a shield pose relative to ring k to the same pose relative to ring
k+1, whose frame {A_k+1} in {A_k} is ``(origin, rotation)`` (:func:`ring_step`). For a ring
step the origin (w, 0, 0) is perpendicular to the rotation axis (in the face plane), so the
motion is a rotation by the ring's angle about an axis through a fixed point C (the centre of the
curve the tapered rings make; a translation for parallel rings): the shield turns as it
advances, at a constant rate per metre, and its pose relative to each new ring is the one it
had relative to the old. Along the path the advance follows a smooth speed profile
(:func:`speed_profile`: no acceleration step).

:class:`RingCycle` runs the cycle: rest, push, wait for the build, and on ``ring_transforms``
re-express the pose in the new ring (P' = R^T (P - o), R' = R^T R) and push again from there.
Its targets are in the frame ``ring_<N>`` of the ring it knows to be current, so that the node
converts them exactly even while the change of reference is on its way. No rclpy.
"""

from dataclasses import dataclass
import math

import numpy as np
from shield_ik_core import rotation_exp, rotation_log, Target

__all__ = ['ring_step', 'speed_profile', 'RingPush', 'RingCycle', 'CyclePhase']


def ring_step(width_m, taper_m=0.0, widest_angle_deg=0.0, outer_diameter_m=6.2):
    """Ring k+1's frame {A_k+1} in ring k's {A_k} (the ring geometry of docs/ring_build.md).

    Origin (w, 0, 0); rotation by -atan(t / D_r) about x × r(beta_w) = (0, -cos beta_w,
    sin beta_w), r(beta) = (0, sin beta, cos beta): the new face is w + t/2 ahead at the widest
    side, w - t/2 at the narrowest.

    Parameters
    ----------
    width_m : float
        w, the ring's mean width (m), > 0.
    taper_m : float
        t, widest minus narrowest width at the outer diameter (m), >= 0.
    widest_angle_deg : float
        beta_w, clock angle of the widest side (deg; 90 = left, 270 = right looking forward).
    outer_diameter_m : float
        D_r (m), > 0.

    Returns
    -------
    origin : numpy.ndarray, shape (3,)
    rotation : numpy.ndarray, shape (3, 3)

    Raises
    ------
    ValueError
        Naming the value that is out of range.
    """
    for name, value, ok in (('width_m', width_m, width_m > 0), ('taper_m', taper_m, taper_m >= 0),
                            ('outer_diameter_m', outer_diameter_m, outer_diameter_m > 0)):
        if not (math.isfinite(value) and ok):
            raise ValueError(f'ring {name} = {value}: expected a finite '
                             f'{"non-negative" if name == "taper_m" else "positive"} length')
    beta = math.radians(widest_angle_deg)
    axis = np.array([0.0, -math.cos(beta), math.sin(beta)])
    rotation = rotation_exp(axis * -math.atan(taper_m / outer_diameter_m))
    return np.array([float(width_m), 0.0, 0.0]), rotation


def speed_profile(t, distance, speed, accel):
    """Rest-to-rest motion over ``distance``: (s, ds/dt, d2s/dt2) at time ``t``.

    The speed ramps up to ``speed`` (less when the distance is too short) along a cycloid,
    v = v_p (u - sin(2 pi u) / (2 pi)), u = t / T, so that the acceleration rises from 0 to
    ``accel`` and back (a = (v_p / T)(1 - cos(2 pi u)), T = 2 v_p / accel) without a step; it
    cruises, then ramps down the same way to rest at ``distance``. A stream of setpoints
    follows that exactly (an acceleration step would not be trackable within a tick). Before
    0: at 0; after the end: at ``distance``, at rest.
    """
    if distance <= 0.0:
        return 0.0, 0.0, 0.0
    peak = min(speed, math.sqrt(0.5 * distance * accel))
    ramp = 2.0 * peak / accel                # each ramp's time; it covers peak * ramp / 2
    cruise = (distance - peak * ramp) / peak
    end = 2.0 * ramp + cruise
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= end:
        return float(distance), 0.0, 0.0
    if t > ramp + cruise:                    # the ramp down: the ramp up mirrored
        s, v, a = _ramp(end - t, peak, ramp)
        return distance - s, v, -a
    if t < ramp:
        return _ramp(t, peak, ramp)
    return 0.5 * peak * ramp + peak * (t - ramp), peak, 0.0


def _ramp(t, peak, ramp):
    """(s, v, a) at ``t`` into a cycloidal ramp from rest to ``peak`` over ``ramp`` s."""
    w = 2.0 * math.pi / ramp
    u = t / ramp
    s = peak * ramp * (0.5 * u * u + (math.cos(w * t) - 1.0) / (2.0 * math.pi) ** 2)
    return s, peak * (u - math.sin(w * t) / (2.0 * math.pi)), peak / ramp * (1 - math.cos(w * t))


def _profile_duration(distance, speed, accel):
    if distance <= 0.0:
        return 0.0
    peak = min(speed, math.sqrt(0.5 * distance * accel))
    ramp = 2.0 * peak / accel
    return 2.0 * ramp + (distance - peak * ramp) / peak


@dataclass(frozen=True)
class RingPush:
    """One push: the rigid motion from a pose relative to ring k to that pose relative to k+1.

    Parameters
    ----------
    origin, rotation : array_like, shapes (3,), (3, 3)
        {A_k+1} in {A_k} (:func:`ring_step`); the origin must be perpendicular to the rotation
        axis, as for every ring step.
    speed_m_s, accel_m_s2 : float
        Peak speed and acceleration of the advance along the path (the speed of a point on
        the curve through the ring origins), m/s and m/s^2.
    """

    origin: np.ndarray
    rotation: np.ndarray
    speed_m_s: float
    accel_m_s2: float

    def __post_init__(self):
        o = np.asarray(self.origin, dtype=float)
        r = np.asarray(self.rotation, dtype=float)
        if not (self.speed_m_s > 0 and self.accel_m_s2 > 0):
            raise ValueError(f'push speed {self.speed_m_s} m/s, acceleration '
                             f'{self.accel_m_s2} m/s^2: expected positive values')
        vector = rotation_log(r)
        angle = float(np.linalg.norm(vector))
        axis = vector / angle if angle > 0.0 else np.array([0.0, 0.0, 1.0])
        if angle > 0.0 and abs(axis @ o) > 1e-9 * max(1.0, float(np.linalg.norm(o))):
            raise ValueError(f'ring step origin {o.tolist()} is not perpendicular to its '
                             f'rotation axis {axis.tolist()}: not a ring step')
        object.__setattr__(self, 'origin', o)
        object.__setattr__(self, 'rotation', r)
        object.__setattr__(self, '_axis', axis)
        object.__setattr__(self, '_angle', angle)

    @property
    def length_m(self):
        """Path length of the advance: the arc through the two ring origins, m."""
        w, a = float(np.linalg.norm(self.origin)), self._angle
        return w if a == 0.0 else w * (a / 2.0) / math.sin(a / 2.0)

    @property
    def duration_s(self):
        """Time of the push from rest to rest, s."""
        return _profile_duration(self.length_m, self.speed_m_s, self.accel_m_s2)

    def _coefficients(self, fraction):
        """(c_o, c_uo, a k) with P = R_u(phi) P0 + c_o o + c_uo (u x o), phi = fraction angle.

        The centre of the turn is C = o / 2 + k (u x o), k = 1 / (2 tan(angle / 2)); the
        coefficients are (I - R_u(phi)) C in the basis (o, u x o), finite as the angle goes to
        0 (then P = P0 + fraction o).
        """
        a = self._angle
        phi = fraction * a
        if a < 1e-12:
            return fraction, 0.5 * (fraction * fraction - fraction) * a, 1.0 - a * a / 12.0
        k = 0.5 / math.tan(a / 2.0)
        one_minus_cos = 2.0 * math.sin(phi / 2.0) ** 2
        return (0.5 * one_minus_cos + k * math.sin(phi), -0.5 * math.sin(phi) + k * one_minus_cos,
                a * k)

    def target(self, position, rotation, t):
        """The shield at ``t`` s into the push that starts (at rest) at ``position, rotation``.

        Parameters
        ----------
        position : array_like, shape (3,)
            P0, the shield origin relative to ring k at the start (m).
        rotation : array_like, shape (3, 3)
            R0, the shield's attitude relative to ring k at the start.
        t : float
            Time since the start of the push, s (before 0: the start; after the end: the end).

        Returns
        -------
        shield_ik_core.Target
            Pose, twist and acceleration in {A_k}, all consistent (v = dP/dt, omega the angular
            velocity of R in {A_k}); at the end the pose is the start pose relative to ring
            k+1: P = R_r P0 + o, R = R_r R0.
        """
        p0 = np.asarray(position, dtype=float)
        r0 = np.asarray(rotation, dtype=float)
        length = self.length_m
        s, ds, dds = speed_profile(t, length, self.speed_m_s, self.accel_m_s2)
        fraction = s / length
        rate, rate_dot = ds / length, dds / length          # d fraction / dt and its derivative
        u, o, a = self._axis, self.origin, self._angle
        uo = np.cross(u, o)
        # Exactly the ring step at the end.
        turn = self.rotation if fraction >= 1.0 else rotation_exp(u * (fraction * a))
        c_o, c_uo, ak = self._coefficients(fraction)
        p = turn @ p0 + c_o * o + c_uo * uo
        # v = dphi/dt u x (P - C) = rate g, g = a u x P - (a / 2) u x o + a k o.
        g = a * np.cross(u, p) - 0.5 * a * uo + ak * o
        v = rate * g
        w = rate * a * u
        acc = rate_dot * g + rate * a * np.cross(u, v)
        return Target(p, turn @ r0, v, w, acc, rate_dot * a * u)


class CyclePhase:
    """What the guidance does in the ring cycle (text values, logged)."""

    RESTING = 'resting'        # at rest before a push (the node starts on the pose)
    PUSHING = 'pushing'
    WAITING = 'waiting'        # at rest after a push: the ring build
    DONE = 'done'              # every push made and its ring built


class RingCycle:
    """The guidance of a drive: rest, push one ring, wait for the ring build, and again.

    Parameters
    ----------
    position, rotation : array_like, shapes (3,), (3, 3)
        The shield's pose relative to the first ring at the start (at rest).
    push : RingPush
        The push (the ring geometry it follows, its speed).
    ring_number : int
        The number of the first ring, as the node's ``ring.number``.
    cycles : int
        Pushes to make (each followed by its build); 0 = no end.
    pause_s : float
        Rest before each push, s (the first: the node starts on the resting pose).
    """

    def __init__(self, position, rotation, push, ring_number=1, cycles=0, pause_s=1.0):
        if cycles < 0 or pause_s < 0:
            raise ValueError(f'cycles = {cycles}, pause_s = {pause_s}: expected values >= 0')
        self.push = push
        self.number = int(ring_number)
        self.cycles = int(cycles)
        self.pause_s = float(pause_s)
        self.pushes = 0                   # pushes finished
        self.phase = CyclePhase.RESTING
        self._base = (np.asarray(position, dtype=float), np.asarray(rotation, dtype=float))
        # The current push's frame in the current ring's (changes at a change of reference).
        self._frame = (np.eye(3), np.zeros(3))
        self._push_at = None              # clock time the current push starts, s

    def frame_id(self, base='ring'):
        """The frame the targets are in: ``<base>_<N>`` of the current ring N."""
        return f'{base}_{self.number}'

    def begin(self, now_s):
        """Start the cycle: rest ``pause_s``, then the first push."""
        if self._push_at is None:
            self._push_at = now_s + self.pause_s

    def sample(self, now_s):
        """The target at ``now_s`` in the current ring (:class:`~shield_ik_core.Target`).

        Moves the phase on (resting -> pushing -> waiting) as time passes; returns the target
        and an event text when the phase changed, else None.
        """
        event = None
        if self._push_at is None:
            self.begin(now_s)
        t = now_s - self._push_at
        if self.phase == CyclePhase.RESTING and t >= 0.0:
            self.phase = CyclePhase.PUSHING
            event = (f'push {self.pushes + 1} from ring {self.number}: '
                     f'{self.push.length_m:.3f} m in {self.push.duration_s:.2f} s')
        if self.phase == CyclePhase.PUSHING and t >= self.push.duration_s:
            self.phase = CyclePhase.WAITING
            self.pushes += 1
            event = f'push {self.pushes} done: waiting for the build of ring {self.number + 1}'
        if self.phase == CyclePhase.PUSHING:
            target = self.push.target(*self._base, t)
        elif self.phase == CyclePhase.WAITING:
            target = self.push.target(*self._base, math.inf)      # the push's end
        else:
            target = self.push.target(*self._base, 0.0)           # at rest on the base pose
        return self._in_current(target), event

    def _in_current(self, target):
        rf, pf = self._frame
        return Target(rf @ target.position + pf, rf @ target.rotation, rf @ target.velocity,
                      rf @ target.angular_velocity, rf @ target.acceleration,
                      rf @ target.angular_acceleration)

    def on_ring_transform(self, parent, child, origin, rotation, now_s):
        """A ``ring_transforms`` message: ring ``child``'s frame (origin, rotation) in
        ``parent``'s (ring numbers). Returns an event text, or None when it is not news.

        A change from the current ring re-expresses everything in the new ring; after a push
        (the build done) the next push starts from there after ``pause_s``, or the cycle ends.
        Older changes (a transient-local history) are ignored; a gap (a change missed) raises
        ValueError, since the pose cannot be followed across it.
        """
        if child <= self.number:
            return None
        if parent != self.number:
            raise ValueError(f'ring_transforms ring_{parent} -> ring_{child}, but the guidance '
                             f'is on ring {self.number}: a change of reference was missed')
        r = np.asarray(rotation, dtype=float)
        o = np.asarray(origin, dtype=float)
        rf, pf = self._frame
        # P' = R^T (P - o), R' = R^T R: the push frame composed into the new ring.
        self._frame = (r.T @ rf, r.T @ (pf - o))
        self.number = child
        if self.phase != CyclePhase.WAITING:
            return f'reference changed to ring {child} during {self.phase}: pose re-expressed'
        end = self._in_current(self.push.target(*self._base, math.inf))
        self._base = (end.position, end.rotation)
        self._frame = (np.eye(3), np.zeros(3))
        if self.cycles and self.pushes >= self.cycles:
            self.phase = CyclePhase.DONE
            return f'ring {child} built: {self.pushes} ring cycles done'
        self.phase = CyclePhase.RESTING
        self._push_at = now_s + self.pause_s
        p = end.position
        return (f'ring {child} built: pose re-expressed in it (P = {p[0]:.4f}, {p[1]:.4f}, '
                f'{p[2]:.4f} m), next push in {self.pause_s:g} s')
