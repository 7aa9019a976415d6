"""fake_hydraulics, the installed executable: joint_states from start-up, following setpoints."""

import itertools
import os
import signal
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from node_harness import INSTALL, Process, stamp_ns, TIMEOUT_S

FAKE_HYDRAULICS_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'fake_hydraulics'
_names = itertools.count()


class HydraulicsProbe:
    """Publishes setpoints to one fake_hydraulics and records its joint_states."""

    def __init__(self, namespace):
        self.node = rclpy.create_node(f'probe_{namespace}', namespace=f'/{namespace}')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.joint_states = []
        self.node.create_subscription(
            JointState, 'joint_states', self.joint_states.append,
            QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
        self.trajectory_pub = self.node.create_publisher(JointTrajectory, 'cylinder_setpoints',
                                                         10)
        self.commands_pub = self.node.create_publisher(Float64MultiArray, 'commands', 10)

    def now_ns(self):
        return self.node.get_clock().now().nanoseconds

    def spin_until(self, condition, timeout=TIMEOUT_S, every=None, period_s=0.05):
        """Spin until ``condition()``; call ``every()`` each ``period_s``. Returns the result."""
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while True:
            result = condition()
            if result or time.monotonic() > deadline:
                return result
            if every is not None and time.monotonic() >= next_call:
                every()
                next_call = time.monotonic() + period_s
            self.executor.spin_once(timeout_sec=0.01)

    def latest(self):
        """(names, positions, velocities) of the latest joint state."""
        msg = self.joint_states[-1]
        return list(msg.name), np.array(msg.position), np.array(msg.velocity)

    def wait_for_joint_states(self, count=3):
        start = len(self.joint_states)
        assert self.spin_until(lambda: len(self.joint_states) >= start + count), \
            'no joint_states'

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def hydraulics(ros, tmp_path):
    """hydraulics(**params) -> (Process, HydraulicsProbe), both closed at the end."""
    started = []

    def start(**params):
        namespace = f'fh{os.getpid()}_{next(_names)}'
        if not FAKE_HYDRAULICS_EXE.exists():
            pytest.fail(f'{FAKE_HYDRAULICS_EXE} is missing: build first (. scripts/env.sh)')
        probe = HydraulicsProbe(namespace)
        proc = Process(FAKE_HYDRAULICS_EXE, tmp_path / f'{namespace}.log', namespace=namespace,
                       params=params, params_file=None)
        started.append((proc, probe))
        return proc, probe

    yield start
    for proc, probe in started:
        try:
            probe.close()
        finally:
            proc.close()


def trajectory(names, positions, velocities=(), stamp=0, time_from_start_ns=0):
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
    msg.joint_names = list(names)
    point = JointTrajectoryPoint()
    point.positions = [float(x) for x in positions]
    point.velocities = [float(x) for x in velocities]
    point.time_from_start.sec, point.time_from_start.nanosec = divmod(time_from_start_ns,
                                                                      1_000_000_000)
    msg.points = [point]
    return msg


def converged(probe, target, atol=1e-6):
    def done():
        if not probe.joint_states:
            return False
        positions = probe.latest()[1]
        return positions.shape == np.shape(target) and np.allclose(positions, target, rtol=0,
                                                                   atol=atol)
    return done


def test_publishes_joint_states_at_start_and_follows_a_trajectory_setpoint(hydraulics):
    proc, probe = hydraulics(initial_stroke_m=0.4, rate_hz=100.0, max_speed_m_s=0.15)
    probe.wait_for_joint_states()
    names, positions, velocities = probe.latest()
    # Before any setpoint: the default 27 cylinders, at rest at their initial strokes.
    assert names == [f'cylinder_{i:02d}' for i in range(1, 28)]
    np.testing.assert_array_equal(positions, 0.4)
    np.testing.assert_array_equal(velocities, 0.0)
    # A setpoint by joint name, in another order: each cylinder goes to its own stroke.
    target = 0.4 + 0.002 * np.arange(27)
    order = np.random.default_rng(1).permutation(27)
    msg = trajectory([names[i] for i in order], target[order])
    start = len(probe.joint_states)
    assert probe.spin_until(converged(probe, target), every=lambda: probe.trajectory_pub.publish(
        msg), period_s=0.1), (probe.latest()[1] - target, proc.output())
    states = probe.joint_states[start:]
    x = np.array([s.position for s in states])
    stamps = np.array([stamp_ns(s) for s in states])
    assert np.all(np.diff(stamps) > 0), 'joint_states stamps not increasing'
    t = (stamps - stamps[0]) * 1e-9         # differences first: seconds since 1970 lose ~0.1 us
    # Never faster than the physical speed, never beyond the target (first order, no overshoot).
    assert np.all(np.abs(np.diff(x, axis=0)) <= 0.15 * np.diff(t)[:, None] + 1e-12)
    assert np.all(x <= target + 1e-12) and np.all(x >= 0.4 - 1e-12)
    # The largest step (52 mm) took at least its distance at the speed limit.
    moving = np.any(np.abs(x - target) > 1e-6, axis=1)
    assert t[moving][-1] - t[0] >= 0.052 / 0.15 - 0.02


def test_stamped_ramp_with_velocities_is_tracked_closely(hydraulics):
    proc, probe = hydraulics(cylinder_count=3, initial_stroke_m=0.2, rate_hz=100.0)
    probe.wait_for_joint_states()
    names = probe.latest()[0]
    speed = np.array([0.05, -0.03, 0.0])
    t0 = probe.now_ns()

    def send():
        now = probe.now_ns()
        probe.trajectory_pub.publish(trajectory(names, 0.2 + speed * (now - t0) * 1e-9, speed,
                                                stamp=now))
    start = len(probe.joint_states)

    def settled():
        # The settling is counted from the first state that moved: on a loaded machine the
        # first point can arrive late, with the ramp already some way off (caught up at the
        # speed limit, then the first-order lag's decay).
        states = probe.joint_states[start:]
        moved = next((stamp_ns(s) for s in states if abs(s.position[0] - 0.2) > 1e-9), None)
        return [] if moved is None else [s for s in states if stamp_ns(s) - moved > 2.0e9]
    # 50 states past the settling, however long a loaded machine takes.
    assert probe.spin_until(lambda: len(settled()) >= 50, every=send, period_s=0.02)
    states = settled()
    t = np.array([stamp_ns(s) - t0 for s in states]) * 1e-9
    error = np.array([s.position for s in states]) - (0.2 + np.outer(t, speed))
    # Each point is due at its stamp and extrapolated with its velocity: the cylinders ride the
    # ramp (without the velocities they would lag by v / k = 5 mm).
    assert np.max(np.abs(error)) < 1e-4, np.max(np.abs(error), axis=0)
    np.testing.assert_allclose([s.velocity for s in states], np.tile(speed, (len(states), 1)),
                               atol=1e-3)


def test_commands_input_takes_its_count_from_the_first_message(hydraulics):
    proc, probe = hydraulics(input='commands', cylinder_count=4, initial_stroke_m=0.0)
    probe.wait_for_joint_states()
    assert len(probe.latest()[0]) == 4
    strokes = [0.01, 0.02, 0.03, 0.04, 0.05]
    msg = Float64MultiArray(data=strokes)
    assert probe.spin_until(converged(probe, strokes),
                            every=lambda: probe.commands_pub.publish(msg), period_s=0.1), \
        proc.output()
    assert probe.latest()[0] == [f'cylinder_{i:02d}' for i in range(1, 6)]
    # Now the count is fixed: a message of another length is refused, the setpoint stays.
    bad = Float64MultiArray(data=[0.5, 0.5, 0.5])
    probe.spin_until(lambda: 'setpoint refused: 3 strokes for 5 cylinders' in proc.output(),
                     every=lambda: probe.commands_pub.publish(bad), period_s=0.1)
    assert 'setpoint refused: 3 strokes for 5 cylinders' in proc.output()
    np.testing.assert_allclose(probe.latest()[1], strokes, atol=1e-6)


@pytest.mark.parametrize('fault, expected_reading', [
    # The sensor reads 2 mm long: the fault parameters reach the model (each fault's
    # behaviour: src/shield_ik_ros/test/test_hydraulics.py).
    ('bias', 0.05 + 0.002),
])
def test_fault_on_one_cylinder(hydraulics, fault, expected_reading):
    proc, probe = hydraulics(cylinder_count=3, fault=fault, fault_cylinder=2, fault_value=0.002,
                             fault_start_s=0.0)
    probe.wait_for_joint_states()
    names = probe.latest()[0]
    msg = trajectory(names, [0.05, 0.05, 0.05])
    target = [0.05, expected_reading, 0.05]
    assert probe.spin_until(converged(probe, target), every=lambda: probe.trajectory_pub.publish(
        msg), period_s=0.1), (probe.latest()[1], proc.output())
    assert f'fault {fault} on cylinder 2 from 0 s' in proc.output()
    velocities = probe.latest()[2]
    np.testing.assert_allclose(velocities, 0.0, atol=1e-4)   # at rest (or a frozen sensor)


def test_sensor_noise_has_the_given_deviation(hydraulics):
    proc, probe = hydraulics(cylinder_count=10, initial_stroke_m=1.0, noise_m=1e-3, seed=3)
    probe.wait_for_joint_states(60)
    readings = np.array([s.position for s in probe.joint_states[-60:]])
    assert abs(readings.mean() - 1.0) < 3e-4
    assert 0.8e-3 < readings.std() < 1.2e-3
    assert len({tuple(r) for r in readings}) == len(readings)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_it_cleanly(hydraulics, sig):
    proc, probe = hydraulics()
    probe.wait_for_joint_states()
    rc, _ = proc.stop(sig)       # killed after TIMEOUT_S (status -9) if it ignored the signal
    assert rc == 0, proc.output()
    assert 'stopping' in proc.output()


@pytest.mark.parametrize('params, parameter', [
    ({'input': 'pressure'}, 'input'),
    ({'fault': 'stall'}, 'fault_cylinder'),           # a fault needs its cylinder
    ({'cylinder_count': 3, 'initial_strokes_m': '[0.1, 0.2]'}, 'initial_strokes_m'),
    ({'max_speed_m_s': 0.0}, 'max_speed_m_s'),
    ({'rate_hz': 'fast'}, 'rate_hz'),
    ({'position_gain': 10.0}, 'position_gain'),       # misspelled: unknown
])
def test_bad_parameter_exits_2_naming_it(hydraulics, params, parameter):
    proc, _ = hydraulics(**params)
    assert proc.wait(TIMEOUT_S) == 2, proc.output()
    fatal = [line for line in proc.output().splitlines() if '[FATAL]' in line]
    assert len(fatal) == 1, proc.output()
    assert f'invalid configuration: {parameter} = ' in fatal[0] or \
        f'invalid configuration: {parameter}: unknown parameter' in fatal[0], fatal[0]
