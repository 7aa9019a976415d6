"""fake_erector's decisions (shield_ik_ros.erector) on a fake clock against a simulated node.

The simulated node keeps the ring-build rules of docs/ring_build.md that the erector relies on:
start is refused while the shield moves, release_next while cylinders seat, segment_placed
while they retract; the phase shows in diagnostics published every DIAG_PERIOD_S; the last
segment's seating ends in a change of reference on ring_transforms. Answers, diagnostics and
ring changes arrive LATENCY_S after they are made. For keying, the simulated shield moves in
given intervals (advancing and turning) and rests between them; its pose in the current ring
is the estimate, every ESTIMATE_PERIOD_S, and the node takes the key (ring.widest_angle_deg)
except during a build.
"""

import heapq
import itertools
import math

import numpy as np
import pytest
from shield_ik_core import key_position, Ring

from shield_ik_ros.erector import ErectorLogic, Step

DT = 0.01
LATENCY_S = 0.03
DIAG_PERIOD_S = 0.2
RETRACT_S = 1.3
SEAT_S = 0.4
ESTIMATE_PERIOD_S = 0.02
PUSH_SPEED_M_S = 0.5
#: The next ring's geometry the key rule uses (taper angle 6.3 mrad).
RING = Ring(1.5, 0.04, 0.0, 6.3)


def rot_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def key_rule(rotation):
    return key_position(RING, rotation, 16)


class SimulatedNode:
    """The ring-build side of shield_ik_node, in time: which step it accepts when."""

    def __init__(self, segments=3, push_end_s=2.0, number=5, lose=(), moves=None,
                 start_after_s=0.0, refuse_keys=0):
        self.segments = segments
        self.lose = set(lose)             # calls taken once but answered as if not
        # The shield moves in these intervals, (start, end, yaw, pitch): turning by yaw and
        # pitch (rad) over each; start is refused until the last one has ended.
        self.moves = list(moves or [(0.0, push_end_s, 0.012, 0.0)])
        self.push_end_s = self.moves[-1][1]
        self.start_after_s = start_after_s  # and until then (the node's own rest check)
        self.refuse_keys = refuse_keys    # key calls refused first ('parameter service busy')
        self.ring_since_s = -math.inf     # the current ring's reference since then
        self.widest_angle_deg = 0.0       # the node's ring.widest_angle_deg
        self.keys = []                    # (time, angle, the shield's rotation then) taken
        self.number = number
        self.building = False
        self.released = 0
        self.retract_until = None        # released cylinders retract until then
        self.retracted = False
        self.seat_until = None
        self.calls = []                  # (time, call, success)
        self.changes = []                # (time, new ring number)

    def phase(self, now):
        if not self.building:
            return 'pushing'
        if self.retract_until is not None:
            return 'retracting' if now < self.retract_until else 'retracted'
        if self.seat_until is not None and now < self.seat_until:
            return 'seating'
        return 'holding'

    def moving(self, now):
        return any(a <= now < b for a, b, _, _ in self.moves)

    def pose(self, now):
        """The shield in the current ring: advanced and turned by the moves since the change."""
        advance, yaw, pitch = 0.0, 0.0, 0.0
        for a, b, dyaw, dpitch in self.moves:
            if a < self.ring_since_s:
                continue
            done = min(max((now - a) / (b - a), 0.0), 1.0)
            advance += done * (b - a) * PUSH_SPEED_M_S
            yaw, pitch = yaw + done * dyaw, pitch + done * dpitch
        return np.array([3.0 + advance, 0.0, 0.0]), rot_z(yaw) @ rot_y(pitch)

    def call(self, name, now, angle=None):
        ok, message = self._call(name, now, angle)
        self.calls.append((now, name, ok))
        if ok and name in self.lose:      # a tick thread too slow to answer in time
            self.lose.discard(name)
            return False, 'no answer from the tick thread within 2 s'
        return ok, message

    def _call(self, name, now, angle):
        if name == 'key':
            if self.building:
                return False, 'ring.widest_angle_deg: refused during a ring build'
            if self.refuse_keys:
                self.refuse_keys -= 1
                return False, 'parameter service busy'
            self.widest_angle_deg = angle
            self.keys.append((now, angle, self.pose(now)[1]))
            return True, ''
        if name == 'start':
            if now < max(self.push_end_s, self.start_after_s):
                return False, f'the shield is moving (largest stroke velocity {0.2 + now:.3g} m/s)'
            if self.building:
                return False, 'ring build already started'
            self.building, self.released = True, 0
            return True, f'ring build of ring {self.number + 1} started'
        if name == 'release_next':
            if not self.building:
                return False, 'release_next: no ring build in progress'
            if self.phase(now) == 'seating':
                return False, 'cylinders are still seating: wait until they are seated'
            if self.retract_until is not None:
                return False, f'segment {self.released} is released: call segment_placed'
            if self.released == self.segments:
                return False, 'every segment is placed'
            self.released += 1
            self.retract_until = now + RETRACT_S
            return True, f'segment {self.released} released'
        if name == 'segment_placed':
            if self.retract_until is None:
                return False, 'no segment is released'
            if now < self.retract_until:
                return False, f'segment {self.released}: cylinders 13, 14 not yet retracted'
            self.retract_until = None
            self.seat_until = now + SEAT_S
            return True, f'segment {self.released} placed'
        if name == 'abort':
            was = self.building
            self.building, self.retract_until = False, None
            return was, 'aborted' if was else 'abort: no ring build in progress'
        raise AssertionError(name)

    def tick(self, now):
        """The change of reference once the last segment is seated; returns the new number."""
        if self.building and self.released == self.segments and self.retract_until is None \
                and self.seat_until is not None and now >= self.seat_until:
            self.building, self.seat_until = False, None
            self.number += 1
            self.changes.append((now, self.number))
            self.ring_since_s = now
            self.moves.append((now, now + 1.5, 0.012, 0.0))          # the next push
            self.push_end_s = now + 1.5
            return self.number
        return None


