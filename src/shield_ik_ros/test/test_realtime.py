"""The deadline tick's real-time helpers: absolute sleeps, and refusals reported, not raised."""

import subprocess
import sys
import time

from shield_ik_ros.realtime import set_fifo_priority, sleep_until_realtime_ns


def test_sleep_until_an_absolute_deadline_wakes_at_or_after_it():
    for delay_ns in (0, 2_000_000, 5_000_000):
        deadline = time.time_ns() + delay_ns
        sleep_until_realtime_ns(deadline)
        woke = time.time_ns()
        assert woke >= deadline
        assert woke - deadline < 1_000_000_000      # generous: a loaded machine


def test_a_deadline_in_the_past_returns_at_once():
    start = time.monotonic()
    sleep_until_realtime_ns(time.time_ns() - 10_000_000_000)
    assert time.monotonic() - start < 1.0


def test_an_impossible_priority_is_refused_with_a_reason():
    problem = set_fifo_priority(100)           # SCHED_FIFO priorities are 1-99
    assert problem and 'SCHED_FIFO priority 100 refused' in problem


def test_lock_memory_reports_success_or_why_not():
    # In a child: MCL_FUTURE would lock every later allocation of the test process.
    code = ('from shield_ik_ros.realtime import lock_memory; p = lock_memory(); '
            'print("locked" if p is None else p)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == 'locked' or out.startswith('mlockall'), out
