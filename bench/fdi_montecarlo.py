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
  when it is told which cylinder may be faulty and the sign (Neyman-Pearson);
* the test over a window of k consecutive messages (``ForwardSettings.window``, through
  ``forward_batch`` with strokes (N, k, n)): each trial a window of k messages whose pose
  advances 0.5 mm a message (the paper run's peak speed, 0.05 m/s, at 100 Hz), fresh noise in
  every message, the bias on all k (or, for the detection delay, on the last j only); false
  alarms (10,000 windows, and a long run), k = 4 at 3, 5 and 10 sigma with both priors (the
  wrong prior's error the same in all k messages), k = 2 and 3 at 5 sigma.

Usage: ``python bench/fdi_montecarlo.py [--trials 10000] [--long-trials 200000]
[--window-long-trials 100000] [--out bench/results_fdi.md]`` (scipy needed for the theory
columns).
"""

import argparse
from dataclasses import replace
import datetime
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import (chi_square_quantile, default_machine,  # noqa: E402
                            forward_batch, ForwardSettings, matrix_from_euler_zyx, rotation_exp,
                            solve, strokes)

SIGMA = 1e-4
ALPHA = 1e-3
BIASES = (3, 5, 10)
PRIOR_LATERAL_M = 0.010
PRIOR_ROLL_DEG = 0.1
WINDOW = 4
# Advance per message within a window: 0.05 m/s at 100 Hz.
STEP_M = 5e-4
# Windows per forward_batch call (memory: k x this many Jacobians).
CHUNK = 10000
# A second, larger false-alarm probability at which the same statistics are also counted: ten
# times the events, so the calibration of the statistic's tail is measured to a few per cent.
ALPHA_WIDE = 1e-2


def wide_threshold(detector):
    """The test threshold at ALPHA_WIDE (24 degrees of freedom, 27 cylinders)."""
    if detector == 'chi2':
        return chi_square_quantile(1 - ALPHA_WIDE, 24)
    return math.sqrt(chi_square_quantile(1 - ALPHA_WIDE / 27, 1))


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


def wide(row):
    """The rate at ALPHA_WIDE over ALPHA_WIDE, with its 95 % interval."""
    lo, hi = wilson(row['wide'], row['count'])
    return (f'{row["wide"] / row["count"] / ALPHA_WIDE:.3f} x [{lo / ALPHA_WIDE:.2f}, '
            f'{hi / ALPHA_WIDE:.2f}]')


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
    applied = np.zeros((count, len(biases)))
    for j, bias in enumerate(biases):
        applied[:, j] = bias * SIGMA * rng.choice([-1.0, 1.0], count)
        measured[np.arange(count), faulty[:, j]] += applied[:, j]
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
           'wide': int(np.sum(result.detection_statistic > wide_threshold(settings.detector))),
           'converged': int(result.converged.sum())}
    if biases:
        hit = (named[:, None] == faulty).any(axis=1) & result.isolated
        out['isolated_right'] = int(hit.sum())
        out['isolated_wrong'] = int((result.isolated & ~hit).sum())
        out['not_isolated'] = int((detected & ~result.isolated).sum())
        if len(biases) == 1:
            right = hit
            exact = strokes(machine, positions, rotations)[np.arange(count), faulty[:, 0]]
            true_bias = measured[np.arange(count), faulty[:, 0]] - exact
            err = result.fault_bias_m[right] - true_bias[right]
            out['bias_error_rms_m'] = float(np.sqrt(np.mean(err ** 2))) if right.any() \
                else math.nan
            # Against the bias itself (without this message's noise on that sensor).
            err = result.fault_bias_m[right] - applied[right, 0]
            out['bias_vs_bias_rms_m'] = float(np.sqrt(np.mean(err ** 2))) if right.any() \
                else math.nan
    # Position error of the estimate in the estimated DOFs (advance x).
    out['x_error_rms_m'] = float(np.sqrt(np.mean((result.positions[:, 0]
                                                  - positions[:, 0]) ** 2)))
    return out


def run_window_case(machine, rng, count, settings, k, bias, prior, biased=None):
    """Windows of ``k`` messages (pose advancing STEP_M a message), a bias of ``bias`` sigma
    (random sign, random cylinder) on the last ``biased`` messages (default all k)."""
    biased = k if biased is None else biased
    totals = {'count': 0, 'wall_s': 0.0, 'detected': 0, 'converged': 0, 'isolated_right': 0,
              'isolated_wrong': 0, 'not_isolated': 0, 'wide': 0}
    squares = {'bias': [], 'x': []}
    left = count
    while left:
        size = min(left, CHUNK)
        left -= size
        start, rotations = random_poses(machine, rng, size)
        positions = start[:, None, :] + np.outer(np.arange(k) * STEP_M, [1.0, 0.0, 0.0])
        measured = strokes(machine, positions, rotations[:, None]) \
            + SIGMA * rng.standard_normal((size, k, machine.cylinder_count))
        faulty = rng.integers(0, machine.cylinder_count, size)
        applied = bias * SIGMA * rng.choice([-1.0, 1.0], size)
        if bias:
            measured[np.arange(size), k - biased:, faulty] += applied[:, None]
        if prior == 'exact':
            prior_p, prior_r = positions, rotations
        else:
            # One prior error per window, the same in all its messages.
            wrong_p, prior_r = wrong_priors(start, rotations, rng)
            prior_p = positions + (wrong_p - start)[:, None, :]
        started = time.perf_counter()
        result = forward_batch(machine, measured, prior_p, prior_r[:, None], settings=settings)
        totals['wall_s'] += time.perf_counter() - started
        assert result.window == k
        hit = result.isolated & (result.fault_cylinder - 1 == faulty)
        totals['count'] += size
        totals['detected'] += int(result.detected.sum())
        totals['wide'] += int(np.sum(result.detection_statistic
                                     > wide_threshold(settings.detector)))
        totals['converged'] += int(result.converged.sum())
        totals['isolated_right'] += int(hit.sum())
        totals['isolated_wrong'] += int((result.isolated & ~hit).sum())
        totals['not_isolated'] += int((result.detected & ~result.isolated).sum())
        squares['bias'].append((result.fault_bias_m[hit] - applied[hit]) ** 2)
        squares['x'].append((result.positions[:, 0] - positions[:, -1, 0]) ** 2)
    out = dict(totals)
    b = np.concatenate(squares['bias'])
    out['bias_vs_bias_rms_m'] = float(np.sqrt(np.mean(b))) if b.size else math.nan
    out['x_error_rms_m'] = float(np.sqrt(np.mean(np.concatenate(squares['x']))))
    return out


def leverage(machine, rng, count=2000):
    """Mean of sqrt(1 - h_ii) at random poses: the share of a bias left in its residual."""
    positions, rotations = random_poses(machine, rng, count)
    j = solve(machine, positions, rotations).jacobian[..., [0, 4, 5]]     # x, pitch, yaw
    g = np.linalg.inv(np.swapaxes(j, 1, 2) @ j)
    h = np.einsum('kni,kij,knj->kn', j, g, j)
    return float(np.mean(np.sqrt(1.0 - h)))


def theory(bias, share, redundancy, used, window=1, biased=None):
    """(chi2 power, w-test power, oracle bound) for a bias of ``bias`` sigma; with a window
    of k messages, ``biased`` of them with the bias (default all)."""
    try:
        from scipy import stats
    except ImportError:
        return math.nan, math.nan, math.nan
    biased = window if biased is None else biased
    # Noncentrality of the faulty (mean) residual: its share of the bias over its sd.
    delta = bias * share * biased / math.sqrt(window)
    q = stats.chi2.ppf(1 - ALPHA, redundancy)
    chi2_power = float(stats.ncx2.sf(q, redundancy, delta * delta))
    c = stats.norm.isf(ALPHA / (2 * used))
    w_power = float(stats.norm.sf(c - delta) + stats.norm.cdf(-c - delta))
    oracle = float(stats.norm.sf(stats.norm.isf(ALPHA) - delta))
    return chi2_power, w_power, oracle


def pct(k, n):
    return f'{100.0 * k / n:.2f} %'


def window_tables(wrows, rows, share, n, args, single_s, total):
    """The Markdown of the windowed cases."""
    k = WINDOW
    lines = ['', '## Over a window of k messages (`ForwardSettings(window=k)`)', '']
    lines.append(f'Each trial is a window of k consecutive messages of one stream, tested as '
                 '`ForwardEstimator` does: every message fitted on all 27 cylinders, the test '
                 'and the isolation on the mean of the k residual vectors, whose noise is '
                 'sigma / sqrt(k), at the same thresholds; the bias estimate is the window\'s, '
                 'the pose the last message\'s (refitted without an isolated cylinder). The '
                 f'pose advances {STEP_M * 1000:g} mm a message (0.05 m/s at 100 Hz); the '
                 'noise is fresh in every message; the bias is on all k messages unless said '
                 'otherwise; the wrong prior is off by the same amount in all k. Theory: the '
                 'tests of the single message with the noncentrality multiplied by '
                 'j / sqrt(k) for a bias present in j of the k messages. '
                 f'{args.window_long_trials:,} windows for the long false-alarm runs '
                 '(exact prior).')
    lines.append('')
    lines.append(f'### False alarms (no fault), window {k}')
    lines.append('')
    lines.append('| detector | prior | windows | false alarms | rate | 95 % interval | vs alpha '
                 f'| the same statistic at alpha = {ALPHA_WIDE:g} |')
    lines.append('|---|---|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            for kind in ('none', 'long'):
                row = wrows.get((detector, prior, kind))
                if row is None:
                    continue
                lo, hi = wilson(row['detected'], row['count'])
                lines.append(f'| {detector} | {prior} | {row["count"]:,} | {row["detected"]} | '
                             f'{row["detected"] / row["count"]:.2e} | [{lo:.2e}, {hi:.2e}] | '
                             f'{row["detected"] / row["count"] / ALPHA:.2f} x | '
                             f'{wide(row)} |')
    lines.append('')
    lines.append(f'### One biased cylinder, window {k}')
    lines.append('')
    lines.append('| detector | prior | bias | detected | isolated correctly | isolated wrongly '
                 '| detected, not isolated | bias estimate rms (vs bias) | theory: chi2 / w / '
                 'oracle |')
    lines.append('|---|---|---|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            for bias in BIASES:
                row = wrows[detector, prior, bias]
                c = row['count']
                chi2_p, w_p, oracle = theory(bias, share, 24, 27, k)
                th = (f'{100 * chi2_p:.1f} / {100 * w_p:.1f} / {100 * oracle:.1f} %'
                      if prior == 'exact' else '')
                lines.append(f'| {detector} | {prior} | {bias} sigma | '
                             f'{pct(row["detected"], c)} | {pct(row["isolated_right"], c)} | '
                             f'{pct(row["isolated_wrong"], c)} | {pct(row["not_isolated"], c)} | '
                             f'{1000 * row["bias_vs_bias_rms_m"]:.3f} mm | {th} |')
    lines.append('')
    lines.append('### Which window meets the 5 sigma goal (exact prior)')
    lines.append('')
    lines.append('Goal: detected >= 99 % and isolated correctly >= 99 %. Window 1 is the '
                 'single-message table above.')
    lines.append('')
    lines.append('| detector | window k | detected | isolated correctly | theory: chi2 / w / '
                 'oracle | goal |')
    lines.append('|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for kk in (1, 2, 3, k):
            row = (rows[detector, 'exact', 5] if kk == 1 else wrows[detector, 'exact', 5]
                   if kk == k else wrows[detector, 'k', kk])
            c = row['count']
            chi2_p, w_p, oracle = theory(5, share, 24, 27, kk)
            met = row['detected'] >= 0.99 * c and row['isolated_right'] >= 0.99 * c
            lines.append(f'| {detector} | {kk} | {pct(row["detected"], c)} | '
                         f'{pct(row["isolated_right"], c)} | {100 * chi2_p:.1f} / '
                         f'{100 * w_p:.1f} / {100 * oracle:.1f} % | '
                         f'{"met" if met else "missed"} |')
    lines.append('')
    lines.append(f'### Detection delay: a 5 sigma bias j messages after its onset (window {k}, '
                 'exact prior)')
    lines.append('')
    lines.append(f'| detector | biased messages j of {k} | detected | isolated correctly | '
                 'theory: chi2 / w |')
    lines.append('|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for j in range(1, k + 1):
            row = wrows[detector, 'exact', 5] if j == k else wrows[detector, 'onset', j]
            c = row['count']
            chi2_p, w_p, _ = theory(5, share, 24, 27, k, j)
            lines.append(f'| {detector} | {j} | {pct(row["detected"], c)} | '
                         f'{pct(row["isolated_right"], c)} | {100 * chi2_p:.1f} / '
                         f'{100 * w_p:.1f} % |')
    lines.append('')
    lines.append(f'Advance error with window {k} (last message): rms of x '
                 f'{1e6 * wrows["chi2", "exact", "none"]["x_error_rms_m"]:.1f} um (exact prior), '
                 f'{1e6 * wrows["chi2", "wrong", "none"]["x_error_rms_m"]:.1f} um (wrong prior): '
                 'the window changes the test, not the pose. Batch time: '
                 f'{wrows["chi2", "exact", "none"]["wall_s"]:.2f} s for {n:,} windows of {k} '
                 f'messages, no fault; {wrows["chi2", "exact", 10]["wall_s"]:.2f} s with a '
                 f'fault in each. Single-message cases {single_s:.0f} s, windowed '
                 f'{total - single_s:.0f} s.')
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=10000)
    parser.add_argument('--long-trials', type=int, default=200000,
                        help='trials of the long false-alarm runs (0: skip)')
    parser.add_argument('--window-long-trials', type=int, default=100000,
                        help='windows of the long windowed false-alarm runs, exact prior '
                        '(0: skip)')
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
    single_s = time.perf_counter() - started
    # The windowed cases, after the single-message ones (whose numbers stay reproducible).
    wrows = {}
    for detector in ('chi2', 'max_normalised'):
        settings = ForwardSettings(sigma_m=SIGMA, alpha=ALPHA, detector=detector, window=WINDOW)
        for prior in ('exact', 'wrong'):
            wrows[detector, prior, 'none'] = run_window_case(machine, rng, n, settings, WINDOW,
                                                             0, prior)
            if prior == 'exact' and args.window_long_trials:
                wrows[detector, prior, 'long'] = run_window_case(
                    machine, rng, args.window_long_trials, settings, WINDOW, 0, prior)
            for bias in BIASES:
                wrows[detector, prior, bias] = run_window_case(machine, rng, n, settings,
                                                               WINDOW, bias, prior)
        for k in (2, 3):
            wrows[detector, 'k', k] = run_window_case(
                machine, rng, n, replace(settings, window=k), k, 5, 'exact')
        for j in (1, 2, 3):
            wrows[detector, 'onset', j] = run_window_case(machine, rng, n, settings, WINDOW, 5,
                                                          'exact', biased=j)
        print(f'{detector}, windows: done ({time.perf_counter() - started:.0f} s)',
              file=sys.stderr)
    total = time.perf_counter() - started

    lines.append('# Stroke-sensor fault detection: Monte-Carlo results')
    lines.append('')
    lines.append(f'Produced by `python bench/fdi_montecarlo.py --trials {n} --long-trials '
                 f'{args.long_trials} --window-long-trials {args.window_long_trials}` on '
                 f'{datetime.date.today().isoformat()} '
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
    lines.append('| detector | prior | trials | false alarms | rate | 95 % interval | vs alpha '
                 f'| the same statistic at alpha = {ALPHA_WIDE:g} |')
    lines.append('|---|---|---|---|---|---|---|---|')
    for detector in ('chi2', 'max_normalised'):
        for prior in ('exact', 'wrong'):
            for kind in ('none', 'long'):
                row = rows.get((detector, prior, kind))
                if row is None:
                    continue
                lo, hi = wilson(row['detected'], row['count'])
                lines.append(f'| {detector} | {prior} | {row["count"]:,} | {row["detected"]} | '
                             f'{row["detected"] / row["count"]:.2e} | [{lo:.2e}, {hi:.2e}] | '
                             f'{row["detected"] / row["count"] / ALPHA:.2f} x | '
                             f'{wide(row)} |')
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
                 '| detected, not isolated | bias estimate rms (vs bias + noise; vs bias) '
                 '| theory: chi2 / w / oracle |')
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
                             f'{1000 * row["bias_error_rms_m"]:.3f} mm; '
                             f'{1000 * row["bias_vs_bias_rms_m"]:.3f} mm | {th} |')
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
    lines += window_tables(wrows, rows, share, n, args, single_s, total)
    text = '\n'.join(lines) + '\n'
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)


if __name__ == '__main__':
    main()
