#!/usr/bin/env python3
"""Cost of the tail gap in ``solve``: this tree against a baseline version, in the same run.

The tail gap (two squared distances per cylinder, their limit checked with the rest) is part of
every ``solve``; the single-pose path is the node's per-tick hot path. This script times, in
interleaved rounds so that noise on the shared machine hits both versions alike:

* ``solve(machine, P, R, velocity=..., ...)`` at one pose (rotation matrix);
* ``solve(machine, target)``, the node's per-tick form;
* ``solve`` of a 10,000-pose batch (the Eq. 37 run);
* the same on this tree's machine with the gap limit on (``limits.min_tail_gap_m: 0.02``; the
  default file leaves it off): the single-pose path does the same work either way, the batch
  path computes the gap rows only when a limit needs them;
* ``tail_gaps`` alone at one pose and over the batch (after only; what reading the gaps
  without the rest costs).

The baseline is another source tree of ``shield_ik_core`` (``--baseline-dir``), or a git
revision extracted with ``git archive`` (``--baseline``, default the merge base with main).
Both versions solve their own default machine at the same pose. Reported: medians, p90 and the
ratio after / before of the medians.

Usage: ``python bench/bench_tail_gap.py [--baseline REV | --baseline-dir DIR] [--runs 3]
[--out bench/results_tail_gap.md] [--quick]``
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, 'src', 'shield_ik_core'))
sys.path.insert(0, HERE)

from bench_core import (interleaved, load_other_version, machine_info, motion,  # noqa: E402
                        quantile)
from shield_ik_core import (default_machine, machine_from_parameters,  # noqa: E402
                            paper_trajectory, solve, tail_gaps, Target)

COUNT = 10_000
SINGLE = ('solve, rotation matrix', 'solve(machine, target)')
BATCH = 'solve, 10,000 poses'


def extract(revision, directory):
    """``src/shield_ik_core`` of a git revision, unpacked under ``directory``."""
    archive = subprocess.run(['git', '-C', ROOT, 'archive', revision, 'src/shield_ik_core'],
                             check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', directory], input=archive, check=True)
    return os.path.join(directory, 'src', 'shield_ik_core')


def default_baseline():
    """The merge base of HEAD with main: this branch's starting point."""
    return subprocess.run(['git', '-C', ROOT, 'merge-base', 'HEAD', 'main'], check=True,
                          capture_output=True, text=True).stdout.strip()


def batch_times(fn, runs):
    """Per-call times (ns) of ``runs`` calls after one untimed call.

    The untimed call lets the allocator settle: glibc serves a block larger than any freed one
    with fresh pages (its mmap threshold follows the largest block freed), so the first call
    after the other version's smaller blocks would pay for page faults, not for the kinematics.
    """
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t0)
    return times


def measure(before, before_config, rounds, calls, batch_runs):
    """Per-call times (ns) of every candidate, before and after, interleaved."""
    # The baseline's own default file (its default_config_path finds this tree's package).
    after_m, before_m = default_machine(), before.load_machine(before_config)
    limited = machine_from_parameters({'limits.min_tail_gap_m': 0.02})
    traj = paper_trajectory(np.array([25.0]), after_m.retracted_position())
    pose = (traj.positions[0], traj.rotations[0], traj.velocities[0],
            traj.angular_velocities[0], traj.accelerations[0], traj.angular_accelerations[0])
    kw = motion(pose)
    after_target, before_target = Target(*pose), before.Target(*pose)
    run = paper_trajectory(np.linspace(0.0, 50.0, COUNT), after_m.retracted_position())
    batch = (run.positions, run.rotations)
    bkw = dict(velocity=run.velocities, angular_velocity=run.angular_velocities,
               acceleration=run.accelerations, angular_acceleration=run.angular_accelerations)
    # The same numbers from both versions (the new one adds the gaps).
    new, old = solve(after_m, *pose[:2], **kw), before.solve(before_m, *pose[:2], **kw)
    np.testing.assert_allclose(new.accelerations, old.accelerations, rtol=0, atol=1e-15)
    assert np.all(np.isfinite(new.tail_gaps))
    candidates = {
        ('after', SINGLE[0]): lambda: solve(after_m, pose[0], pose[1], **kw),
        ('before', SINGLE[0]): lambda: before.solve(before_m, pose[0], pose[1], **kw),
        ('after', SINGLE[1]): lambda: solve(after_m, after_target),
        ('before', SINGLE[1]): lambda: before.solve(before_m, before_target),
        ('limit on', SINGLE[0]): lambda: solve(limited, pose[0], pose[1], **kw),
        ('limit on', SINGLE[1]): lambda: solve(limited, after_target),
        ('after', 'tail_gaps, one pose'): lambda: tail_gaps(after_m, pose[0], pose[1]),
    }
    times = interleaved(candidates, rounds, calls)
    for _ in range(2):                  # interleave the batch runs as well
        for who, m, fn in (('after', after_m, solve), ('before', before_m, before.solve),
                           ('limit on', limited, solve)):
            times.setdefault((who, BATCH), []).extend(
                batch_times(lambda: fn(m, *batch, **bkw), batch_runs))
        times.setdefault(('after', 'tail_gaps, 10,000 poses'), []).extend(
            batch_times(lambda: tail_gaps(after_m, *batch), batch_runs))
    return times


