"""The stream's limits: the one time scaling (time_scale) and limits changed at run time.

time_scale is checked against a brute-force search of the scaling factor; set_limits by the
stream rules on every consecutive pair against the limits in force when the pair was made
(stream_violations), braking without a velocity sign change, and the time to take effect.
"""

import math

from hypothesis import event, example, given, note, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import time_scale, TIME_SCALE_MARGIN
from shield_ik_core.stream import SetpointGenerator, StreamMode, stream_violations

M = TIME_SCALE_MARGIN


# ---------------------------------------------------------------- time_scale
def brute_force_scale(v, a, vmax, amax, steps=200):
    """The largest k in (0, 1] keeping k|v| and k^2|a| within M x limits, by bisection on the
    rule itself (no closed form)."""
    def ok(k):
        return bool(np.all(k * np.abs(v) <= M * vmax) and np.all(k * k * np.abs(a) <= M * amax))

    if ok(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 27), seed=st.integers(0, 2 ** 32 - 1),
       speed=st.floats(-3, 1), accel=st.floats(-3, 1), per_cylinder=st.booleans())
def test_time_scale_is_the_largest_factor_within_the_margin(n, seed, speed, accel, per_cylinder):
    rng = np.random.default_rng(seed)
    vmax = rng.uniform(0.01, 0.3, n) if per_cylinder else 0.1
    amax = rng.uniform(0.002, 0.1, n) if per_cylinder else 0.02
    # Rates from far below to far beyond the limits (10^-3 .. 10 x), some cylinders at rest.
    v = rng.normal(0, 1, n) * 10 ** speed * vmax * (rng.random(n) < 0.8)
    a = rng.normal(0, 1, n) * 10 ** accel * amax * (rng.random(n) < 0.8)
    k = time_scale(v, a, vmax, amax)
    expected = brute_force_scale(v, a, vmax, amax)
    note(f'k = {k!r}, brute force {expected!r}')
    assert 0.0 < k <= 1.0
    assert k == pytest.approx(expected, rel=1e-12, abs=0)
    # Within the margin (to rounding), and the bound is reached unless k = 1.
    assert np.all(k * np.abs(v) <= M * vmax * (1 + 1e-12))
    assert np.all(k * k * np.abs(a) <= M * amax * (1 + 1e-12))
    if k < 1.0:
        k_up = k * (1 + 1e-9)
        assert np.any(k_up * np.abs(v) > M * vmax) or np.any(k_up ** 2 * np.abs(a) > M * amax)


def test_time_scale_cases_and_errors():
    assert time_scale([0.3, -0.15], [0.0, 0.0], 0.1, 0.02) == pytest.approx(M * 0.1 / 0.3)
    # Acceleration bound: k^2 |a| = M A, so k = sqrt(M A / |a|) (not M sqrt(A / |a|)).
    assert time_scale([0.0], [0.08], 0.1, 0.02) == pytest.approx(math.sqrt(M * 0.02 / 0.08))
    assert time_scale([0.0, 0.0], [0.0, 0.0], 0.1, 0.02) == 1.0          # at rest
    assert time_scale([0.09], [0.0], 0.1, 0.02) == 1.0                   # within the margin
    assert time_scale([0.1], [0.0], 0.1, 0.02) == pytest.approx(M)      # on the limit
    with pytest.raises(ValueError, match=r'velocities\[1\] = nan'):
        time_scale([0.1, math.nan], [0.0, 0.0], 0.1, 0.02)
    with pytest.raises(ValueError, match=r'accelerations\[0\] = inf'):
        time_scale([0.1], [math.inf], 0.1, 0.02)
    with pytest.raises(ValueError, match='max_speed'):
        time_scale([0.1], [0.0], 0.0, 0.02)
    with pytest.raises(ValueError, match='max_accel'):
        time_scale([0.1], [0.0], 0.1, [-1.0])


