"""A tick of another length in a transition (a missed tick, a new rate); a stroke end ahead.

The plan's phases are tried in whole ticks of the new dt (exactly checked) before a full
search: back on the old dt after a missed tick that served in every case here, on a coarser
grid in phase 1 and the cruise, on a ten times finer one in most cases.
The stream stays safe and rejoins the target at about the time the plan said. (One missed tick
used to cost two full searches in a row: the longer tick, then the one back on the old dt.)
"""

from hypothesis import example, given, note, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core.stream import SetpointGenerator, StreamMode, stream_violations

N = 27
X0 = np.linspace(0.8, 1.2, N)
JUMP = np.linspace(-0.02, 0.03, N)
ZERO = np.zeros(N)


def run(vmax, amax, x0, target, dts, start=None):
    """A generator from ``x0`` (velocities ``start``, default at rest) stepping ``dts`` (s)
    toward ``target(t)`` -> (x, v), at no acceleration: the generator, the output times and
    samples, and the number of full plan searches at each step."""
    gen = SetpointGenerator(vmax, amax, 0.0, 2.15)
    searches = []
    search = gen._search

    def counted(err, bracket=None):
        searches[-1] += bracket is None          # a full search: its coarse pass
        return search(err, bracket)
    gen._search = counted
    t, times, samples = 0.0, [0.0], [gen.reset(x0, start)]
    zero = np.zeros(len(x0))
    for dt in dts:
        searches.append(0)
        t += dt
        x, v = target(t)
        samples.append(gen.step(dt, x, v, zero))
        times.append(t)
    return gen, np.array(times), samples, searches


def transition(dts, target=lambda t: X0 + JUMP):
    """``run`` from rest at X0 toward ``target(t)`` at rest (0.1 m/s, 0.02 m/s^2)."""
    return run(np.full(N, 0.1), np.full(N, 0.02), X0, lambda t: (target(t), ZERO), dts)


def assert_safe(gen, times, samples):
    x, v, a = (np.array([getattr(s, name) for s in samples])
               for name in ('strokes', 'velocities', 'accelerations'))
    assert stream_violations(times, x, v, a, gen.max_speed, gen.max_accel, gen.stroke_min,
                             gen.stroke_max) == []


def rejoined_at(times, samples):
    return next(t for t, s in zip(times, samples) if s.mode is StreamMode.TRACKING)


@pytest.mark.parametrize('missed_at', [5, 20, 100, 150, 200, 230])
def test_a_missed_tick_costs_at_most_one_search_and_keeps_the_arrival(missed_at):
    dt = 0.01
    steady = [dt] * 600
    _, times, samples, _ = transition(steady)
    planned = rejoined_at(times, samples)
    assert planned > 2.3                                 # the whole range is mid transition
    dts = steady[:missed_at] + [2 * dt] + steady[missed_at + 2:]
    gen, times, samples, searches = transition(dts)
    assert_safe(gen, times, samples)
    assert searches[0] == 1                              # the first plan
    assert searches[missed_at + 1] == 0                  # back on dt: the plan regridded
    early = missed_at < 100                              # phase 1 (accelerating)
    assert sum(searches) == (1 if early else searches[missed_at] + 1) <= 2
    assert samples[missed_at].mode is StreamMode.TRANSITION
    assert abs(rejoined_at(times, samples) - planned) <= 2 * dt
    np.testing.assert_allclose(samples[-1].strokes, X0 + JUMP, rtol=0, atol=1e-12)


def test_a_finer_rate_mid_transition_keeps_the_plan_mostly():
    fast, slow = 0.001, 0.01
    _, times, samples, _ = transition([slow] * 600)
    planned = rejoined_at(times, samples)
    kept = 0
    for at in (10, 50, 100, 150, 200, 230):
        gen, times, samples, searches = transition([slow] * at + [fast] * 6000)
        assert_safe(gen, times, samples)
        assert sum(searches) <= 2
        kept += sum(searches) == 1                       # the first plan only
        assert abs(rejoined_at(times, samples) - planned) <= 2 * slow
    assert kept >= 4                                     # (4 of the 6 when written)


def test_a_coarser_rate_mid_transition_is_safe_and_arrives():
    fast, slow = 0.001, 0.01
    _, times, samples, _ = transition([fast] * 6000)
    planned = rejoined_at(times, samples)
    for at in (100, 1000, 2000):
        gen, times, samples, searches = transition([fast] * at + [slow] * 600)
        assert_safe(gen, times, samples)
        assert sum(searches) <= 2
        assert abs(rejoined_at(times, samples) - planned) <= 2 * slow


def test_a_plan_the_new_tick_cannot_keep_is_searched_anew():
    """The target jumps back at the longer tick: no regridded plan gets there within
    max_accel, so the stream searches a new one, and stays safe."""
    dt = 0.01
    dts = [dt] * 100 + [2 * dt] + [dt] * 900
    jump_back = sum(dts[:101]) - 1e-9

    def target(t):
        return X0 + (JUMP if t < jump_back else -JUMP)
    gen, times, samples, searches = transition(dts, target)
    assert_safe(gen, times, samples)
    assert searches[100] == 1 and sum(searches) == 2
    np.testing.assert_allclose(samples[-1].strokes, X0 - JUMP, rtol=0, atol=1e-12)