def run(logic, node, until_s, unanswered=(), estimates=True):
    """Drive ``logic`` against ``node`` on a fake clock; returns the erector's log."""
    events = []                         # (time, seq, kind, payload): what reaches the erector
    seq = itertools.count()
    log = []
    next_diag = 0.0
    next_estimate = 0.0
    now = 0.0
    while now < until_s and not logic.finished:
        while events and events[0][0] <= now:
            _, _, kind, payload = heapq.heappop(events)
            if kind == 'answer':
                logic.on_response(*payload, now)
            elif kind == 'phase':
                phase, stamp, released, number = payload
                logic.on_phase(phase, stamp, now, released, number)
            elif kind == 'estimate':
                logic.on_estimate(*payload)
            else:
                logic.on_ring_transform(*payload, now)
        call = logic.due(now)
        if call is not None and call not in unanswered:
            ok, message = node.call(call, now, logic.key_angle_deg if call == 'key' else None)
            heapq.heappush(events, (now + LATENCY_S, next(seq), 'answer', (call, ok, message)))
        number = node.tick(now)
        if number is not None:
            heapq.heappush(events, (now + LATENCY_S, next(seq), 'ring', (number, now)))
        if now >= next_diag:
            heapq.heappush(events, (now + LATENCY_S, next(seq), 'phase',
                                    (node.phase(now), now, node.released, node.number)))
            next_diag += DIAG_PERIOD_S
        if estimates and now >= next_estimate - 1e-9:
            heapq.heappush(events, (now + LATENCY_S, next(seq), 'estimate',
                                    (*node.pose(now), now)))
            next_estimate += ESTIMATE_PERIOD_S
        log += logic.log
        logic.log.clear()
        now = round(now + DT, 10)
    return log


def test_two_builds_go_through_every_segment_in_order_and_end():
    node = SimulatedNode(segments=3)
    logic = ErectorLogic(rings=2, place_time_s=0.5, poll_period_s=0.1, timeout_s=60.0)
    log = run(logic, node, 60.0)
    assert logic.step == Step.DONE
    assert logic.new_rings == [6, 7] and [n for _, n in node.changes] == [6, 7]
    accepted = [name for _, name, ok in node.calls if ok]
    build = ['start'] + ['release_next', 'segment_placed'] * 3
    assert accepted == build * 2
    # start was tried during each push and refused, every poll period (not faster).
    refused = [t for t, name, ok in node.calls if name == 'start' and not ok]
    first_change = node.changes[0][0]
    pushes = [(0.0, 2.0), (first_change, first_change + 1.5)]
    assert all(any(a <= t < b for a, b in pushes) for t in refused), refused
    assert all(any(a <= t < b for t in refused) for a, b in pushes)
    assert min(b - a for a, b in zip(refused, refused[1:])) >= 0.1 - 1e-9
    # Each segment_placed comes at least the placing time after its cylinders were retracted
    # (the erector learns it from the diagnostics, at most a period late).
    releases = [t for t, name, ok in node.calls if ok and name == 'release_next']
    placed = [t for t, name, ok in node.calls if ok and name == 'segment_placed']
    for r, p in zip(releases, placed):
        assert r + RETRACT_S + 0.5 <= p <= r + RETRACT_S + 0.5 + DIAG_PERIOD_S + 3 * LATENCY_S \
            + 2 * DT, (r, p)
    # No segment_placed was refused: the erector waited for 'retracted'.
    assert not [1 for _, name, ok in node.calls if name == 'segment_placed' and not ok]
    texts = [text for _, text in log]
    assert any('ring 7 built (3 segments): ring build 2 of 2 complete' in t for t in texts)


