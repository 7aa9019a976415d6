"""The tick grid and the tick and GC statistics. No rclpy.

Tick k is stamped ``origin_ns + k * period_ns`` exactly: the stamp comes from one clock read
and integer arithmetic, so a preemption anywhere in the tick can delay a setpoint but never
shift, repeat or reorder its stamp; a late tick skips grid points, counted as missed.
"""

from dataclasses import dataclass
import time

import numpy as np

__all__ = ['TickGrid', 'TickStats', 'TimingWindow', 'STATS_CAPACITY']

#: Per-tick timing kept for statistics (and the optional stats file): 2**17 ticks, 131 s at 1 kHz.
STATS_CAPACITY = 1 << 17


class TickGrid:
    """Grid of tick stamps: ``origin_ns + k * period_ns`` (integer ns), k strictly increasing."""

    def __init__(self, period_ns, origin_ns):
        self.period_ns = int(period_ns)
        self.origin_ns = int(origin_ns)
        self.k = 0                  # index of the last stamp handed out (0: none yet)
        self.last_stamp_ns = None

    def restart(self, period_ns, origin_ns):
        """A new grid (new rate): its first stamp comes after the last one of the old grid."""
        last = self.last_stamp_ns
        self.period_ns, self.origin_ns, self.k = int(period_ns), int(origin_ns), 0
        if last is not None and origin_ns < last:
            self.origin_ns = last
        self.last_stamp_ns = last

    def next_deadline_ns(self):
        """The time of the grid point after the last stamp handed out (a tick thread's wake-up)."""
        return self.origin_ns + (self.k + 1) * self.period_ns

    def next(self, now_ns):
        """The grid point a tick at ``now_ns`` serves: (stamp_ns, missed grid points).

        It is the latest grid point at or before ``now_ns``, or the one after the last stamp if
        the tick came early; never a stamp at or before the previous one.
        """
        k = (now_ns - self.origin_ns) // self.period_ns
        if k <= self.k:
            k = self.k + 1
        missed = k - self.k - 1 if self.last_stamp_ns is not None else 0
        self.k = k
        stamp = self.origin_ns + k * self.period_ns
        self.last_stamp_ns = stamp
        return stamp, missed


@dataclass(frozen=True)
class TimingWindow:
    """Tick timing since the last report (us unless named otherwise).

    The rate, compute and latency figures are None with fewer than two ticks in the window.
    """

    ticks: int
    missed: int
    late: int
    gc_collections: int
    gc_max_pause_us: float
    achieved_rate_hz: float = None
    compute_p50_us: float = None
    compute_p99_us: float = None
    compute_max_us: float = None
    latency_p50_us: float = None
    latency_p99_us: float = None
    latency_max_us: float = None
    overdue: int = 0              # setpoints written after the time they are for