@st.composite
def missed_ticks(draw):
    n = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    vmax, amax = rng.uniform(0.05, 0.2, n), rng.uniform(0.02, 0.05, n)
    x0 = rng.uniform(0.5, 1.5, n)
    jump = rng.normal(0.0, 0.01, n)
    vt = rng.uniform(-0.3, 0.3, n) * vmax * draw(st.sampled_from([0.0, 1.0]))
    dt = draw(st.sampled_from([0.001, 0.01]))
    # Each tick 1, 2 or 3 grid periods long (missed ticks), at a drawn rate of misses.
    miss = draw(st.sampled_from([0.01, 0.05, 0.3]))
    steps = rng.choice([1, 2, 3], size=int(round(8.0 / dt)), p=[1 - miss, 0.7 * miss, 0.3 * miss])
    return n, vmax, amax, x0, jump, vt, dt, miss, steps


@settings(max_examples=15, deadline=None)
@given(case=missed_ticks())
def test_missed_ticks_in_any_transition_keep_every_rule_and_rejoin(case):
    n, vmax, amax, x0, jump, vt, dt, miss, steps = case
    note(repr((n, vmax.tolist(), amax.tolist(), x0.tolist(), jump.tolist(), vt.tolist(), dt,
               miss)))

    def target(t):
        return x0 + jump + vt * t, vt
    _, times, samples, _ = run(vmax, amax, x0, target, np.full(len(steps), dt))
    planned = rejoined_at(times, samples)
    gen, times, samples, _ = run(vmax, amax, x0, target, steps * dt)
    assert_safe(gen, times, samples)
    if miss <= 0.05:
        # Later, not stuck: with 5 % of the ticks missed a transition took up to 11 % longer in
        # a sample of 40 cases (the same order with a full search at every new dt). With 30 %
        # missed, a moving target may not be rejoined at all: every rule still holds.
        assert rejoined_at(times, samples) <= 1.3 * planned + 30 * dt
        assert samples[-1].mode is StreamMode.TRACKING


def end_case(seed, n, dt, up, found):
    """A target tracked from the start at speed into stroke_max (``up``) or stroke_min: the rng
    (for more draws), vmax, amax, x0, vt, and the time to the end and to a stop there (s).
    Seed 0 is the case ``found`` (vmax, amax, speed, room to the end) for one cylinder."""
    rng = np.random.default_rng(seed)
    vmax, amax = rng.uniform(0.02, 0.1, n), rng.uniform(0.01, 0.05, n)
    speed = rng.uniform(0.2, 0.9, n) * vmax
    room = speed * speed / (2 * amax) + 4 * speed * dt + rng.uniform(0.2, 2.0, n) * speed
    if seed == 0:
        vmax, amax, speed, room = (np.array([value]) for value in found)
    x0 = 2.15 - room if up else room
    vt = speed if up else -speed
    seconds = float(np.max(room / speed)) + 2.0 * float(np.max(speed / amax))
    return rng, vmax, amax, x0, vt, seconds


@settings(max_examples=12, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(1, 2 ** 32 - 1), dt=st.sampled_from([0.001, 0.01]),
       up=st.booleans())
# The case a random run found: tracked at 0.042 m/s into stroke_max, the stream was on the
# target 0.4 mm before it, then jumped to -25 m/s^2 to stay in range.
@example(n=1, seed=0, dt=0.01, up=True)
def test_a_target_tracked_into_a_stroke_end_keeps_every_rule(n, seed, dt, up):
    """At a constant dt (missed ticks: the next test)."""
    _, vmax, amax, x0, vt, seconds = end_case(seed, n, dt, up, (0.1346531, 0.0171404,
                                                                0.0421828, 2.15 - 0.5419))
    steps = np.ones(int((seconds + 1.0) / dt), dtype=int)
    gen, times, samples, _ = run(vmax, amax, x0, lambda t: (x0 + vt * t, vt), steps * dt,
                                 start=vt)
    assert samples[1].mode is StreamMode.TRACKING
    assert_safe(gen, times, samples)
    end = samples[-1]                                     # at rest, on the end it ran into
    assert np.abs(end.velocities).max() < 1e-7            # (creeping onto it, _LATE_TICKS)
    np.testing.assert_allclose(end.strokes, 2.15 if up else 0.0, rtol=0, atol=1e-6)


@settings(max_examples=12, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(1, 2 ** 32 - 1), dt=st.sampled_from([0.001, 0.01]),
       up=st.booleans(), miss=st.sampled_from([0.1, 0.3]))
# A case like those of the run that found it: braking at 1 kHz onto stroke_min with a plan
# tight to it, a 2 ms tick left no knot within max_accel in range, and the stream jumped to
# 0.57 m/s^2 (max_accel 0.044), 13 times the limit (on main before the fix).
@example(n=1, seed=0, dt=0.001, up=False, miss=0.1)
def test_missed_ticks_near_a_stroke_end_keep_every_rule(n, seed, dt, up, miss):
    """A target tracked into a stroke end, with missed ticks: each knot near the end can still
    stop in range if the next tick is _LATE_TICKS as long."""
    rng, vmax, amax, x0, vt, seconds = end_case(seed, n, dt, up,
                                                (0.0551103, 0.0443439, 0.0165, 0.2))
    seconds += 2.0
    # Ticks of one or two periods: the design's margin (three-period ticks broke max_accel in
    # one random case of 40 with 30 % missed, docs/stream.md).
    steps = rng.choice([1, 2], size=int(seconds / dt), p=[1 - miss, miss])
    gen, times, samples, _ = run(vmax, amax, x0, lambda t: (x0 + vt * t, vt), steps * dt,
                                 start=vt)
    assert_safe(gen, times, samples)
    end = samples[-1]                                     # onto the end it ran into
    np.testing.assert_allclose(end.strokes, 2.15 if up else 0.0, rtol=0, atol=1e-5)
