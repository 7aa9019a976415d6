"""Every file in msg_examples/ fills its message type field by field; typos are caught."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from shield_ik_core import default_machine, solve
import yaml

from shield_ik_ros.msg_yaml import fill_message, message_class, message_to_dict, \
    MessageFieldError

EXAMPLES = Path(__file__).resolve().parents[3] / 'msg_examples'
#: File name -> message type; every example must be listed (and every listed one exist).
TYPES = {
    'target_pose_resting.yaml': 'geometry_msgs/msg/PoseStamped',
    'target_pose_mid_advance.yaml': 'geometry_msgs/msg/PoseStamped',
    'target_pose_unreachable.yaml': 'geometry_msgs/msg/PoseStamped',
    'target_twist.yaml': 'geometry_msgs/msg/Twist',
    'target_accel.yaml': 'geometry_msgs/msg/Accel',
    'recorded_joint_trajectory.yaml': 'trajectory_msgs/msg/JointTrajectory',
    'recorded_joint_state.yaml': 'sensor_msgs/msg/JointState',
    'recorded_diagnostic_array.yaml': 'diagnostic_msgs/msg/DiagnosticArray',
}
NOW = (1_797_000_000, 123)


def load(name):
    return yaml.safe_load((EXAMPLES / name).read_text(encoding='utf-8'))


def resolve_now(data):
    """The example with ``now`` stamps replaced as fill_message does."""
    if data == 'now':
        return {'sec': NOW[0], 'nanosec': NOW[1]}
    if isinstance(data, dict):
        return {k: resolve_now(v) for k, v in data.items()}
    if isinstance(data, list):
        return [resolve_now(v) for v in data]
    return data


def assert_same(expected, actual, path=''):
    """Every field given in the example has that value in the filled message."""
    if isinstance(expected, dict):
        for key, value in expected.items():
            assert key in actual, f'{path}.{key} lost'
            assert_same(value, actual[key], f'{path}.{key}')
    elif isinstance(expected, list):
        assert len(expected) == len(actual), path
        for i, (e, a) in enumerate(zip(expected, actual)):
            assert_same(e, a, f'{path}[{i}]')
    elif isinstance(expected, float):
        assert math.isclose(expected, actual, rel_tol=0, abs_tol=0) or expected == actual, path
    else:
        assert expected == actual, path


def test_the_examples_directory_holds_exactly_the_listed_files():
    present = {p.name for p in EXAMPLES.glob('*.yaml')}
    assert present == set(TYPES)


@pytest.mark.parametrize('name', sorted(TYPES))
def test_example_fills_its_message_type_field_by_field(name):
    data = load(name)
    msg = fill_message(message_class(TYPES[name])(), data, now=NOW)
    assert_same(resolve_now(data), message_to_dict(msg))


@pytest.mark.parametrize('name, path, typo', [
    ('target_pose_resting.yaml', ('pose',), 'orientaton'),
    ('target_pose_resting.yaml', ('header',), 'frameid'),
    ('target_twist.yaml', (), 'angualr'),
    ('recorded_joint_trajectory.yaml', ('points', 0), 'positons'),
    ('recorded_diagnostic_array.yaml', ('status', 0), 'hardware'),
])
def test_misspelled_field_is_rejected_naming_it(name, path, typo):
    data = copy.deepcopy(load(name))
    node = data
    for key in path:
        node = node[key]
    first = next(iter(node))
    node[typo] = node.pop(first)
    with pytest.raises(MessageFieldError, match=typo):
        fill_message(message_class(TYPES[name])(), data, now=NOW)


def test_value_of_the_wrong_kind_is_rejected():
    data = load('target_twist.yaml')
    data['linear'] = [1.0, 2.0, 3.0]
    with pytest.raises(MessageFieldError, match='linear'):
        fill_message(message_class(TYPES['target_twist.yaml'])(), data)


def _pose(name):
    msg = fill_message(message_class(TYPES[name])(), load(name), now=NOW)
    p, q = msg.pose.position, msg.pose.orientation
    return (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), msg.header.frame_id


@pytest.mark.parametrize('name, reachable', [('target_pose_resting.yaml', True),
                                             ('target_pose_mid_advance.yaml', True),
                                             ('target_pose_unreachable.yaml', False)])
def test_example_poses_are_in_the_ring_frame_and_reachable_as_named(name, reachable):
    position, quaternion, frame_id = _pose(name)
    assert frame_id == 'ring'
    assert bool(solve(default_machine(), position, quaternion).feasible) is reachable


def test_recorded_outputs_are_consistent_setpoints():
    machine = default_machine()
    setpoints = load('recorded_joint_trajectory.yaml')
    state = load('recorded_joint_state.yaml')
    assert setpoints['joint_names'] == machine.cylinder_names == state['name']
    point = setpoints['points'][0]
    strokes = np.array(point['positions'])
    assert np.all((strokes >= machine.stroke_min) & (strokes <= machine.stroke_max))
    assert np.any(np.array(point['velocities']) != 0.0)
    assert state['header']['stamp'] == setpoints['header']['stamp']
    assert state['position'] == point['positions']
    names = [s['name'] for s in load('recorded_diagnostic_array.yaml')['status']]
    assert names == ['shield_ik_node: inputs', 'shield_ik_node: feasibility',
                     'shield_ik_node: timing']
