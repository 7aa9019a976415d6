"""The final output guard: nothing non-finite or outside a limit is ever published."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
import rclpy
from rclpy.context import Context
from shield_ik_core import solve, Target

from shield_ik_ros.node import HOLD_GUARD, SCALED, ShieldIkNode, TRACKING


@pytest.fixture
def node():
    context = Context()
    rclpy.init(context=context)
    node = ShieldIkNode(context=context, namespace='guard_test')
    sent = []
    node._send = lambda tick_ns: sent.append((node._positions_view.copy(),
                                              node._velocities_view.copy(),
                                              node._accelerations_view.copy()))
    node.sent = sent
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def valid(node):
    n = node._n
    return np.full(n, 0.5), np.full(n, 0.01), np.full(n, 0.001)


def test_valid_setpoints_pass_the_guard(node):
    node._publish(1, *valid(node), TRACKING)
    assert node._state == TRACKING
    np.testing.assert_array_equal(node.sent[-1][0], valid(node)[0])


@pytest.mark.parametrize('field, index, value', [
    (0, 3, math.nan), (1, 0, math.inf), (2, 26, -math.inf),
    (0, 5, 2.15 + 2e-9), (0, 5, -2e-9),          # beyond the stroke range and its 1 nm tolerance
    (1, 7, 0.1 + 1e-9), (1, 7, -0.1000001),      # default max_speed_m_s 0.1 (tolerance 1e-10)
    (2, 9, 0.0200001),                           # default max_accel_m_s2 0.02
])
def test_bad_value_is_never_published_and_the_last_valid_strokes_are_held(
        node, field, index, value):
    node._publish(1, *valid(node), TRACKING)
    bad = [a.copy() for a in valid(node)]
    bad[field][index] = value
    node._publish(2, *bad, TRACKING)
    assert node._state == HOLD_GUARD
    strokes, velocities, accelerations = node.sent[-1]
    np.testing.assert_array_equal(strokes, valid(node)[0])
    assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)


def test_values_within_the_rounding_tolerance_of_a_limit_are_published_on_the_limit(node):
    strokes, velocities, accelerations = valid(node)
    strokes[0], strokes[1] = -0.5e-9, 2.15 + 0.5e-9
    velocities[2], accelerations[3] = -0.1 * (1 + 5e-10), 0.02 * (1 + 5e-10)
    node._publish(1, strokes, velocities, accelerations, TRACKING)
    assert node._state == TRACKING
    sent_strokes, sent_velocities, sent_accelerations = node.sent[-1]
    assert sent_strokes[0] == 0.0 and sent_strokes[1] == 2.15
    assert sent_velocities[2] == -0.1 and sent_accelerations[3] == 0.02
    np.testing.assert_array_equal(sent_strokes[2:], strokes[2:])


def test_nothing_is_published_when_no_valid_setpoint_was_ever_published(node):
    strokes = valid(node)[0]
    strokes[0] = math.nan
    node._publish(1, strokes, *valid(node)[1:], TRACKING)
    assert node._state == HOLD_GUARD and node.sent == []


def test_guard_hold_is_reported_with_its_own_reason_in_diagnostics(node):
    statuses = []
    node._pub_diagnostics = type('P', (), {'publish': lambda self, msg: statuses.append(msg)})()
    node._publish(1, *valid(node), TRACKING)
    bad = [a.copy() for a in valid(node)]
    bad[1][6] = math.nan
    node._publish(2, *bad, TRACKING)
    assert node._state == HOLD_GUARD
    node.on_diagnostics_timer()
    feasibility = [s for s in statuses[-1].status if s.name.endswith('feasibility')][0]
    assert feasibility.level == DiagnosticStatus.ERROR
    assert 'output guard refused cylinder 7 velocity nan' in feasibility.message
    assert {kv.key: kv.value for kv in feasibility.values}['output guard'] == \
        'output guard refused cylinder 7 velocity nan'


def test_scale_speed_moves_the_strokes_no_faster_than_the_speed_limit(node):
    machine = node._machine
    start = machine.retracted_position() + [0.5, 0.0, 0.0]
    node._publish(1, solve(machine, start, np.eye(3)).strokes, np.zeros(node._n),
                  np.zeros(node._n), TRACKING)
    held = node.sent[-1][0].copy()
    # The target is 50 mm ahead and moving at 0.3 m/s, three times the 0.1 m/s limit.
    ahead = start + [0.05, 0.0, 0.0]
    target = Target(ahead, np.eye(3), np.array([0.3, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                    np.zeros(3))
    sol = solve(machine, ahead, np.eye(3), velocity=target.velocity)
    assert not sol.feasible
    node._scaled(2, target, sol)
    assert node._state == SCALED
    strokes, velocities, _ = node.sent[-1]
    period_s = node._timer_period_ns * 1e-9
    # One tick of the speed limit, along the straight line toward the target's strokes.
    np.testing.assert_allclose(strokes - held, np.full(node._n, 0.1 * period_s), rtol=1e-6)
    assert np.max(np.abs(velocities)) <= 0.1
    assert np.all(strokes < sol.strokes)
