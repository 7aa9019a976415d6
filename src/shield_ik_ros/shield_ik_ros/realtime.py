"""Real-time helpers of the deadline tick: absolute-deadline sleep, SCHED_FIFO, mlockall. No rclpy.

Linux only where it matters; elsewhere the sleep falls back to ``time.sleep`` and the others
report that they are unavailable.
"""

import ctypes
import ctypes.util
import os
import time

__all__ = ['sleep_until_realtime_ns', 'set_fifo_priority', 'lock_memory']

_CLOCK_REALTIME = 0
_TIMER_ABSTIME = 1
_MCL_CURRENT, _MCL_FUTURE = 1, 2


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


try:
    _libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    _clock_nanosleep = _libc.clock_nanosleep
    _clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                                 ctypes.POINTER(_Timespec)]
    _mlockall = _libc.mlockall
except (OSError, AttributeError):       # not glibc: relative sleeps, no memory locking
    _libc = _clock_nanosleep = _mlockall = None


def sleep_until_realtime_ns(deadline_ns):
    """Sleep until CLOCK_REALTIME (the ROS system clock) reads ``deadline_ns``.

    An absolute deadline: a preemption before the call cannot push the wake-up later, unlike a
    relative sleep computed from an earlier clock read. ctypes releases the GIL while it sleeps.
    """
    if _clock_nanosleep is None:
        delay = deadline_ns - time.time_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        return
    ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    while _clock_nanosleep(_CLOCK_REALTIME, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:
        pass    # EINTR: a signal woke us early; the deadline stands


def set_fifo_priority(priority):
    """SCHED_FIFO at ``priority`` for the calling thread; None, or why it was refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f'SCHED_FIFO priority {priority} refused ({exc}); normal scheduling'
    return None


def lock_memory():
    """mlockall(MCL_CURRENT | MCL_FUTURE); None, or why it was refused."""
    if _mlockall is None:
        return 'mlockall is not available on this system'
    if _mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        return f'mlockall refused ({os.strerror(ctypes.get_errno())}); memory not locked'
    return None
