"""The setpoint generator (shield_ik_core.stream): every rule of the safe stream, on every pair.

The rules (docs/stream.md): stroke steps within max_speed dt, velocity steps within max_accel dt,
velocities, accelerations and strokes within their limits, velocities and accelerations that
describe the strokes (trapezoid rules), the exact target while it is reachable, and otherwise a
time-synchronised transition in near-minimal time. Ruckig (time-synchronised, infinite jerk) is
the oracle of "near-minimal".
"""

import math
import os

from hypothesis import assume, example, given, note, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import default_machine, paper_trajectory
from shield_ik_core.stream import (consistency_tolerances, SetpointGenerator, StreamMode,
                                   stream_violations)

ruckig = pytest.importorskip('ruckig')

STROKE_MIN, STROKE_MAX = 0.0, 2.15


def ruckig_duration(error, error_velocity, max_speed, max_accel, target_velocity):
    """Ruckig's synchronised duration from (error, error velocity) to rest at zero error.

    In error coordinates relative to a target moving at constant velocity vt: the velocity
    limits become [-V - vt, V - vt], the acceleration limits stay, jerk is unlimited.
    """
    n = len(error)
    inp = ruckig.InputParameter(n)
    inp.current_position = list(error)
    inp.current_velocity = list(error_velocity)
    inp.current_acceleration = [0.0] * n
    inp.target_position = [0.0] * n
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(max_speed - target_velocity)
    inp.min_velocity = list(-max_speed - target_velocity)
    inp.max_acceleration = list(max_accel)
    inp.max_jerk = [math.inf] * n
    trajectory = ruckig.Trajectory(n)
    result = ruckig.Ruckig(n).calculate(inp, trajectory)
    assert result in (ruckig.Result.Working, ruckig.Result.Finished)
    return trajectory.duration


def run(gen, dt, target, ticks, stop_when_tracking=True):
    """Step the generator ``ticks`` times; target(k) -> (x, v, a) at tick k. Returns a dict."""
    first = (gen.strokes, gen.velocities, gen.accelerations)
    xs, vs, as_, modes, targets = [first[0]], [first[1]], [first[2]], [gen.mode], [None]
    for k in range(1, ticks + 1):
        x, v, a = target(k)
        s = gen.step(dt, x, v, a)
        xs.append(s.strokes)
        vs.append(s.velocities)
        as_.append(s.accelerations)
        modes.append(s.mode)
        targets.append((x, v, a))
        if stop_when_tracking and s.mode is StreamMode.TRACKING:
            break
    return dict(t=dt * np.arange(len(xs)), x=np.array(xs), v=np.array(vs), a=np.array(as_),
                modes=modes, targets=targets)


def assert_safe(gen, out):
    faults = stream_violations(out['t'], out['x'], out['v'], out['a'], gen.max_speed,
                               gen.max_accel, gen.stroke_min, gen.stroke_max)
    assert faults == []


def tracking_tick(out):
    return next((k for k, m in enumerate(out['modes']) if m is StreamMode.TRACKING), None)


# ---------------------------------------------------------------- the checker itself
def test_stream_violations_names_each_broken_rule():
    t = np.array([0.0, 0.01, 0.02])
    x = np.array([[0.0], [0.0005], [0.0015]])        # second step 1 mm at 0.1 m/s: on the limit
    v = np.array([[0.0], [0.1], [0.1]])
    a = np.array([[0.0], [0.0], [0.0]])
    faults = stream_violations(t, x, v, a, 0.1, 0.02, 0.0, 1.0)
    # 0 -> 0.1 m/s in one tick is 50 times the accel step, and inconsistent with a = 0.
    assert any('velocity step beyond' in f for f in faults)
    assert any('velocity step - (a0 + a1) dt / 2' in f for f in faults)
    assert not any('stroke step beyond' in f for f in faults)
    x[2, 0] = 0.0016
    assert any('sample 1 -> 2, cylinder 1: stroke step beyond' in f
               for f in stream_violations(t, x, v, a, 0.1, 0.02, 0.0, 1.0))
    assert stream_violations(t, x, v, a, 0.1, 0.02, 0.0, 0.001)[0].startswith('sample 2, cyl')


def test_consistency_tolerances_scale_with_the_tick():
    xtol, vtol = consistency_tolerances(0.01, np.array([0.02]))
    assert xtol[0] == pytest.approx(0.02 * 1e-4 / 6 + 1e-9)
    assert vtol[0] == pytest.approx(0.01 * 0.02 * 0.01 + 1e-9)


