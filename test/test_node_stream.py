"""The node's lifecycle services and outputs with the machine in the loop (fake_hydraulics).

Driven from outside: configure, activate (the first setpoint is the measured strokes),
deactivation mid-move (the stream's controlled stop on the wire, every message accepted by a
stock joint_trajectory_controller's rules, test/jtc_rules.py, then silence), cleanup and
shutdown; a bad configuration fails the configure transition; the 'commands' output for a
forward_command_controller. The stops themselves (stale guidance, unreachable targets, jumps,
the following error, deactivation) are tested on the controller without DDS
(src/shield_ik_ros/test/test_controller_holds.py).
"""

from lifecycle_msgs.msg import Transition
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, solve
from shield_ik_ros.setpoints import TickState
from std_msgs.msg import Float64MultiArray

from jtc_rules import jtc_faults
from node_harness import (arrays, change_state, INSTALL, lifecycle_state, pose_msg, Process,
                          stamp_ns, stream_faults, values)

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


def assert_stream_safe(probe):
    faults = stream_faults(probe.setpoints, MACHINE)
    assert not faults, '\n'.join(faults)
    # A stock controller accepts every message that arrives by the time it is due (stamp +
    # lead): judged then. When each one was written and arrived is load, not behaviour: the
    # node counts each it writes after that (timing report, test_node_grid.py).
    due = [stamp_ns(m) + int(LEAD_S * 1e9) for m in probe.setpoints]
    refused = jtc_faults(probe.setpoints, due, MACHINE.cylinder_names)
    assert not refused, refused[:5]


def test_lifecycle_driven_from_outside_with_a_controlled_stop_on_deactivation(launch, tmp_path):
    proc, probe = launch({'autostart': False, 'require_feedback': True,
                          'diagnostics_period_s': 0.1, 'input_timeout_s': 5.0,
                          'trajectory_lead_s': LEAD_S}, wait=False)
    hyd = start_hydraulics(tmp_path, probe.namespace)
    try:
        assert lifecycle_state(probe) == 'unconfigured'
        assert change_state(probe, Transition.TRANSITION_CONFIGURE)
        assert lifecycle_state(probe) == 'inactive'
        probe.spin_for_messages(probe.diagnostics, 3)
        assert probe.setpoints == []                       # configured, inactive: silent
        assert change_state(probe, Transition.TRANSITION_ACTIVATE)
        first = probe.spin_for_messages(probe.setpoints, 1)[0]
        np.testing.assert_allclose(arrays(first)[0], START_STROKE, atol=1e-12)
        # Moving toward a target 0.2 m away, then deactivated mid-motion.
        assert probe.spin_until(lambda: np.max(np.abs(arrays(probe.setpoints[-1])[1])) > 0.05,
                                every=publish_target(probe, BASE + [0.2, 0, 0]))
        assert change_state(probe, Transition.TRANSITION_DEACTIVATE)
        # The stop is a controlled one (the stream rules hold through it), then silence.
        assert probe.spin_until(lambda: np.all(arrays(probe.setpoints[-1])[1] == 0.0))
        count = len(probe.setpoints)
        probe.spin_for_messages(probe.diagnostics, 5)
        assert len(probe.setpoints) <= count + 1
        assert_stream_safe(probe)
        status = probe.latest_status('feasibility')
        assert values(status)['lifecycle'] == 'inactive'
        # The log names the state the tick went into (throttled, never lost).
        assert probe.spin_until(lambda: TickState.INACTIVE.text in proc.output())
        # Cleanup and configure again, then shut down.
        assert change_state(probe, Transition.TRANSITION_CLEANUP)
        assert lifecycle_state(probe) == 'unconfigured'
        assert change_state(probe, Transition.TRANSITION_CONFIGURE)
        assert change_state(probe, Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert lifecycle_state(probe) == 'finalized'
    finally:
        hyd.close()
    assert 'Traceback' not in proc.output()


def test_a_bad_configuration_fails_the_configure_transition_naming_the_parameter(launch):
    proc, probe = launch({'autostart': False, 'rate_hz': 5000.0}, wait=False)
    assert not change_state(probe, Transition.TRANSITION_CONFIGURE)
    assert lifecycle_state(probe) == 'unconfigured'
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
