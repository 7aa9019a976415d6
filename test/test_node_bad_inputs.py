"""Bad and hostile inputs on the wire: each reaches its rejection counter, named, and the log.

One bad message per reason and per topic (the fields each reason reads: position,
orientation, frame_id and stamp of a PoseStamped, the linear and angular parts of a Twist and
an Accel) is counted under its reason with 'last rejected' naming the topic, while the node
keeps publishing; a rejection is logged with its reason. Then a burst of 10,000 mixed messages
at 10 kHz: the node keeps ticking through it (the tick does not wait on the subscriptions),
counts every reason and logs each once a second with the count of those it did not log.

That a rejected input changes nothing (the held target, twist and accel stay; the setpoints
unchanged), every variant of each reason, and absurd values (1e308, huge rates, a 100,000
character frame) are tested without DDS (src/shield_ik_ros/test/test_inputs.py,
test_controller_holds.py, test_fuzz.py).
"""

import math
import time

from geometry_msgs.msg import Accel, Twist
import numpy as np
from shield_ik_core import default_machine, solve

from node_harness import arrays, pose_msg, stamp_ns, values, vector_msg

MACHINE = default_machine()
START = MACHINE.retracted_position() + np.array([0.6, 0.0, 0.0])
IDENTITY = (0.0, 0.0, 0.0, 1.0)
ZERO = (0.0, 0.0, 0.0)
NAN, INF = math.nan, math.inf


def rejected(probe, reason):
    status = probe.latest_status('inputs')
    return -1 if status is None else int(values(status)[f'rejected {reason}'])


def send_bad(probe, publisher, msg, reason):
    """Publish until the node counts one more rejection for ``reason``; returns the status."""
    assert probe.spin_until(lambda: probe.latest_status('inputs') is not None)
    before = rejected(probe, reason)
    assert probe.spin_until(lambda: rejected(probe, reason) > before,
                            every=lambda: publisher.publish(msg), period_s=0.5), reason
    return probe.latest_status('inputs')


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


def test_one_bad_input_per_reason_and_topic_is_counted_named_and_logged(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 30.0,
                          'max_future_stamp_s': 1.0})
    now = probe.now_ns()
    # Before any target: too old, and unstamped (stamp 0, a common driver mistake).
    for reason, msg in (('too_old', pose_msg(START, IDENTITY, now - int(3600e9))),
                        ('zero_stamp', pose_msg(START, IDENTITY, 0))):
        status = send_bad(probe, probe.pose_pub, msg, reason)
        assert f'target_pose: {reason}' in values(status)['last rejected']
    assert probe.setpoints == []
    held_stamp = probe.now_ns() - int(0.5e9)
    held = pose_msg(START, IDENTITY, held_stamp)
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(held))
    now = probe.now_ns()
    far = START + [0.3, 0.0, 0.0]         # valid geometry: only the defect may cause rejection
    cases = [
        (probe.pose_pub, 'non_finite', pose_msg(far, (0.0, 0.0, NAN, 1.0), now)),
        (probe.pose_pub, 'bad_quaternion', pose_msg(far, (0.0, 0.0, 0.0, 1.5), now)),
        (probe.pose_pub, 'wrong_frame_id', pose_msg(far, IDENTITY, now, frame_id='map')),
        (probe.pose_pub, 'future_stamp', pose_msg(far, IDENTITY, now + int(10e9))),
        # Older than the held stamp, yet younger than input_timeout_s.
        (probe.pose_pub, 'older_than_held', pose_msg(far, IDENTITY, held_stamp - int(1e9))),
        (probe.pose_pub, 'out_of_bounds', pose_msg((1e300, 0.0, 0.0), IDENTITY, now)),
        (probe.twist_pub, 'non_finite', vector_msg(Twist, (0.01, NAN, 0.0), ZERO)),
        (probe.twist_pub, 'out_of_bounds', vector_msg(Twist, ZERO, (0.0, 0.0, 1e160))),
        (probe.accel_pub, 'non_finite', vector_msg(Accel, ZERO, (INF, 0.0, 0.0))),
        (probe.accel_pub, 'out_of_bounds', vector_msg(Accel, (-1e308, 0.0, 0.0), ZERO)),
    ]
    for publisher, reason, msg in cases:
        topic = publisher.topic_name.rsplit('/', 1)[-1]
        status = send_bad(probe, publisher, msg, reason)
        assert f'{topic}: {reason}' in values(status)['last rejected'], (topic, reason)
        count = len(probe.setpoints)
        probe.spin_for_messages(probe.setpoints, 5)     # still publishing, finite
        assert all(np.all(np.isfinite(arrays(m)[k])) for m in probe.setpoints[count:]
                   for k in range(3))
    assert probe.spin_until(lambda: "rejected target_pose: wrong_frame_id: frame_id 'map'"
                            in proc.output())
    assert proc.proc.poll() is None and 'Traceback' not in proc.output()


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
    # of refused inputs must not cost the tick a log call each (docs/node.md, Bad input; the
    # throttle itself: src/shield_ik_ros/test/test_throttle.py). A second later one more of
    # each is logged, with the count of the burst's.
    def lines(needle):
        return [line for line in proc.output().splitlines() if needle in line]

    def one_of_each():
        for kind, _ in BURST_REFUSALS:
            publisher, msg = refused(kind)
            publisher.publish(msg)
    assert probe.spin_until(lambda: all(len(lines(n)) >= 2 for _, n in BURST_REFUSALS),
                            every=one_of_each, period_s=0.2)
    for _, needle in BURST_REFUSALS:
        # Unthrottled, the second line would be the burst's second refusal, without a count.
        logged = lines(needle)
        assert 'more not logged since the last such line' in logged[1], logged[:2]
