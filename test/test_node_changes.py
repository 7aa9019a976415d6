"""Changes on the running node that only the node shows: the tick thread woken by a rate change
(and the request after it kept), a multi-parameter request logged once, use_sim_time refused,
a report period from the change, one node in the graph.

What each change does to the tick (in order, together, the stream after it) is tested on the
controller without DDS (src/shield_ik_ros/test/test_controller.py).
"""

import numpy as np
from rclpy.parameter import Parameter

from node_harness import (get_parameter, NODE_EXE, pose_msg, Process, Probe, set_parameters,
                          stamp_ns, TIMEOUT_S, values)

IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _retracted(advance):
    from shield_ik_core import default_machine
    return tuple(default_machine().retracted_position() + [advance, 0.0, 0.0])


def _timing_values(probe):
    status = probe.wait_for_status('timing', lambda s: True)
    return values(status)


def _feed(probe, position):
    probe.pose_pub.publish(pose_msg(position, IDENTITY, probe.now_ns()))


def test_a_rate_change_takes_effect_from_the_change_and_the_next_request_is_kept(launch):
    """At 1 Hz a change to 100 Hz brings the next setpoint within a fraction of the old
    period (deadline tick: the change wakes the tick thread); a request right after it
    (input_timeout_s) is applied too, not lost to it."""
    _, probe = launch(params={'rate_hz': 1.0})
    position = _retracted(0.5)
    assert probe.spin_until(lambda: len(probe.setpoints) >= 2,
                            every=lambda: _feed(probe, position))
    last = stamp_ns(probe.setpoints[-1])
    probe.expect_rate(100.0)
    assert all(r.successful for r in set_parameters(probe, [Parameter('rate_hz', value=100.0)]))
    assert all(r.successful for r in set_parameters(probe, [
        Parameter('input_timeout_s', value=0.6)]))
    assert probe.spin_until(lambda: len(probe.setpoints) > 30,
                            every=lambda: _feed(probe, position))
    first_new = min(stamp_ns(m) for m in probe.setpoints if stamp_ns(m) > last)
    # Within one old period (1 s) of the last 1 Hz stamp is what a lost wake-up would give
    # at best; the change itself came within a fraction of it.
    assert first_new - last < 1_000_000_000
    stamps = np.array([stamp_ns(m) for m in probe.setpoints[-20:]])
    assert np.diff(stamps).min() == 10_000_000          # the 100 Hz grid
    assert get_parameter(probe, 'rate_hz') == 100.0
    timing = _timing_values(probe)
    assert timing['parameter rate_hz'] == '100.0'
    assert timing['parameter input_timeout_s'] == '0.6'


def test_a_rate_change_from_a_fast_rate_is_never_stamped_early(launch):
    """500 Hz -> 1 Hz: the first 1 Hz tick comes one new period after the change, and no
    setpoint is written before its stamp (a tick right after the change served the first
    grid point of the new rate a whole period early)."""
    _, probe = launch(params={'rate_hz': 500.0})
    position = _retracted(0.5)
    probe.wait_for_tracking(every=lambda: _feed(probe, position))
    probe.expect_rate(1.0)
    set_parameters(probe, [Parameter('rate_hz', value=1.0)])

    def three_at_1_hz():
        stamps = [stamp_ns(m) for m in probe.setpoints[-3:]]
        return len(stamps) == 3 and np.diff(stamps).min() > 500_000_000
    assert probe.spin_until(three_at_1_hz, every=lambda: _feed(probe, position))
    for msg, written_ns in zip(probe.setpoints, probe.setpoints_tx_ns):
        assert written_ns >= stamp_ns(msg) - 1_000_000, 'written before its stamp'
    stamps = [stamp_ns(m) for m in probe.setpoints[-3:]]
    assert np.diff(stamps).min() == 1_000_000_000


