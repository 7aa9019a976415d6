#!/usr/bin/env python3
"""Benchmark of the setpoint generator (shield_ik_core.stream, issue 8). A script, not a test.

Measures, in one run, on the paper's 27-cylinder machine (0.1 m/s, 0.02 m/s^2) at 1 kHz:

(a) ``step()`` in TRACKING mode: the Eq. 37 run's exact IK targets, the generator on them;
(b) ``step()`` in TRANSITION after a 50 mm jump of the target while tracking: the first tick
    (the search of the plan), the second and the following ticks (warm start: the last plan
    re-solved against the newest target), and all ticks of the transition together;
(c) ``stop()`` from motion, per tick;
(d) baselines in the same rounds: a copy baseline (the three target arrays copied into a
    result, what any generator must do at least) and Ruckig (community version, compiled)
    re-planning all 27 cylinders toward the moving target on every tick (``update``), with a
    finite jerk limit (its usual use) and with infinite jerk (the generator's model);
(e) near-minimal time: the planned transition time of the generator (first tick) against
    Ruckig's time-synchronised duration (infinite jerk, the same velocity and acceleration
    limits) on random jumps, in four classes (see docs/stream.md).

Per-call times with ``time.perf_counter_ns``; candidates run in interleaved rounds, so that
noise on the shared machine hits all alike. Reported: median and 90th percentile, and ratios.

Usage: ``python bench/bench_stream.py [--rounds 15] [--out bench/results_stream.md] [--quick]``
"""

import argparse
import datetime
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import default_machine, paper_trajectory  # noqa: E402
from shield_ik_core.stream import SetpointGenerator, StreamMode  # noqa: E402

try:
    import ruckig
except ImportError:         # the benchmark still runs, without the Ruckig rows
    ruckig = None

DT = 0.001
JUMP_M = 0.05


def eq37_targets(machine, t0, seconds):
    times = t0 + DT * np.arange(int(seconds / DT) + 1)
    sol = paper_trajectory(times, machine.retracted_position()).solve(machine)
    return sol.strokes, sol.velocities, sol.accelerations


def timed(fn, *args):
    t0 = time.perf_counter_ns()
    fn(*args)
    return time.perf_counter_ns() - t0


class Tracking:
    """(a) the generator on the Eq. 37 target, one step per call."""

    def __init__(self, machine, x, v, a):
        self.gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
        self.x, self.v, self.a = x, v, a
        self.k = 0
        self.gen.reset(x[0], v[0], a[0])

    def samples(self, count):
        out = []
        for _ in range(count):
            self.k += 1
            if self.k >= len(self.x):
                self.k = 1
                self.gen.reset(self.x[0], self.v[0], self.a[0])
            k = self.k
            out.append(timed(self.gen.step, DT, self.x[k], self.v[k], self.a[k]))
        assert self.gen.mode is StreamMode.TRACKING
        return out


class Transition:
    """(b) a 50 mm jump of the moving target while tracking, to the end of the transition."""

    def __init__(self, machine, x, v, a):
        self.gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
        self.x, self.v, self.a = x, v, a
        self.jump = np.linspace(-JUMP_M, JUMP_M, machine.cylinder_count)

    def run(self):
        """Times of one transition's ticks: first, second, [the others]; its length in ticks."""
        gen, x, v, a = self.gen, self.x, self.v, self.a
        gen.reset(x[0], v[0], a[0])
        ticks = []
        for k in range(1, len(x)):
            ticks.append(timed(gen.step, DT, x[k] + self.jump, v[k], a[k]))
            if gen.mode is StreamMode.TRACKING:
                break
        assert gen.mode is StreamMode.TRACKING, 'the transition did not end'
        return ticks[0], ticks[1], ticks[2:-1], len(ticks)

    def starts(self, count):
        """Times of the first two ticks after the jump, ``count`` times (a reset before each)."""
        gen, x, v, a = self.gen, self.x, self.v, self.a
        first, second = [], []
        for _ in range(count):
            gen.reset(x[0], v[0], a[0])
            first.append(timed(gen.step, DT, x[1] + self.jump, v[1], a[1]))
            second.append(timed(gen.step, DT, x[2] + self.jump, v[2], a[2]))
            assert gen.mode is StreamMode.TRANSITION
        return first, second