def test_without_the_diagnostics_it_polls_segment_placed_after_the_placing_time():
    node = SimulatedNode(segments=2)
    logic = ErectorLogic(rings=1, place_time_s=0.5, poll_period_s=0.1, timeout_s=60.0,
                         wait_retracted=False)
    run(logic, node, 60.0)
    assert logic.step == Step.DONE and logic.new_rings == [6]
    releases = [t for t, name, ok in node.calls if ok and name == 'release_next']
    placed = [(t, ok) for t, name, ok in node.calls if name == 'segment_placed']
    accepted = [t for t, ok in placed if ok]
    for r, p in zip(releases, accepted):
        # The first try a placing time after the release's answer, refused until RETRACT_S, then
        # every poll period (plus the answer's latency) until accepted.
        first = min(t for t, _ in placed if t > r)
        assert first == pytest.approx(r + LATENCY_S + 0.5, abs=2 * DT)
        assert r + RETRACT_S <= p <= r + RETRACT_S + 0.1 + 2 * LATENCY_S + 2 * DT
    assert sum(1 for _, ok in placed if not ok) >= 2 * 5       # ~0.8 s of refusals each


@pytest.mark.parametrize('lost', ['release_next', 'segment_placed'])
def test_a_step_the_node_took_without_saying_so_is_picked_up_from_the_diagnostics(lost):
    node = SimulatedNode(segments=3, lose=[lost])
    logic = ErectorLogic(rings=1, place_time_s=0.2, poll_period_s=0.1, timeout_s=30.0)
    log = run(logic, node, 60.0)
    assert logic.step == Step.DONE and logic.new_rings == [6], log[-5:]
    texts = [text for _, text in log]
    assert sum(f'although {lost} was not answered so' in t for t in texts) == 1, texts
    # Every step taken once by the node.
    assert [name for _, name, ok in node.calls if ok] == \
        ['start'] + ['release_next', 'segment_placed'] * 3


def test_a_repeated_refusal_is_logged_once_per_period_with_its_count():
    node = SimulatedNode(segments=1, push_end_s=12.0)
    logic = ErectorLogic(rings=1, place_time_s=0.1, poll_period_s=0.1, timeout_s=60.0,
                         refusal_log_period_s=5.0)
    log = run(logic, node, 30.0)
    assert logic.step == Step.DONE
    refusals = [text for _, text in log if text.startswith('start refused')]
    tries = sum(1 for _, name, ok in node.calls if name == 'start' and not ok)
    # ~90 refusals over 12 s (a poll period and the answer's latency apart), whose numbers
    # differ: logged at 0, ~5 and ~10 s, each with the count since the one before.
    assert tries > 80 and len(refusals) == 3, refusals
    assert 'more times since' in refusals[1]
    repeats = [int(t.split('(and ')[1].split()[0]) for t in refusals[1:]]
    # Those after the last line are not counted yet (at most its period's worth).
    assert tries - 5.0 / 0.1 <= sum(repeats) + len(refusals) <= tries


def test_no_answer_times_out_aborts_and_fails():
    node = SimulatedNode(segments=2)
    logic = ErectorLogic(rings=1, place_time_s=0.2, poll_period_s=0.1, timeout_s=5.0)
    # segment_placed is never answered (a node that hangs there).
    log = run(logic, node, 30.0, unanswered=('segment_placed',))
    assert logic.step == Step.FAILED
    assert [name for _, name, _ in node.calls][-1] == 'abort'
    assert any('no progress for' in text and 'aborting' in text for _, text in log)


def test_a_change_from_before_the_build_is_history_not_its_end():
    logic = ErectorLogic(rings=1, place_time_s=0.0, poll_period_s=0.1)
    assert logic.due(10.0) == 'start'
    logic.on_ring_transform(5, 3.0, 10.01)          # transient-local history, stamped earlier
    logic.on_response('start', True, 'ring build of ring 6 started', 10.02)
    logic.on_ring_transform(5, 3.0, 10.03)
    assert logic.step == Step.RELEASING and logic.built == 0


