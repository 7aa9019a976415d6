"""TickGrid stamps and TickStats windows (missed, late, percentiles, GC hook). No rclpy."""

import gc

import numpy as np
import pytest

from logic_harness import MS, SEC, T0
from shield_ik_ros.timing import STATS_CAPACITY, TickGrid, TickStats

PERIOD = 10 * MS


def random_call_times(rng, origin, period, count):
    """Timer call times: on time with jitter, early, late, and long preemptions."""
    now, times = origin, []
    for _ in range(count):
        kind = rng.random()
        if kind < 0.6:
            now += period + int(rng.integers(-period // 20, period // 20))
        elif kind < 0.75:
            now += int(rng.integers(0, period // 2))             # early: before the next point
        elif kind < 0.8:
            now -= int(rng.integers(0, 3 * period))              # a clock read behind the last
        elif kind < 0.95:
            now += int(rng.integers(1, 6)) * period + int(rng.integers(0, period))   # late
        else:
            now += int(rng.integers(100, 100_000)) * period + int(rng.integers(0, period))
        times.append(now)
    return times


def check_stream(grid, times, prev_stamp=None):
    """Feed ``times`` to ``grid``; check each stamp against the grid's own definition."""
    origin, period = grid.origin_ns, grid.period_ns
    k_prev = 0 if prev_stamp is None else (prev_stamp - origin) // period
    missed_total = 0
    for now in times:
        stamp, missed = grid.next(now)
        k, rest = divmod(stamp - origin, period)
        assert rest == 0 and k >= 1                            # exactly origin + k * period
        assert prev_stamp is None or stamp > prev_stamp        # strictly increasing
        # The latest grid point at or before now, unless that would not be after the last one.
        latest = (now - origin) // period
        assert k == max(latest, k_prev + 1)
        assert stamp <= max(now, origin + (k_prev + 1) * period)
        assert missed == (k - k_prev - 1 if prev_stamp is not None else 0)
        assert missed >= 0
        missed_total += missed
        prev_stamp, k_prev = stamp, k
    return prev_stamp, k_prev, missed_total


@pytest.mark.parametrize('seed', range(5))
def test_grid_stamps_are_strictly_increasing_grid_points_for_random_call_times(seed):
    rng = np.random.default_rng(seed)
    period = int(rng.choice([500_000, PERIOD, 333_333_333, 7_777_777]))
    grid = TickGrid(period, T0 + int(rng.integers(0, SEC)))
    times = random_call_times(rng, grid.origin_ns, period, 3000)
    last, k_last, missed = check_stream(grid, times)
    # Every grid point from the first stamp to the last was served or counted as missed.
    first_k = (times[0] - grid.origin_ns) // period
    assert missed == k_last - max(first_k, 1) - (len(times) - 1)
    assert grid.last_stamp_ns == last


def test_first_stamp_and_early_calls():
    grid = TickGrid(PERIOD, T0)
    assert grid.next(T0 - 5 * SEC) == (T0 + PERIOD, 0)       # before the origin: first point
    assert grid.next(T0) == (T0 + 2 * PERIOD, 0)             # early: the next point anyway
    assert grid.next(T0 + 2 * PERIOD + 1) == (T0 + 3 * PERIOD, 0)
    assert grid.next(T0 + 7 * PERIOD + PERIOD // 2) == (T0 + 7 * PERIOD, 3)   # late: 3 missed
    assert grid.next(T0 + 8 * PERIOD - 1) == (T0 + 8 * PERIOD, 0)
    # A long preemption skips grid points, counted, and the stamp stays on the grid.
    assert grid.next(T0 + 3600 * SEC + 1) == (T0 + 3600 * SEC, 360_000 - 8 - 1)


def test_first_call_late_counts_no_missed_ticks():
    grid = TickGrid(PERIOD, T0)
    assert grid.next(T0 + 5 * PERIOD + 3) == (T0 + 5 * PERIOD, 0)


@pytest.mark.parametrize('seed', range(3))
def test_restart_with_a_new_period_starts_after_the_last_stamp(seed):
    rng = np.random.default_rng(100 + seed)
    grid = TickGrid(PERIOD, T0)
    last, _, _ = check_stream(grid, random_call_times(rng, T0, PERIOD, 500))
    for new_period in (1_000_000, 50_000_000, 3_333_333):
        # The node reads its clock for the new origin: it may lie before the last stamp (a late
        # tick was stamped ahead of it) or after it.
        origin = last + int(rng.integers(-5 * PERIOD, 5 * PERIOD))
        grid.restart(new_period, origin)
        assert grid.period_ns == new_period
        assert grid.origin_ns == max(origin, last)
        stamp, missed = grid.next(origin)
        assert stamp > last and stamp == grid.origin_ns + new_period and missed == 0
        last, _, _ = check_stream(grid, random_call_times(rng, origin, new_period, 500),
                                  prev_stamp=stamp)


def test_restart_before_any_stamp_keeps_the_new_origin():
    grid = TickGrid(PERIOD, T0)
    grid.restart(2 * PERIOD, T0 - SEC)
    assert grid.origin_ns == T0 - SEC and grid.last_stamp_ns is None
    assert grid.next(T0 - SEC) == (T0 - SEC + 2 * PERIOD, 0)


# ---------------------------------------------------------------- TickStats
def feed(stats, starts, latencies, computes, missed=None, period=PERIOD):
    for i, (start, latency, compute) in enumerate(zip(starts, latencies, computes)):
        stats.tick_started(start, start - latency, 0 if missed is None else missed[i], period)
        stats.tick_done(compute)


def test_window_figures_are_the_percentiles_of_the_window():
    rng = np.random.default_rng(7)
    n = 1001
    starts = T0 + np.arange(n) * PERIOD + rng.integers(0, 100_000, n)
    latencies = rng.integers(0, 2 * PERIOD, n)
    computes = rng.integers(50_000, 500_000, n)
    missed = (rng.random(n) < 0.05) * rng.integers(1, 4, n)
    stats = TickStats()
    feed(stats, starts.tolist(), latencies.tolist(), computes.tolist(), missed.tolist())
    w = stats.take_window()
    assert w.ticks == n and w.missed == missed.sum()
    assert w.late == np.count_nonzero(latencies > PERIOD // 2)
    assert w.achieved_rate_hz == pytest.approx((n - 1) / ((starts[-1] - starts[0]) * 1e-9))
    # The last tick's compute time may still be running when the report is made: excluded.
    c = computes[:-1] * 1e-3
    assert w.compute_p50_us == pytest.approx(np.percentile(c, 50))
    assert w.compute_p99_us == pytest.approx(np.percentile(c, 99))
    assert w.compute_max_us == pytest.approx(c.max())
    lat = latencies * 1e-3
    assert w.latency_p50_us == pytest.approx(np.percentile(lat, 50))
    assert w.latency_p99_us == pytest.approx(np.percentile(lat, 99))
    assert w.latency_max_us == pytest.approx(lat.max())
    assert (stats.ticks_total, stats.missed_total, stats.late_total) == (n, w.missed, w.late)
    # The next window starts empty; the totals carry on.
    empty = stats.take_window()
    assert (empty.ticks, empty.missed, empty.late) == (0, 0, 0)
    assert empty.achieved_rate_hz is None and empty.compute_p99_us is None
    feed(stats, [starts[-1] + PERIOD], [PERIOD], [1000], [2])
    one = stats.take_window()
    assert (one.ticks, one.missed, one.late, one.achieved_rate_hz) == (1, 2, 1, None)
    assert (stats.ticks_total, stats.missed_total, stats.late_total) == \
        (n + 1, w.missed + 2, w.late + 1)


def test_late_means_more_than_half_a_period_after_the_stamp():
    stats = TickStats()
    feed(stats, [T0, T0 + PERIOD, T0 + 2 * PERIOD], [PERIOD // 2, PERIOD // 2 + 1, 0],
         [1, 1, 1])
    assert stats.take_window().late == 1


def test_reset_window_drops_earlier_ticks_and_counts():
    stats = TickStats()
    feed(stats, [T0 + i * PERIOD for i in range(10)], [PERIOD] * 10, [10] * 10, [1] * 10)
    stats.reset_window()
    feed(stats, [T0 + (10 + i) * 2 * PERIOD for i in range(5)], [0] * 5, [20_000] * 5)
    w = stats.take_window()
    assert (w.ticks, w.missed, w.late) == (5, 0, 0)
    assert w.achieved_rate_hz == pytest.approx(50.0)
    assert w.compute_max_us == pytest.approx(20.0)


def test_window_holds_at_most_the_ring_buffer():
    stats = TickStats()
    n = STATS_CAPACITY + 1000
    for i in range(n):
        stats.tick_started(T0 + i * PERIOD, T0 + i * PERIOD - i, 0, PERIOD)
        stats.tick_done(i)
    w = stats.take_window()
    assert w.ticks == STATS_CAPACITY and stats.ticks_total == n
    assert w.latency_max_us == pytest.approx((n - 1) * 1e-3)      # the newest ticks kept
    assert w.compute_max_us == pytest.approx((n - 2) * 1e-3)


def test_gc_hook_times_each_collection_and_reports_it_once():
    stats = TickStats()
    gc.callbacks.append(stats.on_gc)
    try:
        gc.collect()
        gc.collect(0)
    finally:
        gc.callbacks.remove(stats.on_gc)
    generations = [g for g, _ in stats.gc_pauses]
    assert generations[-2:] == [2, 0]
    assert all(duration > 0 for _, duration in stats.gc_pauses)
    w = stats.take_window()
    assert w.gc_collections == len(stats.gc_pauses) >= 2
    assert w.gc_max_pause_us == pytest.approx(max(d for _, d in stats.gc_pauses) * 1e-3)
    assert stats.take_window().gc_collections == 0


def test_save_writes_the_raw_timing(tmp_path):
    stats = TickStats()
    feed(stats, [T0, T0 + PERIOD, T0 + 3 * PERIOD], [5, 6, 7], [100, 200, 300], [0, 0, 1])
    stats.on_gc('start', {'generation': 1})
    stats.on_gc('stop', {'generation': 1})
    path = tmp_path / 'stats.npz'
    stats.save(path, PERIOD)
    data = np.load(path)
    np.testing.assert_array_equal(data['start_ns'], [T0, T0 + PERIOD, T0 + 3 * PERIOD])
    np.testing.assert_array_equal(data['latency_ns'], [5, 6, 7])
    np.testing.assert_array_equal(data['compute_ns'], [100, 200, 300])
    assert data['period_ns'] == PERIOD and data['missed_total'] == 1
    assert data['gc_pauses'].shape == (1, 2) and data['gc_pauses'][0, 0] == 1
