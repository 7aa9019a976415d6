"""No input stops, silences or misleads the node: absurd values, then a valid target is tracked.

Each absurd input is sent on its own to a tracking node; the node must count it under its
reason, stay alive, keep publishing, and track the next valid target exactly. Then a burst of
10,000 mixed messages at 10 kHz: the node keeps its rate and counts every reason.
"""

import time

from geometry_msgs.msg import Accel, Twist
import numpy as np
from shield_ik_core import default_machine, solve

from node_harness import arrays, pose_msg, values, vector_msg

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


def test_a_10khz_burst_of_mixed_inputs_keeps_the_rate_and_is_counted(launch):
    proc, probe = launch({'diagnostics_period_s': 0.2, 'input_timeout_s': 2.0},
                         reliable_inputs=False)
    track(probe, START)
    rng = np.random.default_rng(11)
    messages = []
    for i in range(10_000):
        kind = i % 5
        now = probe.now_ns()
        if kind == 0:
            messages.append((probe.pose_pub, pose_msg(START + [1e-4 * rng.random(), 0, 0],
                                                      IDENTITY, now)))
        elif kind == 1:
            messages.append((probe.pose_pub, pose_msg(START, (0.0, 0.0, 0.0, 0.0), now)))
        elif kind == 2:
            messages.append((probe.twist_pub, vector_msg(Twist, ZERO, (0.0, 0.0, 1e160))))
        elif kind == 3:
            messages.append((probe.pose_pub, pose_msg(START, IDENTITY, now, frame_id='map')))
        else:
            messages.append((probe.accel_pub, vector_msg(Accel, ZERO, ZERO)))
    reports_before = len(probe.diagnostics)
    start = time.monotonic()
    for i, (publisher, msg) in enumerate(messages):
        publisher.publish(msg)
        while time.monotonic() < start + (i + 1) * 1e-4:    # 10 kHz pacing
            pass
    burst_s = time.monotonic() - start
    assert proc.proc.poll() is None, proc.output()
    # The node kept its 100 Hz through the burst, by its own timing reports (queued while the
    # test was busy publishing; 0.2 s apart).
    assert probe.spin_until(lambda: len(probe.diagnostics) >= reports_before + 4 * burst_s / 0.2)
    timing = [values(s) for report in probe.diagnostics[reports_before:] for s in report
              if s.name.endswith(': timing') and 'achieved rate Hz' in values(s)]
    assert len(timing) >= 3 * burst_s / 0.2
    # Generous: a loaded machine misses some ticks; a node swamped by its inputs would not
    # come near (the benchmark measures the real figures).
    rates = [float(t['achieved rate Hz']) for t in timing]
    assert np.median(rates) > 90.0 and min(rates) > 50.0, rates
    probe.spin_for_messages(probe.setpoints, 20)
    status = probe.wait_for_status('inputs', lambda s: all(
        int(values(s)[f'rejected {r}']) > 0
        for r in ('bad_quaternion', 'out_of_bounds', 'wrong_frame_id')))
    assert status is not None, probe.latest_status('inputs')
    assert int(values(status)['received target_pose']) > 100
    track(probe, START + [0.01, 0.0, 0.0])
    # Each reason is logged at most once a second, saying how many it did not log: a flood
    # of refused inputs must not cost the tick a log call each (docs/node.md, Bad input).
    # A second later one more refused quaternion is logged, with the count of the burst's.
    bad = pose_msg(START, (0.0, 0.0, 0.0, 0.0), probe.now_ns())
    probe.spin_until(lambda: time.monotonic() > start + burst_s + 1.1)

    def lines():
        return [line for line in proc.output().splitlines()
                if 'rejected target_pose: bad_quaternion' in line]
    assert probe.spin_until(lambda: len(lines()) >= 2, every=lambda: probe.pose_pub.publish(bad),
                            period_s=0.2)
    elapsed_s = time.monotonic() - start
    assert len(lines()) <= elapsed_s + 2, (len(lines()), elapsed_s)
    assert 'more not logged since the last such line' in lines()[1], lines()[:2]
