#!/usr/bin/env python3
"""Monte-Carlo performance of the stroke-sensor fault detector (issue 9, item 3). A script.

On the paper's 27-cylinder machine (``default_machine()``), sensor noise sigma = 0.1 mm, false-
alarm probability alpha = 1e-3, each trial a random pose (advance 0.2-1.9 m, lateral +-30 mm,
roll, pitch and yaw +-0.57 deg), all through ``forward_batch``:

* false alarms without a fault (10,000 trials, and a long run so the rate is measured to a few
  per cent, not to +-30 %);
* a bias of 3, 5 and 10 sigma (random sign) on a random cylinder: detected, isolated correctly,
  isolated wrongly (a healthy cylinder named), detected but not isolated;
* two simultaneous 10-sigma faults: how many are reported "not isolated" rather than pinned on
  one cylinder;
* every case with an exact prior and with a prior off by 10 mm laterally (random direction) and
  0.1 deg in roll (random sign);
* both detectors: the chi-square test of the issue, and the max normalised residual (w) test;
* next to the rates, what theory says: the chi-square test's power from the noncentral
  chi-square distribution, the w-test's from the normal one, and the best any test could do
  when it is told which cylinder may be faulty and the sign (Neyman-Pearson).

Usage: ``python bench/fdi_montecarlo.py [--trials 10000] [--long-trials 200000]
[--out bench/results_fdi.md]`` (scipy needed for the theory columns).
"""

import argparse
import datetime
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import (default_machine, forward_batch, ForwardSettings,  # noqa: E402
                            matrix_from_euler_zyx, rotation_exp, solve, strokes)

SIGMA = 1e-4
ALPHA = 1e-3
BIASES = (3, 5, 10)
PRIOR_LATERAL_M = 0.010
PRIOR_ROLL_DEG = 0.1


def random_poses(machine, rng, count):
    x = machine.retracted_position()[0] + rng.uniform(0.2, 1.9, count)
    yz = rng.uniform(-0.03, 0.03, (count, 2))
    positions = np.column_stack([x, yz])
    angles = rng.uniform(-0.01, 0.01, (count, 3))
    rotations = matrix_from_euler_zyx(angles[:, 0], angles[:, 1], angles[:, 2])
    return positions, rotations


def wrong_priors(positions, rotations, rng):
    """Priors 10 mm off in a random lateral direction and 0.1 deg off in roll."""
    count = len(positions)
    phi = rng.uniform(0.0, 2 * np.pi, count)
    offset = PRIOR_LATERAL_M * np.column_stack([np.zeros(count), np.cos(phi), np.sin(phi)])
    roll = math.radians(PRIOR_ROLL_DEG) * rng.choice([-1.0, 1.0], count)
    turn = rotation_exp(np.column_stack([roll, np.zeros(count), np.zeros(count)]))
    return positions + offset, turn @ rotations


