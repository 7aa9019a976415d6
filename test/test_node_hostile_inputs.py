"""No input stops, silences or misleads the node: absurd values, then a valid target is tracked.

Each absurd input is sent on its own to a tracking node; the node must count it under its
reason, stay alive, keep publishing, and track the next valid target exactly. Then a burst of
10,000 mixed messages at 10 kHz: the node keeps ticking on its grid, counts every reason and
logs each once a second with the count of those it did not log.
"""

import time

from geometry_msgs.msg import Accel, Twist
import numpy as np
from shield_ik_core import default_machine, solve

from node_harness import arrays, pose_msg, stamp_ns, values, vector_msg

MACHINE = default_machine()
START = MACHINE.retracted_position() + np.array([0.6, 0.0, 0.0])
IDENTITY = (0.0, 0.0, 0.0, 1.0)
ZERO = (0.0, 0.0, 0.0)


def absurd_inputs(probe):
    """(publisher, message, reason) for each hostile input (finite but absurd, or unstamped)."""
    now = probe.now_ns()
    cases = []
    for axis in range(3):
        huge = [0.0, 0.0, 0.0]
        for value in (1e160, -1e308):
            huge[axis] = value
            cases.append((probe.twist_pub, vector_msg(Twist, ZERO, huge), 'out_of_bounds'))
            cases.append((probe.accel_pub, vector_msg(Accel, ZERO, huge), 'out_of_bounds'))
            cases.append((probe.twist_pub, vector_msg(Twist, huge, ZERO), 'out_of_bounds'))
            cases.append((probe.accel_pub, vector_msg(Accel, huge, ZERO), 'out_of_bounds'))
    cases += [
        (probe.pose_pub, pose_msg((1e300, 0.0, 0.0), IDENTITY, now), 'out_of_bounds'),
        (probe.pose_pub, pose_msg(START + [0.0, 80.0, 0.0], IDENTITY, now), 'out_of_bounds'),
        (probe.pose_pub, pose_msg(START, IDENTITY, 0), 'zero_stamp'),
        (probe.pose_pub, pose_msg(START, IDENTITY, now - int(3600e9)), 'too_old'),
    ]
    return cases


def rejected(probe, reason):
    status = probe.latest_status('inputs')
    return -1 if status is None else int(values(status)[f'rejected {reason}'])


def track(probe, position):
    """Publish a valid target until the setpoints are its exact strokes; returns them."""
    expected = solve(MACHINE, position, IDENTITY).strokes

    def publish():
        probe.pose_pub.publish(pose_msg(position, IDENTITY, probe.now_ns()))
        probe.twist_pub.publish(vector_msg(Twist, ZERO, ZERO))
        probe.accel_pub.publish(vector_msg(Accel, ZERO, ZERO))
    ok = probe.spin_until(lambda: probe.setpoints and np.allclose(
        arrays(probe.setpoints[-1])[0], expected, atol=1e-9), every=publish, period_s=0.05)
    assert ok, 'the valid target was not tracked'
    return expected


def test_each_absurd_input_is_refused_and_the_next_valid_target_is_tracked(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 2.0})
    track(probe, START)
    for i, (publisher, msg, reason) in enumerate(absurd_inputs(probe)):
        assert probe.spin_until(lambda: probe.latest_status('inputs') is not None)
        before = rejected(probe, reason)
        assert probe.spin_until(lambda: rejected(probe, reason) > before,
                                every=lambda: publisher.publish(msg), period_s=0.3), (i, reason)
        assert proc.proc.poll() is None, f'node died on case {i} ({reason}): {proc.output()}'
        count = len(probe.setpoints)
        probe.spin_for_messages(probe.setpoints, 5)     # still publishing
        assert all(np.all(np.isfinite(arrays(m)[k])) for m in probe.setpoints[count:]
                   for k in range(3))
        track(probe, START + [0.001 * (i % 5), 0.0, 0.0])
    assert 'Traceback' not in proc.output()