@pytest.mark.parametrize('vt, at', [([0.3, 0.15, -0.3, 0.0], [0.0] * 4),
                                    ([0.05, 0.0, -0.02, 0.01], [0.0, 0.08, 0.01, -0.05])])
def test_the_generator_scales_a_too_fast_target_with_time_scale(vt, at):
    # One scaling in the core: the transition's target_scale is time_scale's factor, for a
    # speed-bound and an acceleration-bound target.
    n, dt = 4, 0.01
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.full(n, 0.5))
    s = gen.step(dt, np.full(n, 0.5), vt, at)
    assert s.mode is StreamMode.TRANSITION
    assert s.target_scale == time_scale(vt, at, 0.1, 0.02) < M
    # A target already scaled by it is within the limits: not scaled again.
    k = s.target_scale
    gen.reset(np.full(n, 0.5))
    again = gen.step(dt, np.full(n, 0.5), np.multiply(vt, k), np.multiply(at, k * k))
    assert again.target_scale == 1.0


# ---------------------------------------------------------------- set_limits
class Recorder:
    """Runs a generator tick by tick, with the limits in force when each pair was made."""

    def __init__(self, gen):
        self.gen = gen
        self.x, self.v, self.a = [gen.strokes], [gen.velocities], [gen.accelerations]
        self.limits = [gen.limits]           # limits[k]: in force for the pair k-1 -> k
        self.pending, self.modes, self.samples = [gen.limits_pending], [gen.mode], [None]

    def tick(self, dt, target=None):
        before = self.gen.limits
        s = self.gen.stop(dt) if target is None else self.gen.step(dt, *target)
        self.x.append(s.strokes)
        self.v.append(s.velocities)
        self.a.append(s.accelerations)
        self.limits.append(before)
        self.pending.append(self.gen.limits_pending)
        self.modes.append(s.mode)
        self.samples.append(s)
        return s

    def violations(self, dt):
        """The stream rules on every consecutive pair, against the limits it was made under."""
        out = []
        for k in range(1, len(self.x)):
            faults = stream_violations([0.0, dt], self.x[k - 1:k + 1], self.v[k - 1:k + 1],
                                       self.a[k - 1:k + 1], *self.limits[k])
            out += [f'pair {k - 1} -> {k}: {f}' for f in faults]
        return out

    def sign_changes(self):
        v = np.array(self.v)
        return np.argwhere(v[1:] * v[:-1] < 0)


def ticks_to_take_effect(gen, dt):
    """The bound on the ticks until pending limits are in force, from the current state.

    A cylinder beyond the new speed limit brakes at A = min(old, new max_accel): the first
    tick from its acceleration a0, reaching at most |v0| + |a0| dt / 2 - A dt / 2, then
    A dt a tick, landing on the limit in the tick that would pass it. A cylinder within the
    speed limit (or only beyond the new max_accel) is within after one tick.
    """
    new, force = gen.new_limits, gen.limits
    vmax = np.minimum(new.max_speed, force.max_speed)
    amax = np.minimum(new.max_accel, force.max_accel)
    over = (np.abs(gen.velocities) + np.abs(gen.accelerations) * dt / 2 - amax * dt / 2
            - vmax) / (amax * dt)
    return 1 + max(0, int(np.max(np.ceil(over - 1e-6))))


def moving_target(x0, vt):
    return lambda k, dt: (x0 + vt * (k * dt), vt, np.zeros_like(vt))


def test_set_limits_before_the_first_reset_applies_at_once():
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=3)
    gen.set_limits([0.05, 0.06, 0.07], 0.01, stroke_max=2.0)
    assert not gen.limits_pending and gen.new_limits is gen.limits
    np.testing.assert_array_equal(gen.max_speed, [0.05, 0.06, 0.07])
    np.testing.assert_array_equal(gen.max_accel, 0.01)
    np.testing.assert_array_equal(gen.stroke_min, 0.0)         # None: kept
    np.testing.assert_array_equal(gen.stroke_max, 2.0)
    assert gen.reset([2.1, 1.0, 1.0]).strokes[0] == 2.0         # the new range clips
    with pytest.raises(ValueError, match='read-only'):
        gen.max_speed[0] = 1.0


