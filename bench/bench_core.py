#!/usr/bin/env python3
"""Benchmark of shield_ik_core's inverse kinematics (issue 2, section 4). A script, not a test.

Measures, in one run on the paper's 27-cylinder machine:

(a) one full ``solve`` (strokes, Jacobian, velocities, exact accelerations, feasibility with
    the steering condition number) at a mid-advance pose of the Eq. 37 run with twist and accel;
(b) baseline 1: a literal per-cylinder transcription of Eq. 5-8 and 19 with 4x4 homogeneous
    matrices (Python loop over cylinders, numpy 4x4 products), plus velocities, exact
    accelerations and the same feasibility checks;
(c) baseline 2: a straightforward vectorised numpy version using ``np.cross``;
(d) batch throughput: cylinder-states per second for a 10,000-pose trajectory through ``solve``;
(e) with ``--compare-with DIR``: the same single pose through another version of the library (a
    source tree, e.g. ``git archive HEAD~3 src/shield_ik_core | tar -x -C /tmp/before``, then
    ``--compare-with /tmp/before/src/shield_ik_core``), interleaved with (a): a before/after
    comparison in one run.

Single-pose timings are per call with ``time.perf_counter_ns``; the candidates run in
interleaved rounds so that noise on the shared machine hits all of them alike. Reported: median
and 90th percentile, and the ratio of each baseline's median to (a)'s. Every baseline's result is
checked against ``solve`` before timing.

Usage: ``python bench/bench_core.py [--runs 3] [--out bench/results_core.md] [--quick]
[--compare-with DIR]``
"""

import argparse
import datetime
import importlib.util
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import (default_machine, paper_trajectory, quaternion_from_matrix,  # noqa
                            solve, Target)

TARGET_SINGLE_US = 20.0
TARGET_BATCH_STATES_S = 5e6


# --------------------------------------------------------------------------- baselines
def baseline_homogeneous(machine, position, rotation, v, w, a, alpha):
    """Baseline 1: Eq. 5-8 and 19 per cylinder with 4x4 homogeneous transforms."""
    transform = np.eye(4)                     # A_T_B (Eq. 5)
    transform[:3, :3] = rotation
    transform[:3, 3] = position
    xdot = np.concatenate([v, w])
    n = machine.cylinder_count
    strokes, velocities, accelerations = np.empty(n), np.empty(n), np.empty(n)
    jacobian = np.empty((n, 6))
    wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    ax = np.array([[0, -alpha[2], alpha[1]], [alpha[2], 0, -alpha[0]],
                   [-alpha[1], alpha[0], 0]])
    feasible = True
    cos_sway = math.cos(math.radians(machine.max_sway_angle_deg))
    x_shield = rotation[:, 0]
    for i in range(n):
        b_h = np.append(machine.shield_points[i], 1.0)
        a_h = np.append(machine.ring_points[i], 1.0)
        d = (transform @ b_h - a_h)[:3]                           # Eq. 6-7
        q = math.sqrt(d @ d)
        stroke = q - machine.closed_lengths[i]                    # Eq. 8
        u = d / q
        r = (transform @ np.append(machine.shield_points[i], 0.0))[:3]   # R B_i
        rx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        jacobian[i, :3] = u
        jacobian[i, 3:] = rx @ u                                   # Eq. 19
        ldot = jacobian[i] @ xdot                                  # Eq. 20
        b = v + wx @ r
        e = a + ax @ r + wx @ (wx @ r)
        lddot = (b @ b - ldot * ldot + d @ e) / q         # exact form (docs/conventions.md)
        strokes[i], velocities[i], accelerations[i] = stroke, ldot, lddot
        feasible &= bool(machine.stroke_min[i] - 1e-9 <= stroke <= machine.stroke_max[i] + 1e-9
                         and abs(ldot) <= machine.max_speed[0]
                         and abs(lddot) <= machine.max_accel[0]
                         and u[0] >= cos_sway and u @ x_shield >= cos_sway)
    length = machine.derived['steering_length']
    steering = np.stack([jacobian[:, 0], jacobian[:, 4] / length, jacobian[:, 5] / length], 1)
    condition = np.linalg.cond(steering)
    feasible &= bool(condition <= machine.max_condition_number)
    return strokes, velocities, accelerations, jacobian, condition, feasible


