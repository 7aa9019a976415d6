"""Fuzz of the node's ROS-free input and setpoint logic (issue 11, item 4, first half).

Over 100,000 random guidance inputs (valid, bad and absurd: NaN, inf, 1e308, huge angular
rates, wrong frames, non-unit quaternions, zero stamps, jumps, stamps far in the past or the
future, malformed tuples, bursts of hundreds of inputs between two ticks) go through
GuidanceInputs and a SetpointDecider built as node.py builds them, ticked on a TickGrid whose
calls come early, late or after long preemptions, with run-time changes of the settings and
of the machine's limits. Deterministic (one seeded numpy Generator) and DDS-free.

The tick is driven as node.on_timer drives it: the setpoint is for the stamp plus
trajectory_lead_s, simulated joint_states give the measured strokes (a bumpless start there).
The guidance alternates between noisy phases, each with a joint_states outage (the feedback
stop), a stalled cylinder (the latched following-error stop) and a deactivation (controlled
stop, silence, then a new start), and exact phases that the stream can track exactly.

After every tick: each published value is finite and within its limit (the machine's
limit_bounds, exactly: no tolerance beyond the limit), stamps strictly increase on the grid,
no exception reached the tick (never HOLD_FAULT), and a setpoint is published exactly while the
stream has a start. Every consecutive pair of published setpoints obeys the stream rules
(shield_ik_core.stream.stream_violations: steps within max_speed dt and max_accel dt, the
velocities and accelerations describe the strokes), except across a run-time change of the
limits and across a re-activation (a new stream); every stop decelerates within max_accel,
and while the ticks keep their length its velocities stay along one direction (one common
scaling) and never grow. Tracking setpoints are the core's solution of the extrapolated target.
Every input's rejection reason is the one its single defect calls for, and every reason occurs.
"""

from collections import Counter
import math

import numpy as np
import pytest
from shield_ik_core import extrapolate, solve, strokes
from shield_ik_core.stream import stream_violations

from logic_harness import feasible_position, machine_with, MACHINE, MS, SEC, T0
from shield_ik_ros.diagnostics import DiagnosticsReporter, Level
from shield_ik_ros.feedback import FollowingError
from shield_ik_ros.inputs import GuidanceInputs, REJECT_REASONS
from shield_ik_ros.settings import NodeSettings
from shield_ik_ros.setpoints import SetpointDecider, TickState
from shield_ik_ros.timing import TickGrid, TickStats

SEED = 11_2026
INPUTS = 104_000
PHASE_TICKS = 1500                                # noisy guidance, then exact, then noisy, ...
SETTINGS = [NodeSettings(), NodeSettings(unreachable_policy='scale_speed'),
            NodeSettings(twist_frame='shield'), NodeSettings(derive_twist_from_poses=True),
            NodeSettings(rate_hz=1000.0, unreachable_policy='scale_speed', twist_frame='shield'),
            NodeSettings(rate_hz=50.0, input_timeout_s=0.05, max_extrapolation_s=0.02,
                         max_future_stamp_s=0.01, quaternion_tolerance=1e-6)]
MACHINES = [MACHINE, machine_with(max_speed_m_s=0.05, max_accel_m_s2=0.01),
            machine_with(max_speed_m_s=0.3, max_accel_m_s2=0.1)]
FRAMES = ['', 'map', 'Ring', 'ring ', ' ring', '/ring', 'ring/', 'ring\x00', 'ring\n',
          'r' * 100_000]
HUGE = [1e3, 1e10, 1e50, 1e160, 1e300, 1e308, 1.7976931348623157e308]
NON_FINITE = [math.nan, math.inf, -math.inf]
POSE_KINDS = {'valid': 0.46, 'jump': 0.05, 'near_future': 0.002, 'non_finite': 0.05,
              'out_of_bounds': 0.05, 'bad_quaternion': 0.05, 'wrong_frame': 0.05,
              'zero_stamp': 0.04, 'future': 0.05, 'past': 0.05, 'older': 0.07,
              'malformed': 0.02}
