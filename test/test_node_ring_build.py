"""The ring build's services and reports on the running node, and the markers' period.

The node (no feedback: the build starts from the held strokes) is guided to a still target
far enough into the push; this test is the erector: each ~/ring_build/<step> service
(std_srvs/Trigger) is answered from the tick, a refusal with its reason, and the 'ring build'
status follows the steps. The whole build (engaged strokes exact, the seated ones the contact
strokes, the change of reference, every refusal, the stream rules) is tested on the
controller without DDS (src/shield_ik_ros/test/test_ring_build.py); a whole ring cycle over
these services, with ring_transforms, is test_ring_demo.py's.
"""

from rclpy.parameter import Parameter
from shield_ik_core import default_machine
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from node_harness import pose_msg, set_parameters, TIMEOUT_S, values

MACHINE = default_machine()
POSITION = MACHINE.retracted_position() + [1.75, 0.0, 0.0]
QUATERNION = (0.0, 0.0, 0.0, 1.0)


def call(probe, client, timeout=TIMEOUT_S):
    future = client.call_async(Trigger.Request())
    assert probe.spin_until(future.done, timeout), f'{client.srv_name}: no answer'
    return future.result()


def test_ring_build_services_answer_from_the_tick_and_the_status_follows(launch):
    proc, probe = launch({'diagnostics_period_s': 0.1, 'ring.segment_count': 3})
    clients = {step: probe.node.create_client(Trigger, f'shield_ik_node/ring_build/{step}')
               for step in ('start', 'release_next', 'segment_placed', 'abort')}
    for client in clients.values():
        assert client.wait_for_service(timeout_sec=TIMEOUT_S)

    def guidance():
        # In ring 1's own frame (a ring_<N> frame is accepted as well as ring_frame_id).
        probe.pose_pub.publish(pose_msg(POSITION, QUATERNION, probe.now_ns(), 'ring_1'))

    def phase():
        status = probe.latest_status('ring build')
        return status and values(status)['phase']
    # Out of order: refused, with the reason, nothing changed.
    answer = call(probe, clients['release_next'])
    assert not answer.success and answer.message
    # At rest on the still target: the build starts.
    assert probe.wait_for_tracking(every=guidance), proc.output()
    assert probe.spin_until(lambda: call(probe, clients['start']).success, every=guidance)
    assert probe.spin_until(lambda: phase() == 'holding', every=guidance)
    answer = call(probe, clients['release_next'])
    assert answer.success and 'retracting' in answer.message, answer.message
    # The released cylinders are on their way back: the segment cannot be placed yet.
    placed = call(probe, clients['segment_placed'])
    assert not placed.success and 'not yet retracted' in placed.message, placed.message
    status = probe.wait_for_status('ring build', lambda s: values(s)['phase'] == 'retracting',
                                   every=guidance)
    assert status is not None and 'building ring 2' in status.message, status
    states = [values(status)[f'cylinder_{i:02d}'] for i in range(1, MACHINE.cylinder_count + 1)]
    assert 'retracting' in states and 'engaged' in states
    # Abort: always allowed; the build ends, pushing against ring 1 again.
    answer = call(probe, clients['abort'])
    assert answer.success, answer.message
    status = probe.wait_for_status('ring build', lambda s: values(s)['phase'] == 'pushing',
                                   every=guidance)
    assert status is not None and values(status)['ring'] == '1'
    assert 'Traceback' not in proc.output()


def test_markers_period_takes_effect_from_the_change_and_0_stops_them(launch):
    """machine_markers every markers_period_s; a run-time change takes effect from the change
    (not at the end of the old period), 0 stops them. As the diagnostics period's test
    (test_node_changes.py): counts in windows far from either period, never a rate."""
    proc, probe = launch({'markers_period_s': 0.2})
    arrivals = []
    probe.node.create_subscription(MarkerArray, 'machine_markers', arrivals.append, 10)

    def guidance():
        probe.pose_pub.publish(pose_msg(POSITION, QUATERNION, probe.now_ns()))

    def quiet_for(seconds):
        probe.spin_until(lambda: False, timeout=0.5, every=guidance)    # in flight
        count = len(arrivals)
        probe.spin_until(lambda: False, timeout=seconds, every=guidance)
        return len(arrivals) == count
    # Markers made before the first pose arrived have no shield to draw: wait for one with
    # the whole picture.
    whole = {'rings', 'shield', 'cylinders', 'tail_gap', 'label'}
    assert probe.spin_until(lambda: arrivals and whole <= {m.ns for m in arrivals[-1].markers},
                            every=guidance), (proc.output(),
                                              [{m.ns for m in a.markers} for a in arrivals])
    # 30 s in force: none for 3 s (0.2 s would have sent about 15).
    assert all(r.successful for r in set_parameters(
        probe, [Parameter('markers_period_s', value=30.0)]))
    assert quiet_for(3.0)
    # Back to 0.2 s: the next ones come from the change, far sooner than the 30 s a change
    # taking effect at the end of the old period would take.
    count = len(arrivals)
    assert all(r.successful for r in set_parameters(
        probe, [Parameter('markers_period_s', value=0.2)]))
    assert probe.spin_until(lambda: len(arrivals) > count, timeout=10.0, every=guidance)
    # 0: none at all.
    assert all(r.successful for r in set_parameters(
        probe, [Parameter('markers_period_s', value=0.0)]))
    assert quiet_for(2.0)
