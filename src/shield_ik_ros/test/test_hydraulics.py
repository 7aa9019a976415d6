"""The simulated hydraulic layer (shield_ik_ros.hydraulics), without ROS."""

import math

import numpy as np
import pytest

from shield_ik_ros.hydraulics import Fault, FaultKind, HydraulicCylinders, HydraulicsError

K = 10.0            # position gain, 1/s
VMAX = 0.15         # physical speed, m/s
STEP = 0.005        # 200 Hz integration


def cylinders(n=3, initial=0.0, **kwargs):
    kwargs.setdefault('position_gain_per_s', K)
    kwargs.setdefault('max_speed_m_s', VMAX)
    kwargs.setdefault('max_step_s', STEP)
    return HydraulicCylinders(np.full(n, initial), **kwargs)


def run(sim, until_s, every_s=STEP):
    """Advance to ``until_s`` and return times, true strokes, true velocities and readings."""
    times, strokes, velocities, readings = [], [], [], []
    t = sim.time_s
    while t < until_s - 1e-12:
        t = min(until_s, t + every_s)
        sim.advance(t)
        times.append(sim.time_s)
        strokes.append(sim.strokes)
        velocities.append(sim.velocities)
        readings.append(sim.measure()[0])
    return np.array(times), np.array(strokes), np.array(velocities), np.array(readings)


def test_small_step_is_a_first_order_response_with_time_constant_one_over_gain():
    sim = cylinders()
    step = np.array([0.01, -0.005, 0.0])       # k * step < VMAX: no saturation
    assert sim.set_setpoint(step) is None
    times, x, u, _ = run(sim, 1.0)
    expected = step * (1.0 - np.exp(-K * times))[:, None]
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-12)
    # The velocity is the derivative of the stroke: central differences, whose truncation error
    # is h^2 / 6 |x'''| <= h^2 / 6 k^3 |step|.
    fd = (x[2:] - x[:-2]) / (times[2:] - times[:-2])[:, None]
    np.testing.assert_allclose(u[1:-1], fd, rtol=0, atol=1.01 * STEP ** 2 / 6 * K ** 3 * 0.01)
    # After one time constant 63.2 % of the step.
    i = int(round(1.0 / K / STEP)) - 1
    assert times[i] == pytest.approx(0.1)
    np.testing.assert_allclose(x[i], step * (1 - math.exp(-1)), atol=1e-12)


def test_integration_step_does_not_change_the_response():
    coarse, fine = cylinders(max_step_s=0.05), cylinders(max_step_s=0.001)
    for sim in (coarse, fine):
        sim.set_setpoint([0.01, 0.002, -0.004])
        sim.advance(0.5)
    np.testing.assert_allclose(coarse.strokes, fine.strokes, rtol=0, atol=1e-13)


def test_large_step_moves_at_the_physical_speed_then_settles():
    sim = cylinders(n=2)
    sim.set_setpoint([0.5, -0.2])
    times, x, u, _ = run(sim, 10.0)
    steps = np.diff(np.vstack([np.zeros(2), x]), axis=0)
    assert np.all(np.abs(steps) <= VMAX * STEP * (1 + 1e-12))
    assert np.all(np.abs(u) <= VMAX * (1 + 1e-12))
    # Saturated at first: exactly the speed limit, on both cylinders.
    np.testing.assert_allclose(x[:100], np.outer(times[:100], [VMAX, -VMAX]), rtol=1e-12)
    # Saturation ends at e = VMAX / K, then first order: no overshoot, converged.
    assert np.all(x[:, 0] <= 0.5 + 1e-15) and np.all(x[:, 1] >= -0.2 - 1e-15)
    np.testing.assert_allclose(x[-1], [0.5, -0.2], atol=1e-9)