class TickStats:
    """Ring buffers of per-tick start, latency (start - stamp) and compute time; GC pauses."""

    def __init__(self):
        self.start_ns = np.zeros(STATS_CAPACITY, np.int64)    # callback start, node clock
        self.latency_ns = np.zeros(STATS_CAPACITY, np.int64)  # start - grid stamp
        self.compute_ns = np.zeros(STATS_CAPACITY, np.int64)  # callback duration
        self.count = 0
        self.ticks_total = self.missed_total = self.late_total = self.overdue_total = 0
        self.gc_pauses = []         # (generation, duration ns); GC runs are rare
        self._gc_start_ns = 0
        self._window_first = 0
        self._window_missed = self._window_late = self._window_overdue = 0
        self._gc_window_count = self._gc_window_max_ns = 0

    def reset_window(self):
        """Start a new statistics window (after a rate change)."""
        self._window_first = self.count
        self._window_missed = self._window_late = self._window_overdue = 0

    def tick_started(self, now_ns, stamp_ns, missed, period_ns):
        """Record a tick that started at ``now_ns`` for grid point ``stamp_ns``."""
        i = self.count % STATS_CAPACITY
        latency = now_ns - stamp_ns
        self.start_ns[i] = now_ns
        self.latency_ns[i] = latency
        self.count += 1
        self.ticks_total += 1
        if missed:
            self._window_missed += missed
            self.missed_total += missed
        if latency > (period_ns >> 1):
            self._window_late += 1
            self.late_total += 1

    def written(self, written_ns, due_ns):
        """Record a publish at ``written_ns`` of a setpoint due at ``due_ns`` (stamp + lead).

        A written-after-due setpoint "ends in the past" for a joint_trajectory_controller even
        before any transport delay, and is refused.
        """
        if written_ns > due_ns:
            self._window_overdue += 1
            self.overdue_total += 1

    def tick_done(self, compute_ns):
        """Record the compute time of the tick recorded last."""
        self.compute_ns[(self.count - 1) % STATS_CAPACITY] = compute_ns

    def on_gc(self, phase, info):
        """A ``gc.callbacks`` hook: time each collection."""
        if phase == 'start':
            self._gc_start_ns = time.perf_counter_ns()
            return
        duration = time.perf_counter_ns() - self._gc_start_ns
        if len(self.gc_pauses) < STATS_CAPACITY:
            self.gc_pauses.append((info['generation'], duration))
        self._gc_window_count += 1
        if duration > self._gc_window_max_ns:
            self._gc_window_max_ns = duration

    def take_window(self):
        """The :class:`TimingWindow` since the last call; starts a new one."""
        first, last = self._window_first, self.count
        first = max(first, last - STATS_CAPACITY)
        idx = np.arange(first, last) % STATS_CAPACITY
        figures = {}
        if len(idx) >= 2:
            starts = self.start_ns[idx]
            span = (starts[-1] - starts[0]) * 1e-9
            rate = (len(idx) - 1) / span if span > 0 else float('nan')
            compute = self.compute_ns[idx[:-1]] * 1e-3   # the last may still be running
            latency = self.latency_ns[idx] * 1e-3
            p50, p99 = np.percentile(compute, [50, 99]) if len(compute) else (0.0, 0.0)
            lat50, lat99 = np.percentile(latency, [50, 99])
            figures = dict(
                achieved_rate_hz=float(rate), compute_p50_us=float(p50),
                compute_p99_us=float(p99),
                compute_max_us=float(compute.max()) if len(compute) else 0.0,
                latency_p50_us=float(lat50), latency_p99_us=float(lat99),
                latency_max_us=float(latency.max()))
        window = TimingWindow(len(idx), self._window_missed, self._window_late,
                              self._gc_window_count, self._gc_window_max_ns * 1e-3,
                              overdue=self._window_overdue, **figures)
        self._window_first = last
        self._window_missed = self._window_late = self._window_overdue = 0
        self._gc_window_count = self._gc_window_max_ns = 0
        return window

    def save(self, path, period_ns):
        """Write the raw tick timing (and GC pauses) to an .npz (for bench/bench_node.py)."""
        idx = np.arange(max(0, self.count - STATS_CAPACITY), self.count) % STATS_CAPACITY
        np.savez(path, start_ns=self.start_ns[idx], latency_ns=self.latency_ns[idx],
                 compute_ns=self.compute_ns[idx], period_ns=np.int64(period_ns),
                 gc_pauses=np.array(self.gc_pauses, dtype=np.int64).reshape(-1, 2),
                 missed_total=np.int64(self.missed_total))


class InjectedPause:
    """Test only: a sleep inside every ``every``-th tick, between the clock read and the
    publish, where a preemption would hit (tests of the stamp grid under load)."""

    def __init__(self, every, seconds):
        self.every, self.seconds = every, seconds
        self._countdown = every

    def __call__(self):
        """Count a tick; sleep on every ``every``-th (never when ``every`` is 0)."""
        if not self._countdown:
            return
        self._countdown -= 1
        if not self._countdown:
            self._countdown = self.every
            time.sleep(self.seconds)
