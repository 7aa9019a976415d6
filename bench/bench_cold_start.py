#!/usr/bin/env python3
"""Why the node's tick costs 2-3x its tight-loop time: the tick starts cold. A script, not a test.

Two measurements, each in interleaved rounds, medians, and a split of the second:

(a) a toy of 14 numpy calls on (27,) arrays against the same arithmetic in a Python loop over
    the 27 elements: in a tight loop, and called once per period at 1 kHz and at 100 Hz,
    sleeping to each deadline in between (what the deadline tick does);
(b) ``TickController.step`` (ROS-free, the node's tick without messages) on the Eq. 37
    guidance at 10 Hz, ticking at 1 kHz and at 100 Hz on the real clock, sleeping to each
    deadline, or spinning to it (the CPU never idles), with its main parts timed inside:
    ``solve_ahead``, the generator's ``step_setpoint`` and the output guard's ``admits``;
    timed after a warm-up of WARMUP_S, once the stream has caught up with the target;
(c) the ticks of (b), sleeping, by what the stream did in them: tracked the target, re-solved
    the remainder of its transition plan, or searched a new plan (after a guidance update the
    plan did not predict). Their shares and percentiles show which ticks make the p99.

Usage: ``python bench/bench_cold_start.py [--seconds 8] [--rounds 3] [--out FILE]``
(default output bench/results_cold_start.md). Run in the project environment
(``. scripts/env.sh``); nothing here needs ROS.
"""

import argparse
import collections
import datetime
import gc
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, '..', 'src', 'shield_ik_core'),
                os.path.join(HERE, '..', 'src', 'shield_ik_ros')]

from shield_ik_core import (default_machine, MACHINE_PARAMETERS,  # noqa: E402
                            paper_trajectory)
from shield_ik_core.rotations import quaternion_from_matrix  # noqa: E402
from shield_ik_core.stream import SetpointGenerator  # noqa: E402
from shield_ik_ros import controller as controller_module  # noqa: E402
from shield_ik_ros import setpoints  # noqa: E402
from shield_ik_ros.guard import OutputGuard  # noqa: E402
from shield_ik_ros.ring_build import build_config  # noqa: E402
from shield_ik_ros.settings import NodeSettings  # noqa: E402

N = 27
RNG = np.random.default_rng(0)
ARRAYS = [RNG.uniform(1.0, 2.0, N) for _ in range(6)]
LISTS = [a.tolist() for a in ARRAYS]
SCRATCH = np.empty(N)
TAKE = np.array([0, 5, 7])
#: Untimed start of (b): the stream starts at rest at the first target's strokes and catches up
#: with the moving Eq. 37 target in about 8 s; until then every tick is a transition.
WARMUP_S = 10.0


def toy_numpy():
    """14 numpy calls on (27,) arrays: ufuncs, a reduction, a dot, a take."""
    a, b, c, d, e, f = ARRAYS
    x = a * b + c
    y = np.sqrt(x * x + d)
    z = y / e - f
    w = np.minimum(np.maximum(z, a), b)
    u = np.abs(w - c) * d
    count = np.count_nonzero((u <= 2.0) & (x >= 0.0))
    q = np.subtract(z, w, out=SCRATCH)
    q *= 0.5
    return count, q.dot(a), np.maximum.reduce(u), np.hypot(x, y).take(TAKE)


def toy_python():
    """The same arithmetic in a Python loop over the 27 elements."""
    a, b, c, d, e, f = LISTS
    total, count = 0.0, 0
    for i in range(N):
        x = a[i] * b[i] + c[i]
        y = math.sqrt(x * x + d[i])
        z = y / e[i] - f[i]
        w = min(max(z, a[i]), b[i])
        u = abs(w - c[i]) * d[i]
        if u <= 2.0 and x >= 0.0:
            count += 1
        total += (z - w) * 0.5 * a[i]
    return count, total


def wait(deadline_ns, spin):
    if spin:
        while time.monotonic_ns() < deadline_ns:
            pass
        return
    delay = deadline_ns - time.monotonic_ns()
    if delay > 0:
        time.sleep(delay * 1e-9)