def stream_ramp(sim, speed, feed_forward, until_s, period_s=0.01):
    """Setpoints of a ramp at 100 Hz (due at their own time); returns the tracking errors."""
    errors = []
    t = 0.0
    while t < until_s:
        velocities = np.full(sim.cylinder_count, speed) if feed_forward else None
        sim.set_setpoint(np.full(sim.cylinder_count, speed * t), velocities, due_s=t)
        t = round(t + period_s, 9)
        sim.advance(t)
        errors.append(speed * t - sim.strokes)
    return np.array(errors)


def test_ramp_is_tracked_with_feed_forward_and_lags_by_v_over_k_without():
    speed = 0.05
    with_ff = stream_ramp(cylinders(n=2), speed, True, 3.0)
    without = stream_ramp(cylinders(n=2), speed, False, 3.0)
    # With the velocity feed-forward the cylinder starts at the ramp and stays on it.
    assert np.max(np.abs(with_ff)) < 1e-12
    # Strokes only: a zero-order hold of each setpoint, tracked by the position loop alone,
    # settles at the steady-state lag v / k plus the hold's half period.
    assert without[-1] == pytest.approx(speed / K, rel=0.15)
    assert np.max(np.abs(without)) > 1e6 * np.max(np.abs(with_ff))


def test_setpoint_is_extrapolated_for_a_bounded_time_only():
    sim = cylinders(n=1, max_extrapolation_s=0.1)
    sim.set_setpoint([0.0], [0.05], due_s=0.0)
    sim.advance(0.05)
    assert sim.strokes[0] == pytest.approx(0.05 * 0.05, abs=1e-12)   # on the moving reference
    sim.advance(5.0)
    # The stream stopped: the reference stops 0.1 s after the due time, and so does the cylinder.
    assert sim.strokes[0] == pytest.approx(0.05 * 0.1, abs=1e-9)
    assert abs(sim.velocities[0]) < 1e-9


def test_a_refused_setpoint_keeps_the_old_one():
    sim = cylinders()
    assert sim.set_setpoint([0.01, 0.01, 0.01]) is None
    assert sim.set_setpoint([0.1, 0.1]) == '2 positions for 3 cylinders'
    assert sim.set_setpoint([0.1, math.nan, 0.1]) == 'non-finite positions'
    assert sim.set_setpoint([0.1] * 3, [0.0, math.inf, 0.0]) == 'non-finite velocities'
    sim.advance(2.0)
    np.testing.assert_allclose(sim.strokes, 0.01, atol=1e-10)


def test_bias_fault_offsets_only_that_sensor_from_its_start():
    sim = cylinders(fault=Fault(FaultKind.BIAS, cylinder=1, value=0.003, start_s=0.5))
    sim.set_setpoint([0.01, 0.01, 0.01])
    times, x, _, readings = run(sim, 1.0)
    offset = readings - x
    before, after = times < 0.5 - 1e-9, times >= 0.5 - 1e-9
    assert np.all(offset[before] == 0.0)
    np.testing.assert_allclose(offset[after], [[0.0, 0.003, 0.0]] * int(after.sum()), atol=1e-15)
    # The bias is in the sensor, not the cylinder: every true stroke follows the same response.
    np.testing.assert_allclose(x[:, 1], x[:, 0], atol=0)


def test_stuck_sensor_freezes_its_reading_while_the_cylinder_moves():
    sim = cylinders(fault=Fault(FaultKind.STUCK, cylinder=2, start_s=0.1))
    sim.set_setpoint([0.01, 0.01, 0.01])
    times, x, _, readings = run(sim, 1.0)
    after = times >= 0.1 - 1e-9
    frozen = 0.01 * (1 - math.exp(-K * 0.1))
    np.testing.assert_allclose(readings[after, 2], frozen, atol=1e-15)
    assert sim.measure()[1][2] == 0.0
    np.testing.assert_allclose(x[:, 2], x[:, 0], atol=0)
    assert x[-1, 2] > 0.0099


