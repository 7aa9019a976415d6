"""The ROS-free logic of ``shield_steering``: guidance fixes in, IK targets out.

Plain numbers in, no messages (as controller.py is for shield_ik_node): the node converts
``guidance_pose``, ``ring_transforms`` and ``estimated_pose`` into the arguments of
:meth:`SteeringController.on_guidance`, :meth:`~SteeringController.on_ring_transform` and
:meth:`~SteeringController.on_estimated_pose`, and publishes what
:meth:`~SteeringController.step` returns. Every accepted fix replans the correction curve
(:func:`shield_ik_core.steering.plan_correction`, the running plan as ``previous``); the targets
are the shield on that curve at the advance speed, in the current ring's frame. When guidance
is older than ``steering.guidance_timeout_s`` nothing is returned: the IK node's staleness
rules then hold the machine (docs/steering_node.md). No rclpy.
"""

from dataclasses import dataclass
import re

import numpy as np
from shield_ik_core import matrix_from_quaternion, rotation_exp, rotation_log, Target
from shield_ik_core.alignment import (DEFAULT_FRONT_LENGTH_M, DEFAULT_TAIL_LENGTH_M,
                                      shield_deviation)
from shield_ik_core.machine import ConfigError
from shield_ik_core.schema import ParameterSpec
from shield_ik_core.steering import (plan_correction, SteeringError,
                                     SteeringSettings)

from .inputs import Rejection

__all__ = ['NODE_STEERING_PARAMETERS', 'pose7', 'Deviations', 'SteeringController', 'ring_pose_from',
           'REFUSAL_REASONS', 'DEVIATION_LABELS']

#: The node's own parameters besides ``steering.*`` of the planner (STEERING_PARAMETERS).
NODE_STEERING_PARAMETERS = {
    'steering.frame_id': ParameterSpec('tunnel', 'header.frame_id guidance_pose must carry'),
    'steering.guidance_timeout_s': ParameterSpec(
        2.0, 'guidance older than this (s) publishes no targets: the IK node holds', 1e-3, 1e6),
    'steering.first_ring_pose': ParameterSpec(
        None, 'the first ring frame {A} in tunnel: x y z qx qy qz qw (survey); unset = '
        're-measured from guidance and estimated_pose', array='double_array'),
    'steering.first_ring_number': ParameterSpec(
        1, "number N of the first ring (frame 'ring_<N>'; the IK node's ring.number)", 0, 10**9),
    'steering.remeasure_window_s': ParameterSpec(
        0.2, 'largest stamp difference (s) between a guidance fix and estimated_pose that '
        're-measures the ring pose', 0.0, 10.0),
    'steering.horizon_rings': ParameterSpec(20, 'ring widths planned ahead', 1, 1000),
    'steering.fix_gain': ParameterSpec(
        0.3, 'weight of a guidance fix against the running plan when replanning: the plan '
        'restarts at plan + gain x (fix - plan) in offsets and attitude (1 = from the fix '
        'alone; less filters the fixes\' noise and the machine\'s lag behind its targets)',
        0.01, 1.0),
    'steering.push_end_x_m': ParameterSpec(
        0.0, "x of B in the current ring's frame where each push ends (m): the target rests "
        'there until the change of reference to the next ring (the ring build); 0 = no end',
        0.0, 100.0),
}

#: Why a guidance fix is refused (the Rejection's reason).
REFUSAL_REASONS = ('wrong_frame_id', 'non_finite', 'bad_quaternion', 'guidance_jump',
                   'deviation', 'plan')
#: The labels of ``steering/deviations`` (Float64MultiArray layout), in order.
DEVIATION_LABELS = ('front_chainage', 'front_h', 'front_v', 'rear_h', 'rear_v', 'trend_h',
                    'trend_v')

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(8)
_RING = re.compile(r'^(?P<base>.+)_(?P<n>\d+)$')


@dataclass(frozen=True)
class Deviations:
    """The latest fix's deviation, as a guidance display shows it (m, mm/m)."""

    front_chainage: float
    front_h: float
    front_v: float
    rear_h: float
    rear_v: float
    trend_h: float
    trend_v: float

    def as_list(self):
        """The values in :data:`DEVIATION_LABELS` order."""
        return [getattr(self, name) for name in DEVIATION_LABELS]


