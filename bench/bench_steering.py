#!/usr/bin/env python3
"""Benchmark of the steering planner (issue 16, item 7). A script, not a test.

(A) Replan time: one replan for a 20-ring horizon on the demo drive (its DTA
    ``demo_drive.xml``, the paper's machine, the default steering limits), from a shield 80 mm
    right and 50 mm low with 3 / 2 mm/m of trend, on the line, the clothoid and the 350 m
    curve: (a) ``plan_correction`` + ``plan_pushes`` (start state, both planes, the curve
    sampled 10 times per ring with exact twist and accel, the 3-D radius check, the pushes and
    following rings, every pose through ``solve``), and its parts; (b) baseline: the two
    planes' plans by the grid LP of ``steering.optimum`` (HiGHS, 12 cells per ring) instead
    of the closed form. Medians of interleaved rounds, against the 1 s guidance period and
    the 10 ms goal.
(B) Optimality of the 1-D planner: a sweep of start offsets and trends under three limit
    sets (the defaults; R 100 m, where the trend change binds and the plan uses bursts; R
    1000 m, where the curvature binds), its length against the LP optimum on grids of 12 and
    24 cells per ring (so that the bursts, dg / k long, are whole cells), and the rings; also
    what a planner with one uniform curvature bound
    ``min(k, dg / w)`` would need.
(C) The 3-D budget split (closed-form equalisation) against the best split found by a sweep of
    200 angles with the exact plane plans.

Usage: ``python bench/bench_steering.py [--rounds 7] [--out bench/results_steering.md]``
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

import scipy  # noqa: E402

from shield_ik_core import default_machine, solve  # noqa: E402
from shield_ik_core.alignment import demo_alignment_path, load_alignment  # noqa: E402
from shield_ik_core.rotations import matrix_from_euler_zyx  # noqa: E402
from shield_ik_core.steering import (grid_optimum, plan_correction, plan_offset,  # noqa: E402
                                     plan_planes, plan_pushes, SteeringError, SteeringSettings)
from shield_ik_core.steering.offset import _bang_bang, effective_curvature  # noqa: E402

GOAL_MS = 10.0
GUIDANCE_PERIOD_MS = 1000.0
PLACES = {'line': 1100.0, 'clothoid': 1270.0, '350 m curve': 1400.0}


def _median_ms(f, rounds, inner):
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(inner):
            f()
        out.append((time.perf_counter() - t) / inner * 1e3)
    return statistics.median(out)


def replan_times(rounds):
    alignment = load_alignment(demo_alignment_path())
    settings = SteeringSettings()
    machine = default_machine()
    cases = []
    for place, c in PLACES.items():
        pos = alignment.point_at(c, 0.08, -0.05)
        rot = alignment.frame(c) @ matrix_from_euler_zyx(0.0, 0.002, 0.003)
        curve = plan_correction(alignment, pos, rot, settings, horizon_rings=20)
        pushes = plan_pushes(curve, machine)
        st = curve.start
        h = (st.horizontal_m, st.trend_horizontal)
        v = (st.vertical_m, st.trend_vertical)
        k_h, k_v = curve.planes.budget
        common = dict(max_trend_change=settings.max_trend_change,
                      ring_width_m=settings.ring_width_m, tolerance_m=settings.tolerance_m)
        dta_curvature = curve.planes.dta_curvature

        def full(pos=pos, rot=rot):
            plan_pushes(plan_correction(alignment, pos, rot, settings, horizon_rings=20),
                        machine)

        def correction(pos=pos, rot=rot):
            plan_correction(alignment, pos, rot, settings, horizon_rings=20)

        def split(curve=curve):
            plan_pushes(curve, machine)

        def planes(h=h, v=v, dta_curvature=dta_curvature):
            plan_planes(h, v, settings, dta_curvature)

        def lp(h=h, v=v, k_h=k_h, k_v=k_v):
            grid_optimum(*h, max_curvature=k_h, **common, cells_per_ring=12)
            grid_optimum(*v, max_curvature=k_v, **common, cells_per_ring=12)

        cases.append((place, c, curve, pushes, (('full', full, 5), ('correction', correction, 5),
                                                ('pushes', split, 5), ('planes', planes, 20),
                                                ('lp', lp, 1))))
    # The load-independent yardstick: one IK solve of one pose (bench/results_core.md).
    p0 = machine.retracted_position() + [0.8, 0.0, 0.0]

    def one_solve():
        solve(machine, p0, [0.0, 0.0, 0.0, 1.0])

    timings = {}
    for _ in range(rounds):                  # interleaved over places and candidates
        timings.setdefault('solve', []).append(_median_ms(one_solve, 1, 200))
        for place, _, _, _, candidates in cases:
            for name, f, inner in candidates:
                timings.setdefault((place, name), []).append(_median_ms(f, 1, inner))
    rows = []
    for place, c, curve, pushes, candidates in cases:
        med = {name: statistics.median(timings[(place, name)]) for name, _, _ in candidates}
        med['solve'] = statistics.median(timings['solve'])
        rows.append((place, c, curve, pushes, med))
    return rows


def sweep(cells):
    offsets_mm = [5, 10, 20, 50, 100, 200, 500, 1000]
    trends = [-10, -5, 0, 5, 10]
    sets = {'defaults (R 250 m, 5 mm/m, w 1.5 m)': (1 / 250, 0.005),
            'R 100 m (trend change binds)': (1 / 100, 0.005),
            'R 1000 m (curvature binds)': (1 / 1000, 0.005)}
    w, tol = 1.5, 0.01
    out = []
    for label, (k, dg) in sets.items():
        ratios, uniform, ring_diff, refused = [], [], [], 0
        for e_mm in offsets_mm:
            for g_mm in trends:
                e0, g0 = e_mm / 1000, g_mm / 1000
                try:
                    plan = plan_offset(e0, g0, max_curvature=k, max_trend_change=dg,
                                       ring_width_m=w, tolerance_m=tol)
                except SteeringError:
                    refused += 1
                    continue
                best = grid_optimum(e0, g0, max_curvature=k, max_trend_change=dg,
                                    ring_width_m=w, tolerance_m=tol, cells_per_ring=cells)
                a, _ = effective_curvature(k, dg, w)
                flat = sum(length for length, _ in _bang_bang(e0, g0, a))
                ratios.append(plan.length_m / best.length_m)
                uniform.append(flat / best.length_m)
                ring_diff.append(plan.rings - int(math.ceil(best.length_m / w - 1e-9)))
        out.append((label, len(ratios), refused, ratios, uniform, ring_diff))
    return out


def split_check(samples=60, seed=1):
    rng = np.random.default_rng(seed)
    settings = SteeringSettings()
    common = dict(max_trend_change=settings.max_trend_change,
                  ring_width_m=settings.ring_width_m, tolerance_m=settings.tolerance_m)
    ratios = []
    for i in range(samples):
        c_h = (1 / 350) if i % 2 else 0.0
        h = (rng.uniform(-0.3, 0.3), rng.uniform(-0.01, 0.01))
        v = (rng.uniform(-0.3, 0.3), rng.uniform(-0.01, 0.01))
        try:
            ours = plan_planes(h, v, settings, (c_h, 0.0)).length_m
        except SteeringError:
            continue
        big_k = settings.max_curvature
        best = math.inf
        lo, hi = 0.0, math.acos(c_h / big_k)
        for t in np.linspace(lo, hi, 202)[1:-1]:
            k_h, k_v = big_k * math.cos(t) - c_h, big_k * math.sin(t)
            try:
                length = max(plan_offset(*h, max_curvature=k_h, **common).length_m,
                             plan_offset(*v, max_curvature=k_v, **common).length_m)
            except SteeringError:
                continue
            best = min(best, length)
        if math.isfinite(best):
            ratios.append(ours / best)
    return ratios


def _stats(values):
    return (f'{min(values):.4f} / {statistics.median(values):.4f} / {max(values):.4f}'
            if values else '-')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=7)
    parser.add_argument('--out', default=os.path.join(HERE, 'results_steering.md'))
    args = parser.parse_args()
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    replans = replan_times(args.rounds)
    load1 = os.getloadavg()[0]
    sweeps = {cells: sweep(cells) for cells in (12, 24)}
    splits = split_check()
    took = time.perf_counter() - t0

    lines = ['# shield_ik_core steering benchmark', '',
             f'Produced by `python bench/bench_steering.py --rounds {args.rounds}` on '
             f'{datetime.date.today()} (Python {platform.python_version()}, numpy '
             f'{np.__version__}, scipy {scipy.__version__}), {took:.0f} s. Wall-clock medians '
             '(`time.perf_counter`) of interleaved rounds.', '',
             '## (A) One replan, 20-ring horizon (demo drive, paper machine, default limits)', '',
             'Start: 80 mm right, 50 mm low, trends -3 / -2 mm/m (yaw 3 mrad left, pitch 2 mrad '
             'nose down relative to the DTA).', '',
             f'Load average (1 min) {load0:.1f} at the start of (A), {load1:.1f} at its end; '
             f'one `solve` of one pose, measured in the same rounds as the yardstick, took '
             f'{1000 * replans[0][4]["solve"]:.1f} us (bench/results_core.md: 17.2 us on an '
             'idle machine), so the times below scale with the load.', '',
             '| place (chainage) | rings needed | (a) replan | in one-pose solves | '
             'plan_correction | plan_pushes | planes only | (b) baseline: LP planes | (b) / (a) | '
             'vs 10 ms goal | of the 1 s guidance period |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for place, c, curve, pushes, med in replans:
        lines.append(f'| {place} ({c:g}) | {curve.rings} | {med["full"]:.2f} ms | '
                     f'{med["full"] / med["solve"]:.0f} | '
                     f'{med["correction"]:.2f} ms | {med["pushes"]:.2f} ms | '
                     f'{1000 * med["planes"]:.0f} us | {med["lp"]:.0f} ms | '
                     f'{med["lp"] / med["full"]:.0f}x | '
                     f'{"met" if med["full"] < GOAL_MS else "missed"} | '
                     f'{100 * med["full"] / GUIDANCE_PERIOD_MS:.2f} % |')
    lines += ['', 'A replan samples 201 poses (10 per ring), builds about 20 following rings, '
              'and solves the IK of all 241 poses (the build points twice) against every limit, '
              'tail gaps included.',
              '', '## (B) The 1-D planner against the LP optimum', '',
              '40 starts: offsets 5, 10, 20, 50, 100, 200, 500, 1000 mm x trends -10, -5, 0, '
              '+5, +10 mm/m; tolerance 10 mm. Ratios are lengths (planner / LP on the grid); '
              'the LP grid can only be longer than the continuous optimum (its switch points '
              'sit on the grid; the grids hold whole bursts of dg / k). "uniform" is a planner '
              'that keeps one curvature bound min(k, dg / w) everywhere (bang-bang in closed '
              'form).', '',
              '| limits | grid | starts planned | refused (forced overshoot) | planner / LP '
              'min / median / max | rings: planner - LP (counts) | uniform / LP min / median / '
              'max |', '|---|---|---|---|---|---|---|']
    for cells, rows in sweeps.items():
        for label, n, refused, ratios, uniform, diff in rows:
            counts = ', '.join(f'{d:+d}: {diff.count(d)}' for d in sorted(set(diff)))
            lines.append(f'| {label} | {cells} cells/ring | {n} | {refused} | {_stats(ratios)} '
                         f'| {counts} | {_stats(uniform)} |')
    lines += ['', '## (C) The 3-D curvature split between plan and profile', '',
              f'{len(splits)} random two-plane starts (offsets within 0.3 m, trends within 10 '
              'mm/m), half on a straight DTA and half on a 350 m curve: the length until both '
              'planes are on the DTA with the closed-form split, over the best of 200 split '
              'angles with the exact plans.', '',
              '| measurement | min / median / max |', '|---|---|',
              f'| closed-form split / best split | {_stats(splits)} |']
    text = '\n'.join(lines) + '\n'
    with open(args.out, 'w', encoding='utf-8') as f:
        f.write(text)
    print(text)


if __name__ == '__main__':
    main()
