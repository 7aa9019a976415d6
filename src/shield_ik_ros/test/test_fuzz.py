"""Fuzz of the node's ROS-free input and setpoint logic (issue 11, item 4, first half).

Over 100,000 random guidance inputs (valid, bad and absurd: NaN, inf, 1e308, huge angular
rates, wrong frames, non-unit quaternions, zero stamps, jumps, stamps far in the past or the
future, malformed tuples, bursts of hundreds of inputs between two ticks) go through
GuidanceInputs and a SetpointDecider built as node.py builds them, ticked on a TickGrid whose
calls come early, late or after long preemptions, with run-time changes of the settings and
of the machine's limits. Deterministic (one seeded numpy Generator) and DDS-free.

After every tick: each published value is finite and within its limit (the machine's
limit_bounds, exactly: no tolerance beyond the limit), a hold repeats the last published
strokes at rest, stamps strictly increase on the grid, no exception reached the tick
(never HOLD_FAULT). Every input's rejection reason is the one its single defect calls for,
and every reason occurs.
"""

from collections import Counter
import math

import numpy as np
import pytest
from shield_ik_core import extrapolate, solve

from logic_harness import feasible_position, machine_with, MACHINE, MS, SEC, T0
from shield_ik_ros.diagnostics import DiagnosticsReporter, Level
from shield_ik_ros.inputs import GuidanceInputs, REJECT_REASONS
from shield_ik_ros.settings import NodeSettings
from shield_ik_ros.setpoints import SetpointDecider, TickState
from shield_ik_ros.timing import TickGrid, TickStats

SEED = 11_2026
INPUTS = 104_000
SETTINGS = [NodeSettings(), NodeSettings(unreachable_policy='scale_speed'),
            NodeSettings(twist_frame='shield'), NodeSettings(derive_twist_from_poses=True),
            NodeSettings(rate_hz=1000.0, unreachable_policy='scale_speed', twist_frame='shield'),
            NodeSettings(rate_hz=50.0, input_timeout_s=0.05, max_extrapolation_s=0.02,
                         max_future_stamp_s=0.01, quaternion_tolerance=1e-6)]