def wilson(k, n, z=1.96):
    """95 % Wilson score interval of a binomial proportion."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def run_case(machine, rng, count, settings, biases, prior):
    """One case: returns a dict of counts and rates."""
    positions, rotations = random_poses(machine, rng, count)
    measured = strokes(machine, positions, rotations) \
        + SIGMA * rng.standard_normal((count, machine.cylinder_count))
    # Distinct random cylinders per trial (the first columns of a random permutation).
    faulty = np.argsort(rng.random((count, machine.cylinder_count)), axis=1)[:, :len(biases)]
    for j, bias in enumerate(biases):
        measured[np.arange(count), faulty[:, j]] += bias * SIGMA * rng.choice([-1.0, 1.0], count)
    if prior == 'exact':
        prior_p, prior_r = positions, rotations
    else:
        prior_p, prior_r = wrong_priors(positions, rotations, rng)
    started = time.perf_counter()
    result = forward_batch(machine, measured, prior_p, prior_r, settings=settings)
    wall = time.perf_counter() - started
    detected = result.detected
    named = result.fault_cylinder - 1
    out = {'count': count, 'wall_s': wall, 'detected': int(detected.sum()),
           'converged': int(result.converged.sum())}
    if biases:
        hit = (named[:, None] == faulty).any(axis=1) & result.isolated
        out['isolated_right'] = int(hit.sum())
        out['isolated_wrong'] = int((result.isolated & ~hit).sum())
        out['not_isolated'] = int((detected & ~result.isolated).sum())
        if len(biases) == 1:
            right = hit
            true_bias = measured[np.arange(count), faulty[:, 0]] - strokes(
                machine, positions, rotations)[np.arange(count), faulty[:, 0]]
            err = result.fault_bias_m[right] - true_bias[right]
            out['bias_error_rms_m'] = float(np.sqrt(np.mean(err ** 2))) if right.any() \
                else math.nan
    # Position error of the estimate in the estimated DOFs (advance x).
    out['x_error_rms_m'] = float(np.sqrt(np.mean((result.positions[:, 0]
                                                  - positions[:, 0]) ** 2)))
    return out


def leverage(machine, rng, count=2000):
    """Mean of sqrt(1 - h_ii) at random poses: the share of a bias left in its residual."""
    positions, rotations = random_poses(machine, rng, count)
    j = solve(machine, positions, rotations).jacobian[..., [0, 4, 5]]     # x, pitch, yaw
    g = np.linalg.inv(np.swapaxes(j, 1, 2) @ j)
    h = np.einsum('kni,kij,knj->kn', j, g, j)
    return float(np.mean(np.sqrt(1.0 - h)))


def theory(bias, share, redundancy, used):
    """(chi2 power, w-test power, oracle bound) for a bias of ``bias`` sigma."""
    try:
        from scipy import stats
    except ImportError:
        return math.nan, math.nan, math.nan
    delta = bias * share                          # noncentrality of the faulty residual
    q = stats.chi2.ppf(1 - ALPHA, redundancy)
    chi2_power = float(stats.ncx2.sf(q, redundancy, delta * delta))
    c = stats.norm.isf(ALPHA / (2 * used))
    w_power = float(stats.norm.sf(c - delta) + stats.norm.cdf(-c - delta))
    oracle = float(stats.norm.sf(stats.norm.isf(ALPHA) - delta))
    return chi2_power, w_power, oracle


def pct(k, n):
    return f'{100.0 * k / n:.2f} %'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=10000)
    parser.add_argument('--long-trials', type=int, default=200000,
                        help='trials of the long false-alarm runs (0: skip)')
    parser.add_argument('--seed', type=int, default=20240909)
    parser.add_argument('--out', help='write the Markdown results here')
    args = parser.parse_args(argv)
    machine = default_machine()
    rng = np.random.default_rng(args.seed)
    started = time.perf_counter()
    share = leverage(machine, rng)
    lines = []
    n = args.trials
    rows = {}
    for detector in ('chi2', 'max_normalised'):
        settings = ForwardSettings(sigma_m=SIGMA, alpha=ALPHA, detector=detector)
        for prior in ('exact', 'wrong'):
            rows[detector, prior, 'none'] = run_case(machine, rng, n, settings, (), prior)
            if args.long_trials:
                rows[detector, prior, 'long'] = run_case(machine, rng, args.long_trials,
                                                         settings, (), prior)
            for bias in BIASES:
                rows[detector, prior, bias] = run_case(machine, rng, n, settings, (bias,),
                                                       prior)
            rows[detector, prior, 'two'] = run_case(machine, rng, n, settings, (10, 10), prior)
            print(f'{detector}, {prior} prior: done ({time.perf_counter() - started:.0f} s)',
                  file=sys.stderr)
    total = time.perf_counter() - started

    lines.append('# Stroke-sensor fault detection: Monte-Carlo results')
    lines.append('')
    lines.append(f'Produced by `python bench/fdi_montecarlo.py --trials {n} --long-trials '
                 f'{args.long_trials}` on {datetime.date.today().isoformat()} '
                 f'({platform.python_version()}, numpy {np.__version__}), '
                 f'{total:.0f} s in all. The paper\'s machine (27 cylinders), sigma = 0.1 mm, '
                 f'alpha = {ALPHA:g}; each trial a random pose (advance 0.2-1.9 m, lateral '
                 '+-30 mm, attitude +-0.57 deg) with fresh noise. The strokes observe x, pitch '
                 'and yaw (24 degrees of freedom for the test); y, z and roll come from the '
                 f'prior. "Wrong prior": {PRIOR_LATERAL_M * 1000:g} mm off laterally in a '
                 f'random direction and {PRIOR_ROLL_DEG:g} deg off in roll. A bias is '
                 '+- k sigma on one random cylinder; "two faults": +-10 sigma on two distinct '
                 'random cylinders. Rates are of all trials; brackets are 95 % Wilson '
                 'intervals.')
    lines.append('')
    lines.append('## False alarms (no fault)')
    lines.append('')
    lines.append('| detector | prior | trials | false alarms | rate | 95 % interval | vs alpha |')
    lines.append('|---|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            for kind in ('none', 'long'):
                row = rows.get((detector, prior, kind))
                if row is None:
                    continue
                lo, hi = wilson(row['detected'], row['count'])
                lines.append(f'| {detector} | {prior} | {row["count"]:,} | {row["detected"]} | '
                             f'{row["detected"] / row["count"]:.2e} | [{lo:.2e}, {hi:.2e}] | '
                             f'{row["detected"] / row["count"] / ALPHA:.2f} x |')
    lines.append('')
    lines.append('## One biased cylinder')
    lines.append('')
    lines.append(f'Theory for the exact prior (mean share of a bias left in its own residual, '
                 f'sqrt(1 - h_ii) = {share:.3f}): "chi2" is the power of the chi-square test '
                 '(noncentral chi-square, 24 degrees of freedom); "w" the power of the max '
                 'normalised residual test at alpha / 27 per cylinder; "oracle" the power of '
                 'the best possible test at the same alpha when it is told which cylinder may '
                 'be biased and in which direction (a one-sided z-test on that residual). No '
                 'detector can beat the oracle.')
    lines.append('')
    lines.append('| detector | prior | bias | detected | isolated correctly | isolated wrongly '
                 '| detected, not isolated | bias estimate rms | theory: chi2 / w / oracle |')
    lines.append('|---|---|---|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            for bias in BIASES:
                row = rows[detector, prior, bias]
                c = row['count']
                chi2_p, w_p, oracle = theory(bias, share, 24, 27)
                th = (f'{100 * chi2_p:.1f} / {100 * w_p:.1f} / {100 * oracle:.1f} %'
                      if prior == 'exact' else '')
                lines.append(f'| {detector} | {prior} | {bias} sigma | '
                             f'{pct(row["detected"], c)} | {pct(row["isolated_right"], c)} | '
                             f'{pct(row["isolated_wrong"], c)} | {pct(row["not_isolated"], c)} | '
                             f'{1000 * row["bias_error_rms_m"]:.3f} mm | {th} |')
    lines.append('')
    lines.append('## Two biased cylinders (10 sigma each)')
    lines.append('')
    lines.append('| detector | prior | detected | reported not isolated | one of the two named '
                 '| a healthy cylinder named |')
    lines.append('|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            row = rows[detector, prior, 'two']
            c = row['count']
            lines.append(f'| {detector} | {prior} | {pct(row["detected"], c)} | '
                         f'{pct(row["not_isolated"], c)} | {pct(row["isolated_right"], c)} | '
                         f'{pct(row["isolated_wrong"], c)} |')
    lines.append('')
    lines.append('## Estimate of the advance')
    lines.append('')
    lines.append('| prior | rms error of x, no fault | with a 10 sigma fault (isolated) |')
    lines.append('|---|---|---|')
    for prior in ('exact', 'wrong'):
        lines.append(f'| {prior} | {1e6 * rows["chi2", prior, "none"]["x_error_rms_m"]:.1f} um '
                     f'| {1e6 * rows["chi2", prior, 10]["x_error_rms_m"]:.1f} um |')
    lines.append('')
    lines.append(f'Batch time: {rows["chi2", "exact", "none"]["wall_s"]:.2f} s for '
                 f'{n:,} estimates with the test, no fault '
                 f'({n / rows["chi2", "exact", "none"]["wall_s"]:,.0f} poses/s); '
                 f'{rows["chi2", "exact", 10]["wall_s"]:.2f} s with a fault in each '
                 '(two refits per trial).')
    text = '\n'.join(lines) + '\n'
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)


if __name__ == '__main__':
    main()
