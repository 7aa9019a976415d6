"""The ring demo's closed loop, short: one ring cycle of four segments (scripts/demo.sh ring).

fake_guidance (ring_cycle) pushes one ring -> shield_ik_node -> fake_hydraulics -> joint_states;
fake_erector builds the ring through the node's services; record_bag writes the run as MCAP.
Checked: the erector completed its build and exited 0, ring_transforms carried exactly the one
change, the guidance followed it, and the bag holds every topic of the loop, readable with
mcap-ros2-support. (The build itself, stroke by stroke, is
src/shield_ik_ros/test/test_ring_build.py's; the services one by one, test_node_ring_build.py's.)
"""

from shield_ik_core import default_machine
from shield_ik_ros.bag import read_bag, summary
from shield_ik_ros.record_bag import TOPICS

from node_harness import ring_changes, stamp_ns, TIMEOUT_S, Tools

MACHINE = default_machine()
#: As scripts/demo.sh ring, with four segments and one ring.
RING = {'ring.width_m': 1.5, 'ring.taper_m': 0.04, 'ring.widest_angle_deg': 270.0,
        'ring.outer_diameter_m': 6.3}
START_STROKE_M = 0.1
NODE_PARAMS = {'require_feedback': True, 'limits.max_speed_m_s': 1.0,
               'limits.max_accel_m_s2': 2.0, 'following_error_warn_m': 0.05,
               'following_error_max_m': 0.5, 'diagnostics_period_s': 0.2,
               'ring_build.retract_speed_m_s': 1.0, 'ring_build.approach_speed_m_s': 0.25,
               'ring.segment_count': 4, **RING}
#: The push (1.5 m at 0.5 m/s: 5 s) and four segments (about 3.5 s each), with room.
RUN_TIMEOUT_S = 60.0


def test_one_ring_cycle_builds_the_ring_and_records_the_bag(launch, tmp_path):
    proc, probe = launch(NODE_PARAMS)
    ns = probe.namespace
    bag_path = tmp_path / 'ring.mcap'
    changes = ring_changes(probe)
    tools = Tools(tmp_path, ns)
    start = tools.start
    try:
        recorder = start('record_bag', {'output': str(bag_path)})
        start('fake_hydraulics', {'max_speed_m_s': 1.5, 'max_extrapolation_s': 0.5,
                                  'initial_stroke_m': START_STROKE_M})
        erector = start('fake_erector', {'rings': 1, 'place_time_s': 0.2,
                                         'poll_period_s': 0.1, 'timeout_s': RUN_TIMEOUT_S})
        # The node publishes the measured strokes at rest once it has feedback.
        assert probe.spin_until(lambda: probe.setpoints), proc.output()
        assert probe.spin_until(lambda: 'first message on' in recorder.output()), \
            recorder.output()
        guidance = start('fake_guidance', {
            'mode': 'ring_cycle', 'ring_cycles': 1, 'ring_width_m': RING['ring.width_m'],
            'ring_taper_m': RING['ring.taper_m'],
            'ring_widest_angle_deg': RING['ring.widest_angle_deg'],
            'ring_outer_diameter_m': RING['ring.outer_diameter_m'],
            'start_advance_m': START_STROKE_M, 'push_speed_m_s': 0.5, 'push_accel_m_s2': 0.5,
            'push_pause_s': 0.5, 'rate_hz': 50.0, 'wait_for_subscribers': 1})
        assert probe.spin_until(lambda: erector.proc.poll() is not None,
                                timeout=RUN_TIMEOUT_S + TIMEOUT_S), erector.output()
        assert erector.proc.returncode == 0, erector.output()
        log = erector.output()
        assert 'ring 2 built (4 segments): ring build 1 of 1 complete' in log, log
        assert all(f'segment {k} placed: ' in log for k in (1, 2, 3, 4)), log
        # The one change, ring_1 -> ring_2, and the guidance re-expressed its pose in ring 2.
        assert probe.spin_until(lambda: changes)
        probe.spin_until(lambda: False, timeout=1.0)
        assert [(m.header.frame_id, m.child_frame_id) for m in changes] == [('ring_1', 'ring_2')]
        assert probe.spin_until(lambda: 'ring 2 built: 1 ring cycles done' in guidance.output()), \
            guidance.output()
        rc, _ = recorder.stop()
        assert rc == 0, recorder.output()
    finally:
        tools.close()
    counts = summary(bag_path)
    expected = {f'/{ns}/{t}' for t in ('target_pose', 'target_twist', 'target_accel',
                                      'cylinder_setpoints', 'cylinder_joint_states',
                                      'joint_states', 'estimated_pose', 'ring_transforms',
                                      'machine_markers')} | {'/diagnostics'}
    # Every default topic has its channel (the steering's and the drive's stay empty here).
    assert set(counts) == {t if t.startswith('/') else f'/{ns}/{t}' for t in TOPICS}, counts
    assert counts[f'/{ns}/ring_transforms'] == ('geometry_msgs/msg/TransformStamped', 1)
    for topic in expected - {f'/{ns}/ring_transforms'}:
        assert counts[topic][1] > 0, (topic, counts[topic])
    (_, type_name, _, change), = read_bag(bag_path, topics=[f'/{ns}/ring_transforms'])
    assert type_name == 'geometry_msgs/msg/TransformStamped'
    # The setpoints were recorded through the whole cycle: from before the change to after it
    # (how many a loaded machine delivered is not behaviour), in order.
    stamps = [stamp_ns(m) for _, _, _, m in read_bag(bag_path, topics=[
        f'/{ns}/cylinder_setpoints'])]
    assert stamps[0] < stamp_ns(change) < stamps[-1]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert (change.header.frame_id, change.child_frame_id) == ('ring_1', 'ring_2')
    assert change.transform.translation.x == RING['ring.width_m']
    assert change.transform.rotation.z > 0                 # widest on the right: turns left
    # The guidance's targets: ring_1 before the change, ring_2 after it.
    frames = [m.header.frame_id for _, _, _, m in read_bag(bag_path, topics=[
        f'/{ns}/target_pose'])]
    assert frames[0] == 'ring_1' and frames[-1] == 'ring_2'
    assert frames == sorted(frames)
