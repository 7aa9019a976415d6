"""Run-time parameter changes are applied, or refused with a reason and the old value kept."""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist
import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.parameter import Parameter

from node_harness import (arrays, pose_msg, setpoint_time_ns, standstill_from, stamp_ns,
                          stream_faults, TIMEOUT_S, values, vector_msg)

IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _call(probe, srv_type, name, request):
    client = probe.node.create_client(srv_type, f'{probe.fqn}/{name}')
    try:
        assert probe.spin_until(lambda: client.service_is_ready()), f'no {name} service'
        future = client.call_async(request)
        assert probe.spin_until(future.done), f'{name} did not answer'
        return future.result()
    finally:
        probe.node.destroy_client(client)


def set_parameters(probe, parameters):
    """Call the node's set_parameters service; returns the list of SetParametersResult."""
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in parameters])
    return _call(probe, SetParameters, 'set_parameters', request).results


def get_parameter(probe, name):
    """The node's current value of ``name``."""
    response = _call(probe, GetParameters, 'get_parameters', GetParameters.Request(names=[name]))
    return Parameter.from_parameter_msg(ParameterMsg(name=name, value=response.values[0])).value


def stamp_steps(probe, seconds):
    """The differences (ns) between consecutive stamps over ``seconds`` of stamps."""
    msgs = probe.spin_for_messages(probe.setpoints, 1)
    start = len(probe.setpoints)
    t0 = stamp_ns(msgs[0])
    assert probe.spin_until(lambda: stamp_ns(probe.setpoints[-1]) - t0 >= seconds * 1e9,
                            timeout=seconds * 4 + TIMEOUT_S)
    return np.diff([stamp_ns(m) for m in probe.setpoints[start - 1:]])


def start_tracking(probe, position):
    msg = pose_msg(position, IDENTITY, probe.now_ns())
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(msg))


def test_ticks_follow_the_rate_and_a_rate_change_at_run_time(launch):
    """The stamps are on the rate's grid: consecutive ones exactly one period apart, every
    difference a whole number of periods, and after a change the new period's. A loaded
    machine may miss ticks (gaps in the grid, counted by the node); the rate achieved is the
    benchmark's (bench/bench_node.py)."""
    from shield_ik_core import default_machine
    proc, probe = launch({'input_timeout_s': 60.0, 'diagnostics_period_s': 0.5})
    start_tracking(probe, default_machine().retracted_position() + [0.5, 0.0, 0.0])
    steps = stamp_steps(probe, 3.0)
    assert steps.min() == 10_000_000 and np.all(steps % 10_000_000 == 0), set(steps)
    # An integer for a double parameter is taken at run time, as at start-up.
    probe.expect_rate(250.0)     # before the call: its answer is awaited while spinning
    result = set_parameters(probe, [Parameter('rate_hz', value=250)])
    assert result[0].successful, result[0].reason
    assert get_parameter(probe, 'rate_hz') == 250.0
    assert isinstance(get_parameter(probe, 'rate_hz'), float)
    # Past the change (its one re-anchored difference), then only the new grid.
    probe.spin_for_messages(probe.setpoints, 50)
    steps = stamp_steps(probe, 3.0)
    assert steps.min() == 4_000_000 and np.all(steps % 4_000_000 == 0), set(steps)
    # The node's own report names the new rate.
    status = probe.wait_for_status('timing', lambda s: values(s).get('rate_hz') == '250')
    assert status is not None, probe.latest_status('timing')


def test_invalid_changes_are_refused_with_reason_and_old_value_kept(launch):
    proc, probe = launch({'diagnostics_period_s': 0.2})
    cases = [
        (Parameter('rate_hz', value=5000.0), '5000'),
        (Parameter('rate_hz', value=0.0), 'rate_hz'),
        (Parameter('twist_frame', value='body'), "'body'"),
        (Parameter('unreachable_policy', value='ignore'), "'ignore'"),
        (Parameter('input_timeout_s', value=-1.0), 'input_timeout_s'),
        (Parameter('ring_frame_id', value=''), 'ring_frame_id'),
        (Parameter('limits.max_speed_m_s', value=-0.5), 'limits.max_speed_m_s'),
        (Parameter('limits.max_sway_angle_deg', value=95.0), 'limits.max_sway_angle_deg'),
        (Parameter('limits.max_condition_number', value=0.5), 'limits.max_condition_number'),
        (Parameter('limits.max_speed_m_s', value=150.0), 'limits.max_speed_m_s out of range'),
        (Parameter('geometry.cylinder_count', value=30), 'read-only'),
        (Parameter('limits.stroke_max_m', value=3.0), 'read-only'),
        (Parameter('rate_hz', value='fast'), 'type'),
        # Limits that would freeze the machine (below the descriptor's range, which rclpy
        # refuses), and values just beyond a documented bound (rclpy's own range check lets
        # 1e-6 relative through; the node's check is strict).
        (Parameter('limits.max_speed_m_s', value=5e-324), 'out of range Min: 0.0001'),
        (Parameter('limits.max_speed_m_s', value=0.0), 'out of range Min: 0.0001'),
        (Parameter('limits.max_accel_m_s2', value=0.0), 'out of range Min: 0.0001'),
        (Parameter('limits.max_accel_m_s2', value=1e-6), 'out of range Min: 0.0001'),
        (Parameter('limits.max_speed_m_s', value=10.000001), '[0.0001, 10]'),
        (Parameter('rate_hz', value=2000.0000001), '2000'),
        (Parameter('ring_frame_id', value=' '), 'frame name'),
        (Parameter('ring_frame_id', value='ring\x07'), 'frame name'),
        (Parameter('ring_frame_id', value='r' * 100_000), '100000 characters'),
    ]
    before = {p.name: get_parameter(probe, p.name) for p, _ in cases}
    for parameter, needle in cases:
        result = set_parameters(probe, [parameter])[0]
        assert not result.successful, parameter.name
        assert needle in result.reason, (parameter.name, result.reason)
    for name, value in before.items():
        assert get_parameter(probe, name) == value, name