def test_raised_limits_apply_at_once_and_tracking_goes_on():
    n, dt = 4, 0.01
    vt = np.array([0.08, -0.05, 0.02, 0.0])
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    target = moving_target(np.zeros(n), vt)
    gen.reset(*target(0, dt))
    rec = Recorder(gen)
    for k in range(1, 50):
        rec.tick(dt, target(k, dt))
    gen.set_limits(0.2, 0.05, -20.0, 20.0)
    assert not gen.limits_pending
    np.testing.assert_array_equal(gen.max_speed, 0.2)
    for k in range(50, 100):
        rec.tick(dt, target(k, dt))
    assert rec.violations(dt) == []
    assert all(m is StreamMode.TRACKING for m in rec.modes[1:])
    np.testing.assert_array_equal(rec.x[-1], target(99, dt)[0])


def test_lowered_speed_and_accel_while_moving_fast_brake_onto_them():
    n, dt = 6, 0.01
    vt = np.array([0.095, -0.08, 0.05, 0.0, 0.03, -0.1])
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    target = moving_target(np.zeros(n), vt)
    gen.reset(*target(0, dt))
    rec = Recorder(gen)
    for k in range(1, 100):
        rec.tick(dt, target(k, dt))
    new_speed = np.array([0.04, 0.04, 0.06, 0.04, 0.04, 0.05])
    gen.set_limits(new_speed, 0.01)
    assert gen.limits_pending
    np.testing.assert_array_equal(gen.max_speed, 0.1)                # still in force
    np.testing.assert_array_equal(gen.new_limits.max_speed, new_speed)
    bound = ticks_to_take_effect(gen, dt)
    # Cylinder 1, (0.095 - 0.04) m/s at 0.01 m/s^2: 5.5 s.
    assert bound == 1 + math.ceil((0.095 - 0.005 * dt - 0.04) / (0.01 * dt) - 1e-6)
    start = len(rec.x) - 1
    for k in range(100, 1200):
        s = rec.tick(dt, target(k, dt))
        if gen.limits_pending:
            # The target is judged by the new limits at once: time-scaled onto them.
            assert s.target_scale == time_scale(vt, np.zeros(n), new_speed, 0.01)
    assert rec.violations(dt) == []
    assert len(rec.sign_changes()) == 0
    switched = rec.pending.index(False, start + 1)
    assert switched - start == bound                 # braking at max_accel: no sooner
    np.testing.assert_array_equal(gen.max_speed, new_speed)
    np.testing.assert_array_equal(gen.max_accel, 0.01)
    # While pending, each cylinder beyond the new speed limit slows down every tick.
    v = np.abs(np.array(rec.v[start:switched + 1]))
    over = v[:-1] > new_speed
    assert np.all(np.diff(v, axis=0)[over] < 0)
    assert np.all(v[-1] <= new_speed * (1 + 1e-12))
    # After the switch: the new limits hold; the stream runs at the scaled target's speed.
    after = np.array(rec.v[switched:])
    assert np.all(np.abs(after) <= new_speed * (1 + 1e-9))
    assert np.all(np.abs(np.array(rec.a[switched:])) <= 0.01 * (1 + 1e-9))


def test_a_lowered_max_accel_alone_takes_effect_after_one_tick():
    n, dt = 3, 0.01
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.zeros(n), [0.01, 0.0, -0.01], [0.02, -0.015, 0.0])
    rec = Recorder(gen)
    gen.set_limits(0.1, 0.005)
    assert gen.limits_pending and ticks_to_take_effect(gen, dt) == 1
    rec.tick(dt, (np.full(n, 0.5), np.zeros(n), np.zeros(n)))
    assert not gen.limits_pending
    for _ in range(3000):
        rec.tick(dt, (np.full(n, 0.5), np.zeros(n), np.zeros(n)))
    assert rec.violations(dt) == [] and rec.modes[-1] is StreamMode.TRACKING


