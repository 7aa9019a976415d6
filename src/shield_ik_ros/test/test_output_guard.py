"""The final output guard: nothing non-finite or outside a limit is ever published."""

import math

import numpy as np
import pytest
import rclpy
from rclpy.context import Context

from shield_ik_ros.node import HOLD_GUARD, ShieldIkNode, TRACKING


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
