"""The node's setpoint stream is safe as a whole, with the machine in the loop (fake_hydraulics).

Every consecutive pair of received setpoints is checked against the stream rules
(``shield_ik_core.stream.stream_violations``: stroke step <= max_speed dt, velocity step <=
max_accel dt, velocities and accelerations consistent with the strokes) through a 50 mm target
jump, an unreachable target and a recovery 80 mm away, stale guidance and a deactivation; every
message against a stock joint_trajectory_controller's acceptance rules (test/jtc_rules.py).
The first setpoint is the measured strokes; nothing is published before feedback; a stalled
cylinder trips the following-error stop, named.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, solve
from std_msgs.msg import Float64MultiArray

from jtc_rules import jtc_faults
from node_harness import (arrays, INSTALL, pose_msg, Process, stamp_ns, stream_faults,
                          TIMEOUT_S, values)

MACHINE = default_machine()
HYDRAULICS_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'fake_hydraulics'
START_STROKE = 0.6
BASE = MACHINE.retracted_position() + np.array([START_STROKE, 0.0, 0.0])
IDENTITY = (0.0, 0.0, 0.0, 1.0)
#: trajectory_lead_s of these tests: each setpoint is for its stamp plus this.
LEAD_S = 0.25


def start_hydraulics(tmp_path, namespace, **params):
    params = {'initial_stroke_m': START_STROKE, **params}
    return Process(HYDRAULICS_EXE, tmp_path / f'{namespace}_hydraulics.log', namespace=namespace,
                   params=params, params_file=None)


@pytest.fixture
def closed_loop(launch, tmp_path):
    """A node that requires feedback, and fake_hydraulics at rest at START_STROKE."""
    started = []

    def start(node_params=None, **hydraulics):
        # A controller refuses a point that is due before it arrives: the lead leaves the
        # node's write latency plus transport LEAD_S (see assert_stream_safe).
        proc, probe = launch({'require_feedback': True, 'diagnostics_period_s': 0.1,
                              'input_timeout_s': 1.0, 'trajectory_lead_s': LEAD_S,
                              **(node_params or {})})
        hyd = start_hydraulics(tmp_path, probe.namespace, **hydraulics)
        started.append(hyd)
        return proc, probe, hyd
    yield start
    for hyd in started:
        hyd.close()


def publish_target(probe, position):
    def publish():
        probe.pose_pub.publish(pose_msg(position, IDENTITY, probe.now_ns()))
    return publish


def state(probe):
    status = probe.latest_status('feasibility')
    return None if status is None else values(status)['state']


def assert_stream_safe(probe):
    faults = stream_faults(probe.setpoints, MACHINE)
    assert not faults, '\n'.join(faults)
    # A stock controller accepts every message that arrives by the time it is due (stamp +
    # lead): judged then. When each one was written and arrived is load, not behaviour: the
    # node counts each it writes after that (timing report, test_node_grid.py).
    due = [stamp_ns(m) + int(LEAD_S * 1e9) for m in probe.setpoints]
    refused = jtc_faults(probe.setpoints, due, MACHINE.cylinder_names)
    assert not refused, refused[:5]


def test_nothing_before_feedback_then_the_first_setpoint_is_the_measured_strokes(launch,
                                                                                 tmp_path):
    proc, probe = launch({'require_feedback': True, 'diagnostics_period_s': 0.1,
                          'trajectory_lead_s': LEAD_S})
    # Guidance but no feedback: nothing is published, and the node says why.
    status = probe.spin_until(lambda: (s := probe.latest_status('feasibility'))
                              and 'waiting for joint_states' in s.message and s,
                              every=publish_target(probe, BASE + [0.01, 0, 0]))
    assert status.level == DiagnosticStatus.WARN
    probe.spin_for_messages(probe.diagnostics, 5)
    assert probe.setpoints == []
    hyd = start_hydraulics(tmp_path, probe.namespace, initial_stroke_m=0.55)
    try:
        first = probe.spin_for_messages(probe.setpoints, 1)[0]
        strokes, velocities, accelerations = arrays(first)
        np.testing.assert_allclose(strokes, 0.55, atol=1e-12)
        assert np.all(velocities == 0.0) and np.all(accelerations == 0.0)
        # Then toward the target (10 mm further than the start of BASE + 0.01) under the limits.
        target = solve(MACHINE, BASE + [0.01, 0, 0], IDENTITY).strokes
        assert probe.spin_until(lambda: np.allclose(arrays(probe.setpoints[-1])[0], target,
                                                    atol=1e-9),
                                every=publish_target(probe, BASE + [0.01, 0, 0]))
        assert_stream_safe(probe)
    finally:
        hyd.close()


def test_jump_unreachable_recovery_and_stale_guidance_keep_the_stream_safe(closed_loop):
    proc, probe, hyd = closed_loop()
    exact = solve(MACHINE, BASE, IDENTITY).strokes
    assert probe.spin_until(lambda: probe.setpoints and np.allclose(
        arrays(probe.setpoints[-1])[0], exact, atol=1e-9), every=publish_target(probe, BASE))
    # A 50 mm jump of the target (a re-initialised guidance system).
    jumped = BASE + [0.05, 0.0, 0.0]
    exact = solve(MACHINE, jumped, IDENTITY).strokes
    assert probe.spin_until(lambda: np.allclose(arrays(probe.setpoints[-1])[0], exact,
                                                atol=1e-9), every=publish_target(probe, jumped))
    # An unreachable target (beyond the sway limit): controlled stop, ERROR naming it.
    unreachable = jumped + [0.0, 0.4, 0.0]
    status = probe.spin_until(lambda: (s := probe.latest_status('feasibility'))
                              and s.level == DiagnosticStatus.ERROR and s,
                              every=publish_target(probe, unreachable))
    assert 'unreachable' in status.message
    # Recovery to a reachable target 80 mm from where the stream stopped.
    recovered = jumped + [0.08, 0.0, 0.0]
    exact = solve(MACHINE, recovered, IDENTITY).strokes
    assert probe.spin_until(lambda: np.allclose(arrays(probe.setpoints[-1])[0], exact,
                                                atol=1e-9), every=publish_target(probe, recovered))
    # Stale guidance (input_timeout_s 1 s): a controlled stop, at rest, ERROR.
    status = probe.wait_for_status('feasibility', lambda s: s.level == DiagnosticStatus.ERROR
                                   and 'guidance stale' in s.message, timeout=TIMEOUT_S)
    assert status is not None
    assert probe.spin_until(lambda: np.all(arrays(probe.setpoints[-1])[1] == 0.0))
    assert_stream_safe(probe)
    assert len(probe.setpoints) > 100
    # The log's last state line names the state the node is in (throttled, never lost).
    assert probe.spin_until(lambda: 'controlled stop: guidance stale' in proc.output())


def test_a_stalled_cylinder_trips_the_following_error_stop_named(closed_loop):
    proc, probe, hyd = closed_loop({'following_error_max_m': 0.01},
                                   fault='stall', fault_cylinder=5, fault_start_s=0.0)
    target = BASE + [0.1, 0.0, 0.0]
    status = probe.spin_until(lambda: (s := probe.latest_status('feasibility'))
                              and 'following error' in s.message
                              and s.level == DiagnosticStatus.ERROR and s,
                              every=publish_target(probe, target), timeout=2 * TIMEOUT_S)
    assert status, probe.latest_status('feasibility')
    assert 'cylinder_05' in status.message
    # The stop is controlled and stays latched while the guidance goes on.
    assert probe.spin_until(lambda: np.all(arrays(probe.setpoints[-1])[1] == 0.0),
                            every=publish_target(probe, target))
    assert state(probe) == 'controlled stop: following error beyond following_error_max_m'
    assert_stream_safe(probe)


def _lifecycle(probe, transition_id):
    client = probe.node.create_client(ChangeState, f'{probe.fqn}/change_state')
    try:
        assert probe.spin_until(client.service_is_ready)
        future = client.call_async(ChangeState.Request(
            transition=Transition(id=transition_id)))
        assert probe.spin_until(future.done)
        return future.result().success
    finally:
        probe.node.destroy_client(client)


def _lifecycle_state(probe):
    client = probe.node.create_client(GetState, f'{probe.fqn}/get_state')
    try:
        assert probe.spin_until(client.service_is_ready)
        future = client.call_async(GetState.Request())
        assert probe.spin_until(future.done)
        return future.result().current_state.label
    finally:
        probe.node.destroy_client(client)


def test_lifecycle_driven_from_outside_with_a_controlled_stop_on_deactivation(launch, tmp_path):
    proc, probe = launch({'autostart': False, 'require_feedback': True,
                          'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0,
                          'trajectory_lead_s': LEAD_S}, wait=False)
    hyd = start_hydraulics(tmp_path, probe.namespace)
    try:
        assert _lifecycle_state(probe) == 'unconfigured'
        assert _lifecycle(probe, Transition.TRANSITION_CONFIGURE)
        assert _lifecycle_state(probe) == 'inactive'
        probe.spin_for_messages(probe.diagnostics, 3)
        assert probe.setpoints == []                       # configured, inactive: silent
        assert _lifecycle(probe, Transition.TRANSITION_ACTIVATE)
        first = probe.spin_for_messages(probe.setpoints, 1)[0]
        np.testing.assert_allclose(arrays(first)[0], START_STROKE, atol=1e-12)
        # Moving toward a target 0.2 m away, then deactivated mid-motion.
        assert probe.spin_until(lambda: np.max(np.abs(arrays(probe.setpoints[-1])[1])) > 0.05,
                                every=publish_target(probe, BASE + [0.2, 0, 0]))
        assert _lifecycle(probe, Transition.TRANSITION_DEACTIVATE)
        # The stop is a controlled one (the stream rules hold through it), then silence.
        assert probe.spin_until(lambda: np.all(arrays(probe.setpoints[-1])[1] == 0.0))
        count = len(probe.setpoints)
        probe.spin_for_messages(probe.diagnostics, 5)
        assert len(probe.setpoints) <= count + 1
        assert_stream_safe(probe)
        status = probe.latest_status('feasibility')
        assert values(status)['lifecycle'] == 'inactive'
        # Cleanup and configure again, then shut down.
        assert _lifecycle(probe, Transition.TRANSITION_CLEANUP)
        assert _lifecycle_state(probe) == 'unconfigured'
        assert _lifecycle(probe, Transition.TRANSITION_CONFIGURE)
        assert _lifecycle(probe, Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert _lifecycle_state(probe) == 'finalized'
    finally:
        hyd.close()
    assert 'Traceback' not in proc.output()


def test_a_bad_configuration_fails_the_configure_transition_naming_the_parameter(launch):
    proc, probe = launch({'autostart': False, 'rate_hz': 5000.0}, wait=False)
    assert not _lifecycle(probe, Transition.TRANSITION_CONFIGURE)
    assert _lifecycle_state(probe) == 'unconfigured'
    assert probe.spin_until(lambda: 'configure failed' in proc.output()
                            and 'rate_hz' in proc.output())
    assert proc.proc.poll() is None


def test_commands_output_for_a_forward_command_controller(closed_loop):
    proc, probe, hyd = closed_loop({'output': 'commands'}, input='commands')
    commands = []
    probe.node.create_subscription(Float64MultiArray, 'commands', commands.append,
                                   QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    measured = []
    probe.node.create_subscription(JointState, 'joint_states', measured.append, 10)
    target = BASE + [0.02, 0.0, 0.0]
    exact = solve(MACHINE, target, IDENTITY).strokes
    assert probe.spin_until(lambda: commands and np.allclose(commands[-1].data, exact,
                                                             atol=1e-9),
                            every=publish_target(probe, target))
    assert probe.setpoints == []              # output 'commands' only
    # The hydraulics follow the commands.
    assert probe.spin_until(lambda: measured and np.allclose(measured[-1].position, exact,
                                                             atol=1e-3))