def test_repeated_set_limits_while_pending_the_newest_wins():
    n, dt = 3, 0.01
    vt = np.array([0.09, -0.09, 0.03])
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    target = moving_target(np.zeros(n), vt)
    gen.reset(*target(0, dt))
    rec = Recorder(gen)
    gen.set_limits(0.02, 0.01)
    assert gen.limits_pending
    for k in range(1, 101):                       # 1 s of braking: 0.09 -> ~0.08 m/s
        rec.tick(dt, target(k, dt))
    assert gen.limits_pending
    # A newer, less strict limit replaces it (in force: still the first ones).
    gen.set_limits(0.06, 0.02)
    assert gen.limits_pending and gen.new_limits.max_speed[0] == 0.06
    np.testing.assert_array_equal(gen.max_speed, 0.1)
    bound = ticks_to_take_effect(gen, dt)
    start = len(rec.x) - 1
    for k in range(101, 101 + bound):
        rec.tick(dt, target(k, dt))
    assert not gen.limits_pending and rec.pending.index(False, start + 1) - start <= bound
    np.testing.assert_array_equal(gen.max_speed, 0.06)
    # Lowered again, then raised back above the stream's speed before it gets there: at once.
    gen.set_limits(0.01, 0.02)
    for k in range(101 + bound, 111 + bound):
        rec.tick(dt, target(k, dt))
    assert gen.limits_pending
    gen.set_limits(0.1, 0.02)
    assert not gen.limits_pending and gen.new_limits is gen.limits
    for k in range(111 + bound, 2000):
        rec.tick(dt, target(k, dt))
    assert rec.violations(dt) == [] and len(rec.sign_changes()) == 0


def test_a_stop_while_limits_are_pending_brakes_onto_them_then_stops():
    n, dt = 4, 0.01
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.zeros(n), [0.1, -0.06, 0.03, 0.0])
    rec = Recorder(gen)
    gen.set_limits(0.05, 0.01)
    bound = ticks_to_take_effect(gen, dt)
    while rec.modes[-1] is not StreamMode.STOPPED:
        rec.tick(dt)
    assert rec.violations(dt) == [] and len(rec.sign_changes()) == 0
    assert rec.pending.index(False, 1) <= bound
    assert gen.velocities.tolist() == [0.0] * n


def test_a_narrowed_stroke_range_is_pending_until_the_strokes_are_inside():
    n, dt = 3, 0.01
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=n)
    # Cylinder 1 beyond the new range, cylinder 2 moving toward it too fast to stop inside
    # (0.1 m/s at 0.02 m/s^2 takes 0.25 m, 0.2 m are left).
    gen.reset([1.9, 1.6, 1.0], [0.0, 0.1, 0.0])
    rec = Recorder(gen)
    gen.set_limits(0.1, 0.02, 0.1, 1.8)
    assert gen.limits_pending
    np.testing.assert_array_equal(gen.stroke_max, 2.15)
    target = (np.array([1.95, 1.7, 0.05]), np.zeros(n), np.zeros(n))   # beyond it: aimed at it
    for _ in range(2000):
        rec.tick(dt, target)
    assert rec.violations(dt) == []
    assert not gen.limits_pending
    np.testing.assert_array_equal(gen.stroke_max, 1.8)
    switched = rec.pending.index(False, 1)
    x = np.array(rec.x)
    assert x[:switched, 1].max() > 1.8                   # it could not stop inside: overshoot
    assert np.all(x[switched:] <= 1.8 + 1e-9) and np.all(x[switched:] >= 0.1 - 1e-9)
    np.testing.assert_allclose(x[-1], [1.8, 1.7, 0.1], atol=1e-9)
    assert rec.modes[-1] is StreamMode.TRANSITION        # the target stays out of range