def ring_pose_from(shield_in_tunnel, shield_in_ring):
    """T_tunnel_ring = T_tunnel_shield T_ring_shield^-1 (DESIGN, the tunnel frame).

    Parameters
    ----------
    shield_in_tunnel, shield_in_ring : tuple
        ``(position (3,), rotation (3, 3))`` of {B}.

    Returns
    -------
    origin : ndarray, shape (3,)
    rotation : ndarray, shape (3, 3)
    """
    p_t, r_t = shield_in_tunnel
    p_r, r_r = shield_in_ring
    rotation = r_t @ r_r.T
    return np.asarray(p_t, float) - rotation @ np.asarray(p_r, float), rotation


def pose7(values, name):
    """``(origin, rotation)`` of a 7-number pose parameter; ConfigError naming ``name``."""
    v = np.asarray(values, dtype=float)
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise ConfigError(name, list(values), '7 finite numbers: x y z qx qy qz qw')
    norm = float(np.linalg.norm(v[3:]))
    if abs(norm - 1.0) > 1e-6:
        raise ConfigError(name, list(values), f'a unit quaternion (norm {norm:.6g})')
    return v[:3].copy(), matrix_from_quaternion(v[3:] / norm)


class SteeringController:
    """Correction curve and ring frames of one drive; targets for shield_ik_node.

    Parameters
    ----------
    alignment : Alignment
        The DTA (:func:`shield_ik_core.alignment.load_alignment`).
    params : dict
        ``steering.*`` values (STEERING_PARAMETERS and NODE_STEERING_PARAMETERS; missing ones
        take their defaults) and optionally ``ring.width_m``.
    front_length_m, tail_length_m : float
        The shield's reference points for the deviations (``geometry.*``).

    Raises
    ------
    ConfigError
        A bad or unknown ``steering.*`` value, named.
    """

    def __init__(self, alignment, params=None, front_length_m=DEFAULT_FRONT_LENGTH_M,
                 tail_length_m=DEFAULT_TAIL_LENGTH_M):
        params = dict(params or {})
        own = {}
        for name, spec in NODE_STEERING_PARAMETERS.items():
            value = params.pop(name, None)
            own[name] = spec.default if value is None else spec.checked(name, value)
        self.settings = SteeringSettings.from_parameters(params)
        self.alignment = alignment
        self.frame_id = own['steering.frame_id']
        self.timeout_ns = int(own['steering.guidance_timeout_s'] * 1e9)
        self.window_ns = int(own['steering.remeasure_window_s'] * 1e9)
        self.horizon_rings = int(own['steering.horizon_rings'])
        self.first_ring = int(own['steering.first_ring_number'])
        self.push_end_x = float(own['steering.push_end_x_m'])
        self.fix_gain = float(own['steering.fix_gain'])
        self._rest = None              # (ring number, Target) where the push of that ring ended
        self._lengths = (front_length_m, tail_length_m)
        # Ring N's frame in ring N-1's, from ring_transforms; poses in tunnel by composition.
        self._relative = {}
        self._base = None              # (ring number, origin, rotation) of a known tunnel pose
        self.ring_pose_source = 'none yet'
        first = own['steering.first_ring_pose']
        if first is not None:
            origin, rotation = pose7(first, 'steering.first_ring_pose')
            self._base = (self.first_ring, origin, rotation)
            self.ring_pose_source = 'parameter steering.first_ring_pose'
        self.current_ring = self.first_ring
        self.plan = None
        self.fix = None                # (stamp_ns, position, rotation) of the last accepted fix
        self.deviation = None
        self.estimate = None           # (stamp_ns, position, rotation) in the current ring
        self.remeasured = None         # (origin, rotation) of the current ring, last re-measure
        self.replans = 0
        self.refusals = {reason: 0 for reason in REFUSAL_REASONS}
        self.last_refusal = None
        self.hold_reason = 'no guidance yet'

    # ------------------------------------------------------------------ inputs
    def on_guidance(self, frame_id, stamp_ns, position, quaternion, now_ns=None):
        """A guidance fix: {B} in ``tunnel``. Accepted -> replan; returns None or a Rejection.

        Parameters
        ----------
        frame_id : str
            Must be ``steering.frame_id``.
        stamp_ns : int
            The fix's stamp (node clock, ns).
        position : array-like, shape (3,)
            B in tunnel (survey coordinates, m).
        quaternion : array-like, shape (4,)
            ``tunnel_R_shield`` (x, y, z, w).
        now_ns : int, optional
            Unused by the checks (the fix's own stamp counts for the timeout); kept for the
            handler signature of the other inputs.
        """
        p = np.asarray(position, dtype=float)
        q = np.asarray(quaternion, dtype=float)
        if frame_id != self.frame_id:
            return self._refuse('wrong_frame_id', f'frame {frame_id!r}, expected '
                                f'{self.frame_id!r} (steering.frame_id)')
        if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p))
                                                     and np.all(np.isfinite(q))):
            return self._refuse('non_finite', f'position {p.tolist()}, quaternion {q.tolist()}')
        norm = float(np.linalg.norm(q))
        if not 0.5 < norm < 2.0:
            return self._refuse('bad_quaternion', f'quaternion norm {norm:.6g}')
        rotation = matrix_from_quaternion(q / norm)
        limit = self.settings.max_guidance_jump_m
        if self.fix is not None:
            # The shield may have advanced since the last fix, at most at the advance speed:
            # only a move beyond that and the limit is a jump (the fixes may be sparse).
            elapsed_s = max(int(stamp_ns) - self.fix[0], 0) * 1e-9
            moved = float(np.linalg.norm(p - self.fix[1]))
            jump = moved - self.settings.advance_speed_m_s * elapsed_s
            if jump > limit:
                return self._refuse('guidance_jump', f'steering.max_guidance_jump_m = {limit:g}:'
                                    f' the fix is {1000.0 * moved:.1f} mm from the last accepted'
                                    f' one, {1000.0 * jump:.1f} mm more than the advance at '
                                    f'steering.advance_speed_m_s in the {elapsed_s:.3f} s since')
        try:
            start_p, start_r = self._start(p, rotation)
            plan = plan_correction(self.alignment, start_p, start_r, self.settings,
                                   horizon_rings=self.horizon_rings, previous=self.plan)
            deviation = shield_deviation(self.alignment, p, rotation, *self._lengths,
                                         max_deviation_m=max(self.settings.max_deviation_m,
                                                             1e-3) * 10.0)
        except SteeringError as exc:
            reason = {'steering.max_deviation_m': 'deviation',
                      'steering.max_guidance_jump_m': 'guidance_jump'}.get(exc.limit, 'plan')
            return self._refuse(reason, str(exc))
        except ValueError as exc:        # AlignmentError: off the alignment's ends
            return self._refuse('deviation', str(exc))
        self.plan, self.fix = plan, (int(stamp_ns), p, rotation)
        self.deviation = Deviations(
            deviation.front.chainage, deviation.front.horizontal_m, deviation.front.vertical_m,
            deviation.rear.horizontal_m, deviation.rear.vertical_m,
            deviation.trend_horizontal_mm_per_m, deviation.trend_vertical_mm_per_m)
        self.replans += 1
        self._remeasure()
        return None

    def _start(self, position, rotation):
        """Where the new plan starts: the fix, or with ``steering.fix_gain`` < 1 the running
        plan's pose at the fix's chainage moved that share of the way to the fix.

        The machine follows its targets with a lag: a fix shows it behind the running plan by
        that lag, and a plan restarted from the fix alone commands the difference again, which
        with the fixes' noise makes the loop chatter (docs/steering_node.md). The share of the
        difference a fix carries is a first-order filter of it, per fix.
        """
        if self.plan is None or self.fix_gain >= 1.0:
            return position, rotation
        chainage = float(self.alignment.deviation(position)[0])
        try:
            s = self.plan.sample([chainage])
        except ValueError:               # the fix is off the plan's span: from the fix
            return position, rotation
        planned_p = s.position[0] + s.origin
        planned_r = s.rotation[0]
        k = self.fix_gain
        blended_p = planned_p + k * (np.asarray(position, float) - planned_p)
        blended_r = planned_r @ rotation_exp(k * rotation_log(planned_r.T @ rotation))
        return blended_p, blended_r

    def on_ring_transform(self, parent, child, origin, quaternion):
        """A change of reference: ring N's frame (``child``) in ring N-1's (``parent``).

        Returns
        -------
        str or None
            None, or why the transform was ignored (not ``<base>_<N-1>`` -> ``<base>_<N>``).
        """
        a, b = _RING.match(parent or ''), _RING.match(child or '')
        if a is None or b is None or a['base'] != b['base'] or int(b['n']) != int(a['n']) + 1:
            return f'ring_transforms {parent!r} -> {child!r}: expected ring_<N-1> -> ring_<N>'
        q = np.asarray(quaternion, dtype=float)
        o = np.asarray(origin, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(o))) or \
                abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
            return f'ring_transforms {parent!r} -> {child!r}: not a finite unit transform'
        n = int(b['n'])
        self._relative[n] = (o.copy(), matrix_from_quaternion(q))
        self.current_ring = max(self.current_ring, n)
        return None

    def on_estimated_pose(self, position, quaternion, stamp_ns):
        """The shield in the current ring (estimated_pose); re-measures the ring's pose."""
        p = np.asarray(position, dtype=float)
        q = np.asarray(quaternion, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))) or \
                float(np.linalg.norm(q)) == 0.0:
            return
        self.estimate = (int(stamp_ns), p, matrix_from_quaternion(q / np.linalg.norm(q)))
        self._remeasure()

    def _remeasure(self):
        if self.fix is None or self.estimate is None or \
                abs(self.fix[0] - self.estimate[0]) > self.window_ns:
            return
        self.remeasured = ring_pose_from(self.fix[1:], self.estimate[1:])
        if self._base is None or self.ring_pose_source.startswith('re-measured'):
            self._base = (self.current_ring, *self.remeasured)
            self.ring_pose_source = f're-measured (ring {self.current_ring})'

    # ------------------------------------------------------------------ ring frames
    def ring_pose(self, number=None):
        """(origin, rotation) of ring ``number`` (default the current one) in tunnel, or None.

        T_tunnel_ring(N+1) = T_tunnel_ring(N) T_N_N+1 from the known pose along the chain of
        ring_transforms (backwards too: a re-measured later ring fixes the earlier ones).
        """
        number = self.current_ring if number is None else int(number)
        if self._base is None:
            return None
        k, origin, rotation = self._base
        while k < number:
            if k + 1 not in self._relative:
                return None
            o, r = self._relative[k + 1]
            origin, rotation = origin + rotation @ o, rotation @ r
            k += 1
        while k > number:
            if k not in self._relative:
                return None
            o, r = self._relative[k]
            rotation = rotation @ r.T
            origin = origin - rotation @ o
            k -= 1
        return origin, rotation

    @property
    def ring_frame_id(self):
        """``ring_<N>`` of the current ring: the frame the targets are in."""
        return f'ring_{self.current_ring}'

    # ------------------------------------------------------------------ output
    def step(self, now_ns):
        """The target at ``now_ns``: {B} on the plan in the current ring's frame, or None.

        None (``hold_reason`` says why) without a plan or a ring pose, or when the last fix
        is older than ``steering.guidance_timeout_s``.
        """
        if self.fix is None:
            self.hold_reason = 'no guidance yet'
            return None
        age = int(now_ns) - self.fix[0]
        if age > self.timeout_ns:
            self.hold_reason = (f'guidance {age * 1e-9:.2f} s old > steering.guidance_timeout_s'
                                f' {self.timeout_ns * 1e-9:g}')
            return None
        ring = self.ring_pose()
        if ring is None:
            self.hold_reason = f'pose of ring {self.current_ring} in tunnel not known yet'
            return None
        if self._rest is not None and self._rest[0] == self.current_ring:
            self.hold_reason = ''
            return self._rest[1]
        try:
            s = self.plan.sample([self._chainage_after(max(age, 0) * 1e-9)])
        except ValueError as exc:        # past the alignment's end
            self.hold_reason = str(exc)
            return None
        self.hold_reason = ''
        target = self._in_ring(s, ring)
        if self.push_end_x and target.position[0] >= self.push_end_x:
            # The push of this ring ends: rest at the end, unchanged by later fixes (their noise
            # would move a shield that must stand still for the build) until the next ring.
            self._rest = (self.current_ring, self._push_end(ring, age))
            return self._rest[1]
        return target

    def _in_ring(self, samples, ring):
        """The plan's (first) sample re-expressed in the ring ``(origin, R)``."""
        origin, rotation = ring
        turn = rotation.T
        # Relative to the alignment's local origin first: survey-size coordinates cancel.
        position = turn @ (samples.position[0] + (samples.origin - origin))
        return Target(position, turn @ samples.rotation[0], turn @ samples.velocity[0],
                      turn @ samples.angular_velocity[0], turn @ samples.acceleration[0],
                      turn @ samples.angular_acceleration[0])

    def _push_end(self, ring, age_ns):
        """B at rest on the plan where its x in the ring reaches ``steering.push_end_x_m``.

        Bisection on the chainage between the fix (or where the shield stands, if it is past
        the end already: never back) and the target's; x grows along the plan.
        """
        low = self.plan.start_chainage
        high = self._chainage_after(max(age_ns, 0) * 1e-9)
        if self._in_ring(self.plan.sample([low]), ring).position[0] < self.push_end_x:
            for _ in range(40):
                mid = 0.5 * (low + high)
                x = self._in_ring(self.plan.sample([mid]), ring).position[0]
                low, high = (mid, high) if x < self.push_end_x else (low, mid)
        end = self._in_ring(self.plan.sample([low]), ring)
        zero = np.zeros(3)
        return Target(end.position, end.rotation, zero, zero, zero, zero)

    def _chainage_after(self, elapsed_s):
        """Chainage B reaches ``elapsed_s`` after the fix at the advance speed.

        Solves t(c) = integral of dc / (dc/dt) = elapsed (Gauss-Legendre over [c0, c], Newton
        on c): the plan's twist holds dc/dt = V / |Q'|, so a constant chainage rate would make
        the poses disagree with the twist (by 3e-6 relative on the test's curve).
        """
        plan = self.plan
        c0 = plan.start_chainage
        c = c0 + float(plan.samples.chainage_rate[0]) * elapsed_s
        if elapsed_s <= 0.0:
            return c0
        for _ in range(3):
            nodes = c0 + (c - c0) * (_GAUSS_X + 1.0) / 2.0
            rates = plan.sample(np.append(nodes, c)).chainage_rate
            t = (c - c0) / 2.0 * float(np.sum(_GAUSS_W / rates[:-1]))
            c += (elapsed_s - t) * float(rates[-1])
        return c

    def deviations(self):
        """The latest accepted fix's :class:`Deviations`, or None."""
        return self.deviation

    def status(self):
        """Key-value pairs for the 'steering' diagnostics status (strings)."""
        out = {'ring': str(self.current_ring), 'ring_frame': self.ring_frame_id,
               'ring_pose_source': self.ring_pose_source, 'replans': str(self.replans),
               'holding': self.hold_reason or 'no', 'last_refusal': str(self.last_refusal or '')}
        if self.push_end_x:
            ended = self._rest is not None and self._rest[0] == self.current_ring
            out['push'] = f'ended at x {self.push_end_x:g} m' if ended else 'pushing'
        for reason, count in self.refusals.items():
            out[f'refused_{reason}'] = str(count)
        if self.plan is not None:
            out['plan_rings'] = str(self.plan.rings)
            out['plan_length_m'] = f'{self.plan.length_m:.3f}'
            out['tolerance_reached_m'] = f'{self.plan.tolerance_reached_m:.3f}'
        if self.deviation is not None:
            for name, value in zip(DEVIATION_LABELS, self.deviation.as_list()):
                out[name] = f'{value:.6f}'
        ring = self.ring_pose()
        if ring is not None and self.remeasured is not None:
            out['remeasure_difference_m'] = f'{np.linalg.norm(self.remeasured[0] - ring[0]):.6f}'
        return out

    def _refuse(self, reason, detail):
        self.refusals[reason] += 1
        self.last_refusal = Rejection('guidance_pose', reason, detail)
        return self.last_refusal

