"""Parameters over the node's services: a rate change on the tick grid, refusals from rclpy and
from the node with their reasons (the old value kept), the declared ranges.

What each accepted change does to the stream, and every refusal reason, is tested on the
controller without DDS (src/shield_ik_ros/test/test_controller.py, test_settings.py).
"""

import numpy as np
from rcl_interfaces.srv import DescribeParameters
from rclpy.parameter import Parameter

from node_harness import (call_service, get_parameter, pose_msg, set_parameters, stamp_ns,
                          TIMEOUT_S, values)

IDENTITY = (0.0, 0.0, 0.0, 1.0)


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
    """One refusal from each source: the node's own check, rclpy's read-only flag, type check
    and descriptor range, and the node's strict bound where rclpy's range check lets 1e-6
    relative through. Every reason the node gives: test_settings.py."""
    proc, probe = launch({'diagnostics_period_s': 0.2})
    cases = [
        (Parameter('rate_hz', value=5000.0), '5000'),
        (Parameter('twist_frame', value='body'), "'body'"),
        (Parameter('geometry.cylinder_count', value=30), 'read-only'),
        (Parameter('rate_hz', value='fast'), 'type'),
        (Parameter('limits.max_speed_m_s', value=0.0), 'out of range Min: 0.0001'),
        (Parameter('limits.max_speed_m_s', value=10.000001), '[0.0001, 10]'),
        (Parameter('rate_hz', value=2000.0000001), '2000'),
    ]
    before = {p.name: get_parameter(probe, p.name) for p, _ in cases}
    for parameter, needle in cases:
        result = set_parameters(probe, [parameter])[0]
        assert not result.successful, parameter.name
        assert needle in result.reason, (parameter.name, result.reason)
    for name, value in before.items():
        assert get_parameter(probe, name) == value, name


def test_numeric_parameters_are_declared_with_ranges(launch):
    proc, probe = launch({'diagnostics_period_s': 0.5})
    names = ['rate_hz', 'limits.max_speed_m_s', 'geometry.ring_radius_m',
             'geometry.cylinder_count']
    descriptors = call_service(probe, DescribeParameters, 'describe_parameters',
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
