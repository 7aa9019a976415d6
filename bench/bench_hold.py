#!/usr/bin/env python3
"""Benchmark of the ring-build hold check (issue 15). A script, not a test.

Measures, in one run on the paper's 27-cylinder machine at the end of a 1.5 m push with a small
attitude (pitch -0.1 deg, yaw 0.1 deg), for four release sets (none; cylinders 1, 2, 27; the
top sector 1-4, 25-27; one half, 1-14, which has no moment balance):

(a) ``hold_check``: the whole check (validation, ``solve`` for the Jacobian, one HiGHS LP,
    the distribution by scaling, the texts) -- what the node runs before a release;
(b) baseline: the same check with a second, min-max LP for the distribution instead of
    scaling the first optimum (what the scaling identity of docs/statics.md saves); its
    distribution's largest force is checked to equal (a)'s before timing;
(c) floor: the one ``scipy.optimize.linprog(method='highs')`` call of (a) alone, on the same
    matrices;
(d) ``solve`` at the pose (the Jacobian), for scale;
(e) the first hold check of a fresh process, which imports scipy.optimize (median of 3
    processes, each minus the same process's ``import shield_ik_core``).

Candidates (a)-(d) run in interleaved rounds of 20 calls each; reported are medians and 90th
percentiles per call and ratios to (a).

Usage: ``python bench/bench_hold.py [--rounds 15] [--out bench/results_hold.md]``
"""

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CORE = os.path.join(HERE, '..', 'src', 'shield_ik_core')
sys.path.insert(0, CORE)

import scipy  # noqa: E402
from scipy.optimize import linprog  # noqa: E402

from shield_ik_core import (default_machine, hold_check, matrix_from_euler_zyx,  # noqa: E402
                            solve)

F_MAX, HOLD, MIN_ENGAGED = 1.33e6, 6.76e6, 12
CALLS = 20
CASES = {
    'none released': [],
    'released 1, 2, 27': [1, 2, 27],
    'top sector released (1-4, 25-27)': [1, 2, 3, 4, 25, 26, 27],
    'one half released (1-14), no balance': list(range(1, 15)),
}


def two_lp_check(machine, position, rotation, released):
    """Baseline: the largest-force LP and, when the force holds, a min-max LP for the forces."""
    check = hold_check(machine, position, rotation, released, 0.0, F_MAX)   # first LP, texts
    if check.largest_force_n < HOLD:
        return check, None
    index = np.array(check.engaged) - 1
    rows = solve(machine, position, rotation).jacobian[index]
    m = len(index)
    a_eq = np.zeros((3, m + 1))
    a_eq[0, :m] = rows[:, 0]
    a_eq[1:, :m] = rows[:, [4, 5]].T / machine.derived['steering_length']
    cost = np.zeros(m + 1)
    cost[m] = 1.0
    res = linprog(cost, A_ub=np.hstack([np.eye(m), -np.ones((m, 1))]), b_ub=np.zeros(m),
                  A_eq=a_eq, b_eq=[HOLD / F_MAX, 0.0, 0.0], bounds=(0.0, 1.0), method='highs')
    return check, F_MAX * res.x[:m]


def lp_alone(machine, position, rotation, released):
    """The one LP of hold_check on the same matrices: a closure that runs it."""
    index = np.array([i for i in range(machine.cylinder_count) if i + 1 not in released])
    rows = solve(machine, position, rotation).jacobian[index]
    axial = rows[:, 0]
    moments = rows[:, [4, 5]].T / machine.derived['steering_length']
    return lambda: linprog(-axial, A_eq=moments, b_eq=np.zeros(2), bounds=(0.0, 1.0),
                           method='highs')


def time_us(fn, calls=CALLS):
    out = []
    for _ in range(calls):
        t = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t) / 1000.0)
    return out


