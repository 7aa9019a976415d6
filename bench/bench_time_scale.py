#!/usr/bin/env python3
"""The time-scaling margin (shield_ik_core.stream.TIME_SCALE_MARGIN) swept. A script, not a test.

A target faster than the limits reaches the generator time-scaled by ``time_scale``: scaled by
the generator itself, or by the node's scale_speed before it (the strokes at the true pose,
the rates scaled). Either way the target's strokes run ahead of the stream. For each margin:

(a) the stream on a target at 0.9 V (lead cylinder; 6 cylinders at 0.5 .. 1 of it), which
    speeds up at A / 2 to f x V, holds it for 3 s and slows back to 0.9 V: the lead
    cylinder's slowest speed while the target is too fast, the largest lag, and the ticks
    that fell back to the target at rest (``target_scale`` 0 or a braking tick);
(b) from rest behind a target at 2 V for 3 s, then standing: stroke covered in the 3 s and the
    time the stream is on the target again.

Limits 0.1 m/s, 0.02 m/s^2, 100 Hz. In (a) each run is repeated with the target pre-scaled as
the node's scale_speed does (the same stream to rounding: both use time_scale). Every stream is
checked with stream_violations (none since the tracking check refuses a non-viable target:
before, margins 0.9 and 0.95 broke the stroke step on the tick the target passed the speed
limit).

Usage: ``python bench/bench_time_scale.py``
"""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'shield_ik_core'))

from shield_ik_core import stream  # noqa: E402

N, DT, V, A = 6, 0.01, 0.1, 0.02
PROFILE = np.linspace(0.5, 1.0, N)
MARGINS = (0.9, 0.95, 0.99, 1.0 - 1e-9)


def lead_speed_up(t, fast, hold_s):
    """Lead cylinder's target speed: 0.9 V, ramp at A / 2 to fast x V at t = 1 s, hold, back."""
    ramp = (fast - 0.9) * V / (0.5 * A)
    s = np.clip(np.minimum((t - 1.0) / ramp, 1.0 - (t - 1.0 - ramp - hold_s) / ramp), 0.0, 1.0)
    return 0.9 * V + (fast - 0.9) * V * s


def follow(margin, xs, vs, as_, node, on_target=True):
    """Run the generator on the target samples (from the first, or from rest at its strokes);
    the strokes, velocities, samples and stream-rule violations."""
    stream.TIME_SCALE_MARGIN = margin
    gen = stream.SetpointGenerator(V, A, -50.0, 50.0, n=N)
    if on_target:
        gen.reset(xs[0], vs[0], as_[0])
    else:
        gen.reset(xs[0])
    out = [(gen.strokes, gen.velocities, gen.accelerations, None)]
    for k in range(1, len(xs)):
        vt, at = vs[k], as_[k]
        if node and (np.abs(vt) > V).any():
            scale = stream.time_scale(vt, at, V, A)
            vt, at = vt * scale, at * (scale * scale)
        s = gen.step(DT, xs[k], vt, at)
        out.append((s.strokes, s.velocities, s.accelerations, s))
    x, v, a = (np.array([o[i] for o in out]) for i in range(3))
    faults = stream.stream_violations(DT * np.arange(len(x)), x, v, a, V, A, -50.0, 50.0)
    return x, v, [o[3] for o in out], faults


def on_target_again(samples):
    last = max((k for k, s in enumerate(samples) if s is not None
                and s.mode is not stream.StreamMode.TRACKING), default=0)
    return (last + 1) * DT if last + 1 < len(samples) else None


def main():
    t = np.arange(0.0, 25.0 + DT / 2, DT)
    factors = (1.01, 1.05, 1.2, 1.5)
    print('(a) on the target at 0.9 V, which speeds up to f x V for 3 s: the lead cylinder\'s '
          'slowest speed while the target is too fast / the largest lag / ticks that fell back '
          'to the target at rest\n')
    print('| margin | ' + ' | '.join(f'f = {f}' for f in factors)
          + ' | node-scaled: largest difference | violations |')
    print('|---|' + '---|' * (len(factors) + 2))
    for margin in MARGINS:
        cells, apart, faults_total = [], 0.0, 0
        for f in factors:
            lead_v = lead_speed_up(t, f, 3.0)
            lead_x = np.concatenate([[0.0], np.cumsum((lead_v[1:] + lead_v[:-1]) / 2 * DT)])
            xs, vs = np.outer(lead_x, PROFILE), np.outer(lead_v, PROFILE)
            as_ = np.outer(np.gradient(lead_v, DT), PROFILE)
            x, v, samples, faults = follow(margin, xs, vs, as_, False)
            x_node = follow(margin, xs, vs, as_, True)[0]
            apart = max(apart, float(np.abs(x - x_node).max()))
            faults_total += len(faults)
            fallback = sum(1 for s in samples if s is not None and (
                s.target_scale == 0.0 or not np.isfinite(s.remaining_s)))
            cells.append(f'{v[lead_v > V, -1].min() / V:.3f} V / '
                         f'{(xs - x)[:, -1].max() * 1e3:.1f} mm / {fallback}')
        print(f'| {margin:.10g} | ' + ' | '.join(cells)
              + f' | {apart * 1e6:.2g} um | {faults_total} |')
    speed = 2.0 * V * PROFILE
    run_s = 3.0
    xs = np.outer(np.minimum(t, run_s), speed)
    vs = np.outer(t < run_s, speed)
    print('\n(b) from rest behind a target at 2 V for 3 s, then standing\n')
    print('| margin | lead stroke at 3 s (target 600 mm) | on the target again | violations |')
    print('|---|---|---|---|')
    for margin in MARGINS:
        x, v, samples, faults = follow(margin, xs, vs, np.zeros_like(xs), False,
                                       on_target=False)
        again = on_target_again(samples)
        k = int(round(run_s / DT))
        print(f'| {margin:.10g} | {x[k, -1] * 1e3:.1f} mm | '
              f'{"not in 25 s" if again is None else f"{again:.2f} s"} | {len(faults)} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