def test_a_knot_on_the_new_speed_limit_accelerating_beyond_it_is_not_within_it():
    # |v| and |a| are within the new limits, but v + a dt / 2 is not: from that knot no step
    # stays within max_speed dt under the new limits, so they wait one tick.
    n, dt = 2, 0.01
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    v0, a0 = np.array([0.05 - 0.02 * dt, -0.01]), np.array([0.02, 0.0])
    gen.reset(np.zeros(n), v0, a0)
    rec = Recorder(gen)
    # A target consistent with that start (a knot of a = 0.02): tracked, v = 0.05, a = 0.02.
    x1 = v0 * dt + (2 * a0 + a0) * dt * dt / 6
    s = rec.tick(dt, (x1, v0 + a0 * dt, a0))
    assert s.mode is StreamMode.TRACKING and s.velocities[0] == pytest.approx(0.05)
    gen.set_limits(0.05, 0.02)
    assert gen.limits_pending and ticks_to_take_effect(gen, dt) == 1
    rec.tick(dt)
    assert not gen.limits_pending and gen.velocities[0] <= 0.05
    for _ in range(200):
        rec.tick(dt)
    assert rec.violations(dt) == []
    # Moving with no tick yet: pending, and the first tick (on the limits in force) decides.
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.zeros(n), v0, a0)
    gen.set_limits(0.08, 0.02)
    assert gen.limits_pending
    gen.stop(dt)
    assert not gen.limits_pending


def test_new_limits_wait_for_a_cylinder_that_could_not_stop_in_the_new_range():
    # Within the new range but 0.2 m from its end at 0.1 m/s, which takes 0.25 m to stop:
    # the old range stays in force while it overshoots, the new one once it can stop in it.
    n, dt = 1, 0.01
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=n)
    gen.reset([1.5], [0.1])
    rec = Recorder(gen)
    rec.tick(dt, ([1.5 + 0.1 * dt], [0.1], [0.0]))
    gen.set_limits(0.1, 0.02, 0.0, 1.7)
    assert gen.limits_pending
    for _ in range(2000):
        rec.tick(dt, ([1.6], [0.0], [0.0]))
    assert rec.violations(dt) == []
    x = np.array(rec.x)[:, 0]
    switched = rec.pending.index(False, 2)
    assert x.max() > 1.7 and np.all(x[switched:] <= 1.7)
    assert rec.modes[-1] is StreamMode.TRACKING and x[-1] == 1.6


def test_set_limits_refuses_bad_values_and_changes_nothing():
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=3)
    gen.reset([1.0] * 3, [0.08] * 3)
    gen.set_limits(0.05, 0.02)
    assert gen.limits_pending
    pending = gen.new_limits
    with pytest.raises(ValueError, match=r'max_speed = \[0.05, 0.0, 0.05\]'):
        gen.set_limits([0.05, 0.0, 0.05], 0.02)
    with pytest.raises(ValueError, match='max_accel = '):
        gen.set_limits(0.05, math.nan)
    with pytest.raises(ValueError, match=r'max_speed: expected a scalar or shape \(3,\)'):
        gen.set_limits([0.05, 0.05], 0.02)
    with pytest.raises(ValueError, match='stroke_min < stroke_max'):
        gen.set_limits(0.05, 0.02, 1.0, 0.5)
    with pytest.raises(ValueError, match=r'stroke_min\[1\] = 3, stroke_max\[1\] = 4: the new '
                                         r'range does not overlap the range in force \[0, '
                                         r'2.15\] \(cylinder 2\)'):
        gen.set_limits(0.05, 0.02, [0.0, 3.0, 0.0], [2.15, 4.0, 2.15])
    assert gen.limits_pending and gen.new_limits is pending
    np.testing.assert_array_equal(gen.max_speed, 0.1)


