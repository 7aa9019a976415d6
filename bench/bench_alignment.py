#!/usr/bin/env python3
"""Benchmark of the designed tunnel axis (issue 16, item 7). A script, not a test.

Measures, in one run on the installed demo drive (data/demo_drive.xml: line, clothoid, 350 m
curve, clothoid, line; survey-size coordinates), the median wall-clock time of one scalar call
of each function a steering node makes per guidance message, against the guidance period
(1 s: tunnel guidance systems report the shield's pose about once a second):

(a) ``Alignment.position(c)``; (b) ``Alignment.state(c)`` (position, tangent, heading, grade,
curvatures at once); (c) ``Alignment.locate(Q)``; (d) ``Alignment.deviation(Q)``;
(e) ``shield_deviation`` (front and rear, trends, relative attitude); (f)
``shield_pose_from_deviation`` with both chainages, (g) with the rear chainage solved for;
(h) baseline for (c): the nearest point of the axis resampled every 1 cm (a polyline of
107,000 vertices, numpy argmin, then projection on the two neighbouring segments), the
approach a table-driven tool takes; its chainage error against (c) is reported too;
(i) throughput: ``position`` over 10,000 chainages, ``locate`` over 1,000 points.

Queries: 200 chainages spread over the drive, points at random offsets up to 0.5 m, shield
poses with random attitude; interleaved rounds.

Usage: ``python bench/bench_alignment.py [--rounds 9] [--out bench/results_alignment.md]``
"""

import argparse
import datetime
import os
import platform
import statistics
import sys
import time

import numpy as np
import scipy

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import matrix_from_euler_zyx  # noqa: E402
from shield_ik_core.alignment import (demo_alignment_path, load_alignment,  # noqa: E402
                                      shield_deviation, shield_pose_from_deviation)

GUIDANCE_PERIOD_S = 1.0
QUERIES = 200


class Polyline:
    """Baseline: the axis resampled every ``step`` m; nearest vertex, then segment projection."""

    def __init__(self, alignment, step=0.01):
        self.c = np.arange(alignment.start, alignment.end, step)
        self.xy = alignment.position(self.c, local=True)[:, :2]
        self.origin = alignment.origin[:2]

    def locate(self, point):
        q = np.asarray(point[:2]) - self.origin
        k = int(np.argmin(((self.xy - q) ** 2).sum(axis=1)))
        best = (np.inf, self.c[k])
        for j in (k - 1, k):
            if 0 <= j < len(self.c) - 1:
                a, b = self.xy[j], self.xy[j + 1]
                u = min(max(float(np.dot(q - a, b - a) / np.dot(b - a, b - a)), 0.0), 1.0)
                d = float(np.hypot(*(a + u * (b - a) - q)))
                best = min(best, (d, self.c[j] + u * (self.c[j + 1] - self.c[j])))
        return best[1]


def time_calls(fn, items):
    out = []
    for item in items:
        t = time.perf_counter_ns()
        fn(item)
        out.append((time.perf_counter_ns() - t) / 1e3)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=9)
    parser.add_argument('--out', help='write the Markdown results here')
    args = parser.parse_args(argv)
    a = load_alignment(demo_alignment_path())
    rng = np.random.default_rng(16)
    c = rng.uniform(a.start + 10.0, a.end - 10.0, QUERIES)
    h = rng.uniform(-0.5, 0.5, QUERIES)
    v = rng.uniform(-0.5, 0.5, QUERIES)
    points = a.point_at(c, h, v)
    poses = []
    for k in range(QUERIES):
        rotation = a.frame(c[k]) @ matrix_from_euler_zyx(*rng.uniform(-0.01, 0.01, 3))
        poses.append((points[k], rotation))
    deviations = [shield_deviation(a, p, r) for p, r in poses]
    polyline = Polyline(a)
    baseline_error = max(abs(polyline.locate(points[k]) - a.locate(points[k]))
                         for k in range(QUERIES))
    items = range(QUERIES)
    candidates = {
        '(a) position(c)': lambda k: a.position(c[k]),
        '(b) state(c): position, tangent, heading, grade, curvatures': lambda k: a.state(c[k]),
        '(c) locate(Q)': lambda k: a.locate(points[k]),
        '(d) deviation(Q)': lambda k: a.deviation(points[k]),
        '(e) shield_deviation(pose)': lambda k: shield_deviation(a, *poses[k]),
        '(f) shield_pose_from_deviation, both chainages': (
            lambda k: shield_pose_from_deviation(a, deviations[k].front, deviations[k].rear,
                                                 deviations[k].roll_deg)),
        '(g) shield_pose_from_deviation, rear chainage solved': (
            lambda k: shield_pose_from_deviation(
                a, deviations[k].front, (deviations[k].rear.horizontal_m,
                                         deviations[k].rear.vertical_m), deviations[k].roll_deg)),
        '(h) baseline: locate on a 1 cm polyline (argmin)': lambda k: polyline.locate(points[k]),
    }
    samples = {name: [] for name in candidates}
    started = time.perf_counter()
    for _ in range(args.rounds):
        for name, fn in candidates.items():
            samples[name] += time_calls(fn, items)
    many_c = np.linspace(a.start, a.end, 10_000)
    many_q = points[np.arange(1000) % QUERIES]
    batch = {'position, 10,000 chainages': [], 'locate, 1,000 points': []}
    for _ in range(args.rounds):
        t = time.perf_counter()
        a.position(many_c)
        batch['position, 10,000 chainages'].append(time.perf_counter() - t)
        t = time.perf_counter()
        a.locate(many_q)
        batch['locate, 1,000 points'].append(time.perf_counter() - t)
    elapsed = time.perf_counter() - started

    base = statistics.median(samples['(c) locate(Q)'])
    rows = ['| measurement | median | p90 | share of the 1 s guidance period | vs (c) |',
            '|---|---|---|---|---|']
    for name, values in samples.items():
        med = statistics.median(values)
        p90 = float(np.percentile(values, 90))
        rows.append(f'| {name} | {med:.0f} us | {p90:.0f} us | '
                    f'{med * 1e-6 / GUIDANCE_PERIOD_S:.2e} | {med / base:.2f}x |')
    for name, values in batch.items():
        med = statistics.median(values)
        count = 10_000 if name.startswith('position') else 1000
        rows.append(f'| (i) {name} | {1e3 * med:.1f} ms | | | {count / med:,.0f} per s |')
    text = '\n'.join([
        '# shield_ik_core alignment benchmark', '',
        f'Produced by `python bench/bench_alignment.py --rounds {args.rounds}` on '
        f'{datetime.date.today().isoformat()} (Python {platform.python_version()}, numpy '
        f'{np.__version__}, scipy {scipy.__version__}), {elapsed:.0f} s. The demo drive '
        f'(`data/demo_drive.xml`, {len(a.plan_elements)} plan elements, {a.length:.0f} m, '
        f'survey-size coordinates); {QUERIES} queries spread over it (points up to 0.5 m off '
        'the axis, shield attitudes up to 0.6 deg), each timed as one scalar call '
        '(`time.perf_counter_ns`), interleaved rounds. The guidance period is 1 s (a tunnel '
        'guidance system reports the shield pose about once a second).', '',
        *rows, '',
        f'Baseline (h) agrees with (c) to {baseline_error:.1e} m in chainage (its vertices are '
        'exact points of the axis; between them it is a chord).', ''])
    print(text)
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(text)


if __name__ == '__main__':
    main()
