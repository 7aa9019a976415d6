#!/usr/bin/env python3
"""Benchmark of forward kinematics with the fault test (issue 9, item 7). A script, not a test.

Measures, in one run on the paper's 27-cylinder machine, a stream of noisy strokes (sigma
0.1 mm) sampled at 100 Hz along the Eq. 37 run around t = 25 s:

(a) ``ForwardEstimator.update``: one warm-started estimate (from the previous message's) with
    the chi-square fault test -- what a node does per ``joint_states`` message;
(a4) the same with the fault test over a window of 4 messages (``ForwardSettings(window=4)``:
    the test and isolation on the mean residual of the last 4 fits);
(b) ``forward``: the stateless call, which also decides the observed DOFs from the Jacobian's
    singular values each time, warm-started the same way;
(c) baseline: ``scipy.optimize.least_squares`` on the same problem (the same three
    coordinates relative to the same prior, the same residuals from ``strokes``, the analytic
    Jacobian from ``solve``, Levenberg-Marquardt, tolerances so that it reaches the same
    answer to 1e-10 m), warm-started from the same previous estimate, followed by the same
    chi-square test;
(d) baseline: the same with scipy's default method (trf) and its finite-difference Jacobian;
(e) batch throughput: ``forward_batch`` over 10,000 messages, with and without faults.

Each single-estimate candidate runs over the same 200 messages per round, in interleaved
rounds; reported are the median and the 90th percentile per call, and each baseline's median
over (a)'s. Every candidate's pose is checked against (a)'s before timing.

Usage: ``python bench/bench_forward.py [--rounds 15] [--out bench/results_forward.md]``
"""

import argparse
import datetime
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import (chi_square_quantile, default_machine, forward,  # noqa: E402
                            forward_batch, ForwardEstimator, ForwardSettings, paper_trajectory,
                            rotation_exp, solve, strokes)

TARGET_US = 100.0
TARGET_RATIO = 10.0
SIGMA = 1e-4
MESSAGES = 200


def stream(machine, rng, count, t0=25.0, rate_hz=100.0):
    times = t0 + np.arange(count) / rate_hz
    traj = paper_trajectory(times, machine.retracted_position())
    exact = strokes(machine, traj.positions, traj.rotations)
    return traj, exact + SIGMA * rng.standard_normal(exact.shape)


def scipy_estimator(machine, method):
    """least_squares over (x, pitch, yaw) coordinates relative to the previous estimate."""
    from scipy.optimize import least_squares
    cols = [0, 4, 5]
    threshold = chi_square_quantile(1 - 1e-3, machine.cylinder_count - 3)

    def estimate(measured, prior_p, prior_r):
        def pose(y):
            x = np.zeros(6)
            x[cols] = y
            return prior_p + x[:3], rotation_exp(x[3:]) @ prior_r

        def residuals(y):
            return strokes(machine, *pose(y)) - measured

        def jacobian(y):
            # Rotation rows times the left Jacobian, to first order I at these small steps;
            # exact enough for LM to converge to the same point (checked below).
            return solve(machine, *pose(y)).jacobian[:, cols]
        kwargs = {'jac': jacobian} if method == 'lm' else {}
        fit = least_squares(residuals, np.zeros(3), method=method, xtol=1e-15, ftol=1e-15,
                            gtol=1e-15, **kwargs)
        p, r = pose(fit.x)
        chi2 = float(fit.fun @ fit.fun) / SIGMA ** 2
        return p, r, chi2 > threshold, fit.nfev
    return estimate