@st.composite
def limit_changes(draw):
    """Limits, a target moving at constant velocity (the stream on it), and limit changes."""
    n = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    vmax, amax = rng.uniform(0.02, 0.2, n), rng.uniform(0.005, 0.05, n)
    vt = rng.uniform(-1, 1, n) * vmax * draw(st.sampled_from([0.3, 0.7, 0.95]))
    dt = draw(st.sampled_from([0.001, 0.01]))
    ticks = draw(st.integers(200, 1500))
    changes = []
    for _ in range(draw(st.integers(1, 5))):
        at = draw(st.integers(0, ticks - 1))
        speed = vmax * np.exp(rng.uniform(-2.5, 1.0, n)) if rng.random() < 0.7 else vmax
        accel = amax * np.exp(rng.uniform(-2.5, 1.0, n)) if rng.random() < 0.7 else amax
        # The range: changed around the strokes, never across them (the bound then holds).
        span = rng.uniform(30.0, 60.0) if rng.random() < 0.3 else None
        changes.append((at, speed, accel, span))
    stops = sorted(draw(st.lists(st.integers(0, ticks - 1), max_size=2)))
    return n, vmax, amax, vt, dt, ticks, sorted(changes, key=lambda c: c[0]), stops


@settings(max_examples=60, deadline=None)
@given(case=limit_changes())
# A random run's case: max_accel falls to a third mid catch-up, so the stream passes the target
# (4 mm ahead) and its new plan reverses to fall back behind it, with no limits pending: a
# reversal of the plan's own, not of the braking onto new limits.
@example(case=(1, np.array([0.06314077]), np.array([0.04049119]), np.array([0.00841204]), 0.01,
               296, [(0, np.array([0.01641944]), np.array([0.02395176]), None),
                     (0, np.array([0.15567381]), np.array([0.05625464]), None),
                     (0, np.array([0.04489156]), np.array([0.0832506]), None),
                     (130, np.array([0.02944936]), np.array([0.01413202]), None),
                     (251, np.array([0.02718548]), np.array([0.0199939]), 35.15993566780755)],
               [0]))
def test_random_limit_changes_at_random_times_keep_every_rule(case):
    n, vmax, amax, vt, dt, ticks, changes, stops = case
    note(repr((n, vmax.tolist(), amax.tolist(), vt.tolist(), dt, ticks, changes, stops)))
    gen = SetpointGenerator(vmax, amax, -100.0, 100.0)
    target = moving_target(np.zeros(n), vt)
    gen.reset(*target(0, dt))
    rec = Recorder(gen)
    # stops: a stop of 100 ticks at each (no target), then the target again.
    stopped = set()
    for s in stops:
        stopped.update(range(s, s + 100))
    deadline = None                               # tick by which pending limits are in force
    changes = list(changes)
    for k in range(1, ticks + 1):
        while changes and changes[0][0] < k:
            _, speed, accel, span = changes.pop(0)
            lo = hi = None
            if span is not None:
                lo, hi = gen.strokes - span, gen.strokes + span
            gen.set_limits(speed, accel, lo, hi)
            deadline = k - 1 + ticks_to_take_effect(gen, dt) if gen.limits_pending else None
            event('pending' if gen.limits_pending else 'at once')
        rec.tick(dt, None if k in stopped else target(k, dt))
        if deadline is not None:
            assert gen.limits_pending or k <= deadline
            assert k < deadline or not gen.limits_pending, 'the new limits took too long'
            if not gen.limits_pending:
                deadline = None
    faults = rec.violations(dt)
    assert faults == [], faults[:3]
    # Braking onto new limits never reverses a cylinder (the plan itself may, after the
    # limits made it pass a moving target).
    braking = [(k, i) for k, i in rec.sign_changes() if rec.pending[k] or rec.pending[k + 1]]
    assert braking == [], braking[:3]
