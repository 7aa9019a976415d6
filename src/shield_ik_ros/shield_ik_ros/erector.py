"""fake_erector's decisions without ROS: which ring-build service to call when.

A ring build, as a segment erector drives it through shield_ik_node's services
(std_srvs/Trigger under ``<node>/ring_build/``, docs/ring_build.md):

1. ``start`` until it succeeds: it is refused while the shield moves or has not advanced a ring
   width yet, so the build starts when the push has ended;
2. per segment, ``release_next`` (refused while the previous segment's cylinders still seat),
   then wait until the node reports the released cylinders retracted (phase ``retracted`` in
   its 'ring build' diagnostics), then the placing time, then ``segment_placed`` (refused while
   they still retract, and then retried); with ``wait_retracted`` false the placing time starts
   at the release and ``segment_placed`` is polled until the node accepts it;
3. after the last segment the node changes the reference to the new ring and publishes it on
   ``ring_transforms``: the build is complete (the erector does not need to know how many
   segments a ring has: until that message it keeps asking for the next release).

Keyed (``keyed=True``): before step 1 the erector waits until the shield is at rest (its
``estimated_pose``, :meth:`ErectorLogic.on_estimate`), chooses the clock angle of the new ring's
widest side from the shield's attitude there (``key_rule``, e.g.
:func:`shield_ik_core.key_position`) and sets it as the node's ``ring.widest_angle_deg`` (the
call KEY); then it calls start. If the shield moves again before start is accepted (start
refused because the push goes on), it keys again at the next rest: never while the shield
moves, never twice in one rest.

:class:`ErectorLogic` holds that state on a clock the caller gives (seconds, any origin shared
with the stamps it is given); the ROS node (fake_erector.py) calls :meth:`~ErectorLogic.due`
on a timer and feeds back responses, diagnostics phases and ring changes. No rclpy.
"""

from collections import deque
import re

import numpy as np

__all__ = ['ErectorLogic', 'KEY', 'Step']

#: Node steps (the service names under ``<node>/ring_build/``).
START, RELEASE, PLACED, ABORT = 'start', 'release_next', 'segment_placed', 'abort'
#: Set the next ring's ``ring.widest_angle_deg`` on the node to :attr:`ErectorLogic.key_angle_deg`.
KEY = 'key'
#: Calls of abort without an answer before the erector gives up.
ABORT_TRIES = 3


class Step:
    """The erector's state (text values, logged)."""

    STARTING = 'starting'          # calling start until it succeeds (keyed: the key first)
    RELEASING = 'releasing'        # calling release_next
    RETRACTING = 'retracting'      # released: waiting for the node's 'retracted'
    PLACING = 'placing'            # the segment goes in (place_time_s)
    PLACE = 'place'                # calling segment_placed
    ABORTING = 'aborting'          # timed out: calling abort
    DONE = 'done'                  # every ring built
    FAILED = 'failed'              # timed out (and aborted)


_NUMBER = re.compile(r'[-+]?\d+(\.\d*)?(e[-+]?\d+)?')


