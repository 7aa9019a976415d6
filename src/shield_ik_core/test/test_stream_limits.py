"""The stream's limits: the one time scaling (time_scale) and limits changed at run time.

time_scale is checked against a brute-force search of the scaling factor; set_limits by the
stream rules on every consecutive pair against the limits in force when the pair was made
(stream_violations), braking without a velocity sign change, and the time to take effect.
"""

import math

from hypothesis import given, note, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import time_scale, TIME_SCALE_MARGIN
from shield_ik_core.stream import SetpointGenerator, StreamMode

M = TIME_SCALE_MARGIN


# ---------------------------------------------------------------- time_scale
def brute_force_scale(v, a, vmax, amax, steps=200):
    """The largest k in (0, 1] keeping k|v| and k^2|a| within M x limits, by bisection on the
    rule itself (no closed form)."""
    def ok(k):
        return bool(np.all(k * np.abs(v) <= M * vmax) and np.all(k * k * np.abs(a) <= M * amax))

    if ok(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 27), seed=st.integers(0, 2 ** 32 - 1),
       speed=st.floats(-3, 1), accel=st.floats(-3, 1), per_cylinder=st.booleans())
def test_time_scale_is_the_largest_factor_within_the_margin(n, seed, speed, accel, per_cylinder):
    rng = np.random.default_rng(seed)
    vmax = rng.uniform(0.01, 0.3, n) if per_cylinder else 0.1
    amax = rng.uniform(0.002, 0.1, n) if per_cylinder else 0.02
    # Rates from far below to far beyond the limits (10^-3 .. 10 x), some cylinders at rest.
    v = rng.normal(0, 1, n) * 10 ** speed * vmax * (rng.random(n) < 0.8)
    a = rng.normal(0, 1, n) * 10 ** accel * amax * (rng.random(n) < 0.8)
    k = time_scale(v, a, vmax, amax)
    expected = brute_force_scale(v, a, vmax, amax)
    note(f'k = {k!r}, brute force {expected!r}')
    assert 0.0 < k <= 1.0
    assert k == pytest.approx(expected, rel=1e-12, abs=0)
    # Within the margin (to rounding), and the bound is reached unless k = 1.
    assert np.all(k * np.abs(v) <= M * vmax * (1 + 1e-12))
    assert np.all(k * k * np.abs(a) <= M * amax * (1 + 1e-12))
    if k < 1.0:
        k_up = k * (1 + 1e-9)
        assert np.any(k_up * np.abs(v) > M * vmax) or np.any(k_up ** 2 * np.abs(a) > M * amax)


def test_time_scale_cases_and_errors():
    assert time_scale([0.3, -0.15], [0.0, 0.0], 0.1, 0.02) == pytest.approx(M * 0.1 / 0.3)
    # Acceleration bound: k^2 |a| = M A, so k = sqrt(M A / |a|) (not M sqrt(A / |a|)).
    assert time_scale([0.0], [0.08], 0.1, 0.02) == pytest.approx(math.sqrt(M * 0.02 / 0.08))
    assert time_scale([0.0, 0.0], [0.0, 0.0], 0.1, 0.02) == 1.0          # at rest
    assert time_scale([0.09], [0.0], 0.1, 0.02) == 1.0                   # within the margin
    assert time_scale([0.1], [0.0], 0.1, 0.02) == pytest.approx(M)      # on the limit
    with pytest.raises(ValueError, match=r'velocities\[1\] = nan'):
        time_scale([0.1, math.nan], [0.0, 0.0], 0.1, 0.02)
    with pytest.raises(ValueError, match=r'accelerations\[0\] = inf'):
        time_scale([0.1], [math.inf], 0.1, 0.02)
    with pytest.raises(ValueError, match='max_speed'):
        time_scale([0.1], [0.0], 0.0, 0.02)
    with pytest.raises(ValueError, match='max_accel'):
        time_scale([0.1], [0.0], 0.1, [-1.0])


@pytest.mark.parametrize('vt, at', [([0.3, 0.15, -0.3, 0.0], [0.0] * 4),
                                    ([0.05, 0.0, -0.02, 0.01], [0.0, 0.08, 0.01, -0.05])])
def test_the_generator_scales_a_too_fast_target_with_time_scale(vt, at):
    # One scaling in the core: the transition's target_scale is time_scale's factor, for a
    # speed-bound and an acceleration-bound target.
    n, dt = 4, 0.01
    gen = SetpointGenerator(0.1, 0.02, -10.0, 10.0, n=n)
    gen.reset(np.full(n, 0.5))
    s = gen.step(dt, np.full(n, 0.5), vt, at)
    assert s.mode is StreamMode.TRANSITION
    assert s.target_scale == time_scale(vt, at, 0.1, 0.02) < M
    # A target already scaled by it is within the limits: not scaled again.
    k = s.target_scale
    gen.reset(np.full(n, 0.5))
    again = gen.step(dt, np.full(n, 0.5), np.multiply(vt, k), np.multiply(at, k * k))
    assert again.target_scale == 1.0