def test_lag_fault_divides_that_cylinders_gain():
    sim = cylinders(fault=Fault(FaultKind.LAG, cylinder=0, value=4.0, start_s=0.0))
    sim.set_setpoint([0.01, 0.01, 0.01])
    times, x, _, _ = run(sim, 1.0)
    np.testing.assert_allclose(x[:, 0], 0.01 * (1 - np.exp(-K / 4.0 * times)), atol=1e-12)
    np.testing.assert_allclose(x[:, 1], 0.01 * (1 - np.exp(-K * times)), atol=1e-12)


def test_stall_fault_stops_that_cylinder_only():
    sim = cylinders(fault=Fault(FaultKind.STALL, cylinder=1, start_s=0.2))
    sim.set_setpoint([0.05, 0.05, 0.05])
    times, x, u, readings = run(sim, 3.0)
    after = times >= 0.2 - 1e-9
    first = int(np.argmax(after))
    stalled_at = x[first, 1]                  # the stroke at the fault's start
    assert 0.0 < x[first - 1, 1] < stalled_at < 0.05
    np.testing.assert_allclose(x[after, 1], stalled_at, atol=0)
    assert np.all(u[after, 1] == 0.0)
    np.testing.assert_allclose(readings[after, 1], stalled_at, atol=0)
    np.testing.assert_allclose(x[-1, [0, 2]], 0.05, atol=1e-9)
    assert sim.fault_active


def test_noise_is_gaussian_with_the_given_deviation_and_reproducible():
    a = cylinders(n=27, noise_m=1e-4, seed=7)
    b = cylinders(n=27, noise_m=1e-4, seed=7)
    ra = np.array([a.measure()[0] for _ in range(400)])
    rb = np.array([b.measure()[0] for _ in range(400)])
    np.testing.assert_array_equal(ra, rb)
    assert abs(ra.mean()) < 1e-5                       # 10,800 draws: sigma/sqrt(N) ~ 1e-6
    assert ra.std() == pytest.approx(1e-4, rel=0.05)
    c = cylinders(n=27, noise_m=1e-4, seed=8)
    assert not np.array_equal(c.measure()[0], ra[0])
    assert np.all(a.strokes == 0.0)                    # noise is in the readings only


@pytest.mark.parametrize('kwargs, parameter', [
    ({'position_gain_per_s': 0.0}, 'position_gain_per_s'),
    ({'position_gain_per_s': math.inf}, 'position_gain_per_s'),
    ({'max_speed_m_s': -1.0}, 'max_speed_m_s'),
    ({'max_speed_m_s': math.nan}, 'max_speed_m_s'),
    ({'noise_m': -1e-3}, 'noise_m'),
    ({'max_extrapolation_s': -0.1}, 'max_extrapolation_s'),
    ({'fault': Fault(FaultKind.STALL, cylinder=3)}, 'fault_cylinder'),
    ({'fault': Fault(FaultKind.BIAS, cylinder=-1)}, 'fault_cylinder'),
    ({'fault': Fault(FaultKind.LAG, cylinder=0, value=0.5)}, 'fault_value'),
    ({'fault': Fault(FaultKind.BIAS, cylinder=0, value=math.nan)}, 'fault_value'),
    ({'fault': Fault(FaultKind.STUCK, cylinder=0, start_s=-1.0)}, 'fault_start_s'),
])
def test_bad_settings_name_the_parameter(kwargs, parameter):
    with pytest.raises(HydraulicsError) as info:
        cylinders(**kwargs)
    assert info.value.parameter == parameter
    assert str(info.value).startswith(f'{parameter} = ')


def test_infinite_speed_means_no_saturation():
    sim = cylinders(n=1, max_speed_m_s=math.inf)
    sim.set_setpoint([1.0])
    sim.advance(0.1)
    assert sim.strokes[0] == pytest.approx(1 - math.exp(-1), abs=1e-12)


def test_bad_initial_strokes_are_refused():
    for initial in ([], [0.0, math.nan]):
        with pytest.raises(HydraulicsError, match='initial_strokes_m'):
            HydraulicCylinders(initial)
