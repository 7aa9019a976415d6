"""Log throttling that costs next to nothing when it suppresses (no rclpy).

rclpy's ``throttle_duration_sec`` identifies its call site by inspecting stack frames on every
call, suppressed or not: about 0.3 ms of Python per call on the project's VM (measured with
rclpy 7.1.5). A flood of bad inputs, each logged "throttled", then takes the tick's time: in the
deadline tick the inputs are taken on the tick thread, and a 10 kHz burst of refused messages
halved the node's rate beside a CPU hog. This throttle decides first, with one clock read and a
dict lookup per call, and counts what it suppressed so that the next line it lets through can
say how many.
"""

import time

__all__ = ['LogThrottle', 'suppressed_text']


class LogThrottle:
    """At most one line per key per ``period_s``; counts the suppressed ones per key.

    Parameters
    ----------
    period_s : float
        Minimum time between two lines of one key, s.
    clock_ns : callable
        Monotonic clock in ns (injectable for tests).
    """

    def __init__(self, period_s=1.0, clock_ns=time.monotonic_ns):
        self.period_ns = int(round(period_s * 1e9))
        self._clock_ns = clock_ns
        self._next_ns = {}
        self._suppressed = {}

    def __call__(self, key, count=True):
        """None to suppress this line; else how many of ``key`` were suppressed before it.

        Parameters
        ----------
        key : hashable
            What makes lines "the same", e.g. ``('rejected', topic, reason)``.
        count : bool
            Count this call if it is suppressed (False for a retry of a line already
            counted).

        Returns
        -------
        int or None
            None: do not log. An int (0 the first time): log, and say this many were not.
        """
        now = self._clock_ns()
        if now < self._next_ns.get(key, now):
            if count:
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return None
        self._next_ns[key] = now + self.period_ns
        return self._suppressed.pop(key, 0)


def suppressed_text(count):
    """The suffix of a throttled line: '' or ' (N more not logged since the last such line)'.

    Parameters
    ----------
    count : int
        What :class:`LogThrottle` returned.

    Returns
    -------
    str
    """
    return f' ({count} more not logged since the last such line)' if count else ''