#: What the burst sends, one kind in five each: (reason counted, the node's log line for it).
BURST_REFUSALS = (('bad_quaternion', 'rejected target_pose: bad_quaternion'),
                  ('out_of_bounds', 'rejected target_twist: out_of_bounds'),
                  ('wrong_frame_id', 'rejected target_pose: wrong_frame_id'))


def test_a_10khz_burst_of_mixed_inputs_is_ticked_through_counted_and_logged_once(launch):
    proc, probe = launch({'diagnostics_period_s': 0.2, 'input_timeout_s': 2.0},
                         reliable_inputs=False)
    track(probe, START)
    rng = np.random.default_rng(11)

    def refused(kind):
        if kind == 'bad_quaternion':
            return probe.pose_pub, pose_msg(START, (0.0, 0.0, 0.0, 0.0), probe.now_ns())
        if kind == 'out_of_bounds':
            return probe.twist_pub, vector_msg(Twist, ZERO, (0.0, 0.0, 1e160))
        return probe.pose_pub, pose_msg(START, IDENTITY, probe.now_ns(), frame_id='map')
    messages = []
    for i in range(10_000):
        kind = i % 5
        if kind == 0:
            messages.append((probe.pose_pub, pose_msg(START + [1e-4 * rng.random(), 0, 0],
                                                      IDENTITY, probe.now_ns())))
        elif kind < 4:
            messages.append(refused(BURST_REFUSALS[kind - 1][0]))
        else:
            messages.append((probe.accel_pub, vector_msg(Accel, ZERO, ZERO)))
    start = time.monotonic()
    burst_start_ns = probe.now_ns()
    for i, (publisher, msg) in enumerate(messages):
        publisher.publish(msg)
        while time.monotonic() < start + (i + 1) * 1e-4:    # 10 kHz pacing
            pass
    burst_end_ns = probe.now_ns()
    assert proc.proc.poll() is None, proc.output()
    # The node ticked and reported through the burst: setpoints and timing reports stamped
    # during it (queued while this process was busy publishing), every stamp on the tick grid
    # (the launch fixture). How many it managed is bench/bench_node.py's (the flood rows).
    assert probe.spin_until(lambda: probe.setpoints
                            and stamp_ns(probe.setpoints[-1]) > burst_end_ns)
    assert any(burst_start_ns < stamp_ns(m) < burst_end_ns for m in probe.setpoints)
    assert probe.spin_until(lambda: probe.diagnostics_ns
                            and probe.diagnostics_ns[-1] > burst_end_ns)
    assert any(burst_start_ns < t < burst_end_ns and any(s.name.endswith(': timing') for s in r)
               for r, t in zip(probe.diagnostics, probe.diagnostics_ns))
    # Each reason counted, never more often than sent (2,000 each; best effort may lose some).
    status = probe.wait_for_status('inputs', lambda s: all(
        int(values(s)[f'rejected {r}']) > 0 for r, _ in BURST_REFUSALS))
    assert status is not None, probe.latest_status('inputs')
    assert all(int(values(status)[f'rejected {r}']) <= 2000 for r, _ in BURST_REFUSALS), status
    assert int(values(status)['received target_pose']) > 100
    track(probe, START + [0.01, 0.0, 0.0])
    # Each reason is logged at most once a second, saying how many it did not log: a flood
    # of refused inputs must not cost the tick a log call each (docs/node.md, Bad input).
    # A second later one more of each is logged, with the count of the burst's.
    def lines(needle):
        return [line for line in proc.output().splitlines() if needle in line]

    def one_of_each():
        for kind, _ in BURST_REFUSALS:
            publisher, msg = refused(kind)
            publisher.publish(msg)
    assert probe.spin_until(lambda: all(len(lines(n)) >= 2 for _, n in BURST_REFUSALS),
                            every=one_of_each, period_s=0.2)
    elapsed_s = time.monotonic() - start
    for _, needle in BURST_REFUSALS:
        logged = lines(needle)
        assert len(logged) <= elapsed_s + 2, (needle, len(logged), elapsed_s)
        assert 'more not logged since the last such line' in logged[1], logged[:2]
