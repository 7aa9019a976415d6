"""FollowingError: setpoint minus measured stroke, the warning and the latched fault. No rclpy."""

import numpy as np
import pytest

from logic_harness import MACHINE, N
from shield_ik_ros.feedback import FollowingError

NAMES = MACHINE.cylinder_names
WARN, MAX = 0.005, 0.02
SETPOINT = np.full(N, 0.5)


def measured_with(errors):
    """Measured strokes whose following errors (setpoint - measured) are ``errors`` {index: m}."""
    m = SETPOINT.copy()
    for i, e in errors.items():
        m[i] -= e
    return m


def test_nothing_before_the_first_update():
    f = FollowingError(NAMES)
    assert (f.errors, f.largest, f.fault, f.warning) == (None, None, None, None)


def test_errors_are_setpoint_minus_measured_and_the_largest_is_absolute():
    f = FollowingError(NAMES)
    assert f.update(SETPOINT, measured_with({2: 0.001, 9: -0.003}), WARN, MAX) is None
    expected = np.zeros(N)
    expected[2], expected[9] = 0.001, -0.003
    np.testing.assert_allclose(f.errors, expected, rtol=0, atol=1e-15)
    assert f.largest == pytest.approx(0.003, abs=1e-15) and isinstance(f.largest, float)
    assert f.warning is None and f.fault is None


def test_warning_names_the_cylinders_beyond_the_warn_level_with_their_signed_errors():
    f = FollowingError(NAMES)
    assert f.update(SETPOINT, measured_with({2: 0.006, 9: -0.0075, 11: 0.004}), WARN, MAX) \
        is None
    assert f.warning == 'cylinder_03 +6.00 mm, cylinder_10 -7.50 mm'
    assert f.fault is None
    # Back within the warn level: the warning goes (it is not latched).
    f.update(SETPOINT, measured_with({2: 0.001}), WARN, MAX)
    assert f.warning is None


def test_the_levels_are_strict_bounds():
    f = FollowingError(NAMES)
    f.update(SETPOINT, SETPOINT - 0.25, 0.25, 0.5)       # exactly at the warn level (exact)
    assert f.warning is None
    f.update(SETPOINT, SETPOINT - 0.5, 0.25, 0.5)        # exactly at the maximum
    assert f.fault is None and f.warning.startswith('cylinder_01 +500.00 mm')
    assert f.update(SETPOINT, SETPOINT - np.nextafter(0.5, 1.0), 0.25, 0.5) is not None


def test_fault_latches_naming_the_cylinders_beyond_the_maximum():
    f = FollowingError(NAMES)
    fault = f.update(SETPOINT, measured_with({2: 0.025, 4: -0.021, 6: 0.01}), WARN, MAX)
    assert fault == 'cylinder_03 +25.00 mm, cylinder_05 -21.00 mm (max 0.02 m)'
    assert f.fault == fault
    assert f.warning == 'cylinder_03 +25.00 mm, cylinder_05 -21.00 mm, cylinder_07 +10.00 mm'
    # Latched: the error returns to zero, or another cylinder goes further, the first fault
    # stays (until clear()); the errors and the warning follow the measurements.
    assert f.update(SETPOINT, SETPOINT, WARN, MAX) == fault
    assert f.largest == 0.0 and f.warning is None and f.fault == fault
    assert f.update(SETPOINT, measured_with({20: 0.1}), WARN, MAX) == fault


def test_many_cylinders_are_named_up_to_eight_then_counted():
    f = FollowingError(NAMES)
    f.update(SETPOINT, SETPOINT - 0.03, WARN, MAX)
    names = ', '.join(f'{NAMES[i]} +30.00 mm' for i in range(8))
    assert f.fault == names + f' and {N - 8} more (max 0.02 m)'
    assert f.warning == names + f' and {N - 8} more'


def test_clear_forgets_the_fault_and_the_errors():
    f = FollowingError(NAMES)
    f.update(SETPOINT, measured_with({0: 0.05}), WARN, MAX)
    assert f.fault is not None
    f.clear()
    assert (f.errors, f.largest, f.fault, f.warning) == (None, None, None, None)
    # A new fault after clear() is the new one.
    assert f.update(SETPOINT, measured_with({26: -0.03}), WARN, MAX) == \
        'cylinder_27 -30.00 mm (max 0.02 m)'


def test_setpoint_history_gives_the_stream_at_the_measurements_time():
    from shield_ik_ros.feedback import SetpointHistory
    history = SetpointHistory(3, capacity=8)
    assert history.at(0, 10) is None
    period = 10_000_000
    for k in range(20):                       # more than the capacity: a ring
        t = k * period
        history.record(t, np.full(3, 0.1 * k), np.full(3, 10.0))
    # Between two setpoints: the nearest one moved on with its velocity.
    np.testing.assert_allclose(history.at(17 * period + 3_000_000, period), 1.7 + 0.03)
    np.testing.assert_allclose(history.at(18 * period - 2_000_000, period), 1.8 - 0.02)
    assert history.at(40 * period, period) is None          # no setpoint that recent
    assert history.at(5 * period, period) is None           # older than the ring holds
