"""The deadline tick's real-time helpers: absolute sleeps, and refusals reported, not raised."""

import subprocess
import sys
import threading
import time

from shield_ik_ros.realtime import set_fifo_priority, sleep_until_realtime_ns

#: Bound of a wait for a call to return: generous (a loaded machine), far below the hour a
#: misread deadline would take.
TIMEOUT_S = 20.0


def returns(deadline_ns):
    """Whether sleep_until_realtime_ns(deadline_ns) returns within TIMEOUT_S (in a thread)."""
    thread = threading.Thread(target=sleep_until_realtime_ns, args=(deadline_ns,), daemon=True)
    thread.start()
    thread.join(TIMEOUT_S)
    return not thread.is_alive()


def test_sleep_until_an_absolute_deadline_wakes_at_or_after_it():
    for delay_ns in (0, 2_000_000, 5_000_000):
        deadline = time.time_ns() + delay_ns
        sleep_until_realtime_ns(deadline)
        assert time.time_ns() >= deadline
    # Read in the wrong unit, a deadline 0.1 s ahead would lie hours or centuries ahead.
    assert returns(time.time_ns() + 100_000_000)


def test_a_deadline_in_the_past_returns_at_once():
    # An hour ago: a sleep for the difference, or a wait for the clock to wrap, never returns.
    assert returns(time.time_ns() - 3600 * 1_000_000_000)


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
