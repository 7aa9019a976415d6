"""A whole ring build on the running node, with fake_hydraulics closing the loop.

shield_ik_node (require_feedback, time-compressed limits) and fake_hydraulics run as processes;
this test is the guidance (a still target) and the erector (it calls the services). Checked:
no engaged stroke moves while others are released, the seated strokes equal the contact
strokes, the reference changes (ring_transforms, the 'ring build' status), and the stream
rules hold on every consecutive pair of setpoints.
"""

import time

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from shield_ik_core import (default_machine, machine_from_parameters, matrix_from_quaternion,
                            quaternion_from_matrix, strokes as stroke_equation)
from shield_ik_core import ring_from_parameters
from shield_ik_core.rings import contact_strokes
from std_srvs.srv import Trigger

from node_harness import (arrays, INSTALL, pose_msg, Process, stamp_ns, stream_faults,
                          TIMEOUT_S, values)

MACHINE = default_machine()
HYDRAULICS_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'fake_hydraulics'
POSITION = MACHINE.retracted_position() + [1.75, 0.0, 0.0]
QUATERNION = (0.0, 0.0, 0.0, 1.0)
#: Time-compressed: 10x the paper machine's assumed limits, the build's speeds likewise.
PARAMS = {'require_feedback': True, 'rate_hz': 50.0, 'diagnostics_period_s': 0.2,
          'limits.max_speed_m_s': 1.0, 'limits.max_accel_m_s2': 2.0,
          'ring_build.retract_speed_m_s': 0.5, 'ring_build.approach_speed_m_s': 0.2,
          'ring.segment_count': 3, 'following_error_max_m': 0.2,
          'following_error_warn_m': 0.1, 'feedback_timeout_s': 3.0}


def call(probe, client, timeout=TIMEOUT_S):
    future = client.call_async(Trigger.Request())
    assert probe.spin_until(future.done, timeout), f'{client.srv_name}: no answer'
    return future.result()