def table(medians, p90):
    lines = ['| measurement | before | after | after / before | after p90 | limit on | '
             'limit on / before |', '|---|---|---|---|---|---|---|']
    for name in SINGLE + (BATCH,):
        unit, scale = ('ms', 1e6) if name == BATCH else ('us', 1e3)
        b, a = medians[('before', name)] / scale, medians[('after', name)] / scale
        on = medians[('limit on', name)] / scale
        lines.append(f'| {name} | {b:.2f} {unit} | {a:.2f} {unit} | {a / b:.3f}x | '
                     f'{p90[("after", name)] / scale:.2f} {unit} | {on:.2f} {unit} | '
                     f'{on / b:.3f}x |')
    for name, unit, scale in (('tail_gaps, one pose', 'us', 1e3),
                              ('tail_gaps, 10,000 poses', 'ms', 1e6)):
        lines.append(f'| {name} (alone) | | {medians[("after", name)] / scale:.2f} {unit} | | '
                     f'{p90[("after", name)] / scale:.2f} {unit} | | |')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--baseline', metavar='REV', help='git revision (default: merge base '
                       'of HEAD with main)')
    group.add_argument('--baseline-dir', metavar='DIR',
                       help='source tree holding the baseline shield_ik_core package')
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--out', help='write the markdown results here')
    parser.add_argument('--quick', action='store_true', help='fewer repetitions (smoke run)')
    args = parser.parse_args(argv)
    info = machine_info()
    with tempfile.TemporaryDirectory() as tmp:
        revision = None
        if args.baseline_dir:
            path = args.baseline_dir
        else:
            revision = args.baseline or default_baseline()
            path = extract(revision, tmp)
        before = load_other_version(path)
        config = os.path.join(path, 'shield_ik_core', 'config', 'paper_machine.yaml')
        rounds, calls, batch_runs = (5, 200, 2) if args.quick else (30, 1000, 5)
        runs = [measure(before, config, rounds, calls, batch_runs) for _ in range(args.runs)]
    medians = {k: statistics.median(statistics.median(r[k]) for r in runs) for k in runs[0]}
    p90 = {k: statistics.median(quantile(r[k], 0.9) for r in runs) for k in runs[0]}
    ratios = [[statistics.median(r[(who, n)]) / statistics.median(r[('before', n)])
               for who in ('after', 'limit on') for n in SINGLE + (BATCH,)] for r in runs]
    text = table(medians, p90)
    print(text)
    if args.out:
        baseline = f'git revision `{revision[:12]}`' if revision else f'`{args.baseline_dir}`'
        per_run = '\n'.join(f'| {k + 1} | ' + ' | '.join(f'{x:.3f}x' for x in row) + ' |'
                            for k, row in enumerate(ratios))
        doc = [
            '# Cost of the tail gap in solve',
            '',
            f'Produced by `python bench/bench_tail_gap.py --runs {args.runs} --out '
            f'{os.path.relpath(args.out, ROOT)}`: this tree ("after") against {baseline} '
            '("before", the same library without the tail gap), in one process, interleaved '
            f'rounds of {calls} calls ({rounds} rounds per run) per single-pose candidate and '
            f'{2 * batch_runs} batch calls per run. The pose is the Eq. 37 run at t = 25 s with '
            'its twist and accel; the batch is the whole run at 10,000 poses. Wall clock '
            '(`time.perf_counter_ns`) per call; medians of the runs\' medians.',
            '',
            text,
            '',
            'Ratios to before of the medians, per run:',
            '',
            '| run | after: solve, matrix | solve(target) | batch | limit on: solve, matrix | '
            'solve(target) | batch |',
            '|---|---|---|---|---|---|---|',
            per_run,
            '',
            'What the single-pose path does more. Without a gap limit (the default file): the '
            'same matrices as before, one branch on the ring axes and one on the gap limit, '
            'and three more fields in the result; the gaps are computed on first access of '
            '`IKSolution.tail_gaps` (from the pose, like the sway angles from the result). '
            'With the limit: six more Python float products for the parameter vector, four '
            'more rows in the gathered matrix K and the product block (54 x 9 instead of 46 x '
            '7), two more result rows (the squared distances, checked against (R_s - min gap)^2 '
            'with the rest) and a slice for the division by q that skips them. The batch '
            'path, with the limit, computes the squared distances per chunk of 512 poses (one '
            '27 x 2 by 2 x 1024 matrix product and eight elementwise operations) into a result '
            'block of 12 rows instead of 10; without it nothing more. Each batch measurement '
            'follows one untimed call of the same version, so that the allocator has settled '
            'on the block size (a first call after the smaller blocks of the other version '
            'pays for fresh pages; measured up to 2x on this machine).',
            '',
            '## Machine',
            '',
            *[f'- {k}: {v}' for k, v in info.items()],
            '- note: a shared, noisy 2-core VM; other jobs may have been running (see the '
            'load average).',
            '']
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write('\n'.join(doc))
        print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