MACHINES = [MACHINE, machine_with(max_speed_m_s=0.05, max_accel_m_s2=0.01),
            machine_with(max_speed_m_s=0.0, max_accel_m_s2=0.0)]     # 0: no limit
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
    """

    def __init__(self, rng):
        self.rng = rng
        self.pose_kinds = self._draw(POSE_KINDS)
        self.vector_kinds = self._draw(VECTOR_KINDS)
        self.base = feasible_position(0.0)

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
        q = self._quaternion(2e-4)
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

    def vector(self, limits, scales):
        """(6 values of a twist or an accel, expected reason or None)."""
        rng = self.rng
        kind = next(self.vector_kinds)
        max_linear, max_angular = limits
        values = np.concatenate([rng.normal(0, scales[0], 3), rng.normal(0, scales[1], 3)])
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


def check_published(decider, bounds, previous):
    """The outputs of a tick that published: finite, within the limits, holds at rest."""
    s, v, a = decider.strokes, decider.velocities, decider.accelerations
    assert np.isfinite(s).all() and np.isfinite(v).all() and np.isfinite(a).all()
    assert (s >= bounds.stroke_min).all() and (s <= bounds.stroke_max).all()
    assert (np.abs(v) <= bounds.max_speed).all() and (np.abs(a) <= bounds.max_accel).all()
    if decider.state.is_hold:
        np.testing.assert_array_equal(s, previous)
        assert not v.any() and not a.any()


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')   # 1e308 quaternions
def test_no_input_makes_the_logic_publish_a_bad_value_or_raise():
    rng = np.random.default_rng(SEED)
    guidance = Guidance(rng)
    settings, machine = SETTINGS[0], MACHINE
    n = machine.cylinder_count
    inputs = GuidanceInputs(settings)
    decider = SetpointDecider(machine, settings, np.zeros(n), np.zeros(n), np.zeros(n))
    grid = TickGrid(settings.period_ns, T0)
    stats, reporter = TickStats(), DiagnosticsReporter()
    bounds = machine.limit_bounds

    sent, ticks, checked_values = 0, 0, 0
    reasons, states, received = Counter(), Counter(), Counter()
    now = prev_call = T0
    last_stamp = last_published_stamp = None
    previous = None
    while sent < INPUTS:
        # ------------------------------------------------ the next timer call
        due = (grid.last_stamp_ns or grid.origin_ns) + grid.period_ns
        r = rng.random()
        if r < 0.85:
            call = due + int(rng.integers(0, grid.period_ns // 5))
        elif r < 0.92:
            call = due - int(rng.integers(0, grid.period_ns // 2))          # early
        elif r < 0.985:
            call = due + int(rng.integers(1, 6)) * grid.period_ns           # late
        elif r < 0.998:
            call = due + int(rng.integers(SEC // 3, 3 * SEC))               # preempted
        else:
            call = prev_call - int(rng.integers(0, 50 * MS))                # clock stepped back
        # ------------------------------------------------ inputs until then (or a burst)
        count = int(rng.integers(100, 400)) if rng.random() < 0.02 else int(rng.poisson(4))
        if ticks < 3:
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
                    values, expected = guidance.vector(limits, (0.01, 1e-4))
                else:
                    limits = (settings.max_target_accel_m_s2,
                              settings.max_target_angular_accel_rad_s2)
                    values, expected = guidance.vector(limits, (0.002, 1e-5))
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
        if inputs.expiry_ns is not None and stamp > inputs.expiry_ns:
            inputs.expire(stamp)
        published = decider.tick(stamp, inputs.target, inputs.target_stamp_ns, grid.period_ns)
        stats.tick_done(int(rng.integers(50_000, 400_000)))
        ticks += 1
        state = decider.state
        states[state] += 1
        assert state is not TickState.HOLD_FAULT, decider.fault
        assert state is not TickState.HOLD_GUARD, decider.guard_reason
        assert published == (decider.held is not None), state
        if published:
            assert last_published_stamp is None or stamp > last_published_stamp
            last_published_stamp = stamp
            check_published(decider, bounds, previous)
            previous = decider.strokes.copy()
            if state is TickState.TRACKING and ticks % 7 == 0:
                # The published values are the core's solution at the extrapolated target.
                dt = min(max((stamp - inputs.target_stamp_ns) * 1e-9, 0.0),
                         decider.settings.max_extrapolation_s)
                x = extrapolate(inputs.target, dt)
                sol = solve(machine, x.position, x.rotation, velocity=x.velocity,
                            angular_velocity=x.angular_velocity, acceleration=x.acceleration,
                            angular_acceleration=x.angular_acceleration)
                np.testing.assert_allclose(decider.strokes, sol.strokes, rtol=0, atol=1e-12)
                np.testing.assert_allclose(decider.velocities, sol.velocities, rtol=0,
                                           atol=1e-12)
                checked_values += 1
        else:
            assert state in (TickState.WAITING, TickState.HOLD_STALE,
                             TickState.HOLD_UNREACHABLE)
        if ticks % 97 == 0:                        # the diagnostics never raise, whatever state
            for report in (reporter.inputs(inputs, state, now), reporter.feasibility(decider),
                           reporter.timing(stats, decider.settings.rate_hz)):
                assert report.level in Level and report.message
                assert all(isinstance(value, str) for _, value in report.values)
        if ticks % 1000 == 0:
            # A run-time parameter change, applied as node.on_parameters_set does: every
            # settings variant in turn, and every machine's limits.
            change = ticks // 1000
            new = SETTINGS[change % len(SETTINGS)]
            if change % 2 == 0:
                machine = MACHINES[change // 2 % len(MACHINES)]
                decider.set_machine(machine)
                bounds = machine.limit_bounds
            old, settings = settings, new
            inputs.settings = decider.settings = settings
            if settings.rate_hz != old.rate_hz:
                grid.restart(settings.period_ns, now)
                stats.reset_window()

    assert sent >= 100_000
    assert dict(inputs.received) == dict(received)
    assert inputs.rejected == {reason: reasons[reason] for reason in REJECT_REASONS}
    missing = [reason for reason in REJECT_REASONS if not reasons[reason]]
    assert not missing, missing
    # The stream exercised every state the logic can reach without a bug.
    reached = {state for state in TickState if states[state]}
    assert reached == set(TickState) - {TickState.HOLD_GUARD, TickState.HOLD_FAULT}, states
    assert checked_values > 100
    # Enough of each to mean something (seeded: the counts are the same on every run).
    assert min(reasons.values()) >= 100 and states[TickState.TRACKING] > 1000