def test_whole_ring_build_on_fake_hydraulics(launch, tmp_path):
    held = stroke_equation(MACHINE, POSITION, QUATERNION)
    proc, probe = launch(PARAMS)
    ns = probe.namespace
    hydraulics = Process(HYDRAULICS_EXE, tmp_path / f'{ns}_hydraulics.log', namespace=ns,
                         params={'max_speed_m_s': 1.5, 'initial_strokes_m': held.tolist()},
                         params_file=None)
    rings = []
    probe.node.create_subscription(
        TransformStamped, 'ring_transforms', rings.append,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    clients = {step: probe.node.create_client(Trigger, f'shield_ik_node/ring_build/{step}')
               for step in ('start', 'release_next', 'segment_placed', 'abort')}
    try:
        for client in clients.values():
            assert client.wait_for_service(timeout_sec=TIMEOUT_S)

        def guidance():
            # In ring 1's own frame: never ambiguous across the change of reference.
            probe.pose_pub.publish(pose_msg(POSITION, QUATERNION, probe.now_ns(), 'ring_1'))
        # At rest on the held strokes, tracking the still target.
        assert probe.wait_for_tracking(every=guidance), proc.output()
        assert probe.spin_until(lambda: call(probe, clients['start']).success, every=guidance)
        start_count = len(probe.setpoints)
        ring = ring_from_parameters({}, MACHINE)
        contact = contact_strokes(MACHINE, ring, POSITION, matrix_from_quaternion(QUATERNION))
        segments = []
        for k in range(3):
            before = len(probe.setpoints)
            answer = call(probe, clients['release_next'])
            assert answer.success, answer.message
            # Refused while retracting, then accepted: the erector's poll.
            placed = probe.spin_until(lambda: call(probe, clients['segment_placed']),
                                      every=guidance)
            refusals = 0
            while not placed.success:
                assert 'not yet retracted' in placed.message, placed.message
                refusals += 1
                placed = call(probe, clients['segment_placed'])
                probe.spin_until(lambda: False, timeout=0.1, every=guidance)
            assert refusals >= 1
            segments.append((before, answer.message))
            if k < 2:
                # Seated: the next release is accepted only then.
                assert probe.spin_until(
                    lambda: (status := probe.latest_status('ring build')) is not None
                    and values(status)['phase'] == 'holding', every=guidance)
        assert probe.spin_until(lambda: rings, every=guidance), 'no ring_transforms'
        change = rings[0]
        assert (change.header.frame_id, change.child_frame_id) == ('ring_1', 'ring_2')
        assert change.transform.translation.x == ring.width_m
        status = probe.wait_for_status('ring build', lambda s: values(s)['ring'] == '2')
        assert values(status)['phase'] == 'pushing'
        probe.spin_for_messages(probe.setpoints, 10)
        build = probe.setpoints[start_count:]
        x = np.array([arrays(m)[0] for m in build])
        # The seated strokes are the contact strokes on ring 2, exactly as commanded.
        np.testing.assert_allclose(x[-1], contact, atol=1e-9)
        # Before its release, each cylinder held its stroke exactly.
        released = [[int(c) for c in msg.split('cylinders ')[1].split(' retracting')[0]
                     .split(', ')] for _, msg in segments]
        for (before, _), members in zip(segments, released):
            upto = before - start_count
            for m in members:
                np.testing.assert_array_equal(x[:upto, m - 1], held[m - 1])
        assert sorted(m for ms in released for m in ms) == list(range(1, 28))
        faults = stream_faults(probe.setpoints, machine_from_parameters(
            {'limits.max_speed_m_s': 1.0, 'limits.max_accel_m_s2': 2.0}))
        assert not faults, faults[:5]
        # After the change a target in 'ring' means ring 2: the same physical pose holds.
        origin, rotation = ring.transform()
        p2 = rotation.T @ (POSITION - origin)
        q2 = quaternion_from_matrix(rotation.T)
        last = len(probe.setpoints)
        probe.spin_until(lambda: len(probe.setpoints) > last + 20,
                         every=lambda: probe.pose_pub.publish(pose_msg(p2, q2, probe.now_ns())))
        np.testing.assert_allclose(arrays(probe.setpoints[-1])[0], contact, atol=1e-6)
        assert stamp_ns(change) > 0
    finally:
        hydraulics.close()


def test_markers_period_takes_effect(launch):
    """machine_markers every markers_period_s; a run-time change takes effect, 0 stops them."""
    from rclpy.parameter import Parameter
    from visualization_msgs.msg import MarkerArray
    from test_node_parameters import set_parameters
    proc, probe = launch({'markers_period_s': 1.0})
    arrivals = []
    probe.node.create_subscription(MarkerArray, 'machine_markers',
                                   lambda msg: arrivals.append((time.monotonic(), msg)), 10)

    def guidance():
        probe.pose_pub.publish(pose_msg(POSITION, QUATERNION, probe.now_ns()))
    assert probe.spin_until(lambda: len(arrivals) >= 3, every=guidance), proc.output()
    slow = np.diff([t for t, _ in arrivals[-3:]])
    assert np.all(slow > 0.6), slow
    namespaces = {m.ns for m in arrivals[-1][1].markers}
    assert {'rings', 'shield', 'cylinders', 'tail_gap', 'label'} <= namespaces
    assert all(r.successful for r in set_parameters(
        probe, [Parameter('markers_period_s', value=0.2)]))
    start = len(arrivals)
    assert probe.spin_until(lambda: len(arrivals) >= start + 6, every=guidance)
    fast = np.diff([t for t, _ in arrivals[start + 1:]])
    assert np.median(fast) < 0.5, fast
    assert all(r.successful for r in set_parameters(
        probe, [Parameter('markers_period_s', value=0.0)]))
    probe.spin_until(lambda: False, timeout=0.5, every=guidance)
    stopped = len(arrivals)
    probe.spin_until(lambda: False, timeout=2.0, every=guidance)
    assert len(arrivals) == stopped