def baseline_numpy_cross(machine, position, rotation, v, w, a, alpha):
    """Baseline 2: the straightforward vectorised numpy version with np.cross."""
    r = machine.shield_points @ rotation.T                        # R B_i, (n, 3)
    d = position + r - machine.ring_points
    q = np.linalg.norm(d, axis=1)
    strokes = q - machine.closed_lengths
    u = d / q[:, None]
    jacobian = np.hstack([u, np.cross(r, u)])
    velocities = jacobian @ np.concatenate([v, w])
    wr = np.cross(w, r)
    b = v + wr
    e = a + np.cross(alpha, r) + np.cross(w, wr)
    accelerations = (np.sum(b * b, axis=1) - velocities ** 2 + np.sum(d * e, axis=1)) / q
    ring_sway = np.degrees(np.arccos(np.clip(u[:, 0], -1, 1)))
    shield_sway = np.degrees(np.arccos(np.clip(u @ rotation[:, 0], -1, 1)))
    length = machine.derived['steering_length']
    steering = np.stack([u[:, 0], jacobian[:, 4] / length, jacobian[:, 5] / length], 1)
    condition = np.linalg.cond(steering)
    sway = machine.max_sway_angle_deg
    feasible = bool(np.all((strokes >= machine.stroke_min - 1e-9)
                           & (strokes <= machine.stroke_max + 1e-9)
                           & (np.abs(velocities) <= machine.max_speed)
                           & (np.abs(accelerations) <= machine.max_accel)
                           & (ring_sway <= sway) & (shield_sway <= sway))
                    and condition <= machine.max_condition_number)
    return strokes, velocities, accelerations, jacobian, condition, feasible


# --------------------------------------------------------------------------- timing
def interleaved(candidates, rounds, calls):
    """Per-call times (ns) of each candidate, run in alternating rounds."""
    times = {name: [] for name in candidates}
    clock = time.perf_counter_ns
    for name, fn in candidates.items():          # warm-up
        for _ in range(200):
            fn()
    for _ in range(rounds):
        for name, fn in candidates.items():
            out = times[name]
            for _ in range(calls):
                t0 = clock()
                fn()
                out.append(clock() - t0)
    return times


def quantile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def machine_info():
    model = 'unknown'
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        'CPU': model,
        'cores (os.cpu_count)': str(os.cpu_count()),
        'Python': platform.python_version(),
        'numpy': np.__version__,
        'platform': platform.platform(),
        'OPENBLAS_CORETYPE': os.environ.get('OPENBLAS_CORETYPE', '(not set)'),
        'load average at start': ' '.join(f'{x:.2f}' for x in os.getloadavg()),
        'date (UTC)': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M'),
    }


def motion(pose):
    """The keyword arguments of ``solve`` for the twist and accel of ``pose``."""
    return dict(zip(('velocity', 'angular_velocity', 'acceleration', 'angular_acceleration'),
                    pose[2:]))


