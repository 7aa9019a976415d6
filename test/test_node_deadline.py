"""The 'deadline' tick mode: same setpoints, grid stamps, parameters and clean stops as 'timer'.

It is the default, so the whole process-level suite runs in it (``SHIELD_IK_TICK_MODE=timer``
runs it with the timer tick instead). These tests pin the mode down.
"""

import signal

from geometry_msgs.msg import Twist
import numpy as np
import pytest
from rclpy.parameter import Parameter
from shield_ik_core import default_machine, extrapolate, solve, Target

from node_harness import (arrays, pose_msg, set_parameters, setpoint_time_ns, stamp_ns,
                          stream_faults, values, vector_msg)

MACHINE = default_machine()
POSITION = MACHINE.retracted_position() + np.array([0.5, 0.0, 0.0])
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def test_deadline_tick_publishes_the_exact_extrapolated_solution(launch):
    proc, probe = launch({'tick_mode': 'deadline', 'rate_hz': 500.0, 'input_timeout_s': 60.0,
                          'max_extrapolation_s': 60.0})
    stamp = probe.now_ns()
    v = np.array([0.02, 0.0, 0.0])

    def publish():
        probe.twist_pub.publish(vector_msg(Twist, v, (0.0, 0.0, 0.0)))
        probe.pose_pub.publish(pose_msg(POSITION, IDENTITY, stamp))
    assert probe.spin_until(lambda: probe.setpoints and np.any(arrays(probe.setpoints[-1])[1]),
                            every=publish)
    # From rest to the moving target (a limited transition), then exact: every setpoint
    # stamped after the first tracking report.
    since = probe.wait_for_tracking(every=publish)
    assert since, 'the node never reported tracking'
    assert probe.spin_until(lambda: sum(stamp_ns(m) > since for m in probe.setpoints) >= 10)
    target = Target(POSITION, np.eye(3), v, np.zeros(3), np.zeros(3), np.zeros(3))
    for msg in [m for m in probe.setpoints if stamp_ns(m) > since]:
        x = extrapolate(target, (setpoint_time_ns(msg) - stamp) * 1e-9)
        expected = solve(MACHINE, x.position, x.rotation, velocity=x.velocity)
        np.testing.assert_allclose(arrays(msg)[0], expected.strokes, atol=1e-9)
        np.testing.assert_allclose(arrays(msg)[1], expected.velocities, atol=1e-12)
    assert not stream_faults(probe.setpoints, MACHINE)
    status = probe.wait_for_status('feasibility', lambda s: True)
    assert values(status)['state'] == 'tracking'
    assert 'deadline tick' in proc.output()


def test_deadline_tick_applies_a_rate_change_on_a_new_grid(launch):
    proc, probe = launch({'tick_mode': 'deadline', 'input_timeout_s': 60.0,
                          'diagnostics_period_s': 0.2})
    msg = pose_msg(POSITION, IDENTITY, probe.now_ns())
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(msg))
    probe.expect_rate(400.0)
    result = set_parameters(probe, [Parameter('rate_hz', value=400.0)])
    assert result[0].successful, result[0].reason
    probe.spin_for_messages(probe.setpoints, 40)
    gaps = np.diff([stamp_ns(m) for m in probe.spin_for_messages(probe.setpoints, 200)])
    assert gaps.min() == 2_500_000 and np.all(gaps % 2_500_000 == 0)
    status = probe.wait_for_status('timing', lambda s: values(s)['rate_hz'] == '400')
    assert status is not None


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_deadline_tick_stops_cleanly_on_a_signal(launch, sig):
    proc, probe = launch({'tick_mode': 'deadline', 'rate_hz': 1000.0,
                          'realtime_priority': 10, 'lock_memory': True})
    # Freshly stamped each time: a pose stamped once ages past input_timeout_s (0.5 s) while a
    # loaded machine takes its time to deliver the first one, and is then refused for ever.
    assert probe.spin_until(lambda: len(probe.setpoints) > 100, every=lambda: probe.pose_pub
                            .publish(pose_msg(POSITION, IDENTITY, probe.now_ns())))
    # By itself, with status 0, through its stop flag (Process.stop kills it after TIMEOUT_S:
    # status -9). How long it takes is bench/bench_node.py's (stop after SIGINT).
    rc, _ = proc.stop(sig)
    assert rc == 0, (rc, proc.output())
    assert 'stopping' in proc.output() and 'Traceback' not in proc.output()