def first_check_ms():
    code = ('import time; t = time.perf_counter(); import shield_ik_core as s; '
            't1 = time.perf_counter(); m = s.default_machine(); '
            'p = m.retracted_position() + [1.5, 0, 0]; t2 = time.perf_counter(); '
            's.hold_check(m, p, [0, 0, 0, 1], [1, 2, 27], 6.76e6, 1.33e6); '
            't3 = time.perf_counter(); print((t1 - t) * 1e3, (t3 - t2) * 1e3)')
    env = dict(os.environ, PYTHONPATH=CORE + os.pathsep + os.environ.get('PYTHONPATH', ''))
    runs = []
    for _ in range(3):
        out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
        runs.append((float(out[0]), float(out[1])))
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=15)
    parser.add_argument('--out', help='write the Markdown results here')
    args = parser.parse_args(argv)
    started = time.perf_counter()

    machine = default_machine()
    position = machine.retracted_position() + [1.5, 0.01, -0.01]
    rotation = matrix_from_euler_zyx(np.radians(0.1), np.radians(-0.1), 0.0)

    candidates = {}
    checks = {}
    for name, released in CASES.items():
        check = hold_check(machine, position, rotation, released, HOLD, F_MAX, MIN_ENGAGED)
        checks[name] = check
        base, forces = two_lp_check(machine, position, rotation, released)
        if forces is not None:      # the same min-max value, two ways
            assert abs(forces.max() - check.forces.max()) <= 1e-6 * F_MAX, name
        candidates[name] = {
            '(a) hold_check': lambda r=released: hold_check(machine, position, rotation, r,
                                                            HOLD, F_MAX, MIN_ENGAGED),
            '(b) baseline: second, min-max LP': lambda r=released: two_lp_check(
                machine, position, rotation, r),
            '(c) floor: the one linprog call': lp_alone(machine, position, rotation, released),
        }
    solve_fn = (lambda: solve(machine, position, rotation))

    samples = {(c, k): [] for c in CASES for k in candidates[c]}
    solve_samples = []
    for _ in range(args.rounds):
        for case in CASES:
            for key, fn in candidates[case].items():
                samples[(case, key)] += time_us(fn)
        solve_samples += time_us(solve_fn)
    import_ms, first_ms = first_check_ms()

    def p90(x):
        return float(np.percentile(x, 90))

    lines = [
        '# shield_ik_core hold-check benchmark', '',
        f'Produced by `python bench/bench_hold.py --rounds {args.rounds}` on '
        f'{datetime.date.today().isoformat()} (Python {platform.python_version()}, numpy '
        f'{np.__version__}, scipy {scipy.__version__}), '
        f'{time.perf_counter() - started:.0f} s. The paper\'s machine (27 cylinders) at the end '
        'of a 1.5 m push, pitch -0.1 deg, yaw 0.1 deg; hold force 6.76 MN, max force 1.33 MN '
        'per cylinder. Wall-clock time per call (`time.perf_counter_ns`), '
        f'{args.rounds} interleaved rounds of {CALLS} calls per candidate.', '',
        '| release set | result | measurement | median | p90 | vs (a) |',
        '|---|---|---|---|---|---|',
    ]
    for case in CASES:
        check = checks[case]
        result = (f'holds, largest {check.largest_force_n / 1e6:.2f} MN' if check.feasible
                  else 'refused, no moment balance' if check.largest_force_n == 0
                  else f'refused, largest {check.largest_force_n / 1e6:.2f} MN')
        base = statistics.median(samples[(case, '(a) hold_check')])
        for key in candidates[case]:
            x = samples[(case, key)]
            lines.append(f'| {case} | {result} | {key} | {statistics.median(x):.0f} us | '
                         f'{p90(x):.0f} us | {statistics.median(x) / base:.2f}x |')
    lines += [
        f'| (any) | | (d) solve at the pose (the Jacobian) | '
        f'{statistics.median(solve_samples):.1f} us | {p90(solve_samples):.1f} us | |',
        '',
        f'(e) First hold check of a fresh process (imports scipy.optimize): {first_ms:.0f} ms, '
        f'after `import shield_ik_core` in {import_ms:.0f} ms (medians of 3 processes).',
        '',
    ]
    text = '\n'.join(lines)
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