def load_other_version(path):
    """The shield_ik_core package in the source tree ``path``, as module shield_ik_core_before."""
    init = os.path.join(path, 'shield_ik_core', '__init__.py')
    spec = importlib.util.spec_from_file_location(
        'shield_ik_core_before', init,
        submodule_search_locations=[os.path.dirname(init)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def measure(m, pose, quat, batch_args, batch_quat, rounds, calls, batch_runs, before=None):
    """One full measurement: single-pose medians and p90 (us), batch medians (ms)."""
    kw = motion(pose)
    target = Target(*pose)

    def full_access():
        s = solve(m, target)
        return s.ring_sway_deg, s.shield_sway_deg, s.group_mean_strokes, s.group_mean_velocities

    candidates = {
        A_MATRIX: lambda: solve(m, pose[0], pose[1], **kw),
        A_TARGET: lambda: solve(m, target),
        A_QUAT: lambda: solve(m, pose[0], quat, **kw),
        A_LAZY: full_access,
        BASE_2: lambda: baseline_numpy_cross(m, *pose),
    }
    if before is not None:
        # The other version's own machine object; keywords work with either API.
        other_solve, other_machine = before.solve, before.default_machine()
        candidates[BEFORE] = lambda: other_solve(other_machine, pose[0], pose[1], **kw)
    times = interleaved(candidates, rounds, calls)
    # Baseline 1 is ~50x slower: fewer calls per round, same number of rounds.
    times.update(interleaved({BASE_1: lambda: baseline_homogeneous(m, *pose)}, rounds,
                             max(20, calls // 20)))
    med = {k: statistics.median(v) / 1e3 for k, v in times.items()}
    p90 = {k: quantile(v, 0.9) / 1e3 for k, v in times.items()}
    batch = {}
    for key, bargs in ((BATCH_MATRIX, batch_args), (BATCH_QUAT, (batch_args[0], batch_quat)
                                                     + batch_args[2:])):
        ns, cpu = [], []
        bkw = motion(bargs)
        for _ in range(batch_runs):
            t0, c0 = time.perf_counter_ns(), time.process_time_ns()
            solve(m, bargs[0], bargs[1], **bkw)
            ns.append(time.perf_counter_ns() - t0)
            cpu.append(time.process_time_ns() - c0)
        batch[key] = statistics.median(ns) / 1e6
        batch[key + CPU] = statistics.median(cpu) / 1e6
    return med, p90, batch


A_MATRIX = '(a) solve, rotation matrix'
A_TARGET = '(a) solve(machine, target), the node\'s form'
A_QUAT = '(a) solve, quaternion'
BEFORE = '(e) before: the other version\'s solve, rotation matrix'
A_LAZY = '(a) solve + lazy fields (sway angles, group means)'
BASE_1 = '(b) baseline 1: per-cylinder 4x4 homogeneous'
BASE_2 = '(c) baseline 2: numpy with np.cross'
BATCH_MATRIX = '(d) batch, 10,000 poses x 27 cylinders, rotation matrices'
BATCH_QUAT = '(d) batch, same with quaternions'
CPU = ', process CPU time'
COUNT = 10_000


def numpy_call_overhead_us():
    """Median cost of one small numpy call: an elementwise product of two (10, 27) arrays."""
    x, y = np.ones((10, 27)), np.ones((10, 27))
    times = []
    clock = time.perf_counter_ns
    for _ in range(20000):
        t0 = clock()
        np.multiply(x, y)
        times.append(clock() - t0)
    return statistics.median(times) / 1e3


def table(med, p90, batch, states_per_pose):
    lines = ['| measurement | median | p90 | vs (a) | target |', '|---|---|---|---|---|']
    for key in (A_MATRIX, A_TARGET, A_QUAT, A_LAZY, BASE_1, BASE_2, BEFORE):
        if key not in med:
            continue
        target = ''
        if key in (A_MATRIX, A_TARGET, A_QUAT):
            target = (f'<= {TARGET_SINGLE_US:g} us: '
                      f'{"met" if med[key] <= TARGET_SINGLE_US else "MISSED"}')
        lines.append(f'| {key} | {med[key]:.1f} us | {p90[key]:.1f} us | '
                     f'{med[key] / med[A_MATRIX]:.2f}x | {target} |')
    for key in (BATCH_MATRIX, BATCH_QUAT, BATCH_MATRIX + CPU):
        states = COUNT * states_per_pose / (batch[key] / 1e3)
        target = (f'>= 5 M/s: {"met" if states >= TARGET_BATCH_STATES_S else "MISSED"}'
                  if key == BATCH_MATRIX else '')
        lines.append(f'| {key} | {batch[key]:.1f} ms | | {states / 1e6:.2f} M cylinder-states/s'
                     f' | {target} |')
    lines[-1] = lines[-1].replace('| >= 5 M/s: met |', '| (load check) |').replace(
        '| >= 5 M/s: MISSED |', '| (load check) |')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', help='write the markdown results here')
    parser.add_argument('--runs', type=int, default=1, help='repeat the whole measurement')
    parser.add_argument('--quick', action='store_true', help='fewer repetitions (smoke run)')
    parser.add_argument('--compare-with', metavar='DIR',
                        help='source tree holding another version of the shield_ik_core '
                        'package: time its solve too, interleaved (before/after)')
    args = parser.parse_args(argv)
    info = machine_info()
    before = load_other_version(args.compare_with) if args.compare_with else None

    m = default_machine()
    traj = paper_trajectory(np.array([25.0]), m.retracted_position())   # mid-advance, x = 1.06 m
    pose = (traj.positions[0], traj.rotations[0], traj.velocities[0],
            traj.angular_velocities[0], traj.accelerations[0], traj.angular_accelerations[0])
    quat = quaternion_from_matrix(traj.rotations[0])
    ref = solve(m, pose[0], pose[1], **motion(pose))
    for fn in (baseline_homogeneous, baseline_numpy_cross):
        got = fn(m, *pose)
        for x, y in zip(got[:4], (ref.strokes, ref.velocities, ref.accelerations,
                                  ref.jacobian)):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        assert math.isclose(got[4], ref.steering_condition, rel_tol=1e-7)
        assert got[5] == ref.feasible
    assert ref.feasible
    np.testing.assert_allclose(solve(m, pose[0], quat, **motion(pose)).strokes, ref.strokes,
                               atol=1e-12)
    np.testing.assert_array_equal(solve(m, Target(*pose)).accelerations, ref.accelerations)
    if before is not None:
        other = before.solve(before.default_machine(), pose[0], pose[1], **motion(pose))
        np.testing.assert_allclose(other.accelerations, ref.accelerations, rtol=0, atol=1e-15)

    # Batch: the whole Eq. 37 run at 10,000 poses through the same entry point.
    run = paper_trajectory(np.linspace(0.0, 50.0, COUNT), m.retracted_position())
    batch_args = (run.positions, run.rotations, run.velocities, run.angular_velocities,
                  run.accelerations, run.angular_accelerations)
    sol = solve(m, batch_args[0], batch_args[1], **motion(batch_args))
    assert sol.strokes.shape == (COUNT, m.cylinder_count) and bool(np.all(sol.feasible))
    batch_quat = quaternion_from_matrix(run.rotations)

    rounds, calls, batch_runs = (5, 200, 3) if args.quick else (30, 1000, 11)
    results = []
    for k in range(args.runs):
        results.append(measure(m, pose, quat, batch_args, batch_quat, rounds, calls,
                               batch_runs, before))
        print(f'run {k + 1} of {args.runs}:')
        print(table(*results[-1], m.cylinder_count))
    med = {key: statistics.median(r[0][key] for r in results) for key in results[0][0]}
    p90 = {key: statistics.median(r[1][key] for r in results) for key in results[0][1]}
    batch = {key: statistics.median(r[2][key] for r in results) for key in results[0][2]}
    summary = table(med, p90, batch, m.cylinder_count)
    overhead = numpy_call_overhead_us()
    speedups = (f'Speed-up of (a) over baseline 1: {med[BASE_1] / med[A_MATRIX]:.1f}x; over '
                f'baseline 2: {med[BASE_2] / med[A_MATRIX]:.1f}x (medians, same runs).')
    print(f'median over {args.runs} runs:' if args.runs > 1 else '')
    print(summary)
    print(speedups)
    if args.out:
        per_run = '\n'.join(
            f'| {k + 1} | {r[0][A_MATRIX]:.1f} | {r[0][A_QUAT]:.1f} | {r[0][BASE_1]:.0f} | '
            f'{r[0][BASE_2]:.1f} | {COUNT * m.cylinder_count / r[2][BATCH_MATRIX] / 1e3:.2f} |'
            for k, r in enumerate(results))
        info_lines = '\n'.join(f'- {k}: {v}' for k, v in info.items())
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(
                '# shield_ik_core benchmark\n\n'
                f'Produced by `python bench/bench_core.py --runs {args.runs} --out '
                f'bench/results_core.md`: the paper\'s machine (27 cylinders), the pose of the '
                f'Eq. 37 run at t = 25 s with its twist and accel. Each run: {rounds} '
                f'interleaved rounds x {calls} calls per single-pose candidate (baseline 1: '
                f'{max(20, calls // 20)} calls per round), {batch_runs} batch calls. Times are '
                f'wall clock (`time.perf_counter_ns`) per call; the batch is also given in '
                f'process CPU time, which shows how much of the wall time other jobs took.\n\n'
                f'## Median over {args.runs} run(s)\n\n{summary}\n\n{speedups}\n\n'
                '"(a) solve" computes strokes, the Jacobian, stroke velocities, exact '
                'accelerations and feasibility (every per-cylinder limit and the steering '
                'condition number). Sway angles and group means are computed on first access; '
                'the "+ lazy fields" row includes them.\n\n'
                '## What bounds the single-pose time\n\n'
                f'One small numpy call (an elementwise product of two (10, 27) arrays) takes '
                f'{overhead:.2f} us median here. The single-pose path makes about 20 numpy '
                'calls that do arithmetic (gather of K, two small matrix products, the '
                'elementwise product, sqrt, division, the l\'\' correction, the limit '
                'comparisons and count, the 3x3 steering Gram matrix, strokes) plus a '
                'dozen view and conversion calls, and about 200 Python float operations '
                '(the 3x3 products of omega and alpha with R, the quaternion, the closed-form '
                'condition number). Per-call overhead, not arithmetic, is what remains: the '
                '27-cylinder arrays are small enough that the work inside each call is a few '
                'hundred nanoseconds.\n\n'
                '## Each run (medians)\n\n'
                '| run | (a) matrix, us | (a) quaternion, us | baseline 1, us | baseline 2, us '
                '| batch, M states/s |\n|---|---|---|---|---|---|\n'
                f'{per_run}\n\n## Machine\n\n{info_lines}\n'
                '- note: a shared, noisy 2-core VM; other jobs (ROS node tests, validation '
                'runs) may have been running, see the load average.\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