def toy_times(fn, rate_hz, seconds):
    """Per-call ns of ``fn``: back to back (rate None), or once per period after a sleep."""
    out = []
    start = time.monotonic_ns()
    deadline = start
    period = int(1e9 / rate_hz) if rate_hz else 0
    while time.monotonic_ns() - start < seconds * 1e9:
        if period:
            deadline += period
            wait(deadline, spin=False)
        t0 = time.perf_counter_ns()
        fn()
        out.append(time.perf_counter_ns() - t0)
    return out[len(out) // 4:]          # the first quarter warms up


class Parts:
    """Wrap methods to time them inside the tick (about 0.2 us of overhead a call)."""

    def __init__(self):
        self.times = collections.defaultdict(list)
        self._undo = []

    def wrap(self, owner, name, label):
        original = getattr(owner, name)
        times = self.times[label]

        def timed(*args, **kwargs):
            t0 = time.perf_counter_ns()
            result = original(*args, **kwargs)
            times.append(time.perf_counter_ns() - t0)
            return result
        setattr(owner, name, timed)
        self._undo.append((owner, name, original))

    def mark(self, owner, name, ran):
        """Wrap a method to add ``name`` to the set ``ran`` when it runs (untimed)."""
        original = getattr(owner, name)

        def marked(*args, **kwargs):
            ran.add(name)
            return original(*args, **kwargs)
        setattr(owner, name, marked)
        self._undo.append((owner, name, original))

    def restore(self):
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


def make_controller(rate_hz):
    machine = default_machine()
    settings = NodeSettings(require_feedback=False, rate_hz=rate_hz)
    values = {**settings.parameters(),
              **{name: spec.default for name, spec in MACHINE_PARAMETERS.items()}}
    out = np.zeros((3, machine.cylinder_count))
    c = controller_module.TickController(machine, settings, out,
                                         build=build_config(values, machine),
                                         ring_number=values['ring.number'])
    c.activate()
    return machine, c


def tick_kind(ran, status):
    """What the stream did in a tick, a row of (c)."""
    if '_search' in ran:
        return 'full plan search'
    if '_warm' in ran:
        return 'plan re-solved'
    return status.state.name.lower().replace('_', ' ')


def tick_times(rate_hz, spin, seconds):
    """Per-part ns lists of TickController.step at ``rate_hz`` on the real clock; the step's
    times also by tick kind, under the keys ``('kind', name)``."""
    machine, c = make_controller(rate_hz)
    trajectory = paper_trajectory(np.arange(0.0, 50.0, 0.1), machine=machine)
    parts = Parts()
    parts.wrap(setpoints, 'solve_ahead', 'solve_ahead')
    parts.wrap(SetpointGenerator, 'step_setpoint', 'step_setpoint')
    parts.wrap(OutputGuard, 'admits', 'guard admits (each)')
    step = parts.times['TickController.step']
    ran = set()
    parts.mark(SetpointGenerator, '_search', ran)
    parts.mark(SetpointGenerator, '_warm', ran)
    period = int(1e9 / rate_hz)
    start = deadline = time.monotonic_ns()
    next_guidance, k = start, 0
    warm_until = start + int(WARMUP_S * 1e9)
    try:
        while deadline - start < (seconds + WARMUP_S) * 1e9:
            deadline += period
            wait(deadline, spin)
            now = time.monotonic_ns()
            if now >= next_guidance:        # the executor's part, not timed
                # Stamped when due and received now, as the node receives fake_guidance's
                # samples: after their stamp. (Stamped on receipt, after the wake-up, a pose
                # would be dated one wake-up latency late: a small jump each sample.)
                t = trajectory.target(k % len(trajectory.times))
                k += 1
                c.on_twist((*t.velocity, *t.angular_velocity), now)
                c.on_accel((*t.acceleration, *t.angular_acceleration), now)
                c.on_pose(c.settings.ring_frame_id, next_guidance, tuple(t.position),
                          tuple(quaternion_from_matrix(t.rotation)), now)
                next_guidance += 100_000_000
                now = time.monotonic_ns()
            ran.clear()
            t0 = time.perf_counter_ns()
            result = c.step(now, deadline, period)
            elapsed = time.perf_counter_ns() - t0
            step.append(elapsed)
            parts.times['kind', tick_kind(ran, result.status)].append(elapsed)
            if now < warm_until:
                for times in parts.times.values():
                    times.clear()
    finally:
        parts.restore()
    return dict(parts.times)


def median_us(values):
    return float(np.median(values)) / 1000.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=8.0, help='per measurement and round')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--out', default=os.path.join(HERE, 'results_cold_start.md'))
    args = ap.parse_args()
    gc.disable()                            # no collection inside a timed call
    started = time.monotonic()
    toy = collections.defaultdict(list)
    ticks = collections.defaultdict(lambda: collections.defaultdict(list))
    for _ in range(args.rounds):
        for name, fn in (('numpy', toy_numpy), ('Python loop', toy_python)):
            for rate in (None, 1000.0, 100.0):
                toy[name, rate] += toy_times(fn, rate, args.seconds / 4 if rate is None
                                             else args.seconds / 2)
        for rate in (1000.0, 100.0):
            for spin in (False, True):
                for part, values in tick_times(rate, spin, args.seconds).items():
                    ticks[rate, spin][part] += values
    lines = [
        '# Cold start of the tick',
        '',
        f'Generated by `python bench/bench_cold_start.py --seconds {args.seconds:g} --rounds '
        f'{args.rounds}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, '
        f'{(time.monotonic() - started) / 60:.1f} minutes in all. Machine: {os.cpu_count()} '
        f'cores; {platform.platform()}; Python {platform.python_version()}; numpy '
        f'{np.__version__}; load average at the end {" ".join(f"{x:.2f}" for x in os.getloadavg())}.',
        'Medians of per-call times pooled over the interleaved rounds, us.',
        '',
        '## (a) 14 numpy calls on (27,) arrays, and the same arithmetic in a Python loop',
        '',
        '| code | tight loop | once a period, 1 kHz | once a period, 100 Hz | 1 kHz / tight | '
        '100 Hz / tight |',
        '|---|---|---|---|---|---|',
    ]
    for name in ('numpy', 'Python loop'):
        tight, k1, h1 = (median_us(toy[name, r]) for r in (None, 1000.0, 100.0))
        lines.append(f'| {name} | {tight:.1f} | {k1:.1f} | {h1:.1f} | {k1 / tight:.1f}x | '
                     f'{h1 / tight:.1f}x |')
    lines += [
        '',
        '## (b) TickController.step on the Eq. 37 guidance, sleeping or spinning to each deadline',
        '',
        f'Timed after {WARMUP_S:g} s, once the stream (started at rest) has caught up with the '
        'moving target.',
        '',
        '| part | 1 kHz, sleep | 1 kHz, spin | 100 Hz, sleep | 100 Hz, spin |',
        '|---|---|---|---|---|',
    ]
    columns = [(1000.0, False), (1000.0, True), (100.0, False), (100.0, True)]
    for part in ('TickController.step', 'solve_ahead', 'step_setpoint', 'guard admits (each)'):
        cells = ' | '.join(f'{median_us(ticks[c][part]):.1f}' for c in columns)
        lines.append(f'| {part} | {cells} |')
    lines += [
        '',
        '## (c) The ticks of (b), sleeping, by what the stream did',
        '',
        'Share of the ticks, and percentiles of TickController.step in each kind, us.',
        '',
        '| rate | kind | share | p50 | p99 |',
        '|---|---|---|---|---|',
    ]
    for rate, label in ((1000.0, '1 kHz'), (100.0, '100 Hz')):
        times = ticks[rate, False]
        kinds = {key[1]: v for key, v in times.items() if isinstance(key, tuple) and v}
        total = sum(len(v) for v in kinds.values())
        for name, values in sorted(kinds.items(), key=lambda kv: -len(kv[1])):
            p50, p99 = np.percentile(values, [50, 99]) / 1000.0
            lines.append(f'| {label} | {name} | {100.0 * len(values) / total:.2f} % | '
                         f'{p50:.1f} | {p99:.1f} |')
        p50, p99 = np.percentile(times['TickController.step'], [50, 99]) / 1000.0
        lines.append(f'| {label} | all | 100 % | {p50:.1f} | {p99:.1f} |')
    text = '\n'.join(lines) + '\n'
    with open(args.out, 'w', encoding='utf-8') as fh:
        fh.write(text)
    print(text)


if __name__ == '__main__':
    main()
