"""The MCAP bag format of record_bag (shield_ik_ros.bag), without DDS.

Every topic type record_bag records is written as rclpy serializes it and read back with
mcap-ros2-support's decoder, which parses our schema text: the decoded message must equal the
original field by field, so the schema (the .msg definitions and their dependencies) is right.
"""

import array
import math

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped, TransformStamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import Marker
import yaml

from shield_ik_ros import bag
from shield_ik_ros.record_bag import _message_class, TOPICS


def _fill(msg, seed):
    """Set every field of a message to a value derived from ``seed`` (recursively)."""
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        seed += 1
        if hasattr(value, 'get_fields_and_field_types'):
            _fill(value, seed * 7)
        elif kind == 'double':                  # all 53 bits: a float32 would show
            setattr(msg, name, seed * 0.125 + 1.0 / 3.0)
        elif kind == 'float':                   # exact in float32
            setattr(msg, name, seed * 0.125)
        elif kind in ('int32', 'uint32', 'int8', 'uint8', 'int16', 'uint16', 'int64', 'uint64',
                      'octet', 'byte'):
            setattr(msg, name, seed % 100 if kind != 'octet' else bytes([seed % 100]))
        elif kind == 'string':
            setattr(msg, name, f'{name}_{seed}')
        elif kind == 'boolean':
            setattr(msg, name, bool(seed % 2))
        elif kind.startswith('sequence<double') or kind.startswith('double['):
            n = len(value) if kind.startswith('double[') else 3
            setattr(msg, name, [seed + 0.5 * k for k in range(n)])
        elif kind == 'sequence<string>':
            setattr(msg, name, [f'{name}_{k}' for k in range(3)])
    return msg


def _same(original, decoded, path='msg'):
    """Field-by-field equality of an rclpy message and a decoded one; the differences."""
    out = []
    for name in original.get_fields_and_field_types():
        a, b = getattr(original, name), getattr(decoded, name)
        where = f'{path}.{name}'
        if hasattr(a, 'get_fields_and_field_types'):
            out += _same(a, b, where)
        elif isinstance(a, (list, tuple, array.array, np.ndarray)) and len(a) and \
                hasattr(a[0], 'get_fields_and_field_types'):
            if len(a) != len(b):
                out.append(f'{where}: {len(a)} vs {len(b)} items')
            for k, (x, y) in enumerate(zip(a, b)):
                out += _same(x, y, f'{where}[{k}]')
        elif isinstance(a, (list, tuple, array.array, np.ndarray)):
            if list(a) != list(b):
                out.append(f'{where}: {list(a)[:4]} vs {list(b)[:4]}')
        elif isinstance(a, bytes):
            if a != (b if isinstance(b, bytes) else bytes([b])):
                out.append(f'{where}: {a!r} vs {b!r}')
        elif a != b:
            out.append(f'{where}: {a!r} vs {b!r}')
    return out


def _examples():
    """A populated message of each recorded type, nested sequences included."""
    out = {}
    for topic, (type_name, _, _) in TOPICS.items():
        out[topic] = _fill(_message_class(type_name)(), len(topic))
    trajectory = out['cylinder_setpoints']
    trajectory.joint_names = ['cylinder_01', 'cylinder_02']
    trajectory.points = [JointTrajectoryPoint(positions=[0.5, 0.25], velocities=[0.1, -0.2],
                                              accelerations=[0.0, 1e-3],
                                              time_from_start=Duration(sec=0, nanosec=30))]
    out['/diagnostics'].status = [DiagnosticStatus(
        level=b'\x01', name='shield_ik_node: ring build', message='pushing', hardware_id='x',
        values=[KeyValue(key='ring', value='3'), KeyValue(key='phase', value='pushing')])]
    marker = _fill(Marker(), 5)
    marker.points = [Point(x=1.0, y=2.0, z=3.0), Point(x=-1.0, y=0.5, z=math.pi)]
    out['machine_markers'].markers = [marker, _fill(Marker(), 9)]
    return out


def test_every_recorded_type_reads_back_equal_with_the_ros2_decoder(tmp_path):
    path = tmp_path / 'all.mcap'
    messages = _examples()
    with bag.BagWriter(path) as writer:
        for topic, msg in messages.items():
            writer.add_topic(f'/ns/{topic.lstrip("/")}', TOPICS[topic][0])
            for k in range(3 if topic == 'joint_states' else 1):
                writer.write(f'/ns/{topic.lstrip("/")}', serialize_message(msg), 1000 + k)
    seen = {}
    for topic, type_name, log_time, decoded in bag.read_bag(path):
        name = topic.split('/ns/', 1)[1]
        key = name if name in messages else '/' + name
        assert type_name == TOPICS[key][0]
        assert not _same(messages[key], decoded), (key, _same(messages[key], decoded)[:5])
        seen[key] = seen.get(key, 0) + 1
    assert seen == {k: (3 if k == 'joint_states' else 1) for k in messages}
    info = bag.summary(path)
    assert info['/ns/joint_states'] == ('sensor_msgs/msg/JointState', 3)
    assert set(info) == {f'/ns/{k.lstrip("/")}' for k in messages}