def test_limit_change_rebuilds_the_machine(launch):
    from shield_ik_core import default_machine, extrapolate, solve, Target
    machine = default_machine()
    # One pose extrapolated with its twist (no republishing): a long timeout and horizon.
    proc, probe = launch({'diagnostics_period_s': 0.1, 'input_timeout_s': 60.0,
                          'max_extrapolation_s': 60.0})
    position = machine.retracted_position() + [0.5, 0.0, 0.0]
    stamp = probe.now_ns()
    msg = pose_msg(position, IDENTITY, stamp)
    speed = 0.02
    target = Target(position, np.eye(3), np.array([speed, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                    np.zeros(3))

    def publish():
        probe.twist_pub.publish(vector_msg(Twist, (speed, 0.0, 0.0), (0.0, 0.0, 0.0)))
        probe.pose_pub.publish(msg)

    def exact(m):
        sol = solve(machine, extrapolate(target, (setpoint_time_ns(m) - stamp) * 1e-9))
        strokes, velocities, _ = arrays(m)
        return np.allclose(strokes, sol.strokes, rtol=0, atol=1e-9) and \
            np.allclose(velocities, sol.velocities, rtol=0, atol=1e-9)
    # Tracking (after the start transition), at about 0.02 m/s.
    assert probe.spin_until(lambda: probe.setpoints and exact(probe.setpoints[-1])
                            and values(probe.latest_status('feasibility'))['state'] == 'tracking',
                            every=publish)
    assert np.all(arrays(probe.setpoints[-1])[1] > 0.9 * speed)
    before = len(probe.setpoints)
    # 0.02 m/s is within the default 0.1 m/s; a 0.01 m/s limit makes it infeasible.
    result = set_parameters(probe, [Parameter('limits.max_speed_m_s', value=0.01)])
    assert result[0].successful, result[0].reason
    status = probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.ERROR)
    assert status and 'speed' in values(status)['limits at fault']
    # A controlled stop, then a held standstill.
    assert probe.spin_until(lambda: (k := standstill_from(probe.setpoints[before:])) is not None
                            and len(probe.setpoints) - before - k >= 5)
    # The stream rules, before and after the change (the pair across it is not checked: the
    # node brings the velocities within the new limit at once).
    stopped = probe.setpoints[before:]
    first_slow = next(i for i, m in enumerate(stopped) if np.all(np.abs(arrays(m)[1]) <= 0.01))
    slow = default_machine_with_speed(machine, 0.01)
    assert not stream_faults(probe.setpoints[:before + first_slow], machine)
    assert not stream_faults(stopped[first_slow:], slow)
    # 0 (the core's "no limit") is refused, the stream needs a finite one: 0.01 stays.
    result = set_parameters(probe, [Parameter('limits.max_speed_m_s', value=0.0)])
    assert not result[0].successful and 'out of range' in result[0].reason, result[0].reason
    assert get_parameter(probe, 'limits.max_speed_m_s') == 0.01
    # A higher limit: the target is feasible again; the stream catches up with it (a limited
    # transition) and tracks it exactly, velocities back.
    result = set_parameters(probe, [Parameter('limits.max_speed_m_s', value=0.2)])
    assert result[0].successful, result[0].reason
    since = probe.wait_for_tracking(every=publish)
    assert since, 'the node never reported tracking'
    assert probe.spin_until(lambda: sum(stamp_ns(m) > since for m in probe.setpoints) >= 5)
    again = [m for m in probe.setpoints if stamp_ns(m) > since]
    assert all(exact(m) for m in again)
    assert np.all(arrays(again[-1])[1] > 0.9 * speed)
    fast = default_machine_with_speed(machine, 0.2)
    assert not stream_faults(probe.setpoints[before + first_slow:], fast)


def default_machine_with_speed(machine, max_speed):
    """``machine`` with another stroke speed limit (m/s)."""
    import dataclasses
    return dataclasses.replace(machine, max_speed=max_speed)


def test_numeric_parameters_are_declared_with_ranges(launch):
    proc, probe = launch({'diagnostics_period_s': 0.5})
    names = ['rate_hz', 'limits.max_speed_m_s', 'geometry.ring_radius_m',
             'geometry.cylinder_count']
    descriptors = _call(probe, DescribeParameters, 'describe_parameters',
                        DescribeParameters.Request(names=names)).descriptors
    by_name = {d.name: d for d in descriptors}
    rate = by_name['rate_hz'].floating_point_range[0]
    assert (rate.from_value, rate.to_value) == (1.0, 2000.0)
    speed = by_name['limits.max_speed_m_s'].floating_point_range[0]
    assert (speed.from_value, speed.to_value) == (1e-4, 10.0)
    assert by_name['geometry.ring_radius_m'].read_only
    assert by_name['geometry.ring_radius_m'].floating_point_range[0].to_value == 100.0
    count = by_name['geometry.cylinder_count'].integer_range[0]
    assert (count.from_value, count.to_value) == (3, 1000)
    assert all(d.description for d in descriptors)