class ErectorLogic:
    """The ring builds of a segment erector, step by step.

    Parameters
    ----------
    rings : int
        Builds to make (>= 1); then :attr:`step` is DONE.
    place_time_s : float
        Time the erector takes to place a segment once its cylinders are retracted, s.
    poll_period_s : float
        Wait after a refusal before the same call again, s.
    timeout_s : float
        A wait for the next step longer than this (no call succeeded, no phase reached) ends
        the run: the build is aborted and :attr:`step` is FAILED. 0 = no limit.
    refusal_log_period_s : float
        A refusal that repeats (the same text but for its numbers) is logged again only after
        this long, with how often it came meanwhile.
    wait_retracted : bool
        Start the placing time when the node reports the cylinders retracted (:meth:`on_phase`);
        False: at the release (then segment_placed is refused until they are).
    keyed : bool
        Key each ring before its build: at rest, :meth:`due` returns KEY (set the node's
        ``ring.widest_angle_deg`` to :attr:`key_angle_deg`) before start. False: start at once,
        the node's ring as it is.
    key_rule : callable or None
        ``key_rule(rotation) -> (widest_angle_deg, residual_rad)`` or ``-> widest_angle_deg``:
        the key from the shield's rotation in the current ring (3x3, the estimate at rest);
        required with ``keyed``.
    rest_tolerance_m : float
        At rest: every estimated position of the last ``rest_time_s`` within this of the newest
        one, m (> 0).
    rest_time_s : float
        How long the estimates must show the shield still, s (>= 0).
    """

    def __init__(self, rings, place_time_s=1.0, poll_period_s=0.2, timeout_s=300.0,
                 refusal_log_period_s=5.0, wait_retracted=True, keyed=False, key_rule=None,
                 rest_tolerance_m=1e-4, rest_time_s=0.5):
        if rings < 1:
            raise ValueError(f'rings = {rings}: expected at least one ring build')
        for name, value in (('place_time_s', place_time_s), ('timeout_s', timeout_s),
                            ('refusal_log_period_s', refusal_log_period_s)):
            if not value >= 0:
                raise ValueError(f'{name} = {value}: expected a time >= 0 s')
        if not poll_period_s > 0:
            raise ValueError(f'poll_period_s = {poll_period_s}: expected a positive period')
        if keyed and not callable(key_rule):
            raise ValueError(f'key_rule = {key_rule!r}: keyed needs a callable '
                             'key_rule(rotation) -> widest angle in deg')
        if not rest_tolerance_m > 0:
            raise ValueError(f'rest_tolerance_m = {rest_tolerance_m}: expected a positive '
                             'distance in m')
        if not rest_time_s >= 0:
            raise ValueError(f'rest_time_s = {rest_time_s}: expected a time >= 0 s')
        self.rings = int(rings)
        self.place_time_s = float(place_time_s)
        self.poll_period_s = float(poll_period_s)
        self.timeout_s = float(timeout_s)
        self.refusal_log_period_s = float(refusal_log_period_s)
        self.wait_retracted = bool(wait_retracted)
        self.keyed = bool(keyed)
        self.key_rule = key_rule
        self.rest_tolerance_m = float(rest_tolerance_m)
        self.rest_time_s = float(rest_time_s)
        self.step = Step.STARTING
        self.built = 0                  # ring builds completed
        self.segment = 0                # segments released in the current build
        self.placed = 0                 # segments placed in the current build
        self.new_rings = []             # the numbers of the rings built, in order
        self.log = []                   # (level, text) for the caller to log and clear
        self.ring = None                # the current ring's number, once the node has said it
        self.key_angle_deg = None       # the widest side's angle of the KEY call (out or last)
        self.key_residual_rad = None    # what key_rule said is left of the shield's lean
        self.keys = []                  # (ring number or None, angle deg, residual) accepted
        self._estimates = deque()       # (stamp_s, position, rotation): the rest window
        self._at_rest = False
        self._rest_episode = 0          # counts the starts of rest
        self._keyed_episode = None      # the rest episode in which the ring was keyed
        self._pending = None            # the call awaiting its response
        self._abort_tries = 0
        self._dropped = []              # calls whose answers come after a change: ignored
        self._next_s = None             # earliest time of the next call
        self._since_s = None            # start of the current wait (for the timeout)
        self._build_start_s = None      # when start succeeded (ring changes before it: history)
        self._released_s = None
        self._asked_s = None            # the first call of the current step
        self._last_call = None
        self._placing_until_s = None
        self._refusal = (None, None, 0, 0.0)   # (key, text, repeats, last logged time)

    # ------------------------------------------------------------------ queries
    @property
    def finished(self):
        """True once DONE or FAILED."""
        return self.step in (Step.DONE, Step.FAILED)

    def due(self, now_s):
        """The service step to call now (``'start'``, ...), or None (waiting, or a call is out).

        Call it periodically (faster than ``poll_period_s``); every step it returns must be
        answered with :meth:`on_response` (or :meth:`on_no_response`).
        """
        if self.finished:
            return None
        if self._since_s is None:
            self._since_s = now_s
        waited = now_s - self._since_s
        if self.timeout_s and waited > self.timeout_s:
            if self.step == Step.ABORTING:      # the abort itself is not answered
                self._say('error', f'abort: no answer within timeout_s {self.timeout_s:g}')
                self.step = Step.FAILED
                return None
            self._say('error', f'no progress for {waited:.1f} s in step {self.step} '
                      f'(timeout_s {self.timeout_s:g}): aborting the build')
            if self._pending is not None:      # never answered: its answer, if any, ignored
                self._dropped.append(self._pending)
                self._pending = None
            self.step = Step.ABORTING
            self._since_s = now_s
            self._next_s = None
        if self._pending is not None:
            return None
        if self.step == Step.PLACING and now_s >= self._placing_until_s:
            self._say('info', f'segment {self.segment} in place: segment_placed')
            self.step = Step.PLACE
            self._next_s = None
        if self._next_s is not None and now_s < self._next_s:
            return None
        call = {Step.STARTING: START, Step.RELEASING: RELEASE, Step.PLACE: PLACED,
                Step.ABORTING: ABORT}.get(self.step)
        if call == START and self.keyed:
            # Start only at rest, keyed in this rest: a key from before the shield last moved
            # is stale, and a build must not start on it.
            if not self._at_rest:
                return None
            if self._keyed_episode != self._rest_episode:
                call = KEY
                self._choose_key()
        self._pending = call
        if call != self._last_call:          # the first attempt at this step
            self._asked_s = now_s
            self._last_call = call
        return call

    # ------------------------------------------------------------------ feedback
    def on_response(self, call, success, message, now_s):
        """The node's answer to ``call``: ``success`` and its message (the refusal's reason)."""
        if self._take(call):
            return
        if self.step == Step.ABORTING:
            self._say('error' if success else 'warning',
                      f'abort: {message}' if success else f'abort refused: {message}')
            self.step = Step.FAILED
            return
        if not success:
            self._refused(call, message, now_s)
            self._next_s = now_s + self.poll_period_s
            return
        self._refusal = (None, None, 0, 0.0)
        self._next_s = None
        self._since_s = now_s
        if call == KEY:
            self._keyed_episode = self._rest_episode
            ring = self.ring + 1 if self.ring is not None else None
            self.keys.append((ring, self.key_angle_deg, self.key_residual_rad))
            residual = None if self.key_residual_rad is None else \
                f'{self.key_residual_rad * 1e3:.3f} mrad of lean left'
            details = '; '.join(text for text in (residual, message) if text)
            self._say('info', f'{f"ring {ring}" if ring is not None else "the next ring"}: '
                      f'widest side at {self.key_angle_deg:g} deg'
                      + (f' ({details})' if details else ''))
        elif call == START:
            self.segment = self.placed = 0
            self._build_start_s = now_s
            self._say('info', f'start (ring build {self.built + 1} of {self.rings}): {message}')
            self.step = Step.RELEASING
        elif call == RELEASE:
            self.segment += 1
            self._released_s = now_s
            self._say('info', f'release_next: {message}')
            self.step = Step.RETRACTING
            if not self.wait_retracted:
                self._place(now_s, 'placing it')
        elif call == PLACED:
            self.placed += 1
            self._say('info', f'segment_placed: {message}')
            self.step = Step.RELEASING

    def on_no_response(self, call, reason, now_s, quiet=False):
        """``call`` got no answer (the service is not there): try again after the poll period
        (an abort at most ABORT_TRIES times, then FAILED). ``quiet``: the caller logs it."""
        if self._take(call):
            return
        if not quiet:
            self._say('warning', f'{call}: no answer ({reason}); retrying')
        self._next_s = now_s + self.poll_period_s
        if self.step == Step.ABORTING:
            self._abort_tries += 1
            if self._abort_tries >= ABORT_TRIES:
                self._say('error', f'abort: no answer after {ABORT_TRIES} tries ({reason})')
                self.step = Step.FAILED

    def on_phase(self, phase, stamp_s, now_s, released=None, ring=None):
        """The node's ring-build phase, segments released and current ring number (its 'ring
        build' diagnostics, stamped ``stamp_s``).

        The diagnostics also mend a lost answer: a call that the node took although its answer
        said otherwise (or never came) shows there as one segment more released, or as the
        released segment seating. The erector then goes on from there, saying so.
        """
        if ring is not None:                # (ring numbers only go up: a late status is old)
            self.ring = max(int(ring), self.ring or 0)
        if self.step == Step.RELEASING and released == self.segment + 1 \
                and phase in ('retracting', 'retracted') and self._asked_s is not None \
                and stamp_s >= self._asked_s and self._pending is None:
            self.segment += 1
            self._released_s = self._asked_s
            self._since_s = now_s
            self._say('warning', f'the node reports segment {self.segment} released although '
                      'release_next was not answered so: going on from there')
            self.step = Step.RETRACTING
        if self.step == Step.PLACE and released == self.segment and self._pending is None \
                and phase in ('seating', 'holding') and self._asked_s is not None \
                and stamp_s >= self._asked_s:
            self.placed += 1
            self._since_s = now_s
            self._say('warning', f'the node reports segment {self.segment} placed although '
                      'segment_placed was not answered so: going on from there')
            self.step = Step.RELEASING
            self._next_s = None
        if self.step == Step.RETRACTING and phase == 'retracted' \
                and stamp_s >= self._released_s:
            self._place(now_s, 'cylinders retracted; placing it')

    def _place(self, now_s, what):
        self._placing_until_s = now_s + self.place_time_s
        self._since_s = now_s
        self._say('info', f'segment {self.segment}: {what} ({self.place_time_s:g} s)')
        self.step = Step.PLACING

    def on_ring_transform(self, child_number, stamp_s, now_s):
        """A ``ring_transforms`` message: ring ``child_number`` is the reference since
        ``stamp_s``. The change that ends the current build completes it."""
        self.ring = max(int(child_number), self.ring or 0)
        if self._build_start_s is None or stamp_s < self._build_start_s \
                or self.step in (Step.STARTING, Step.DONE, Step.FAILED):
            return                       # history, or no build of ours
        if self.placed == 0:
            self._say('warning', f'ring {child_number} became the reference before any segment '
                      'was placed')
        self.built += 1
        self.new_rings.append(int(child_number))
        self._build_start_s = None
        self._since_s = now_s
        self._say('info', f'ring {child_number} built ({self.placed} segments): ring build '
                  f'{self.built} of {self.rings} complete')
        # A release_next still out is answered 'no ring build in progress': ignored.
        if self._pending is not None:
            self._dropped.append(self._pending)
        self._pending = None
        self._next_s = None
        # The estimates are in the new ring now: the next key waits for a rest seen there.
        self._estimates.clear()
        self._set_rest(False)
        self.step = Step.DONE if self.built >= self.rings else Step.STARTING

    def on_estimate(self, position, rotation, stamp_s):
        """The node's latest ``estimated_pose``: the shield in the current ring, P (3,) in m and
        R (3, 3), stamped ``stamp_s``. Updates :attr:`at_rest`; older stamps are ignored."""
        if self._estimates and stamp_s <= self._estimates[-1][0]:
            return
        self._estimates.append((float(stamp_s), np.array(position, float),
                                np.array(rotation, float)))
        start = stamp_s - self.rest_time_s
        # Keep the newest estimate at or before the window's start: it shows where the shield
        # was when the window began.
        while len(self._estimates) > 1 and self._estimates[1][0] <= start:
            self._estimates.popleft()
        still = self._estimates[0][0] <= start
        if still:
            window = np.array([p for _, p, _ in self._estimates])
            moved = np.linalg.norm(window - window[-1], axis=1).max()
            still = bool(moved < self.rest_tolerance_m)
        self._set_rest(still)

    @property
    def at_rest(self):
        """True while the estimates of the last ``rest_time_s`` show the shield still."""
        return self._at_rest

    def _set_rest(self, still):
        if still and not self._at_rest:
            self._rest_episode += 1
        self._at_rest = still

    def _choose_key(self):
        result = self.key_rule(self._estimates[-1][2])
        if isinstance(result, (tuple, list)):
            angle, residual = result
        else:
            angle, residual = result, None
        self.key_angle_deg = float(angle)
        self.key_residual_rad = None if residual is None else float(residual)

    def _take(self, call):
        """True for the answer to a dropped call (answers of one service come in order)."""
        if call in self._dropped:
            self._dropped.remove(call)
            return True
        if call != self._pending:
            raise ValueError(f'answer to {call!r}, but the pending call is {self._pending!r}')
        self._pending = None
        return False

    # ------------------------------------------------------------------ log
    def _say(self, level, text):
        self.log.append((level, text))

    def _refused(self, call, message, now_s):
        key = (call, _NUMBER.sub('#', message))
        last_key, _, repeats, logged_s = self._refusal
        if key == last_key and now_s - logged_s < self.refusal_log_period_s:
            self._refusal = (key, message, repeats + 1, logged_s)
            return
        again = f' (and {repeats} more times since {now_s - logged_s:.1f} s)' \
            if key == last_key and repeats else ''
        self._say('info', f'{call} refused: {message}{again}')
        self._refusal = (key, message, 0, now_s)