def test_two_parameters_in_one_request_are_one_change_logged_once(launch):
    proc, probe = launch()
    position = _retracted(0.5)
    probe.wait_for_tracking(every=lambda: _feed(probe, position))
    results = set_parameters(probe, [Parameter('max_target_distance_m', value=0.1),
                                     Parameter('input_timeout_s', value=0.6)])
    assert all(r.successful for r in results), results
    # Both in force, from one change: one log line naming both.
    timing = probe.wait_for_status('timing', lambda s: values(s).get(
        'parameter max_target_distance_m') == '0.1')
    assert timing is not None and values(timing)['parameter input_timeout_s'] == '0.6'
    assert probe.spin_until(lambda: 'parameters changed: input_timeout_s, '
                            'max_target_distance_m' in proc.output())


def test_use_sim_time_is_refused_once_configured(launch):
    _, probe = launch()
    position = _retracted(0.5)
    probe.wait_for_tracking(every=lambda: _feed(probe, position))
    (result,) = set_parameters(probe, [Parameter('use_sim_time', value=True)])
    assert not result.successful
    assert 'use_sim_time = True: refused, it is read at configure only' in result.reason
    assert get_parameter(probe, 'use_sim_time') is False
    n = len(probe.setpoints)
    assert probe.spin_until(lambda: len(probe.setpoints) > n + 20,
                            every=lambda: _feed(probe, position))
    state = probe.latest_status('feasibility')
    assert state is not None and values(state)['state'] == 'tracking', values(state)


def test_a_shorter_diagnostics_period_takes_effect_from_the_change(launch):
    """30 s in force, then 1 s: the next report about 1 s after the last, not 30 s."""
    _, probe = launch(params={'diagnostics_period_s': 1.0})
    assert probe.spin_until(lambda: probe.diagnostics)
    set_parameters(probe, [Parameter('diagnostics_period_s', value=30.0)])
    probe.spin_until(lambda: False, timeout=2.0)
    count = len(probe.diagnostics)
    probe.spin_until(lambda: False, timeout=3.0)
    assert len(probe.diagnostics) == count                 # 30 s in force: none for 3 s
    set_parameters(probe, [Parameter('diagnostics_period_s', value=1.0)])
    # Generous, but far from the 30 s that a change taking effect at the end of the old
    # period would take.
    assert probe.spin_until(lambda: len(probe.diagnostics) > count, timeout=10.0)


def test_one_node_in_the_graph_owns_every_topic_under_a_remapped_name(ros, tmp_path):
    """-r __node:=thrust_ik gives one node of that name, in the deadline tick mode too."""
    namespace = f'rename_{tmp_path.name[-8:]}'
    proc = Process(NODE_EXE, tmp_path / 'node.log', namespace=namespace,
                   params={'require_feedback': False, 'tick_mode': 'deadline'},
                   extra_args=['-r', '__node:=thrust_ik'])
    probe = Probe(namespace)
    try:
        def graph():
            return [(n, ns) for n, ns in probe.node.get_node_names_and_namespaces()
                    if ns == f'/{namespace}' and not n.startswith('probe_')]
        want_subs = {f'/{namespace}/target_pose', f'/{namespace}/target_twist',
                     f'/{namespace}/target_accel', f'/{namespace}/joint_states'}
        want_pubs = {f'/{namespace}/cylinder_setpoints', f'/{namespace}/cylinder_joint_states',
                     '/diagnostics', f'/{namespace}/estimated_pose'}

        def owned():
            # Discovery is incremental: wait for every topic, not just the first one seen.
            found = _topics(probe, namespace)
            return found is not None and want_subs <= found[0] and want_pubs <= found[1]
        assert probe.spin_until(lambda: graph() == [('thrust_ik', f'/{namespace}')]
                                and owned(), timeout=TIMEOUT_S), (graph(),
                                                                   _topics(probe, namespace))
        probe.spin_until(lambda: False, timeout=1.0)
        assert graph() == [('thrust_ik', f'/{namespace}')]     # still one
    finally:
        probe.close()
        proc.close()


def _topics(probe, namespace):
    try:
        subs = probe.node.get_subscriber_names_and_types_by_node('thrust_ik', f'/{namespace}')
        pubs = probe.node.get_publisher_names_and_types_by_node('thrust_ik', f'/{namespace}')
    except Exception:  # noqa: BLE001 - not discovered yet
        return None
    return {n for n, _ in subs}, {n for n, _ in pubs}