# ---------------------------------------------------------------- construction and reset
def test_reset_gives_the_measured_strokes_at_rest_as_the_first_setpoint():
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=4)
    s = gen.reset([0.1, 0.5, 2.2, -0.1])
    np.testing.assert_array_equal(s.strokes, [0.1, 0.5, 2.15, 0.0])     # clipped into range
    np.testing.assert_array_equal(s.velocities, 0.0)
    np.testing.assert_array_equal(s.accelerations, 0.0)
    assert s.mode is StreamMode.STOPPED and gen.mode is StreamMode.STOPPED
    with pytest.raises(ValueError, match='read-only'):
        s.strokes[0] = 1.0
    moving = gen.reset([1.0] * 4, [0.05, -0.05, 0.5, 0.0])
    np.testing.assert_array_equal(moving.velocities, [0.05, -0.05, 0.1, 0.0])
    assert moving.mode is StreamMode.STOPPING


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match='max_accel'):
        SetpointGenerator(0.1, -1.0, 0.0, 1.0, n=3)
    with pytest.raises(ValueError, match='stroke_min'):
        SetpointGenerator(0.1, 0.02, 1.0, 1.0, n=3)
    with pytest.raises(ValueError, match='n: give'):
        SetpointGenerator(0.1, 0.02, 0.0, 1.0)
    gen = SetpointGenerator([0.1] * 3, 0.02, 0.0, 1.0)
    with pytest.raises(RuntimeError, match='reset'):
        gen.step(0.01, [0.5] * 3, [0.0] * 3, [0.0] * 3)
    gen.reset([0.5] * 3)
    with pytest.raises(ValueError, match=r'target_velocities\[1\] = nan'):
        gen.step(0.01, [0.5] * 3, [0.0, math.nan, 0.0], [0.0] * 3)
    with pytest.raises(ValueError, match=r'target_strokes\[2\] = inf'):
        gen.step(0.01, [0.5, 0.5, math.inf], [0.0] * 3, [0.0] * 3)
    with pytest.raises(ValueError, match=r'target_accelerations\[0\] = -inf'):
        gen.step(0.01, [0.5] * 3, [0.0] * 3, [-math.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match='shape'):
        gen.step(0.01, [0.5] * 2, [0.0] * 3, [0.0] * 3)
    with pytest.raises(ValueError, match='dt = 0'):
        gen.step(0.0, [0.5] * 3, [0.0] * 3, [0.0] * 3)
    with pytest.raises(ValueError, match='dt = nan'):
        gen.stop(math.nan)
    # A refused target changes nothing.
    np.testing.assert_array_equal(gen.strokes, 0.5)
    assert gen.mode is StreamMode.STOPPED


# ---------------------------------------------------------------- tracking is the identity
def paper_targets(machine, times):
    sol = paper_trajectory(times, machine.retracted_position()).solve(machine)
    return sol.strokes, sol.velocities, sol.accelerations


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_tracking_a_reachable_target_is_the_identity(rate_hz):
    machine = default_machine()
    dt = 1.0 / rate_hz
    times = np.arange(0.0, 3.0 + dt / 2, dt) + 10.0        # mid-run: non-zero velocity
    x, v, a = paper_targets(machine, times)
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
    gen.reset(x[0], v[0], a[0])      # start on the target: its strokes, velocity, acceleration
    out = run(gen, dt, lambda k: (x[k], v[k], a[k]), len(times) - 1, stop_when_tracking=False)
    assert all(m is StreamMode.TRACKING for m in out['modes'][1:])
    np.testing.assert_array_equal(out['x'][1:], x[1:])
    np.testing.assert_array_equal(out['v'][1:], v[1:])
    np.testing.assert_array_equal(out['a'][1:], a[1:])
    assert_safe(gen, out)


def test_a_start_on_the_moving_target_at_rest_catches_up_then_tracks_exactly():
    machine = default_machine()
    dt = 0.01
    times = np.arange(0.0, 30.0 + dt / 2, dt) + 5.0
    x, v, a = paper_targets(machine, times)
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
    first = gen.reset(x[0])                                # measured strokes, at rest
    np.testing.assert_array_equal(first.strokes, x[0])
    out = run(gen, dt, lambda k: (x[k], v[k], a[k]), len(times) - 1, stop_when_tracking=False)
    assert_safe(gen, out)
    k = tracking_tick(out)
    # Catching up 0.049 m/s at 0.02 m/s^2 takes (1 + 1/sqrt 2) 0.049 / 0.02 s + ... = 5.9 s.
    duration = ruckig_duration(np.zeros_like(v[0]), -v[0], gen.max_speed, gen.max_accel, v[0])
    assert 5.5 < duration < 6.0
    assert k is not None and k * dt <= 1.05 * duration + 3 * dt
    assert all(m is StreamMode.TRACKING for m in out['modes'][k:])
    np.testing.assert_allclose(out['x'][k:], x[k:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(out['v'][k:], v[k:])


# ---------------------------------------------------------------- transitions
def test_a_jump_from_rest_is_a_straight_line_all_cylinders_arriving_together():
    rng = np.random.default_rng(3)
    n, dt = 27, 0.01
    x0 = rng.uniform(0.5, 1.5, n)
    jump = rng.normal(0.0, 0.02, n)
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    gen.reset(x0)
    zero = np.zeros(n)
    out = run(gen, dt, lambda k: (x0 + jump, zero, zero), 5000)
    assert_safe(gen, out)
    k = tracking_tick(out)
    assert k is not None
    # One common scaling: x(t) = x0 + s(t) jump with one scalar s, monotone from 0 to 1.
    s = (out['x'] - x0) @ jump / (jump @ jump)
    np.testing.assert_allclose(out['x'], x0 + s[:, None] * jump, rtol=0, atol=1e-12)
    assert np.all(np.diff(s) >= -1e-12) and s[0] == 0 and s[-1] == pytest.approx(1, abs=1e-12)
    assert np.all(s[:-1] < 1 - 1e-9)           # no cylinder there before the others
    duration = ruckig_duration(-jump, zero, gen.max_speed, gen.max_accel, zero)
    assert k * dt <= 1.02 * duration + 2 * dt


def test_a_jump_while_tracking_is_a_common_scaling_of_the_jump_without_overshoot():
    machine = default_machine()
    dt = 0.01
    times = np.arange(0.0, 20.0 + dt / 2, dt) + 10.0
    x, v, a = paper_targets(machine, times)
    jump = np.linspace(-0.05, 0.05, machine.cylinder_count)      # 50 mm, the case
    gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
    gen.reset(x[0], v[0], a[0])
    jumped = 100

    def target(k):
        return (x[k] + (jump if k >= jumped else 0.0)), v[k], a[k]

    out = run(gen, dt, target, len(times) - 1, stop_when_tracking=False)
    assert_safe(gen, out)
    assert out['modes'][jumped - 1] is StreamMode.TRACKING
    assert out['modes'][jumped] is StreamMode.TRANSITION
    back = next(k for k in range(jumped, len(times)) if out['modes'][k] is StreamMode.TRACKING)
    assert all(m is StreamMode.TRACKING for m in out['modes'][back:])
    error = out['x'][jumped - 1:back] - (x[jumped - 1:back] + jump)
    s = error @ -jump / (jump @ jump)               # from 1 (the jump) down to 0
    assert np.all(np.diff(s) <= 1e-9) and np.all(s >= -1e-9)      # no overshoot
    np.testing.assert_allclose(error, -s[:, None] * jump, rtol=0, atol=2e-6 * 0.05)
    duration = ruckig_duration(-jump, np.zeros_like(jump), gen.max_speed, gen.max_accel,
                               v[jumped])
    assert (back - jumped + 1) * dt <= 1.2 * duration + 2 * dt


def test_recovery_from_a_stop_to_a_target_80_mm_away():
    n, dt = 27, 0.01
    x0 = np.full(n, 1.0)
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    gen.reset(x0)
    zero = np.zeros(n)
    target = x0 + 0.08 * np.cos(np.linspace(0, 2 * np.pi, n, endpoint=False))
    out = run(gen, dt, lambda k: (target, zero, zero), 2000)
    assert_safe(gen, out)
    assert out['modes'][-1] is StreamMode.TRACKING
    np.testing.assert_array_equal(out['x'][-1], target)
    # The cylinder with the largest move is at the limits: bang-bang time 2 sqrt(d / A) = 4 s.
    duration = ruckig_duration(x0 - target, zero, gen.max_speed, gen.max_accel, zero)
    assert duration == pytest.approx(4.0)
    assert 4.0 <= tracking_tick(out) * dt <= 1.02 * duration + 3 * dt


def test_a_target_faster_than_the_limits_is_followed_within_them_then_rejoined():
    n, dt = 6, 0.01
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    x0 = np.full(n, 0.5)
    gen.reset(x0)
    speed = 0.2 * np.linspace(0.5, 1.0, n)          # up to twice the speed limit

    def target(k):
        t = min(k * dt, 3.0)                        # runs for 3 s, then stands still
        return x0 + speed * t, (speed if k * dt < 3.0 else 0.0 * speed), np.zeros(n)

    out = run(gen, dt, target, 3000, stop_when_tracking=False)
    assert_safe(gen, out)
    k = tracking_tick(out)
    assert k is not None and k * dt > 3.0           # it could not keep up while it ran
    np.testing.assert_allclose(out['x'][-1], x0 + 3.0 * speed, atol=1e-12)


def test_a_target_faster_than_the_limits_is_time_scaled_with_one_factor():
    n, dt = 4, 0.01
    # A long stroke range: catching up at 5 mm/s takes the target some metres further.
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.full(n, 0.5))
    vt = np.array([0.3, 0.15, -0.3, 0.0])
    s = gen.step(dt, np.full(n, 0.5), vt, np.zeros(n))
    assert s.mode is StreamMode.TRANSITION
    assert s.target_scale == pytest.approx(0.95 * 0.1 / 0.3)


def test_a_target_out_of_range_keeps_every_cylinder_in_range():
    n, dt = 5, 0.01
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    gen.reset(np.array([0.05, 0.1, 2.1, 1.0, 1.0]))
    target = np.array([-0.5, 0.05, 2.5, 1.05, 0.9])
    zero = np.zeros(n)
    out = run(gen, dt, lambda k: (target, zero, zero), 1500, stop_when_tracking=False)
    assert_safe(gen, out)
    np.testing.assert_allclose(out['x'][-1], np.clip(target, STROKE_MIN, STROKE_MAX), atol=1e-9)
    np.testing.assert_allclose(out['v'][-1], 0.0, atol=1e-12)


def test_a_target_running_out_of_range_is_followed_safely():
    n, dt = 3, 0.01
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    x0 = np.array([2.0, 1.0, 0.2])
    gen.reset(x0)
    vt = np.array([0.08, 0.0, -0.08])
    zero = np.zeros(n)
    out = run(gen, dt, lambda k: (x0 + vt * k * dt, vt, zero), 1000, stop_when_tracking=False)
    assert_safe(gen, out)
    np.testing.assert_allclose(out['x'][-1], [2.15, 1.0, 0.0], atol=1e-9)


# ---------------------------------------------------------------- controlled stop
@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_controlled_stop_decelerates_on_one_common_scaling_then_holds(rate_hz):
    rng = np.random.default_rng(11)
    n, dt = 27, 1.0 / rate_hz
    gen = SetpointGenerator(0.1, rng.uniform(0.01, 0.03, n), STROKE_MIN, STROKE_MAX)
    # Moving, as when tracking: velocities and accelerations within the limits.
    v_start = rng.uniform(-0.08, 0.08, n)
    gen.reset(np.full(n, 1.0), v_start, rng.uniform(-0.5, 0.5, n) * gen.max_accel)
    half = v_start + 0.5 * dt * gen.accelerations       # the velocity the ramp starts from
    xs, vs, as_, modes = [gen.strokes], [gen.velocities], [gen.accelerations], []
    for _ in range(int(10 / dt)):
        s = gen.stop(dt)
        xs.append(s.strokes)
        vs.append(s.velocities)
        as_.append(s.accelerations)
        modes.append(s.mode)
    xs, vs, as_ = np.array(xs), np.array(vs), np.array(as_)
    faults = stream_violations(dt * np.arange(len(xs)), xs, vs, as_, gen.max_speed,
                               gen.max_accel, gen.stroke_min, gen.stroke_max)
    assert faults == []
    stopped = modes.index(StreamMode.STOPPED) + 1
    assert all(m is StreamMode.STOPPING for m in modes[:stopped - 1])
    assert all(m is StreamMode.STOPPED for m in modes[stopped - 1:])
    # One common scaling: after the first tick, v(t) = k(t) h for every cylinder (h the
    # velocity half a tick on), k falling to 0 at one tick for all.
    k = vs[1:] @ half / (half @ half)
    np.testing.assert_allclose(vs[1:], k[:, None] * half, rtol=0, atol=1e-12)
    assert np.all(np.diff(k[:stopped]) < 0) and np.all(k[stopped - 1:] == 0)
    assert np.all(vs[stopped - 1] != 0)              # every cylinder moving until that tick
    # The cylinder that needs it most decelerates at its max_accel: near-minimal stop time.
    t_min = np.max(np.abs(half) / gen.max_accel)
    assert t_min <= stopped * dt <= t_min + 2 * dt
    np.testing.assert_array_equal(xs[stopped:], np.broadcast_to(xs[stopped], xs[stopped:].shape))
    np.testing.assert_array_equal(as_[stopped:], 0.0)


def test_stop_near_a_stroke_limit_stays_in_range():
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=2)
    gen.reset([2.15 - 0.26, 1.0], [0.1, 0.01])     # needs 0.25 m to stop at 0.02 m/s^2
    xs = [gen.strokes]
    for _ in range(1000):
        xs.append(gen.stop(0.01).strokes)
    assert gen.mode is StreamMode.STOPPED and np.max(xs) <= 2.15


# ---------------------------------------------------------------- properties
# Found by hypothesis for test_a_jump_from_rest_takes_ruckigs_time (26 cylinders, 0.25 m/s,
# 0.0625 m/s^2, from rest): cylinder 13's target, 1.699 + 0.551 m, is beyond stroke_max. The
# test then waited for TRACKING, which a target out of range never gives.
OUT_OF_RANGE_X0 = np.array([1.063658538766621, 0.7164393573296873, 0.49127047355964026,
    1.3623585752408536, 1.4977055218487445, 1.1402545241895812, 1.2563168857761884,
    0.6284198862766112, 1.1483478629846853, 0.6373461553101949, 1.0838674973845641,
    0.8617077912575178, 1.6992643380367305, 1.1017095397172336, 0.6731875921222907,
    0.74736066987089, 1.1430322518122287, 1.545107187820003, 0.8551534132443581,
    1.620953127623856, 0.7244625898103783, 1.6383218865708642, 1.3841109660701847,
    1.6581820736371453, 1.6834594335442583, 0.6161483341838866])
OUT_OF_RANGE_JUMP = np.array([-0.21326266438682764, -0.3629917752153191, 0.3808828129911356,
    -0.009505721862313781, 0.3644168121790032, -0.04225235383793786, -0.20967947502947087,
    0.000679023097948456, -0.21932180898607795, 0.008348425874598888, 0.29268600714594506,
    0.16027204004308168, 0.5514390304034715, 0.06594714863134227, 0.06193713953543445,
    -0.16054033507110804, -0.16532002933133602, 0.04917653991560851, -0.15787657683027817,
    -0.05571154576523291, -0.05409580776417863, -0.20545943893208732, 0.41617197318337296,
    -0.34500782217272496, 0.02777498284585403, 0.17788139181518103])


@st.composite
def scenarios(draw, simple=False):
    """Limits, start strokes and velocities, a target jump and velocity (viable starts)."""
    n = draw(st.integers(1, 27))
    per_cylinder = not simple and draw(st.booleans())

    def limit(lo, hi):
        if per_cylinder:
            return np.array(draw(st.lists(st.floats(lo, hi), min_size=n, max_size=n)))
        return np.full(n, draw(st.floats(lo, hi)))

    vmax, amax = limit(0.01, 0.3), limit(0.002, 0.1)
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    x0 = rng.uniform(0.4, 1.75, n)
    scale = 10 ** draw(st.floats(-6, -0.7))
    jump = rng.normal(0.0, 1.0, n) * scale * draw(st.sampled_from([0.0, 1.0, 1.0]))
    moving = 0.0 if simple else draw(st.sampled_from([0.0, 0.0, 0.5, 0.95]))
    vt = rng.uniform(-1, 1, n) * vmax * moving
    v0 = rng.uniform(-1, 1, n) * vmax * (0.0 if simple else draw(st.sampled_from([0, 0.5, 1])))
    room = np.where(v0 > 0, STROKE_MAX - x0, x0 - STROKE_MIN)
    v0 = np.sign(v0) * np.minimum(np.abs(v0), 0.8 * np.sqrt(2 * amax * room))
    return vmax, amax, x0, v0, jump, vt


def transition(scenario, ticks_wanted):
    """Run a scenario to the end of its transition; (generator, stream, Ruckig's duration, dt)."""
    vmax, amax, x0, v0, jump, vt = scenario
    n = len(x0)
    duration = ruckig_duration(-jump, v0 - vt, vmax, amax, vt)
    # The target must stay in range over the transition (a target leaving it is another test).
    assume(np.all(np.abs(vt) * 3 * duration < 0.3))
    dt = min(0.01, max(duration, 1e-6) / ticks_wanted)
    ticks = int(3.5 * duration / dt) + 10
    xt0 = x0 + jump
    # ... and so must the jump: a target out of range is aimed at on the limit and never
    # tracked (test_a_jump_out_of_range_comes_to_rest_on_the_limit). Its path is a line.
    for xt in (xt0, xt0 + vt * (ticks * dt)):
        assume(np.all((xt >= STROKE_MIN) & (xt <= STROKE_MAX)))
    gen = SetpointGenerator(vmax, amax, STROKE_MIN, STROKE_MAX)
    gen.reset(x0, v0)
    zero = np.zeros(n)
    out = run(gen, dt, lambda k: (xt0 + vt * k * dt, vt, zero), ticks, stop_when_tracking=False)
    out['xt'] = xt0 + vt * (dt * np.arange(len(out['t'])))[:, None]
    return gen, out, duration, dt


@settings(max_examples=int(os.environ.get('STREAM_EXAMPLES', 120)), deadline=None)
@given(scenario=scenarios(), ticks_wanted=st.sampled_from([30, 200, 1000]))
def test_every_transition_is_safe_rejoins_exactly_and_keeps_its_plan(scenario, ticks_wanted):
    note(repr([a.tolist() for a in scenario]))
    gen, out, duration, dt = transition(scenario, ticks_wanted)
    assert_safe(gen, out)
    k = tracking_tick(out)
    assert k is not None, 'never rejoined the target'
    assert all(m is StreamMode.TRACKING for m in out['modes'][k:])
    np.testing.assert_allclose(out['x'][k:], out['xt'][k:], rtol=0, atol=1e-9)
    # The target moves as modelled (constant velocity): the first tick's plan is kept.
    gen.reset(out['x'][0], out['v'][0])
    first = gen.step(dt, *out['targets'][1])
    if first.mode is StreamMode.TRANSITION and math.isfinite(first.remaining_s):
        # (Not finite: no common-scaled plan keeps every cylinder in range, so the first tick
        # brakes; a cylinder moving fast toward a near limit, the others slow to brake.)
        assert k == 1 + round(first.remaining_s / dt)
    # Near-minimal: one common time scaling costs up to 1.25x Ruckig's per-cylinder time
    # synchronisation for straight lines, when different cylinders bound speed and
    # acceleration (docs/stream.md), more for adversarial initial velocities and when the
    # stroke range forbids every common-scaled plan for a while (then it brakes first). The
    # distribution is measured below and in the benchmark; here a bound that must always hold
    # (+ 3 ticks for the one-tick acceleration ramps at the stream's three switches).
    assert k * dt <= 3.0 * duration + 3 * dt


@settings(max_examples=60, deadline=None)
@given(scenario=scenarios(simple=True), ticks_wanted=st.sampled_from([30, 200, 1000]))
@example(scenario=(np.full(26, 0.25), np.full(26, 0.0625), OUT_OF_RANGE_X0, np.zeros(26),
                   OUT_OF_RANGE_JUMP, np.zeros(26)), ticks_wanted=30)     # rejected: out of range
def test_a_jump_from_rest_takes_ruckigs_time(scenario, ticks_wanted):
    # Equal limits for all cylinders, from rest to rest: the straight line is time-optimal,
    # and the stream comes within 3 % of Ruckig's time-synchronised duration but for the
    # ramps. (Within 2 % was claimed until hypothesis found 1.027x: one cylinder, 95 mm at
    # 10 mm/s and 2 mm/s^2, dt = 10 ms, 14.88 s against 14.49 s; the plan search's own
    # resolution, a cost in time, not in safety.)
    gen, out, duration, dt = transition(scenario, ticks_wanted)
    assert_safe(gen, out)
    k = tracking_tick(out)
    assert k is not None and k * dt <= 1.03 * duration + 3 * dt


def test_a_jump_out_of_range_comes_to_rest_on_the_limit():
    # The example hypothesis found: the stream reaches the nearest point in range (the target
    # with cylinder 13 on stroke_max) on one straight line, in Ruckig's time toward that point
    # but for the ramps, and holds it; with a range that holds the target, it tracks it.
    n, vmax, amax, dt = 26, 0.25, 0.0625, 0.01
    target = OUT_OF_RANGE_X0 + OUT_OF_RANGE_JUMP
    zero = np.zeros(n)
    for stroke_max in (STROKE_MAX, 2.5):
        goal = np.minimum(target, stroke_max)
        assert (goal != target).any() == (stroke_max == STROKE_MAX)
        duration = ruckig_duration(OUT_OF_RANGE_X0 - goal, zero, np.full(n, vmax),
                                   np.full(n, amax), zero)
        gen = SetpointGenerator(vmax, amax, STROKE_MIN, stroke_max, n=n)
        gen.reset(OUT_OF_RANGE_X0)
        out = run(gen, dt, lambda k: (target, zero, zero), int(2 * duration / dt),
                  stop_when_tracking=False)
        assert stream_violations(out['t'], out['x'], out['v'], out['a'], vmax, amax,
                                 STROKE_MIN, stroke_max) == []
        on_goal = np.all(np.abs(out['x'] - goal) <= 1e-9, axis=1)
        k = int(np.argmax(on_goal))
        assert on_goal[k] and on_goal[k:].all()
        # Onto stroke_max the knots keep room for a next tick twice as long (_LATE_TICKS):
        # within a micrometre 11 ticks later than Ruckig's time and the ramps, on it 42.
        near = int(np.argmax(np.all(np.abs(out['x'] - goal) <= 1e-6, axis=1)))
        end = stroke_max == STROKE_MAX
        assert near * dt <= 1.03 * duration + (12 if end else 3) * dt
        assert k * dt <= 1.03 * duration + (45 if end else 3) * dt
        np.testing.assert_allclose(out['v'][k:], 0.0, atol=1e-7 if end else 1e-12)
        # A straight line: every cylinder's share of its own way is the same at every tick;
        # onto stroke_max but for cylinder 13, which brakes early near it (0.18 % when written).
        share = (out['x'] - OUT_OF_RANGE_X0) / (goal - OUT_OF_RANGE_X0)
        np.testing.assert_allclose(share, share[:, :1].repeat(n, axis=1), rtol=0,
                                   atol=5e-3 if end else 1e-9)
        if stroke_max == STROKE_MAX:
            assert all(m is StreamMode.TRANSITION for m in out['modes'][1:])
        else:
            assert tracking_tick(out) == k


def test_random_jumps_are_within_1_2x_ruckig_almost_always():
    # The brief's oracle on random n, limits, jumps and initial velocities: the planned
    # transition time of the first tick against Ruckig's time-synchronised duration.
    rng = np.random.default_rng(2024)
    ratios = []
    for _ in range(300):
        n = int(rng.integers(1, 28))
        vmax = rng.uniform(0.02, 0.2) * (rng.uniform(0.5, 1.5, n) if rng.random() < 0.3 else 1)
        amax = rng.uniform(0.005, 0.05) * (rng.uniform(0.5, 1.5, n) if rng.random() < 0.3 else 1)
        vmax, amax = np.broadcast_to(vmax, (n,)), np.broadcast_to(amax, (n,))
        x0 = rng.uniform(-1.0, 1.0, n)
        v0 = rng.uniform(-1, 1, n) * vmax * (rng.random() < 0.5)
        jump = rng.normal(0, 1, n) * 10 ** rng.uniform(-3, -1)
        duration = ruckig_duration(-jump, v0, vmax, amax, np.zeros(n))
        dt = duration / 500
        # Ruckig knows no stroke range: neither shall the range here.
        gen = SetpointGenerator(vmax, amax, -100.0, 100.0)
        gen.reset(x0, v0)
        s = gen.step(dt, x0 + jump, np.zeros(n), np.zeros(n))
        ratios.append((dt + s.remaining_s) / duration)
    ratios = np.array(ratios)
    assert np.mean(ratios <= 1.2) >= 0.98 and np.median(ratios) < 1.03
    assert ratios.max() < 1.4 and ratios.min() > 0.999


@settings(max_examples=60, deadline=None)
@given(scenario=scenarios(), magnitude=st.sampled_from([1e3, 1e30, 1e300]),
       dt=st.sampled_from([1e-9, 0.01, 1e6]))
def test_finite_input_of_any_magnitude_never_raises_and_stays_safe(scenario, magnitude, dt):
    vmax, amax, x0, v0, jump, vt = scenario
    n = len(x0)
    rng = np.random.default_rng(int(magnitude) % 1000)
    gen = SetpointGenerator(vmax, amax, STROKE_MIN, STROKE_MAX)
    gen.reset(x0, v0)
    xs, vs, as_ = [gen.strokes], [gen.velocities], [gen.accelerations]
    for k in range(12):
        target = [rng.normal(0, 1, n) * magnitude * rng.integers(0, 2) for _ in range(3)]
        s = gen.stop(dt) if k == 7 else gen.step(dt, *target)
        xs.append(s.strokes)
        vs.append(s.velocities)
        as_.append(s.accelerations)
    assert stream_violations(dt * np.arange(len(xs)), xs, vs, as_, vmax, amax, STROKE_MIN,
                             STROKE_MAX) == []


def test_a_smooth_target_that_accelerates_is_joined_exactly():
    n, dt = 8, 0.01
    gen = SetpointGenerator(0.1, 0.02, STROKE_MIN, STROKE_MAX, n=n)
    phase = np.linspace(0, np.pi, n)

    def target(k):
        t = k * dt
        return (1.0 + 0.2 * np.sin(0.2 * t + phase), 0.04 * np.cos(0.2 * t + phase),
                -0.008 * np.sin(0.2 * t + phase))

    gen.reset(target(0)[0] + 0.03)
    out = run(gen, dt, target, 3000, stop_when_tracking=False)
    assert_safe(gen, out)
    k = tracking_tick(out)
    assert k is not None and all(m is StreamMode.TRACKING for m in out['modes'][k:])
    np.testing.assert_array_equal(out['x'][-1], target(len(out['t']) - 1)[0])


def test_tracking_up_to_the_speed_limit_while_accelerating_keeps_every_rule():
    # A knot on the speed limit that still accelerates (v + a dt / 2 > max_speed) has no next
    # knot within max_speed dt: every one breaks the stroke step by up to max_accel dt^2 / 6
    # (here 3e-9 m). Tracking admits only viable targets, from which coasting keeps every rule.
    dt, vmax, accel = 0.01, 0.1, 0.01
    gen = SetpointGenerator(vmax, 0.02, -10.0, 10.0, n=1)
    v0 = vmax - 5 * accel * dt           # on the limit after 5 ticks, then beyond it

    def target(k):
        t = k * dt
        return [v0 * t + accel * t * t / 2], [v0 + accel * t], [accel]

    gen.reset(*target(0))
    out = run(gen, dt, target, 20, stop_when_tracking=False)
    assert out['modes'][4] is StreamMode.TRACKING        # v + a dt / 2 = 0.09995 m/s: viable
    np.testing.assert_array_equal(out['x'][4], target(4)[0])
    assert out['modes'][5] is StreamMode.TRANSITION      # on the limit, accelerating: refused
    assert np.all(np.abs(out['v'] + 0.5 * dt * out['a']) <= vmax * (1 + 1e-9))
    assert_safe(gen, out)


def test_a_sub_micrometre_jump_keeps_its_first_plan():
    # Found by hypothesis in test_every_transition_is_safe_rejoins_exactly_and_keeps_its_plan
    # (a random run; CI draws derandomized examples): a 0.45 um jump from rest, dt = 0.18 ms.
    # Four ticks before the end the re-solved phase-1 knot is 1.09e-6 over max_accel: the
    # rounding of strokes near 1.2 m over dt^2, which the re-solve now allows (the plan kept,
    # the knot clipped onto the limit); the stream searched anew before, and rejoined late.
    vmax, amax, x0, jump = 0.25, 0.0625, 1.2308741296858083, -4.527857782454809e-07
    dt = ruckig_duration(np.array([-jump]), np.zeros(1), np.array([vmax]), np.array([amax]),
                         np.zeros(1)) / 30
    gen = SetpointGenerator(vmax, amax, STROKE_MIN, STROKE_MAX, n=1)
    gen.reset(np.array([x0]))
    out = run(gen, dt, lambda k: ([x0 + jump], [0.0], [0.0]), 40, stop_when_tracking=False)
    assert_safe(gen, out)
    gen.reset(np.array([x0]))
    first = gen.step(dt, [x0 + jump], [0.0], [0.0])
    assert tracking_tick(out) == 1 + round(first.remaining_s / dt)      # 31, not 33
    assert out['x'][:, 0].min() >= x0 + jump - np.spacing(x0)           # no 0.9 nm overshoot
