"""The 'deadline' tick: a thread that sleeps to absolute deadlines, ticks, takes the inputs.

Nothing on its path waits for the executor: the guidance subscriptions are in a callback group
no executor runs, and this thread takes their messages itself after the publish (and, when
the period is long, once more 5 ms before the next deadline); parameter
changes arrive through the controller's queue, and :meth:`DeadlineLoop.wake` cuts a long sleep
short so that a change (a new rate) takes effect from the change, not at the old deadline.
Diagnostics and garbage collection run in the slack after the publish.
"""

import gc
import sys
import threading
import time

from .qos import INPUT_QOS
from .realtime import set_fifo_priority, sleep_until_realtime_ns

__all__ = ['DeadlineLoop']

#: Sleeps longer than this wait on the wake event first (a change cuts them short); the last
#: part is an absolute clock_nanosleep, for the tick's timing.
_WAKEABLE_NS = 5_000_000


class DeadlineLoop:
    """The tick thread of one configured node.

    ``node`` provides ``tick(start, now_ns) -> stamp_ns``, ``grid`` (a TickGrid),
    ``apply_requested()`` (True if the grid restarted), ``diagnostics_due_ns``,
    ``publish_diagnostics(stamp_ns)``, ``report_tick_error(exc)`` and ``context``;
    ``clock_ns()`` reads the node clock; ``takes`` are (subscription, callback) pairs.
    """

    def __init__(self, node, clock_ns, takes, realtime_priority=0, warn=None):
        self._node, self._clock_ns = node, clock_ns
        self._priority, self._warn = realtime_priority, warn
        self._takes = [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in takes]
        self._stop = False
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name='shield_ik_tick', daemon=True)

    def start(self):
        """Start the thread."""
        self._thread.start()

    def wake(self):
        """A change is queued: apply it now, not at the next deadline."""
        self._wake.set()

    def stop(self):
        """Stop and join (within one period, or at once from a long sleep)."""
        self._stop = True
        self._wake.set()
        self._thread.join(timeout=5.0)

    def _sleep_until(self, deadline_ns):
        """Sleep to ``deadline_ns``; False if woken early by a change.

        A long sleep takes the inputs once more just before the deadline: taken only after
        the publish, they would be a whole period old at a low rate (at 1 Hz older than the
        default input_timeout_s), and the node would hold on stale guidance for ever.
        """
        remaining = deadline_ns - time.time_ns()
        if remaining > _WAKEABLE_NS:
            if self._wake.wait((remaining - _WAKEABLE_NS) * 1e-9):
                self._wake.clear()
                return False
            if self._node.apply_requested():      # changes first: inputs meet the new ones
                return False
            self._take_inputs()
        sleep_until_realtime_ns(deadline_ns)
        return True

    def _take_inputs(self):
        for handle, msg_type, raw, callback in self._takes:
            for _ in range(INPUT_QOS.depth):
                with handle:
                    taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                callback(taken[0])

    def _run(self):
        node = self._node
        if self._priority:
            problem = set_fifo_priority(self._priority)
            if problem and self._warn is not None:
                self._warn(problem)
        # The executor thread is mostly asleep in rcl; when it does run Python, a short switch
        # interval bounds how long the tick waits for the GIL (default 5 ms).
        sys.setswitchinterval(1e-4)
        gc.disable()                   # collected below, in slack time only
        while not self._stop:
            try:
                self._once(node)
            except Exception as exc:  # noqa: BLE001 - the tick thread must not die
                if self._stop or not node.context.ok():
                    break
                node.report_tick_error(exc)

    def _once(self, node):
        deadline = node.grid.next_deadline_ns()
        woken = not self._sleep_until(deadline)
        regridded = node.apply_requested()
        if woken or regridded or self._stop:
            return                     # a new deadline (a new rate) from the change on
        start = time.perf_counter_ns()
        stamp_ns = node.tick(start, self._clock_ns())
        # After the publish: the inputs (for the next tick; at most one period more of input
        # latency, measured to keep their 0.2-1 ms off the path to the publish), then
        # diagnostics and collection, each only with half a period to spare.
        self._take_inputs()
        period_ns = node.grid.period_ns
        next_deadline = deadline + period_ns
        due = node.diagnostics_due_ns
        if stamp_ns >= due and (time.time_ns() < next_deadline - (period_ns >> 1)
                                or stamp_ns >= due + 100_000_000):
            node.publish_diagnostics(stamp_ns)
        counts = gc.get_count()
        if counts[0] >= 700 and time.time_ns() < next_deadline - (period_ns >> 1):
            # Young generations first: a collection in the slack, never on the tick's path.
            gc.collect(0 if counts[1] < 10 else (1 if counts[2] < 10 else 2))