def test_an_answer_after_the_change_is_ignored_and_the_next_build_starts():
    logic = ErectorLogic(rings=2, place_time_s=0.0, poll_period_s=0.1)
    assert logic.due(0.0) == 'start'
    logic.on_response('start', True, 'started', 0.1)
    assert logic.due(0.2) == 'release_next'
    logic.on_response('release_next', True, 'released', 0.3)
    logic.on_phase('retracted', 0.4, 0.45)
    assert logic.due(0.5) == 'segment_placed'
    logic.on_response('segment_placed', True, 'placed', 0.6)
    assert logic.due(0.7) == 'release_next'
    logic.on_ring_transform(2, 0.75, 0.8)            # the change comes before the answer
    assert logic.built == 1 and logic.step == Step.STARTING
    logic.on_response('release_next', False, 'release_next: no ring build in progress', 0.85)
    assert logic.due(0.9) == 'start'
    with pytest.raises(ValueError, match='pending call'):
        logic.on_response('segment_placed', True, 'x', 1.0)


@pytest.mark.parametrize('kwargs, match', [
    (dict(rings=0), 'rings = 0'), (dict(rings=1, poll_period_s=0.0), 'poll_period_s'),
    (dict(rings=1, place_time_s=-1.0), 'place_time_s')])
def test_bad_settings_are_refused_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ErectorLogic(**kwargs)


# ---------------------------------------------------------------------- keying
def resting_since(node, t):
    """How long the simulated shield had stood still at time t (s; 0 while it moves)."""
    if node.moving(t):
        return 0.0
    ends = [b for a, b, _, _ in node.moves if b <= t]
    return t - max(ends) if ends else t


def keyed_logic(**kwargs):
    return ErectorLogic(**{'rings': 1, 'place_time_s': 0.2, 'poll_period_s': 0.1,
                           'timeout_s': 60.0, 'keyed': True, 'key_rule': key_rule, **kwargs})


def test_keyed_sets_the_key_once_at_rest_before_start():
    # Start is refused for 1.5 s of the rest (the node's own check): the key is not repeated.
    node = SimulatedNode(segments=2, start_after_s=3.5)
    logic = keyed_logic()
    log = run(logic, node, 60.0)
    assert logic.step == Step.DONE and logic.new_rings == [6]
    keys = [(t, ok) for t, name, ok in node.calls if name == 'key']
    starts = [t for t, name, ok in node.calls if name == 'start' and ok]
    assert len(keys) == 1 and keys[0][1]
    (t_key, angle, rotation), = node.keys
    # At rest for rest_time_s (as the estimates show it, a latency late), and before start.
    assert resting_since(node, t_key) >= 0.5 + LATENCY_S - 1e-9
    assert resting_since(node, t_key) <= 0.5 + LATENCY_S + ESTIMATE_PERIOD_S + 2 * DT
    assert t_key < starts[0]
    # No start before the key: the erector waited for rest instead of polling start.
    assert min(t for t, name, _ in node.calls if name == 'start') > t_key
    # The shield yawed left by 12 mrad: widest on the right, 12 - 6.3 mrad of lean left.
    assert angle == 270.0 == logic.key_angle_deg
    expected = key_position(RING, rotation, 16)
    assert (angle, logic.key_residual_rad) == pytest.approx(expected)
    assert logic.keys == [(6, 270.0, pytest.approx(0.012 - RING.taper_angle_rad))]
    texts = [text for _, text in log]
    assert any(t.startswith('ring 6: widest side at 270 deg (5.6') for t in texts), texts


def test_the_shield_moving_again_before_start_gets_a_new_key_at_the_next_rest():
    # The push stops for 1 s (start refused: not done), then goes on turning nose up.
    node = SimulatedNode(segments=2, moves=[(0.0, 1.0, 0.012, 0.0), (2.0, 3.0, 0.0, -0.03)])
    logic = keyed_logic()
    log = run(logic, node, 60.0)
    assert logic.step == Step.DONE
    keys = [t for t, name, _ in node.calls if name == 'key']
    assert len(keys) == 2 and [t for t, _, _ in node.keys] == keys
    first, second = node.keys
    assert 1.0 < first[0] < 2.0 < 3.0 < second[0]
    for t, angle, rotation in node.keys:
        assert resting_since(node, t) >= 0.5 + LATENCY_S - 1e-9
        assert angle == key_position(RING, rotation, 16)[0]
    assert first[1] == 270.0 and second[1] != first[1]
    # Start tried in the first rest (after its key), refused; accepted after the second key.
    starts = [(t, ok) for t, name, ok in node.calls if name == 'start']
    assert any(first[0] < t < 2.0 and not ok for t, ok in starts)
    assert min(t for t, ok in starts if ok) > second[0]
    # The node's ring at the build: the second key.
    assert node.widest_angle_deg == second[1]
    assert sum('widest side at' in text for _, text in log) == 2