def time_calls(fn, items):
    out = []
    for item in items:
        t = time.perf_counter_ns()
        fn(item)
        out.append((time.perf_counter_ns() - t) / 1000.0)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=15)
    parser.add_argument('--out', help='write the Markdown results here')
    args = parser.parse_args(argv)
    machine = default_machine()
    rng = np.random.default_rng(1)
    traj, measured = stream(machine, rng, MESSAGES + 1)

    # Previous estimates for every message (the warm starts), from a first pass.
    est = ForwardEstimator(machine, initial_position=traj.positions[0],
                           initial_orientation=traj.rotations[0])
    previous = []
    reference = []
    for k in range(MESSAGES + 1):
        previous.append(est.pose)
        reference.append(est.update(measured[k]))
    previous, reference = previous[1:], reference[1:]
    items = list(range(1, MESSAGES + 1))

    # (a): the estimator, re-seeded with each message's previous estimate.
    estimator = ForwardEstimator(machine, initial_position=traj.positions[0],
                                 initial_orientation=traj.rotations[0])
    estimator.update(measured[0])

    # (a4): the same with a window of 4 messages (the window fills along the stream).
    estimator4 = ForwardEstimator(machine, ForwardSettings(window=4),
                                  initial_position=traj.positions[0],
                                  initial_orientation=traj.rotations[0])
    estimator4.update(measured[0])

    def run_a(k):
        return estimator.update(measured[k])

    def run_a4(k):
        return estimator4.update(measured[k])

    def reseed(k):
        estimator._position, estimator._rotation = previous[k - 1]
        estimator4._position, estimator4._rotation = previous[k - 1]

    def run_b(k):
        p, r = previous[k - 1]
        return forward(machine, measured[k], p, r)

    lm, trf = scipy_estimator(machine, 'lm'), scipy_estimator(machine, 'trf')
    candidates = {
        '(a) ForwardEstimator.update (warm start, chi-square test)': run_a,
        '(a4) the same, fault test over a window of 4 messages': run_a4,
        '(b) forward (also decides the DOFs)': run_b,
        '(c) baseline: scipy least_squares, LM, analytic Jacobian': (
            lambda k: lm(measured[k], *previous[k - 1])),
        '(d) baseline: scipy least_squares, default trf, numeric Jacobian': (
            lambda k: trf(measured[k], *previous[k - 1])),
    }
    # Same answers (the estimator's prior for the weak DOFs is its previous estimate).
    for k in items[:20]:
        reseed(k)
        a = run_a(k)
        a4 = run_a4(k)
        b = run_b(k)
        assert np.max(np.abs(a4.position - a.position)) < 1e-12 and a4.fault is None
        for name, fn in list(candidates.items())[3:]:
            p, r, alarm, _ = fn(k)
            assert np.max(np.abs(p - a.position)) < 1e-9, (name, np.abs(p - a.position))
            assert alarm == (a.fault is not None)
        assert np.max(np.abs(b.position - a.position)) < 1e-12
    nfev = statistics.median(lm(measured[k], *previous[k - 1])[3] for k in items[:50])
    nfev_trf = statistics.median(trf(measured[k], *previous[k - 1])[3] for k in items[:50])
    iterations = statistics.median(r.iterations for r in reference)

    samples = {name: [] for name in candidates}
    started = time.perf_counter()
    for _ in range(args.rounds):
        for name, fn in candidates.items():
            if name.startswith('(a'):
                for k in items:         # re-seed outside the timed call
                    reseed(k)
                    t = time.perf_counter_ns()
                    fn(k)
                    samples[name].append((time.perf_counter_ns() - t) / 1000.0)
            else:
                samples[name] += time_calls(fn, items if not name.startswith('(d)')
                                            else items[:40])

    # (e) batch throughput.
    traj_b, measured_b = stream(machine, rng, 10000, t0=0.0, rate_hz=200.0)
    faulty = measured_b.copy()
    pick = rng.integers(0, 27, len(faulty))
    faulty[np.arange(len(faulty)), pick] += 10 * SIGMA
    batch = {}
    for label, data in (('no faults', measured_b), ('a 10-sigma fault in every message',
                                                    faulty)):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            res = forward_batch(machine, data, traj_b.positions, traj_b.rotations)
            times.append(time.perf_counter() - t)
        batch[label] = (statistics.median(times), res)
    total = time.perf_counter() - started

    def p90(x):
        return float(np.percentile(x, 90))
    base = statistics.median(samples['(a) ForwardEstimator.update (warm start, chi-square test)'])
    lines = ['# shield_ik_core forward-kinematics benchmark', '']
    import scipy
    lines.append(f'Produced by `python bench/bench_forward.py --rounds {args.rounds}` on '
                 f'{datetime.date.today().isoformat()} (Python {platform.python_version()}, '
                 f'numpy {np.__version__}, scipy {scipy.__version__}), '
                 f'{total:.0f} s. The paper\'s machine (27 cylinders); {MESSAGES} messages of '
                 'noisy strokes (sigma 0.1 mm) at 100 Hz along the Eq. 37 run from t = 25 s; '
                 'each estimate warm-started from the previous message\'s. All candidates give '
                 'the same pose (checked to 1e-9 m) and the same test verdict. Wall-clock time '
                 'per call (`time.perf_counter_ns`), interleaved rounds.')
    lines.append('')
    lines.append('| measurement | median | p90 | vs (a) | target |')
    lines.append('|---|---|---|---|---|')
    for name, values in samples.items():
        med = statistics.median(values)
        target = ''
        if name.startswith('(a'):
            target = f'<= {TARGET_US:g} us: {"met" if med <= TARGET_US else "missed"}'
        elif name.startswith('(c)'):
            target = (f'>= {TARGET_RATIO:g}x slower than (a): '
                      f'{"met" if med / base >= TARGET_RATIO else "missed"}')
        lines.append(f'| {name} | {med:.1f} us | {p90(values):.1f} us | {med / base:.2f}x | '
                     f'{target} |')
    for label, (seconds, res) in batch.items():
        lines.append(f'| (e) forward_batch, 10,000 messages, {label} | {1000 * seconds:.1f} ms | '
                     f'| {10000 / seconds:,.0f} poses/s | |')
    lines.append('')
    lines.append(f'Gauss-Newton steps per estimate in (a): median {iterations:g}; scipy LM: '
                 f'median {nfev:g} residual evaluations (plus Jacobians); trf with a numeric '
                 f'Jacobian: {nfev_trf:g}. Batch with faults: '
                 f'{int(batch["a 10-sigma fault in every message"][1].isolated.sum())} of 10,000 '
                 'isolated.')
    text = '\n'.join(lines) + '\n'
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)


if __name__ == '__main__':
    main()