class Stop:
    """(c) stop() from the Eq. 37 motion, to standstill."""

    def __init__(self, machine, x, v, a):
        self.gen = SetpointGenerator(0.1, 0.02, 0.0, 2.15, n=machine.cylinder_count)
        self.x, self.v, self.a = x, v, a

    def run(self, count):
        out = []
        while len(out) < count:
            self.gen.reset(self.x[0], self.v[0], self.a[0])
            while self.gen.mode is not StreamMode.STOPPED and len(out) < count:
                out.append(timed(self.gen.stop, DT))
        return out


def copy_baseline(x, v, a, count):
    out = []
    for k in range(count):
        j = k % len(x)
        t0 = time.perf_counter_ns()
        result = (x[j].copy(), v[j].copy(), a[j].copy())
        out.append(time.perf_counter_ns() - t0)
    assert len(result) == 3
    return out


class RuckigOnline:
    """(d) Ruckig re-planning all cylinders toward the moving target every tick."""

    def __init__(self, n, x, v, a, jerk):
        self.otg = ruckig.Ruckig(n, DT)
        self.inp = ruckig.InputParameter(n)
        self.out = ruckig.OutputParameter(n)
        inp = self.inp
        inp.max_velocity = [0.1] * n
        inp.max_acceleration = [0.02] * n
        inp.max_jerk = [jerk] * n
        self.x, self.v, self.a = x, v, a
        self.jump = np.linspace(-JUMP_M, JUMP_M, n)
        self.k = 0
        self.restart()

    def restart(self):
        self.k = 0
        self.inp.current_position = list(self.x[0])
        self.inp.current_velocity = list(self.v[0])
        self.inp.current_acceleration = list(self.a[0])

    def samples(self, count):
        out = []
        inp, otg, res = self.inp, self.otg, self.out
        for _ in range(count):
            self.k += 1
            if self.k >= len(self.x):
                self.restart()
                self.k = 1
            k = self.k
            t0 = time.perf_counter_ns()
            inp.target_position = (self.x[k] + self.jump).tolist()
            inp.target_velocity = self.v[k].tolist()
            inp.target_acceleration = self.a[k].tolist()
            result = otg.update(inp, res)
            res.pass_to_input(inp)
            strokes = np.array(res.new_position)
            out.append(time.perf_counter_ns() - t0)
            assert result in (ruckig.Result.Working, ruckig.Result.Finished), result
        assert strokes.shape == self.x[0].shape
        return out


def ruckig_duration(error, error_velocity, vmax, amax, vt):
    n = len(error)
    inp = ruckig.InputParameter(n)
    inp.current_position = list(error)
    inp.current_velocity = list(error_velocity)
    inp.current_acceleration = [0.0] * n
    inp.target_position = [0.0] * n
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(vmax - vt)
    inp.min_velocity = list(-vmax - vt)
    inp.max_acceleration = list(amax)
    inp.max_jerk = [math.inf] * n
    trajectory = ruckig.Trajectory(n)
    ruckig.Ruckig(n).calculate(inp, trajectory)
    return trajectory.duration


def duration_ratios(kind, count, seed):
    """Planned transition time (first tick) / Ruckig's time-synchronised duration."""
    rng = np.random.default_rng(seed)
    ratios = []
    while len(ratios) < count:
        n = int(rng.integers(1, 28))
        if kind == 'per-cylinder limits, initial velocities':
            vmax, amax = rng.uniform(0.02, 0.2, n), rng.uniform(0.005, 0.05, n)
        else:
            vmax = np.full(n, rng.uniform(0.02, 0.2))
            amax = np.full(n, rng.uniform(0.005, 0.05))
        jump = rng.normal(0, 1, n) * 10 ** rng.uniform(-3, -1)
        v0, vt = np.zeros(n), np.zeros(n)
        if 'initial velocities' in kind:
            v0 = rng.uniform(-1, 1, n) * vmax
        if kind == 'moving target, jump while tracking':
            vt = rng.uniform(-0.9, 0.9, n) * vmax
            v0 = vt.copy()
        duration = ruckig_duration(-jump, v0 - vt, vmax, amax, vt)
        if not duration > 0:
            continue
        dt = duration / 500             # 500 ticks: the ramps cost ~0.6 %
        gen = SetpointGenerator(vmax, amax, -100.0, 100.0)     # Ruckig knows no stroke range
        gen.reset(np.zeros(n), v0)
        s = gen.step(dt, jump + vt * dt, vt, np.zeros(n))
        ratios.append((dt + s.remaining_s) / duration)
    return np.array(ratios)