VECTOR_KINDS = {'valid': 0.55, 'fast': 0.1, 'edge': 0.03, 'non_finite': 0.1,
                'out_of_bounds': 0.2, 'malformed': 0.02}


class Guidance:
    """A random guidance driver: each input has at most one defect, and says which reason.

    Valid poses follow a slow advance (so that successive poses, and twists derived from them,
    are realistic); valid twists and accels are of the machine's order, 'fast' ones up to the
    input bounds (infeasible for the machine: holds, or scale_speed).

    While :attr:`smooth` is set (:meth:`set_smooth`), the valid inputs are exact: poses on a
    steady advance at 4 mm/s from where the noisy advance was, without noise, at zero attitude,
    twists and accels its derivatives, and no valid input off it (a 'jump' is a valid pose,
    'fast' and 'edge' valid vectors); the defective ones are as always. That is
    guidance the stream can track exactly: a tracked target must move consistently from tick to
    tick, its velocity step within 1 % of max_accel dt of its accelerations' (2 um/s at 100 Hz),
    which noisy guidance, or a twist a few ms older than the pose it extrapolates while the
    target accelerates, is not (then the stream is a transition, safe but not exact).
    """

    def __init__(self, rng):
        self.rng = rng
        self.pose_kinds = self._draw(POSE_KINDS)
        self.vector_kinds = self._draw(VECTOR_KINDS)
        self.base = feasible_position(0.0)
        self.smooth = False
        self._origin = None                       # (t s, x m) where the smooth advance starts

    def set_smooth(self, smooth, now):
        if smooth and not self.smooth:
            t = (now - T0) * 1e-9
            self._origin = (t, self.base[0] + 0.6 + 0.2 * math.sin(t / 30.0))
        self.smooth = smooth

    @staticmethod
    def derivatives():
        """(twist, accel) of the smooth phase's advance, 6 values each, in {A}."""
        return (0.004, 0.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 6

    def _draw(self, weights):
        p = np.array(list(weights.values()))
        kinds = list(weights)
        picks = self.rng.choice(len(kinds), size=2 * INPUTS, p=p / p.sum()).tolist()
        return iter([kinds[i] for i in picks])

    def _quaternion(self, spread):
        x, y, z = self.rng.normal(0.0, spread, 3).tolist()
        if spread >= 0.5:                          # any attitude
            w = self.rng.normal()
            norm = math.sqrt(x * x + y * y + z * z + w * w)
            return [x / norm, y / norm, z / norm, w / norm]
        return [x, y, z, math.sqrt(1.0 - x * x - y * y - z * z)]

    def pose(self, now, inputs):
        """(on_pose arguments, expected reason or None)."""
        rng, s = self.rng, inputs.settings
        kind = next(self.pose_kinds)
        frame = s.ring_frame_id
        stamp = now - int(rng.integers(0, MS // 20))  # a little transport delay
        t = (stamp - T0) * 1e-9
        noise = rng.normal(0.0, 1e-6, 3).tolist()
        position = [self.base[0] + 0.6 + 0.2 * math.sin(t / 30.0) + noise[0],
                    0.003 * math.sin(t / 7.0) + noise[1], noise[2]]
        if self.smooth:
            position = [self._origin[1] + 0.004 * (t - self._origin[0]), 0.0, 0.0]
            if kind == 'jump':
                kind = 'valid'
        q = [0.0, 0.0, 0.0, 1.0] if self.smooth else self._quaternion(2e-4)
        if s.quaternion_tolerance >= 1e-4:         # nearly unit: normalised, accepted
            scale = 1.0 + rng.uniform(-0.5, 0.5) * s.quaternion_tolerance
            q = [c * scale for c in q]
        reason = None
        if kind == 'jump':                         # valid but anywhere: mostly unreachable
            direction = rng.normal(0.0, 1.0, 3)
            position = (direction * (rng.uniform(0, s.max_target_distance_m)
                                     / np.linalg.norm(direction))).tolist()
            q = self._quaternion(1.0)
        elif kind == 'near_future':                # ahead of the clock, within the bound
            stamp = now + int(rng.integers(0, s.max_future_ns + 1))
        elif kind == 'non_finite':
            values = position + q
            values[rng.integers(0, 7)] = NON_FINITE[rng.integers(0, 3)]
            position, q, reason = values[:3], values[3:], 'non_finite'
        elif kind == 'out_of_bounds':
            direction = rng.normal(0.0, 1.0, 3)
            # From just beyond the bound to 1e308, log-uniform.
            magnitude = 10 ** min(math.log10(s.max_target_distance_m) + rng.uniform(1e-6, 310),
                                  308.0)
            position = (direction / np.linalg.norm(direction) * magnitude).tolist()
            reason = 'out_of_bounds'
        elif kind == 'bad_quaternion':
            choice = rng.integers(0, 3)
            if choice == 0:
                scale = 0.0
            elif choice == 1:
                scale = 1.0 + (rng.integers(0, 2) * 2 - 1) * rng.uniform(2, 900) \
                    * s.quaternion_tolerance
            else:
                scale = HUGE[rng.integers(0, len(HUGE) - 1)]     # finite: at most 1e308
            q, reason = [c * scale for c in q], 'bad_quaternion'
        elif kind == 'wrong_frame':
            frame, reason = FRAMES[rng.integers(0, len(FRAMES))], 'wrong_frame_id'
        elif kind == 'zero_stamp':
            stamp, reason = 0, 'zero_stamp'
        elif kind == 'future':                     # time travel forwards
            stamp = now + s.max_future_ns + int(rng.integers(1, 10 ** rng.integers(1, 19)))
            reason = 'future_stamp'
        elif kind == 'past':                       # time travel backwards, even before 1970
            stamp = now - s.timeout_ns - int(rng.integers(1, 10 ** rng.integers(1, 19)))
            if rng.random() < 0.1:
                stamp = -int(rng.integers(1, 10 ** 18))
            reason = 'too_old'
        elif kind == 'older' and inputs.pose is not None:
            stamp = inputs.pose.stamp_ns - int(rng.integers(1, 20 * MS))
        elif kind == 'malformed':
            choice = rng.integers(0, 4)
            if choice == 0:
                position = position[:2]
            elif choice == 1:
                q = q + [0.0]
            elif choice == 2:
                position = [position[0], 'x', position[2]]
            else:
                q = None
            reason = 'internal_error'
        if stamp == 0 and reason is None:
            reason = 'zero_stamp'
        elif reason is None:
            # Well-formed: only the clock and the held stamp can refuse it.
            if stamp - now > s.max_future_ns:
                reason = 'future_stamp'
            elif now - stamp > s.timeout_ns:
                reason = 'too_old'
            elif inputs.pose is not None and stamp < inputs.pose.stamp_ns:
                reason = 'older_than_held'
        return (frame, stamp, tuple(position), None if q is None else tuple(q), now), reason

    def vector(self, limits, scales, exact):
        """(6 values of a twist or an accel, expected reason or None); ``exact`` the valid
        values of the smooth phase."""
        rng = self.rng
        kind = next(self.vector_kinds)
        max_linear, max_angular = limits
        values = np.concatenate([rng.normal(0, scales[0], 3), rng.normal(0, scales[1], 3)])
        if self.smooth:
            values = np.array(exact, dtype=float)
            if kind in ('fast', 'edge'):
                kind = 'valid'
        reason = None
        if kind == 'fast':                         # valid, but beyond the machine's rates
            values[:3] *= max_linear / scales[0] * rng.uniform(0.01, 1)
            values[3:] *= max_angular / scales[1] * rng.uniform(0.01, 1)
            # Clear of the bound by more than rounding (the 'edge' kind is exactly on it).
            values[:3] *= min(1.0, 0.999 * max_linear / np.linalg.norm(values[:3]))
            values[3:] *= min(1.0, 0.999 * max_angular / np.linalg.norm(values[3:]))
        elif kind == 'edge':                       # exactly on a bound: accepted
            values[:] = 0.0
            values[rng.integers(0, 3)] = (rng.integers(0, 2) * 2 - 1) * max_linear
            values[rng.integers(3, 6)] = (rng.integers(0, 2) * 2 - 1) * max_angular
        elif kind == 'non_finite':
            values[rng.integers(0, 6)] = NON_FINITE[rng.integers(0, 3)]
            reason = 'non_finite'
        elif kind == 'out_of_bounds':              # huge rates among them (issue 11)
            i = rng.integers(0, 6)
            bound = max_linear if i < 3 else max_angular
            values[i] = (rng.integers(0, 2) * 2 - 1) * (
                HUGE[rng.integers(0, len(HUGE))] if rng.random() < 0.5
                else bound * (1 + 10 ** rng.uniform(-6, 2)))
            reason = 'out_of_bounds'
        elif kind == 'malformed':
            values = np.resize(values, [0, 3, 5, 7, 12][rng.integers(0, 5)]) \
                if rng.random() < 0.8 else None
            reason = 'internal_error'
        return (None if values is None else tuple(values.tolist())), reason


class Hydraulics:
    """Measured strokes as joint_states would give them: the published setpoints with sensor
    noise; outages (no joint_states: stale feedback) and stalled cylinders (a following error
    that grows until the node's following-error stop), when the test says so."""

    def __init__(self, rng, strokes):
        self.rng = rng
        self.strokes = strokes.copy()             # before the first setpoint: at rest here
        self.outage_until = 5                     # the first joint_states after 5 ticks
        self.stall = None                         # (cylinder, drift per tick m)
        self.stalled = 0.0

    def outage(self, tick, ticks):
        self.outage_until = tick + ticks

    def stall_one(self):
        self.stall, self.stalled = (int(self.rng.integers(0, len(self.strokes))),
                                    float(self.rng.uniform(1e-4, 1e-3))), 0.0

    def measure(self, tick):
        """The latest measured strokes at tick ``tick`` (None during an outage)."""
        return None if tick < self.outage_until else self.strokes

    def follow(self, published):
        """The cylinders follow the published strokes (but a stalled one): measured now."""
        self.strokes = published + self.rng.normal(0.0, 2e-4, published.shape)
        if self.stall is not None:
            self.stalled += self.stall[1]
            self.strokes[self.stall[0]] -= self.stalled
        return self.strokes


def check_segment(rows, bounds, stats):
    """The stream rules on every consecutive pair of one stream segment (same limits)."""
    if len(rows) > 1:
        # Integer nanoseconds since the first row first: 1.7e18 ns as a float is 256 ns coarse.
        times = np.array([r[0] - rows[0][0] for r in rows], dtype=float) * 1e-9
        x, v, a = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
        bad = stream_violations(times, x, v, a, bounds.max_speed, bounds.max_accel,
                                bounds.stroke_min, bounds.stroke_max)
        assert bad == [], bad
        stats['pairs'] += len(rows) - 1
    rows.clear()


def check_stop(decider, previous, direction, dt, last_dt):
    """A controlled-stop tick: within max_accel, velocities along one direction (the common
    scaling), never faster than the tick before once the stop has begun. Returns the
    direction (the half-tick velocity when the stop began), None when not checked.

    The direction is checked while the ticks keep their length: a tick longer than the one
    before (missed ticks, a lower rate) changes the knots (test_setpoints.py,
    test_a_stop_over_a_longer_tick_does_not_reverse).
    """
    v, a = decider.velocities, decider.accelerations
    amax = decider.guard.bounds.max_accel
    assert (np.abs(a) <= amax).all()
    if previous is None or last_dt is None or abs(dt - last_dt) > 1e-9:
        return None
    if direction is None:                         # the stop's first tick
        direction = previous[2] + 0.5 * dt * previous[3]
    else:
        assert np.linalg.norm(v) <= np.linalg.norm(previous[2]) * (1 + 1e-12) + 1e-15
    norm = np.linalg.norm(direction)
    if norm > 0:
        along = v @ direction / norm
        assert np.linalg.norm(v - along * direction / norm) <= 1e-9 * norm + 1e-12, \
            (v, direction)
        assert along >= -1e-12                    # no reversal
    else:
        assert not v.any()
    return direction


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')   # 1e308 quaternions
def test_no_input_makes_the_logic_publish_a_bad_value_or_raise():
    rng = np.random.default_rng(SEED)
    guidance = Guidance(rng)
    settings, machine = SETTINGS[0], MACHINE
    n = machine.cylinder_count
    inputs = GuidanceInputs(settings)
    decider = SetpointDecider(machine, settings, np.zeros((3, n)))
    following = FollowingError(machine.cylinder_names)
    grid = TickGrid(settings.period_ns, T0)
    stats, reporter = TickStats(), DiagnosticsReporter()
    bounds = decider.guard.bounds                 # the limits the stream is on
    # The cylinders start up to 50 mm from the guidance's first targets: a bumpless start,
    # then a transition.
    hydraulics = Hydraulics(rng, strokes(MACHINE, np.array(feasible_position(0.6)),
                                         (0.0, 0.0, 0.0, 1.0)) + rng.uniform(-0.05, 0.05, n))

    sent, ticks, checked_values = 0, 0, 0
    reasons, states, received, counts = Counter(), Counter(), Counter(), Counter()
    now = prev_call = T0
    last_stamp = last_published_stamp = None
    segment = []                                  # the current stream's published rows
    previous = stop_direction = last_dt = None
    active, deactivating, inactive_until, deactivate_at = True, False, None, None
    events = []
    while sent < INPUTS:
        # ------------------------------------------------ the next timer call
        guidance.set_smooth((ticks + 1) // PHASE_TICKS % 2 == 1, prev_call)  # noisy, exact, ...
        due = (grid.last_stamp_ns or grid.origin_ns) + grid.period_ns
        r = rng.random()
        if r < 0.85:
            call = due + int(rng.integers(0, grid.period_ns // 5))
        elif r < 0.92:
            call = due - int(rng.integers(0, grid.period_ns // 2))          # early
        elif r < 0.985:
            call = due + int(rng.integers(1, 6)) * grid.period_ns           # late
        elif guidance.smooth:
            call = due                             # (no preemption while the guidance is exact)
        elif r < 0.998:
            call = due + int(rng.integers(SEC // 3, 3 * SEC))               # preempted
        else:
            call = prev_call - int(rng.integers(0, 50 * MS))                # clock stepped back
        # ------------------------------------------------ inputs until then (or a burst)
        count = int(rng.integers(100, 400)) if rng.random() < 0.02 else int(rng.poisson(4))
        if ticks < 8:
            count = 0                              # the first ticks wait for a target
        span = max(call - prev_call, 1)
        for offset in np.sort(rng.integers(0, span, count)).tolist():
            now = prev_call + offset
            topic = rng.random()
            if topic < 0.5:
                args, expected = guidance.pose(now, inputs)
                rejection = inputs.on_pose(*args)
                received['target_pose'] += 1
            else:
                name = 'twist' if topic < 0.75 else 'accel'
                if name == 'twist':
                    limits = (settings.max_target_speed_m_s,
                              settings.max_target_angular_speed_rad_s)
                    values, expected = guidance.vector(limits, (0.01, 1e-4),
                                                       guidance.derivatives()[0])
                else:
                    limits = (settings.max_target_accel_m_s2,
                              settings.max_target_angular_accel_rad_s2)
                    values, expected = guidance.vector(limits, (0.002, 1e-5),
                                                       guidance.derivatives()[1])
                rejection = getattr(inputs, f'on_{name}')(values, now)
                received[f'target_{name}'] += 1
            got = None if rejection is None else rejection.reason
            assert got == expected, (args if topic < 0.5 else values, rejection)
            if got:
                reasons[got] += 1
            sent += 1
        # ------------------------------------------------ the tick, as node.on_timer does it
        now = prev_call = call
        stamp, missed = grid.next(now)
        assert last_stamp is None or stamp > last_stamp
        assert (stamp - grid.origin_ns) % grid.period_ns == 0 and missed >= 0
        last_stamp = stamp
        stats.tick_started(now, stamp, missed, grid.period_ns)
        ticks += 1
        # Once in every noisy phase: a joint_states outage, a stalled cylinder, a deactivation.
        phase, offset = divmod(ticks, PHASE_TICKS)
        if offset == 1:
            events = np.sort(rng.integers(1, PHASE_TICKS, 3)).tolist() if phase % 2 == 0 \
                else []
        if offset in events:
            which = events.index(offset)
            if which == 0:
                hydraulics.outage(ticks, int(rng.integers(10, 200)))
            elif which == 1 and active:
                hydraulics.stall_one()
            elif deactivate_at is None:
                deactivate_at = ticks
        # The lifecycle: deactivated (and after a following-error stop, latched until
        # re-activation); re-activated some ticks later (restart: a new bumpless start).
        if active and deactivate_at is not None and deactivate_at <= ticks:
            active, deactivate_at = False, None
            deactivating = decider.started
            if not deactivating:
                decider.restart()
                inactive_until = ticks + int(rng.integers(5, 100))
        if not (active or deactivating):
            if ticks >= inactive_until:
                decider.restart()
                following.clear()
                hydraulics.stall = None
                active, inactive_until = True, None
                check_segment(segment, bounds, counts)
                previous = stop_direction = None
            stats.tick_done(50_000)
            continue
        for_ns = stamp + settings.lead_ns
        if inputs.expiry_ns is not None and for_ns > inputs.expiry_ns:
            inputs.expire(for_ns)
        measured = hydraulics.measure(ticks)
        stop = None
        if deactivating:
            stop = TickState.INACTIVE
        else:
            if not decider.started and measured is not None:
                decider.start(measured, None if rng.random() < 0.7
                              else rng.normal(0.0, 0.01, n))
            if following.fault is not None:
                stop = TickState.HOLD_FOLLOWING
                decider.stop_reason = f'following error {following.fault}'
                if deactivate_at is None:
                    deactivate_at = ticks + int(rng.integers(50, 400))
            elif measured is None and decider.started:
                stop = TickState.HOLD_FEEDBACK
                decider.stop_reason = 'joint_states stale'
        published = decider.tick(for_ns, inputs.target, inputs.target_stamp_ns, grid.period_ns,
                                 stop)
        if decider.guard.bounds is not bounds:
            # New limits in force (set_machine): the stream so far is judged by the old ones,
            # from here on by the new; the pair across the change by neither set alone (a
            # motion beyond new, lower limits is clipped into them, per cylinder).
            counts['limit changes'] += 1
            check_segment(segment, bounds, counts)
            bounds = decider.guard.bounds
            stop_direction = None
            previous = None if previous is None else (None,) + previous[1:]
        stats.tick_done(int(rng.integers(50_000, 400_000)))
        state = decider.state
        states[state] += 1
        assert state is not TickState.HOLD_FAULT, decider.fault
        assert state is not TickState.HOLD_GUARD, decider.guard_reason
        assert not decider.guard_reason.startswith('stream '), decider.guard_reason
        assert published == decider.started, state
        if published:
            assert last_published_stamp is None or for_ns > last_published_stamp
            last_published_stamp = for_ns
            s, v, a = decider.strokes, decider.velocities, decider.accelerations
            assert np.isfinite(s).all() and np.isfinite(v).all() and np.isfinite(a).all()
            assert (s >= bounds.stroke_min).all() and (s <= bounds.stroke_max).all()
            assert (np.abs(v) <= bounds.max_speed).all() and (np.abs(a) <= bounds.max_accel).all()
            dt = None if previous is None or previous[0] is None else \
                (for_ns - previous[0]) * 1e-9
            if state.is_hold or state is TickState.INACTIVE:
                stop_direction = check_stop(decider, None if dt is None else previous,
                                            stop_direction, dt, last_dt)
                counts['stop ticks'] += 1
                counts['stop ticks along one direction'] += stop_direction is not None
            else:
                stop_direction = None
            previous, last_dt = (for_ns, s.copy(), v.copy(), a.copy()), dt
            segment.append(previous)
            if measured is not None:
                following.update(decider.held, hydraulics.follow(decider.held),
                                 settings.following_error_warn_m, settings.following_error_max_m)
            if state is TickState.TRACKING and ticks % 7 == 0:
                # The published values are the core's solution at the extrapolated target;
                # beyond max_extrapolation_s, at the horizon pose at rest.
                age = (for_ns - inputs.target_stamp_ns) * 1e-9
                dt = min(max(age, 0.0), decider.settings.max_extrapolation_s)
                sol = solve(machine, extrapolate(inputs.target, dt))
                frozen = age > decider.settings.max_extrapolation_s
                np.testing.assert_allclose(s, sol.strokes, rtol=0, atol=1e-12)
                np.testing.assert_allclose(v, 0.0 if frozen else sol.velocities, rtol=0,
                                           atol=1e-12)
                np.testing.assert_allclose(a, 0.0 if frozen else sol.accelerations, rtol=0,
                                           atol=1e-12)
                checked_values += 1
        else:
            assert state is TickState.WAITING_FEEDBACK
        if deactivating and decider.stopped:
            deactivating = False
            decider.restart()
            inactive_until = ticks + int(rng.integers(5, 100))
            counts['deactivations'] += 1
        if ticks % 97 == 0:                        # the diagnostics never raise, whatever state
            lifecycle = 'deactivating' if deactivating else 'active'
            for report in (reporter.inputs(inputs, state, now),
                           reporter.feasibility(decider, following, lifecycle),
                           reporter.timing(stats, decider.settings.rate_hz)):
                assert report.level in Level and report.message
                assert all(isinstance(value, str) for _, value in report.values)
        if ticks % 1000 == 0:
            # A run-time parameter change, applied as node.on_parameters_set does: every
            # settings variant in turn, and every machine's limits.
            change = ticks // 1000
            new = SETTINGS[change % len(SETTINGS)]
            if change % 2 == 0:
                new_machine = MACHINES[change // 2 % len(MACHINES)]
                machine = new_machine
                decider.set_machine(machine)
            old, settings = settings, new
            inputs.settings = decider.settings = settings
            if settings.rate_hz != old.rate_hz:
                grid.restart(settings.period_ns, now)
                stats.reset_window()
    check_segment(segment, bounds, counts)

    assert sent >= 100_000
    assert dict(inputs.received) == dict(received)
    assert inputs.rejected == {reason: reasons[reason] for reason in REJECT_REASONS}
    missing = [reason for reason in REJECT_REASONS if not reasons[reason]]
    assert not missing, missing
    # The stream exercised every state the logic can reach without a bug.
    reached = {state for state in TickState if states[state]}
    # (The ring build's state comes from the controller's build, not from guidance: its
    # stream is checked pair by pair in test_ring_build.py.)
    assert reached == set(TickState) - {TickState.HOLD_GUARD, TickState.HOLD_FAULT,
                                        TickState.RING_BUILD}, states
    assert checked_values > 100
    # Enough of each to mean something (seeded: the counts are the same on every run).
    # (Tracking: 797 ticks since the knots near a stroke end keep room for a longer tick,
    # over 1000 before; the fuzzed targets run at the ends often.)
    assert min(reasons.values()) >= 100 and states[TickState.TRACKING] > 500
    assert states[TickState.TRANSITION] > 1000 and counts['stop ticks'] > 1000
    assert counts['pairs'] > 0.9 * sum(states.values()) and counts['deactivations'] >= 3
    assert counts['limit changes'] >= 3
    print(f'\n{ticks} ticks, {counts["pairs"]} pairs checked, {counts["stop ticks"]} stop ticks '
          f'({counts["stop ticks along one direction"]} along one direction), '
          f'{counts["deactivations"]} deactivations, {counts["limit changes"]} limit changes;',
          ', '.join(f'{state.name} {count}' for state, count in states.items()))