def test_a_refused_key_is_retried_every_poll_period_at_rest():
    node = SimulatedNode(segments=2, refuse_keys=2)
    logic = keyed_logic(refusal_log_period_s=0.0)
    log = run(logic, node, 60.0)
    assert logic.step == Step.DONE
    tries = [(t, ok) for t, name, ok in node.calls if name == 'key']
    assert [ok for _, ok in tries] == [False, False, True]
    gaps = np.diff([t for t, _ in tries])
    assert np.all(gaps >= 0.1 - 1e-9) and np.all(gaps <= 0.1 + LATENCY_S + 2 * DT)
    assert all(resting_since(node, t) > 0.5 for t, _ in tries)
    assert min(t for t, name, _ in node.calls if name == 'start') > tries[-1][0]
    assert sum(text == 'key refused: parameter service busy' for _, text in log) == 2


def test_every_ring_is_keyed_after_its_own_push():
    node = SimulatedNode(segments=2)
    logic = keyed_logic(rings=2)
    run(logic, node, 60.0)
    assert logic.step == Step.DONE and logic.new_rings == [6, 7]
    assert [ring for ring, _, _ in logic.keys] == [6, 7]
    starts = [t for t, name, ok in node.calls if name == 'start' and ok]
    change = node.changes[0][0]
    (k1, _, _), (k2, _, _) = node.keys
    assert k1 < starts[0] < change < k2 < starts[1]
    # The second key waited for the second push's end (the estimates of the new ring).
    assert resting_since(node, k2) >= 0.5 + LATENCY_S - 1e-9


def test_not_keyed_the_calls_are_those_of_before():
    def calls(estimates):
        node = SimulatedNode(segments=3)
        logic = ErectorLogic(rings=2, place_time_s=0.5, poll_period_s=0.1, timeout_s=60.0)
        run(logic, node, 60.0, estimates=estimates)
        assert logic.step == Step.DONE and logic.keys == []
        return node.calls
    with_estimates = calls(True)
    assert with_estimates == calls(False)
    assert 'key' not in {name for _, name, _ in with_estimates}


def test_rest_needs_rest_time_s_of_estimates_within_the_tolerance():
    logic = keyed_logic(rest_tolerance_m=1e-4, rest_time_s=0.5)
    eye = np.eye(3)
    t = 0.0
    for k in range(30):                          # moving at 10 mm/s
        logic.on_estimate([0.01 * t, 0, 0], eye, t)
        assert not logic.at_rest
        t += 0.02
    rest_x = 0.01 * t
    start = t
    noise = np.random.default_rng(3).uniform(-4e-5, 4e-5, 100)
    states = []
    for dx in noise:                             # still, within +-40 um
        logic.on_estimate([rest_x + dx, 0, 0], eye, t)
        states.append((round(t - start, 6), logic.at_rest))
        t += 0.02
    # At rest once 0.5 s of still estimates cover the window, and then throughout.
    assert [s for s in states if s[1]][0][0] == pytest.approx(0.5)
    assert all(rest for dt, rest in states if dt >= 0.5)
    assert logic.due(t) == 'key'                 # a key for this rest
    logic.on_response('key', True, '', t)
    assert logic.due(t) == 'start'
    # A step of 0.2 mm ends the rest; the next rest is a new episode: keyed again.
    logic.on_estimate([rest_x + 2e-4, 0, 0], eye, t + 0.02)
    assert not logic.at_rest
    logic.on_response('start', False, 'the shield is moving', t + 0.03)
    assert logic.due(t + 0.5) is None            # not at rest: no key, no start
    for k in range(30):
        logic.on_estimate([rest_x + 2e-4, 0, 0], eye, t + 0.04 + 0.02 * k)
    assert logic.at_rest and logic.due(t + 1.0) == 'key'
    # Estimates out of order are ignored.
    logic.on_estimate([5.0, 0, 0], eye, 0.0)
    assert logic.at_rest


@pytest.mark.parametrize('kwargs, match', [
    (dict(keyed=True), 'key_rule = None: keyed needs a callable'),
    (dict(keyed=True, key_rule=90.0), 'key_rule = 90.0'),
    (dict(rest_tolerance_m=0.0), 'rest_tolerance_m = 0.0'),
    (dict(rest_time_s=-1.0), 'rest_time_s = -1.0')])
def test_bad_keying_settings_are_refused_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ErectorLogic(rings=1, **kwargs)