def us(values):
    return statistics.median(values) / 1000.0, float(np.percentile(values, 90)) / 1000.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=15)
    parser.add_argument('--out', help='write the results as Markdown to this file')
    parser.add_argument('--quick', action='store_true', help='few rounds, for a smoke test')
    args = parser.parse_args(argv)
    rounds = 3 if args.quick else args.rounds
    per_round = 300 if args.quick else 1000
    machine = default_machine()
    x, v, a = eq37_targets(machine, 10.0, 8.0)
    tracking = Tracking(machine, x, v, a)
    transition = Transition(machine, x, v, a)
    stop = Stop(machine, x, v, a)
    rk = {}
    if ruckig is not None:
        rk = {'finite jerk (0.1 m/s^3)': RuckigOnline(machine.cylinder_count, x, v, a, 0.1),
              'infinite jerk': RuckigOnline(machine.cylinder_count, x, v, a, math.inf)}
    res = {k: [] for k in ('tracking', 'first', 'second', 'warm', 'transition', 'stop', 'copy')}
    res.update({f'ruckig {k}': [] for k in rk})
    lengths = []
    for _ in range(rounds):
        res['copy'] += copy_baseline(x, v, a, per_round)
        res['tracking'] += tracking.samples(per_round)
        first, second, warm, length = transition.run()
        res['warm'] += warm
        res['transition'] += [first, second] + warm
        lengths.append(length)
        first, second = transition.starts(per_round // 20)
        res['first'] += first
        res['second'] += second
        res['stop'] += stop.run(per_round)
        for name, r in rk.items():
            res[f'ruckig {name}'] += r.samples(per_round)
    rows = [
        ('(a) step(), tracking (the identity)', res['tracking']),
        ('(b) step(), transition: first tick (search)', res['first']),
        ('(b) step(), transition: second tick (warm start)', res['second']),
        ('(b) step(), transition: later ticks (warm start)', res['warm']),
        ('(b) step(), transition: every tick of it', res['transition']),
        ('(c) stop(), per tick', res['stop']),
        ('(d) baseline: copy of the target (3 arrays)', res['copy']),
    ] + [(f'(d) baseline: Ruckig update(), 27 DOF, {k}', res[f'ruckig {k}']) for k in rk]
    base = us(res['transition'])[0]
    table = ['| measurement | median | p90 | vs transition tick |', '|---|---|---|---|']
    for name, values in rows:
        med, p90 = us(values)
        table.append(f'| {name} | {med:.1f} us | {p90:.1f} us | {med / base:.2f}x |')
    n_ratio = 60 if args.quick else 400
    kinds = ['scalar limits, from rest', 'moving target, jump while tracking',
             'scalar limits, initial velocities', 'per-cylinder limits, initial velocities']
    ratio_rows = ['| random jumps | cases | median | p90 | p99 | max | share <= 1.2x |',
                  '|---|---|---|---|---|---|---|']
    if ruckig is not None:
        for seed, kind in enumerate(kinds):
            r = duration_ratios(kind, n_ratio, seed)
            ratio_rows.append(f'| {kind} | {len(r)} | {np.median(r):.3f} | '
                              f'{np.percentile(r, 90):.3f} | {np.percentile(r, 99):.3f} | '
                              f'{r.max():.3f} | {100 * np.mean(r <= 1.2):.1f} % |')
    head = (f'Produced by `python bench/bench_stream.py --rounds {rounds}'
            f'{" --out " + args.out if args.out else ""}` on {platform.node() or "this machine"}'
            f', {datetime.datetime.now():%Y-%m-%d %H:%M}, Python {platform.python_version()}, '
            f'numpy {np.__version__}'
            + (f', ruckig {ruckig.__version__}' if ruckig is not None else ', no ruckig')
            + f'. The paper\'s machine (27 cylinders, 0.1 m/s, 0.02 m/s^2) at 1 kHz, the Eq. 37 '
            f'run from t = 10 s; {rounds} interleaved rounds of {per_round} calls per candidate '
            f'(one transition per round: {statistics.median(lengths)} ticks after a '
            f'{1000 * JUMP_M:.0f} mm jump, and {per_round // 20} starts of it for the first and '
            f'second ticks).')
    text = '\n'.join(['# Setpoint generator benchmark', '', head, '', '## Per-tick cost', ''] +
                     table + ['', '## Transition time against Ruckig', '',
                              'Planned transition time of the generator (first tick, 500 '
                              'ticks per transition) / Ruckig\'s time-synchronised duration '
                              '(infinite jerk, the same limits).', ''] + ratio_rows) + '\n'
    print(text)
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