def test_schema_is_the_msg_text_then_each_dependency_once():
    text = bag.message_definition('geometry_msgs/msg/PoseStamped')
    own = bag.msg_file('geometry_msgs/msg/PoseStamped').read_text(encoding='utf-8')
    assert text.startswith(own.rstrip('\n') + '\n' + '=' * 80 + '\nMSG: ')
    names = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert names == ['std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/Pose',
                     'geometry_msgs/Point', 'geometry_msgs/Quaternion']
    markers = bag.message_definition('visualization_msgs/msg/MarkerArray')
    names = [line[5:] for line in markers.splitlines() if line.startswith('MSG: ')]
    assert len(names) == len(set(names)) and 'visualization_msgs/Marker' in names
    assert 'builtin_interfaces/Duration' in names          # Marker.lifetime
    with pytest.raises(FileNotFoundError, match='no_such_msgs/msg/Thing.msg'):
        bag.message_definition('no_such_msgs/msg/Thing')


def test_offered_qos_is_rosbag2s_integer_yaml():
    profile = yaml.safe_load(bag.qos_profile_yaml('reliable', 'transient_local', depth=1000))
    assert profile == [{'history': 1, 'depth': 1000, 'reliability': 1, 'durability': 1,
                        'deadline': {'sec': 0, 'nsec': 0}, 'lifespan': {'sec': 0, 'nsec': 0},
                        'liveliness': 1,
                        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
                        'avoid_ros_namespace_conventions': False}]
    assert yaml.safe_load(bag.qos_profile_yaml('best_effort'))[0]['reliability'] == 2


def test_a_ring_transform_round_trips_with_its_channel_metadata(tmp_path):
    from mcap.reader import make_reader
    msg = TransformStamped()
    msg.header.frame_id, msg.child_frame_id = 'ring_1', 'ring_2'
    msg.transform.translation.x = 1.5
    msg.transform.rotation.z, msg.transform.rotation.w = 0.0032, math.sqrt(1 - 0.0032 ** 2)
    path = tmp_path / 'ring.mcap'
    with bag.BagWriter(path, ros_distro='jazzy') as writer:
        writer.add_topic('/ring_transforms', 'geometry_msgs/msg/TransformStamped',
                         bag.qos_profile_yaml('reliable', 'transient_local', depth=1000))
        writer.write('/ring_transforms', serialize_message(msg), 5)
        writer.add_topic('/target_pose', 'geometry_msgs/msg/PoseStamped')
        writer.write('/target_pose', serialize_message(PoseStamped()), 6)
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        info = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    channels = {c.topic: c for c in info.channels.values()}
    qos = yaml.safe_load(channels['/ring_transforms'].metadata['offered_qos_profiles'])
    assert qos[0]['durability'] == 1 and qos[0]['depth'] == 1000
    assert channels['/ring_transforms'].message_encoding == 'cdr'
    assert info.schemas[channels['/ring_transforms'].schema_id].encoding == 'ros2msg'
    assert metadata['rosbag2'] == {'ROS_DISTRO': 'jazzy'}
    (_, _, t, decoded), = bag.read_bag(path, topics=['/ring_transforms'])
    assert t == 5 and decoded.child_frame_id == 'ring_2'
    assert decoded.transform.rotation.w == msg.transform.rotation.w


def test_a_missing_package_is_named_with_what_to_install():
    with pytest.raises(bag.MissingPackageError, match="PyPI package 'mcap-ros2-support'"):
        bag._require('mcap_ros2_no_such_module', 'mcap-ros2-support')


def test_joint_state_example_keeps_its_arrays(tmp_path):
    msg = JointState(name=['a', 'b'], position=[0.1, 0.2], velocity=[], effort=[1.0, 2.0])
    path = tmp_path / 'js.mcap'
    with bag.BagWriter(path) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        writer.write('/joint_states', serialize_message(msg), 1)
    (_, _, _, decoded), = bag.read_bag(path)
    assert list(decoded.position) == [0.1, 0.2] and list(decoded.velocity) == []
    assert not _same(msg, decoded)
