"""Helpers for the integration tests: run the installed executables, talk to them with rclpy.

Every wait is on a condition with a generous bound (the CI machine has 2 shared cores); nothing
sleeps and hopes.
"""

import os
from pathlib import Path
import signal
import subprocess
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'
NODE_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'shield_ik_node'
FAKE_GUIDANCE_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'fake_guidance'
DEFAULT_PARAMS = INSTALL / 'shield_ik_ros' / 'share' / 'shield_ik_ros' / 'config' / \
    'paper_machine.yaml'
#: Bound for conditions that normally take well under a second.
TIMEOUT_S = 20.0


def ros_env():
    """The environment for child processes: loopback discovery, this run's domain id."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _param_arg(name, value):
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, str):
        text = value
    else:
        text = repr(value)
    return ['-p', f'{name}:={text}']


def params_for_any_namespace(path, source=DEFAULT_PARAMS):
    """Copy of a parameters file keyed ``/**`` (a plain ``shield_ik_node:`` key only matches
    the node in the root namespace; the tests give each node its own)."""
    text = Path(source).read_text(encoding='utf-8')
    assert '\nshield_ik_node:\n' in text
    Path(path).write_text(text.replace('\nshield_ik_node:\n', '\n/**:\n'), encoding='utf-8')
    return Path(path)


class Process:
    """A child process (an installed executable) with its output in a log file."""

    def __init__(self, exe, log_path, namespace=None, params=None, params_file=DEFAULT_PARAMS,
                 extra_args=()):
        self.log_path = Path(log_path)
        cmd = [str(exe), '--ros-args']
        if namespace:
            cmd += ['-r', f'__ns:=/{namespace}']
        if params_file:
            cmd += ['--params-file', str(params_file)]
        for name, value in (params or {}).items():
            cmd += _param_arg(name, value)
        cmd += list(extra_args)
        self.cmd = cmd
        self._log = open(self.log_path, 'w', encoding='utf-8')
        self.proc = subprocess.Popen(cmd, env=ros_env(), stdout=self._log,
                                     stderr=subprocess.STDOUT)

    def output(self):
        """Everything the process printed so far."""
        self._log.flush()
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def wait(self, timeout=TIMEOUT_S):
        """Exit status (raises subprocess.TimeoutExpired)."""
        return self.proc.wait(timeout)

    def stop(self, sig=signal.SIGINT, timeout=TIMEOUT_S):
        """Send ``sig``; returns (exit status, seconds until it exited)."""
        if self.proc.poll() is not None:
            return self.proc.returncode, 0.0
        start = time.monotonic()
        self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        return rc, time.monotonic() - start

    def close(self):
        """Stop (if still running) and close the log."""
        self.stop()
        self._log.close()


class StampCheck:
    """Checks every received message's stamp: strictly increasing and on the node's tick grid.

    The grid is origin + k * period (integer ns), so consecutive stamps differ by a whole
    number of periods (a gap is a missed or a lost message). After a rate change the next
    difference re-anchors the grid once (:meth:`expect_rate`).
    """

    def __init__(self, topic, rate_hz):
        self.topic = topic
        self.period_ns = int(round(1e9 / rate_hz))
        self.periods = {self.period_ns}
        self.reanchors = 0
        self.last_ns = None
        self.count = 0
        self.faults = []

    def expect_rate(self, rate_hz):
        """The node's rate_hz changes: one difference may start the new grid."""
        self.period_ns = int(round(1e9 / rate_hz))
        self.periods.add(self.period_ns)
        self.reanchors += 1

    def __call__(self, msg):
        stamp = stamp_ns(msg)
        self.count += 1
        last, self.last_ns = self.last_ns, stamp
        if last is None:
            return
        gap = stamp - last
        if gap <= 0:
            self.faults.append(f'{self.topic} message {self.count}: stamp {stamp} not after '
                               f'{last} (difference {gap} ns)')
        elif not any(gap % p == 0 for p in self.periods):
            if self.reanchors:
                self.reanchors -= 1
            else:
                self.faults.append(f'{self.topic} message {self.count}: stamp difference '
                                   f'{gap} ns is not a whole number of periods '
                                   f'{sorted(self.periods)} ns (off the tick grid)')


class Probe:
    """The test side: publishers of the inputs and recorders of the outputs of one node.

    Every received setpoint and joint state goes through a :class:`StampCheck`; the launch
    fixture fails the test if any stamp was out of order or off the grid.
    """

    def __init__(self, namespace, reliable_inputs=True, rate_hz=100.0):
        self.namespace = namespace
        self.node = rclpy.create_node(f'probe_{namespace}', namespace=f'/{namespace}')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Accel, PoseStamped, Twist
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE if reliable_inputs
                         else ReliabilityPolicy.BEST_EFFORT)
        self.pose_pub = self.node.create_publisher(PoseStamped, 'target_pose', qos)
        self.twist_pub = self.node.create_publisher(Twist, 'target_twist', qos)
        self.accel_pub = self.node.create_publisher(Accel, 'target_accel', qos)
        self.setpoints = []        # JointTrajectory, reliable subscription
        self.setpoints_rx_ns = []  # their reception times (middleware, system clock)
        self.setpoints_tx_ns = []  # their source times (the node's write, system clock)
        self.setpoints_best_effort = []
        self.joint_states = []
        self.diagnostics = []      # lists of DiagnosticStatus of this node's reports
        self.diagnostics_ns = []   # the stamp of each (node clock, ns)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.stamp_checks = [StampCheck(topic, rate_hz) for topic in (
            'cylinder_setpoints', 'cylinder_setpoints (best effort)', 'cylinder_joint_states')]
        for store, check, msg_type, topic, qos, times in (
                (self.setpoints, self.stamp_checks[0], JointTrajectory, 'cylinder_setpoints',
                 reliable, (self.setpoints_rx_ns, self.setpoints_tx_ns)),
                (self.setpoints_best_effort, self.stamp_checks[1], JointTrajectory,
                 'cylinder_setpoints', best_effort, None),
                (self.joint_states, self.stamp_checks[2], JointState, 'cylinder_joint_states',
                 reliable, None)):
            self.node.create_subscription(msg_type, topic, self._recorder(store, check, times),
                                          qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.fqn = f'/{namespace}/shield_ik_node'

    @staticmethod
    def _recorder(store, check, times=None):
        if times is None:
            def record(msg):
                check(msg)
                store.append(msg)
            return record

        def record_with_info(msg, info):
            # The middleware's reception time and the writer's source time (system clock). This
            # Python process may take messages late and in batches under load; the source time
            # is when the node wrote them.
            times[0].append(info['received_timestamp'])
            times[1].append(info['source_timestamp'])
            check(msg)
            store.append(msg)
        return record_with_info

    def expect_rate(self, rate_hz):
        """Tell the stamp checks that the node's rate changes."""
        for check in self.stamp_checks:
            check.expect_rate(rate_hz)

    def clear_setpoints(self):
        """Forget the setpoints received so far, with their reception and source times."""
        for store in (self.setpoints, self.setpoints_rx_ns, self.setpoints_tx_ns):
            store.clear()

    def stamp_faults(self):
        """Every stamp fault seen on any output so far."""
        return [f for check in self.stamp_checks for f in check.faults]

    def _on_diagnostics(self, msg):
        ours = [s for s in msg.status
                if any(kv.key == 'node' and kv.value == self.fqn for kv in s.values)]
        if ours:
            self.diagnostics.append(ours)
            self.diagnostics_ns.append(stamp_ns(msg))

    def now_ns(self):
        """Node clock of the test (the same system clock as the node's)."""
        return self.node.get_clock().now().nanoseconds

    def spin_until(self, condition, timeout=TIMEOUT_S, every=None, period_s=0.05):
        """Spin until ``condition()``; call ``every()`` each ``period_s``. Returns the result."""
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while True:
            result = condition()
            if result:
                return result
            now = time.monotonic()
            if now > deadline:
                return result
            if every is not None and now >= next_call:
                every()
                next_call = now + period_s
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for_messages(self, store, count, timeout=TIMEOUT_S):
        """Wait until ``count`` more messages are in ``store``; returns them."""
        start = len(store)
        assert self.spin_until(lambda: len(store) >= start + count, timeout), \
            f'only {len(store) - start} of {count} messages within {timeout} s'
        return store[start:start + count]

    def wait_for_node(self, timeout=TIMEOUT_S):
        """Until the node's subscriptions and outputs match ours (discovery done)."""
        ok = self.spin_until(lambda: self.pose_pub.get_subscription_count() >= 1
                             and self.twist_pub.get_subscription_count() >= 1
                             and self.accel_pub.get_subscription_count() >= 1
                             and self.node.count_publishers(f'/{self.namespace}/'
                                                            'cylinder_joint_states') >= 1, timeout)
        assert ok, 'node did not appear'

    def latest_status(self, part):
        """The latest DiagnosticStatus '<node>: part' (or None)."""
        for report in reversed(self.diagnostics):
            for status in report:
                if status.name.endswith(f': {part}'):
                    return status
        return None

    def wait_for_status(self, part, predicate, timeout=TIMEOUT_S, every=None):
        """Wait for a report of ``part`` newer than now that satisfies ``predicate``
        (``every`` is called each 0.05 s meanwhile)."""
        start = len(self.diagnostics)

        def found():
            for report in self.diagnostics[start:]:
                for status in report:
                    if status.name.endswith(f': {part}') and predicate(status):
                        return status
            return None
        return self.spin_until(found, timeout, every=every)

    def wait_for_tracking(self, timeout=TIMEOUT_S, every=None, period_s=0.05):
        """Wait for a 'feasibility' report newer than now in state 'tracking' (the stream is the
        exact IK solution); returns its stamp (ns, node clock), or None. Every setpoint stamped
        after it comes from a tick after the report: exact as long as the target stays
        reachable within the limits. ``every`` is called each ``period_s`` meanwhile."""
        start = len(self.diagnostics)

        def found():
            for k in range(start, len(self.diagnostics)):
                if any(s.name.endswith(': feasibility') and values(s).get('state') == 'tracking'
                       for s in self.diagnostics[k]):
                    return self.diagnostics_ns[k]
            return None
        return self.spin_until(found, timeout, every=every, period_s=period_s)

    def close(self):
        """Destroy the probe node."""
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def call_service(probe, srv_type, name, request):
    """Call the node's service ``<node>/name`` (waiting for it); returns the response."""
    client = probe.node.create_client(srv_type, f'{probe.fqn}/{name}')
    try:
        assert probe.spin_until(client.service_is_ready), f'no {name} service'
        future = client.call_async(request)
        assert probe.spin_until(future.done), f'{name} did not answer'
        return future.result()
    finally:
        probe.node.destroy_client(client)


def set_parameters(probe, parameters):
    """Call the node's set_parameters service with rclpy Parameters; returns the list of
    SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in parameters])
    return call_service(probe, SetParameters, 'set_parameters', request).results


def get_parameter(probe, name):
    """The node's current value of ``name`` (get_parameters service)."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import Parameter
    response = call_service(probe, GetParameters, 'get_parameters',
                            GetParameters.Request(names=[name]))
    return Parameter.from_parameter_msg(ParameterMsg(name=name, value=response.values[0])).value


def change_state(probe, transition_id):
    """Request a lifecycle transition (lifecycle_msgs Transition id); returns its success."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    return call_service(probe, ChangeState, 'change_state', ChangeState.Request(
        transition=Transition(id=transition_id))).success


def lifecycle_state(probe):
    """The node's lifecycle state label ('unconfigured', 'inactive', 'active', ...)."""
    from lifecycle_msgs.srv import GetState
    return call_service(probe, GetState, 'get_state', GetState.Request()).current_state.label


def values(status):
    """KeyValues of a DiagnosticStatus as a dict."""
    return {kv.key: kv.value for kv in status.values}


def stamp_ns(msg):
    """Header stamp in ns."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def pose_msg(position, quaternion, stamp_ns_, frame_id='ring'):
    """A PoseStamped."""
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns_), 1_000_000_000)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(x) for x in position)
    q.x, q.y, q.z, q.w = (float(x) for x in quaternion)
    return msg


def vector_msg(cls, linear, angular):
    """A Twist or Accel."""
    msg = cls()
    msg.linear.x, msg.linear.y, msg.linear.z = (float(x) for x in linear)
    msg.angular.x, msg.angular.y, msg.angular.z = (float(x) for x in angular)
    return msg


def arrays(msg):
    """(positions, velocities, accelerations) of a JointTrajectory, as arrays."""
    point = msg.points[0]
    return (np.array(point.positions), np.array(point.velocities),
            np.array(point.accelerations))


def setpoint_time_ns(msg):
    """The time a JointTrajectory's values are for: stamp + time_from_start of its point."""
    d = msg.points[0].time_from_start
    return stamp_ns(msg) + d.sec * 1_000_000_000 + d.nanosec


def stream_faults(messages, machine):
    """Every broken stream rule over consecutive setpoints (shield_ik_core.stream_violations).

    Checked over each run of consecutive ticks (stamps one period apart). A gap in the received
    stamps is a tick the node missed or a message this process lost (a reliable writer keeps
    only its last 10 for a reader that lags): the rules of the pair around a lost message do
    not apply, so gaps split the runs. How many ticks a loaded machine misses is not checked
    (the node counts them; bench/bench_node.py measures them), but no consecutive pair at all
    would leave nothing checked, and is a fault itself.
    """
    from shield_ik_core.stream import stream_violations
    if len(messages) < 2:
        return []
    b = machine.limit_bounds
    times = np.array([setpoint_time_ns(m) for m in messages], dtype=np.int64)
    x, v, a = (np.array([arrays(m)[k] for m in messages]) for k in range(3))
    steps = np.diff(times)
    period = steps[steps > 0].min() if np.any(steps > 0) else 1
    cuts = np.flatnonzero(steps != period) + 1
    faults = []
    if len(cuts) == len(steps):
        faults.append(f'no two of {len(messages)} setpoints one period apart: nothing checked')
    for run in np.split(np.arange(len(times)), cuts):
        if len(run) >= 2:
            t = (times[run] - times[run[0]]) * 1e-9
            faults += [f'from message {run[0]}: {f}' for f in stream_violations(
                t, x[run], v[run], a[run], b.max_speed, b.max_accel, b.stroke_min,
                b.stroke_max)]
    return faults


def standstill_from(messages):
    """Index of the first of ``messages`` (JointTrajectory) from which every one is at rest
    (velocities and accelerations exactly 0) at the same strokes to the end, or None."""
    k = len(messages)
    last = None
    while k > 0:
        strokes, velocities, accelerations = arrays(messages[k - 1])
        if np.any(velocities != 0.0) or np.any(accelerations != 0.0) or (
                last is not None and np.any(strokes != last)):
            break
        last = strokes
        k -= 1
    return None if k == len(messages) else k


def ring_changes(probe):
    """The list ``ring_transforms`` messages arrive in (reliable, transient local, as the node)."""
    from geometry_msgs.msg import TransformStamped
    from rclpy.qos import DurabilityPolicy
    changes = []
    probe.node.create_subscription(
        TransformStamped, 'ring_transforms', changes.append,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return changes


class Tools:
    """The installed tools a test starts beside the node, in its namespace; ``close()`` all."""

    def __init__(self, tmp_path, namespace):
        self.tmp_path, self.namespace, self.started = tmp_path, namespace, {}

    def start(self, name, params):
        """Start ``lib/shield_ik_ros/<name>`` with ``params`` (no params file); the Process."""
        self.started[name] = Process(
            INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / name,
            self.tmp_path / f'{self.namespace}_{name}.log', namespace=self.namespace,
            params=params, params_file=None)
        return self.started[name]

    def close(self):
        for process in self.started.values():
            process.close()
