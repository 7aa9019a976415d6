"""LogThrottle: one line per key per period, the suppressed ones counted."""

from shield_ik_ros.throttle import LogThrottle, suppressed_text

SEC = 1_000_000_000


class Clock:
    def __init__(self):
        self.ns = 5 * SEC

    def __call__(self):
        return self.ns


def test_first_line_passes_then_the_key_is_quiet_for_the_period_and_counted():
    clock = Clock()
    throttle = LogThrottle(1.0, clock)
    assert throttle('a') == 0
    for _ in range(7):
        clock.ns += SEC // 10
        assert throttle('a') is None
    clock.ns += 3 * SEC // 10                   # 1.0 s after the first: passes, says 7
    assert throttle('a') == 7
    assert throttle('a') is None                # and the count starts again
    clock.ns += SEC
    assert throttle('a') == 1


def test_exactly_one_period_later_passes_one_ns_earlier_does_not():
    clock = Clock()
    throttle = LogThrottle(0.5, clock)
    assert throttle('k') == 0
    clock.ns += SEC // 2 - 1
    assert throttle('k') is None
    clock.ns += 1
    assert throttle('k') == 1


def test_keys_are_independent():
    clock = Clock()
    throttle = LogThrottle(1.0, clock)
    assert throttle(('rejected', 'target_pose', 'bad_quaternion')) == 0
    assert throttle(('rejected', 'target_pose', 'wrong_frame_id')) == 0
    assert throttle(('rejected', 'target_pose', 'bad_quaternion')) is None
    assert throttle(('rejected', 'target_twist', 'bad_quaternion')) == 0


def test_suppressed_text():
    assert suppressed_text(0) == ''
    assert suppressed_text(3) == ' (3 more not logged since the last such line)'


def test_a_retry_is_not_counted_twice():
    clock = Clock()
    throttle = LogThrottle(1.0, clock)
    assert throttle('state') == 0
    assert throttle('state') is None                    # a change, suppressed: counted
    for _ in range(5):
        assert throttle('state', count=False) is None   # the same change, retried each tick
    clock.ns += SEC
    assert throttle('state', count=False) == 1
