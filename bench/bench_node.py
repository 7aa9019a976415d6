#!/usr/bin/env python3
"""Benchmark of shield_ik_node's tick timing (issue 10, item 3); writes bench/results_node.md.

Run after building, in the project environment::

    . scripts/env.sh && python bench/bench_node.py            # about 11 minutes
    python bench/bench_node.py --quick                          # about 3 minutes, a short look
    python bench/bench_node.py --list                           # the configurations
    python bench/bench_node.py --configs '*-1k,*-1k-hog'        # only those (fnmatch patterns)
    python bench/bench_node.py --configs 'timer-1k,deadline-1k,deadline-100' \
        --baseline /tmp/nostream/install --baseline-name 'without the stream (2d82c4e)' \
        --output bench/results_stream_cost.md

Configurations, each ``--seconds`` in total (default 30), run in ``--rounds`` interleaved rounds
(default 3) so that a noisy spell of the shared machine hits all of them alike; at 1 kHz, each
idle and with a one-core CPU hog (a child ``python -c 'while True: pass'`` started for the
configuration and killed after it):

1. a bare rclpy timer (SingleThreadedExecutor, a callback that only records its timing);
2. a bare absolute-deadline thread: a thread sleeping with ``sleep_until_realtime_ns`` to grid
   deadlines under SCHED_FIFO 50, with ``mlockall``, ``gc.freeze`` and a 0.1 ms switch
   interval, recording the same quantities, beside an executor thread spinning an idle node:
   the best Python does here, the floor for the node's deadline mode;
3. the installed node in ``tick_mode`` 'timer' and in 'deadline' (``realtime_priority`` 50,
   ``lock_memory`` true), fed by ``fake_guidance`` (Eq. 37, 10 Hz, looping);

then the node in each mode at 1 kHz with a reliable subscriber of its setpoints
(``record_setpoints``), the node in each mode at 100 Hz against a bare timer at 100 Hz, the
node at 100 Hz as the tests run it (tick_mode 'deadline', normal scheduling) under a flood of
refused inputs (a child publishing 10,000 a second: zero quaternions, wrong frame ids, absurd
twists; test_node_bad_inputs.py's burst, which asserts behaviour only), idle and beside the
CPU hog, and the input-to-output latency of each mode at 1 kHz and 100 Hz: this script steps
the target pose by 10 um (small enough for the node's rate limits to let the next tick move)
at a random phase of the tick grid and times the first setpoint that moves toward it (seen
from this process, so the number includes this process's own receive latency: an upper
bound). The node runs open loop
(``require_feedback:=false`` when it has that parameter: no joint_states), as fed by guidance
alone. With ``--baseline INSTALL`` (another build, e.g. of an earlier commit), the node of
that install runs beside each chosen row 'node timer 1 kHz', 'node timer 100 Hz', 'node
deadline 1 kHz' and 'node deadline 100 Hz', in the same rounds, and the report states the
per-tick compute of this install against it (``--baseline-name`` labels it).

The node writes its raw per-tick timing (tick start on the node clock, start latency after its
grid stamp, compute time) and every garbage-collector pause to ``stats_file`` at shutdown; the
bare timer and thread record the same quantities the same way, so the ratios compare like with
like. Jitter is |period - nominal period| between successive tick starts; a missed tick is a
grid point with no tick (from the gaps between the ticks' grid stamps), in % of grid points.
Every node run also times its stop: SIGINT to exit, stats_file written (the process-level
tests only check that it stops by itself with status 0).
"""

import argparse
import dataclasses
from dataclasses import dataclass
import datetime
import fnmatch
import gc
import os
from pathlib import Path
import platform
import shlex
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def install_paths(install):
    """The executables' directory and the parameter file of a colcon install prefix."""
    install = Path(install)
    return (install / 'shield_ik_ros' / 'lib' / 'shield_ik_ros',
            install / 'shield_ik_ros' / 'share' / 'shield_ik_ros' / 'config' /
            'paper_machine.yaml')


LIB, PARAMS = install_paths(ROOT / 'install')      # --install changes both
BASELINE = None                                     # --baseline
BASELINE_NAME = 'baseline'
WARMUP_S = 2.0
FIFO_PRIORITY = 50
LATENCY_STEP_M = 1e-5           # target steps of the latency runs (see run_latency)
DEADLINE_ARGS = ['-p', 'tick_mode:=deadline', '-p', f'realtime_priority:={FIFO_PRIORITY}',
                 '-p', 'lock_memory:=true']


def open_loop_args():
    """Node arguments for a run fed by guidance alone (no joint_states), as before feedback."""
    from shield_ik_ros.parameters import NODE_PARAMETERS
    return ['-p', 'require_feedback:=false'] if 'require_feedback' in NODE_PARAMETERS else []


def env():
    e = dict(os.environ)
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    e.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    return e


def install_env(install):
    """:func:`env` with PYTHONPATH led by ``install``'s packages, checked.

    An installed executable is an entry-point script that imports the first ``shield_ik_ros``
    on the path: run from this tree's environment, another install's executable would run this
    tree's code.
    """
    install = Path(os.path.abspath(install))     # not resolved: a symlink install stays put
    e = env()
    paths = sorted(str(p) for p in install.glob('*/lib/python3*/site-packages'))
    e['PYTHONPATH'] = os.pathsep.join(paths + [e.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    done = subprocess.run(
        [sys.executable, '-c', 'import shield_ik_ros, shield_ik_core; '
         'print(shield_ik_ros.__file__); print(shield_ik_core.__file__)'],
        env=e, capture_output=True, text=True)
    where = done.stdout.split()
    if done.returncode or not all(Path(os.path.abspath(w)).is_relative_to(install)
                                  for w in where):
        raise SystemExit(f'{install}: its shield_ik_ros and shield_ik_core are not the ones '
                         f'imported ({where or done.stderr.strip()[-300:]})')
    return e


@dataclass(frozen=True)
class Config:
    """One measured configuration: ``kind`` 'bare timer', 'bare deadline', 'node' or 'latency'."""

    key: str
    name: str
    kind: str
    rate_hz: float
    mode: str = 'timer'             # the node's tick_mode
    hog: bool = False
    subscriber: bool = False
    gc_freeze: bool = True
    default: bool = True
    baseline: bool = False          # the --baseline install's node
    flood: bool = False             # beside a flood of refused inputs (run_flood)


def _configs():
    out = []
    for hog in (False, True):
        tail, suffix = (', CPU hog', '-hog') if hog else ('', '')
        out += [Config(f'bare-timer-1k{suffix}', f'bare rclpy timer 1 kHz{tail}', 'bare timer',
                       1000.0, hog=hog),
                Config(f'bare-deadline-1k{suffix}', f'bare deadline thread 1 kHz{tail}',
                       'bare deadline', 1000.0, hog=hog),
                Config(f'timer-1k{suffix}', f'node timer 1 kHz{tail}', 'node', 1000.0,
                       hog=hog),
                Config(f'deadline-1k{suffix}', f'node deadline 1 kHz{tail}', 'node', 1000.0,
                       'deadline', hog=hog)]
    out += [Config('timer-1k-sub', 'node timer 1 kHz, reliable subscriber', 'node', 1000.0,
                   subscriber=True),
            Config('deadline-1k-sub', 'node deadline 1 kHz, reliable subscriber', 'node',
                   1000.0, 'deadline', subscriber=True),
            Config('bare-timer-100', 'bare rclpy timer 100 Hz', 'bare timer', 100.0),
            Config('timer-100', 'node timer 100 Hz', 'node', 100.0),
            Config('deadline-100', 'node deadline 100 Hz', 'node', 100.0, 'deadline'),
            Config('timer-1k-nofreeze', 'node timer 1 kHz, gc_freeze false', 'node', 1000.0,
                   gc_freeze=False, default=False)]
    out += [Config(f'flood-100{suffix}', f'node deadline 100 Hz, normal scheduling, 10 kHz '
                   f'refused-input flood{tail}', 'node', 100.0, 'deadline', hog=hog, flood=True)
            for hog, tail, suffix in ((False, '', ''), (True, ', CPU hog', '-hog'))]
    # The --baseline install's node, beside the row of the same mode and rate (its name is
    # completed by --baseline-name).
    out += [Config(f'baseline-{key}', f'{mode} {rate}', 'node',
                   1000.0 if rate == '1 kHz' else 100.0, mode, default=False, baseline=True)
            for key, mode, rate in (('timer-1k', 'timer', '1 kHz'),
                                    ('timer-100', 'timer', '100 Hz'),
                                    ('deadline-1k', 'deadline', '1 kHz'),
                                    ('deadline-100', 'deadline', '100 Hz'))]
    for rate, tag in ((1000.0, '1k'), (100.0, '100')):
        for mode in ('timer', 'deadline'):
            out.append(Config(f'latency-{mode}-{tag}', f'node {mode} {rate:g} Hz', 'latency',
                              rate, mode))
    return out


CONFIGS = _configs()


def select(patterns):
    """The configurations matching comma-separated fnmatch ``patterns`` ('default': the rest).

    Never the baseline-* rows: --baseline adds those beside the rows they compare with.
    """
    pool = [c for c in CONFIGS if not c.baseline]
    if patterns in (None, '', 'default'):
        return [c for c in pool if c.default]
    chosen = []
    for pattern in patterns.split(','):
        hits = [c for c in pool if fnmatch.fnmatch(c.key, pattern.strip())]
        if not hits:
            raise SystemExit(f'--configs: {pattern!r} matches none of '
                             f'{", ".join(c.key for c in pool)}')
        chosen += [c for c in hits if c not in chosen]
    return [c for c in CONFIGS if c in chosen]      # in the table's order


# ---------------------------------------------------------------------------- bare baselines
def _save(out, start, latency, compute, count, period_ns):
    np.savez(out, start_ns=start[:count], latency_ns=latency[:count],
             compute_ns=compute[:count], period_ns=np.int64(period_ns),
             gc_pauses=np.zeros((0, 2), np.int64), missed_total=np.int64(-1))


def bare_timer(rate_hz, seconds, out):
    """A bare rclpy timer recording what the node records (child process mode)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node('bare_timer')
    n_max = int(rate_hz * (seconds + 5))
    start = np.zeros(n_max, np.int64)
    latency = np.zeros(n_max, np.int64)
    compute = np.zeros(n_max, np.int64)
    count = [0]
    clock = node.get_clock()
    timer = None

    def on_timer():
        t0 = time.perf_counter_ns()
        now = clock.now().nanoseconds
        lat = max(0, timer.timer_period_ns - timer.time_until_next_call())
        i = count[0]
        if i < n_max:
            start[i], latency[i] = now, lat
            compute[i] = time.perf_counter_ns() - t0
            count[0] = i + 1

    timer = node.create_timer(1.0 / rate_hz, on_timer)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    _save(out, start, latency, compute, count[0], timer.timer_period_ns)
    node.destroy_node()
    rclpy.try_shutdown()


def bare_deadline(rate_hz, seconds, out):
    """A bare absolute-deadline tick thread beside an executor spinning an idle node (child).

    The thread does what the node's deadline loop does minus the work: sleep to the next grid
    point, read the node clock, take the latest grid point at or before it, record.
    """
    import threading
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from shield_ik_ros.realtime import lock_memory, set_fifo_priority, sleep_until_realtime_ns
    rclpy.init()
    node = rclpy.create_node('bare_deadline')
    problems = [lock_memory()]
    sys.setswitchinterval(1e-4)     # as the node: bounds the wait for the GIL
    n_max = int(rate_hz * (seconds + 5))
    start = np.zeros(n_max, np.int64)
    latency = np.zeros(n_max, np.int64)
    compute = np.zeros(n_max, np.int64)
    count = [0]
    clock = node.get_clock()
    period = int(round(1e9 / rate_hz))
    stop_flag = [False]

    def loop():
        problems.append(set_fifo_priority(FIFO_PRIORITY))
        origin = clock.now().nanoseconds
        k = 0
        while not stop_flag[0]:
            sleep_until_realtime_ns(origin + (k + 1) * period)
            t0 = time.perf_counter_ns()
            now = clock.now().nanoseconds
            k = max(k + 1, (now - origin) // period)
            i = count[0]
            if i < n_max:
                start[i], latency[i] = now, now - (origin + k * period)
                compute[i] = time.perf_counter_ns() - t0
                count[0] = i + 1

    thread = threading.Thread(target=loop, daemon=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread.start()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    stop_flag[0] = True
    thread.join(1.0)
    for problem in problems:
        if problem:
            print(f'bare deadline: {problem}', file=sys.stderr)
    _save(out, start, latency, compute, count[0], period)
    node.destroy_node()
    rclpy.try_shutdown()


#: The flood's message rate (test_node_bad_inputs.py's burst), Hz.
FLOOD_HZ = 10_000.0


def run_flood(seconds, out):
    """Publish refused inputs at FLOOD_HZ for ``seconds`` (child process mode); the count sent
    and the time it took go to ``out`` (two numbers)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, Twist
    from shield_ik_ros.qos import INPUT_QOS
    rclpy.init()
    node = rclpy.create_node('input_flood')
    pose_pub = node.create_publisher(PoseStamped, 'target_pose', INPUT_QOS)
    twist_pub = node.create_publisher(Twist, 'target_twist', INPUT_QOS)
    zero_quaternion, wrong_frame, absurd = PoseStamped(), PoseStamped(), Twist()
    zero_quaternion.header.frame_id = 'ring'          # orientation all zero: bad_quaternion
    wrong_frame.header.frame_id = 'map'
    wrong_frame.pose.orientation.w = 1.0
    absurd.angular.z = 1e160                          # out_of_bounds
    clock = node.get_clock()
    start = time.monotonic()
    sent = 0
    while time.monotonic() < start + seconds:
        kind = sent % 3
        if kind == 2:
            twist_pub.publish(absurd)
        else:
            msg = zero_quaternion if kind == 0 else wrong_frame
            msg.header.stamp = clock.now().to_msg()
            pose_pub.publish(msg)
        sent += 1
        while time.monotonic() < start + sent / FLOOD_HZ:    # pacing, as the test's burst
            pass
    Path(out).write_text(f'{sent} {time.monotonic() - start}\n', encoding='utf-8')
    node.destroy_node()
    rclpy.try_shutdown()


# ---------------------------------------------------------------------------- statistics
def tick_stats(paths):
    """Statistics of the stats files of one configuration's rounds (warm-up dropped)."""
    jitter, latency, compute, gc_pauses = [], [], [], []
    ticks = expected = missed = 0
    span_s = 0.0
    stop_s, flood_sent, flood_s, lowest_1s = [], 0, 0.0, []
    for path in paths:
        side = Path(f'{path}.stop')
        if side.exists():
            stop_s.append(float(side.read_text(encoding='utf-8')))
        side = Path(f'{path}.flood')
        if side.exists():
            n, t = side.read_text(encoding='utf-8').split()
            flood_sent, flood_s = flood_sent + int(n), flood_s + float(t)
        d = np.load(path)
        start = d['start_ns']
        keep = start >= start[0] + WARMUP_S * 1e9
        start, lat = start[keep], d['latency_ns'][keep]
        period = int(d['period_ns'])
        jitter.append(np.abs(np.diff(start) - period) * 1e-3)
        latency.append(lat * 1e-3)
        compute.append(d['compute_ns'][keep] * 1e-3)
        gc_pauses.append(d['gc_pauses'])
        span = (start[-1] - start[0]) * 1e-9
        span_s += span
        # Ticks in each whole second of the window (the tests' burst lasts about one).
        edges = np.arange(start[0], start[-1], 1_000_000_000)
        if len(edges) > 1:
            lowest_1s.append(int(np.diff(np.searchsorted(start, edges)).min()))
        ticks += len(start) - 1
        # Grid points with no tick: from the ticks' grid stamps (start - latency).
        gaps = np.rint(np.diff(start - lat) / period).astype(np.int64)
        expected += int(np.sum(gaps))
        missed += int(np.sum(np.maximum(gaps - 1, 0)))
    jitter, latency, compute = (np.concatenate(x) for x in (jitter, latency, compute))
    gc_pauses = np.concatenate(gc_pauses)
    return {
        'ticks': ticks, 'expected': expected, 'missed': missed,
        'missed_pct': 100.0 * missed / expected,
        'rate_hz': ticks / span_s,
        'jitter_us': np.percentile(jitter, [50, 99, 100]),
        'latency_us': np.percentile(latency, [50, 99, 100]),
        'compute_us': np.percentile(compute, [50, 99, 100]),
        'compute_over_200us': int(np.sum(compute > 200.0)),
        'gc_count': len(gc_pauses),
        'gc_by_generation': {g: int(np.sum(gc_pauses[:, 0] == g)) for g in (0, 1, 2)}
        if len(gc_pauses) else {},
        'gc_max_us': float(gc_pauses[:, 1].max() * 1e-3) if len(gc_pauses) else 0.0,
        'stop_s': stop_s,
        'flood_hz': flood_sent / flood_s if flood_s else None,
        'lowest_1s_ticks': min(lowest_1s) if lowest_1s else None,
    }


# ---------------------------------------------------------------------------- phases
def stop(proc, timeout=10):
    """SIGINT, then a kill after ``timeout``; seconds from the signal to its exit (None: it had
    exited already, or was killed)."""
    if proc.poll() is not None:
        return None
    start = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None
    return time.monotonic() - start


def run_bare(config, seconds, tmp, tag):
    out = tmp / f'{config.key}_{tag}.npz'
    flag = '--bare' if config.kind == 'bare timer' else '--bare-deadline'
    subprocess.run([sys.executable, __file__, flag, str(config.rate_hz), str(seconds), str(out)],
                   env=env(), check=True)
    return out


def baseline_open_loop_args(cache={}):
    """open_loop_args() for the --baseline node: an older node refuses unknown parameters."""
    if 'args' not in cache:
        has = subprocess.run(
            [sys.executable, '-c', 'from shield_ik_ros.parameters import NODE_PARAMETERS; '
             "print('require_feedback' in NODE_PARAMETERS)"],
            env=install_env(BASELINE), capture_output=True, text=True, check=True).stdout
        cache['args'] = ['-p', 'require_feedback:=false'] if has.strip() == 'True' else []
    return cache['args']


def run_node(config, seconds, tmp, tag):
    out = tmp / f'{config.key}_{tag}.npz'
    log = open(tmp / f'{config.key}_{tag}.log', 'w')
    recorder = None
    if config.subscriber:
        # A reliable subscriber of cylinder_setpoints (and best effort of the joint states), in
        # its own process on the same 2 cores, as a controller would be.
        recorder = subprocess.Popen(
            [str(LIB / 'record_setpoints'), '--ros-args', '-p', f'output:={tmp / "rec.npz"}'],
            env=env(), stdout=log, stderr=subprocess.STDOUT)
    lib, params = install_paths(BASELINE) if config.baseline else (LIB, PARAMS)
    node = subprocess.Popen(
        [str(lib / 'shield_ik_node'), '--ros-args', '--params-file', str(params),
         '-p', f'rate_hz:={config.rate_hz}', '-p', f'stats_file:={out}',
         '-p', f'gc_freeze:={"true" if config.gc_freeze else "false"}']
        + (baseline_open_loop_args() if config.baseline else open_loop_args())
        + (['-p', 'tick_mode:=deadline'] if config.flood else
           DEADLINE_ARGS if config.mode == 'deadline' else []),
        env=install_env(BASELINE) if config.baseline else env(), stdout=log,
        stderr=subprocess.STDOUT)
    guidance = subprocess.Popen(
        [str(LIB / 'fake_guidance'), '--ros-args', '-p', 'loop:=true',
         '-p', 'wait_for_subscribers:=1'], env=env(), stdout=log, stderr=subprocess.STDOUT)
    flood = None
    if config.flood:
        flood = subprocess.Popen([sys.executable, __file__, '--flood', str(seconds + 1.0),
                                  f'{out}.flood'], env=env(), stdout=log,
                                 stderr=subprocess.STDOUT)
    try:
        time.sleep(seconds + 1.0)      # start-up, then the measured window
    finally:
        if flood is not None:
            try:
                flood.wait(30)         # it ends by itself, having written its count
            except subprocess.TimeoutExpired:
                stop(flood)
        stop(guidance)
        stopped = stop(node)
        if recorder is not None:
            stop(recorder)
        log.close()
    if stopped is not None:
        Path(f'{out}.stop').write_text(f'{stopped}\n', encoding='utf-8')
    return out


def run_config(config, seconds, tmp, tag):
    """One round of one configuration, with its CPU hog if it has one."""
    hog = None
    if config.hog:
        # One core busy at normal priority, for this configuration only.
        hog = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    try:
        if config.kind == 'node':
            return run_node(config, seconds, tmp, tag)
        return run_bare(config, seconds, tmp, tag)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def run_latency(config, samples, tmp):
    """Step the target back and forth; time the first setpoint that moves toward each new one.

    The steps are small (``LATENCY_STEP_M`` along the advance axis) so that the node's speed and
    acceleration limits let the first tick after the input move the strokes; the node is at
    rest (identical setpoints) before each step.
    """
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from shield_ik_core import default_machine, solve
    from trajectory_msgs.msg import JointTrajectory

    log = open(tmp / f'{config.key}.log', 'w')
    node_proc = subprocess.Popen(
        [str(LIB / 'shield_ik_node'), '--ros-args', '--params-file', str(PARAMS),
         '-p', f'rate_hz:={config.rate_hz}', '-p', 'input_timeout_s:=5.0',
         '-r', '__ns:=/latency'] + open_loop_args()
        + (DEADLINE_ARGS if config.mode == 'deadline' else []),
        env=env(), stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    probe = rclpy.create_node('latency_probe', namespace='/latency')
    pub = probe.create_publisher(PoseStamped, 'target_pose', 10)
    received = []
    probe.create_subscription(
        JointTrajectory, 'cylinder_setpoints',
        lambda m: received.append((time.perf_counter_ns(), m.points[0].positions[0])),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    machine = default_machine()
    p0 = machine.retracted_position() + [0.5, 0.0, 0.0]
    xs = (0.0, LATENCY_STEP_M)
    strokes = [float(solve(machine, p0 + [x, 0, 0], [0, 0, 0, 1]).strokes[0]) for x in xs]

    def spin_for(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.01)

    def at_rest(timeout_s=2.0):
        """The stroke once the last 5 setpoints are identical (None: never at rest)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.01)
            last = [s0 for _, s0 in received[-5:]]
            if len(last) == 5 and max(last) == min(last):
                return last[-1]
        return None

    latencies = []
    rng = np.random.default_rng(0)
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.05)
        for k in range(samples + 2):
            which = k % 2
            msg = PoseStamped()
            msg.header.frame_id = 'ring'
            msg.header.stamp = probe.get_clock().now().to_msg()
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
                float(v) for v in p0 + [xs[which], 0, 0])
            msg.pose.orientation.w = 1.0
            steady = at_rest() if k >= 2 else None
            # At a random phase of the tick grid (at_rest returns just after a setpoint).
            time.sleep(rng.uniform(0.0, 1.0 / config.rate_hz))
            received.clear()
            t_pub = time.perf_counter_ns()
            pub.publish(msg)
            seen = None
            end = time.monotonic() + 2.0
            while steady is not None and seen is None and time.monotonic() < end:
                rclpy.spin_once(probe, timeout_sec=0.01)
                for t_rx, s0 in received:
                    if (s0 - steady) * (strokes[which] - steady) > 0:
                        seen = t_rx
                        break
            if seen is not None:                  # the first two also wait for discovery
                latencies.append((seen - t_pub) * 1e-3)
            spin_for(0.05)
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        stop(node_proc)
        log.close()
    lat = np.array(latencies)
    return {'samples': len(lat), 'lost': samples - len(lat),
            'latency_us': np.percentile(lat, [50, 99, 100]) if len(lat) else [np.nan] * 3}


# ---------------------------------------------------------------------------- report
def machine_text():
    cpu = 'unknown CPU'
    try:
        for line in open('/proc/cpuinfo', encoding='utf-8'):
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    import rclpy
    version = getattr(rclpy, '__version__', None)
    if version is None:
        try:
            from importlib.metadata import version as v
            version = v('rclpy')
        except Exception:  # noqa: BLE001 (only for the report)
            version = 'unknown'
    return (f'{os.cpu_count()} cores, {cpu}; Linux {platform.release()}; Python '
            f'{platform.python_version()}; rclpy {version}; RMW '
            f'{os.environ.get("RMW_IMPLEMENTATION", "default")}; load average at start '
            f'{" ".join(f"{x:.2f}" for x in os.getloadavg())}')


def build_text():
    """Which build ran: the install's node module time and the tree's commit."""
    import shield_ik_ros.node
    path = Path(shield_ik_ros.node.__file__)
    when = datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.timezone.utc)
    try:
        head = subprocess.run(['git', '-C', str(ROOT), 'log', '-1', '--format=%h'],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(ROOT), 'status', '--porcelain', '--', 'src'],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        head, dirty = 'unknown', ''
    return (f'`shield_ik_ros` from {path.parents[5]}, node.py installed '
            f'{when:%Y-%m-%d %H:%M} UTC; tree at {head}'
            f'{" (with uncommitted changes under src/)" if dirty else ""} at the start')


def fmt(values, digits=0):
    return ' / '.join(f'{v:.{digits}f}' for v in values)


def _ratio(a, b):
    return a / b if b > 0 else (0.0 if a == 0 else float('inf'))


def _verdict(ok):
    return 'met' if ok else '**missed**'


def goal_lines(by):
    """The issue's goals at 1 kHz for each tick mode, against the bare timer of the same run."""
    bare, floor = by.get('bare-timer-1k'), by.get('bare-deadline-1k')
    lines = []
    for mode in ('timer', 'deadline'):
        node, hog = by.get(f'{mode}-1k'), by.get(f'{mode}-1k-hog')
        if node is None:
            continue
        lines.append(f'- node, tick_mode {mode}:')
        if bare is not None:
            r = _ratio(node['missed_pct'], bare['missed_pct'])
            lines.append(f"  - missed ticks {node['missed_pct']:.3f} % vs bare rclpy timer "
                         f"{bare['missed_pct']:.3f} % = {r:.2f}x (goal <= 0.5x): "
                         f'{_verdict(r <= 0.5)}.')
            r = _ratio(node['jitter_us'][1], bare['jitter_us'][1])
            lines.append(f"  - p99 period jitter {node['jitter_us'][1]:.0f} us vs "
                         f"{bare['jitter_us'][1]:.0f} us = {r:.2f}x (goal <= 0.6x): "
                         f'{_verdict(r <= 0.6)}.')
        c99 = node['compute_us'][1]
        lines.append(f'  - callback compute p99 {c99:.0f} us = {c99 / 200:.2f}x the goal 200 us'
                     f": {_verdict(c99 <= 200)} ({node['compute_over_200us']} ticks over).")
        if hog is not None:
            lines.append(f"  - under the CPU hog: missed {hog['missed_pct']:.3f} % = "
                         f"{hog['missed_pct']:.2f}x the goal 1 %: "
                         f"{_verdict(hog['missed_pct'] <= 1.0)}.")
    for key in ('timer-1k', 'timer-100', 'deadline-1k', 'deadline-100'):
        node, before = by.get(key), by.get(f'baseline-{key}')
        if node is None or before is None:
            continue
        (a50, a99), (b50, b99) = node['compute_us'][:2], before['compute_us'][:2]
        lines.append(f'- per-tick compute, {key}: p50 / p99 {a50:.0f} / {a99:.0f} us against '
                     f'{b50:.0f} / {b99:.0f} us for the node {BASELINE_NAME} = '
                     f'{_ratio(a50, b50):.2f}x / {_ratio(a99, b99):.2f}x.')
    if floor is not None and bare is not None:
        lines.append(
            f"- the floor, bare deadline thread: missed {floor['missed_pct']:.3f} % "
            f"({_ratio(floor['missed_pct'], bare['missed_pct']):.2f}x the bare timer), p99 "
            f"jitter {floor['jitter_us'][1]:.0f} us "
            f"({_ratio(floor['jitter_us'][1], bare['jitter_us'][1]):.2f}x).")
    return lines


def report(results, args, started):
    cmd = shlex.join(['python', 'bench/bench_node.py'] + args.argv)
    lines = [
        '# shield_ik_node tick benchmark',
        '',
        f'Generated by `{cmd}` ({args.seconds:g} s per configuration in {args.rounds} '
        f'interleaved rounds) on {started} UTC, {results["minutes"]:.1f} minutes in all.',
        f'Machine: {machine_text()}. The machine is shared (other jobs may run): compare the',
        'node with the baselines measured in the same run, not with other runs.',
        f'Build: {results["build"]}.',
        '',
        'Node: installed `shield_ik_node`, default machine (27 cylinders), fed by `fake_guidance`',
        '(Eq. 37, 10 Hz, looping), open loop (`require_feedback:=false`, no joint_states),',
        "stats from its own `stats_file`; 'deadline' rows run with",
        f'`realtime_priority:={FIFO_PRIORITY}` and `lock_memory:=true`. No subscriber of its',
        'outputs unless the row says so (`record_setpoints`: reliable on the setpoints, best',
        'effort on the joint states, a Python process on the same 2 cores). Bare rclpy timer: a',
        'callback that only records its timing. Bare deadline thread: the same recording in a',
        f'thread sleeping to absolute grid deadlines under SCHED_FIFO {FIFO_PRIORITY}, mlockall,',
        'gc.freeze, switch interval 0.1 ms, beside an executor spinning an idle node. CPU hog: a',
        "child `python -c 'while True: pass'` (normal priority) for the configuration. Each",
        'process is started anew each round and its first 2 s dropped; statistics pool the',
        'rounds. Missed: grid points with no tick, % of grid points. Units: us.',
        '',
    ]
    if results['ticks']:
        lines += [
            '| run | ticks | missed (%) | achieved Hz | jitter p50 / p99 / max | start latency '
            'p50 / p99 / max | compute p50 / p99 / max | GC collections (gen 0/1/2), max pause |',
            '|---|---|---|---|---|---|---|---|']
    for config, r in results['ticks']:
        gens = r['gc_by_generation']
        gc_text = (f"{r['gc_count']} ({gens.get(0, 0)}/{gens.get(1, 0)}/{gens.get(2, 0)}), "
                   f"{r['gc_max_us']:.0f} us" if config.kind == 'node' else 'n/a')
        lines.append(f"| {config.name} | {r['ticks']} | {r['missed']} ({r['missed_pct']:.3f}) | "
                     f"{r['rate_hz']:.2f} | {fmt(r['jitter_us'])} | {fmt(r['latency_us'])} | "
                     f"{fmt(r['compute_us'], 1)} | {gc_text} |")
    floods = [(c, r) for c, r in results['ticks'] if c.flood]
    if floods:
        lines += ['', '## Refused-input flood (100 Hz)', '',
                  'The node as the process-level tests run it, beside a child publishing '
                  'refused inputs; the fewest ticks in any whole second of the measured windows '
                  '(100 at the full rate):', '',
                  '| run | flood sent (Hz) | missed (%) | fewest ticks in 1 s |',
                  '|---|---|---|---|']
        for config, r in floods:
            sent = f"{r['flood_hz']:.0f}" if r['flood_hz'] else 'n/a'
            lines.append(f"| {config.name} | {sent} | {r['missed_pct']:.3f} | "
                         f"{r['lowest_1s_ticks']} |")
    stops = [(c, r['stop_s']) for c, r in results['ticks'] if c.kind == 'node' and r['stop_s']]
    if stops:
        lines += ['', '## Stop on SIGINT', '',
                  'From SIGINT to the exit of the node (stats_file written), each round, s:', '',
                  '| run | rounds | max | each |', '|---|---|---|---|']
        for config, times in stops:
            lines.append(f"| {config.name} | {len(times)} | {max(times):.3f} | "
                         f"{' '.join(f'{t:.3f}' for t in times)} |")
    by = {config.key: r for config, r in results['ticks']}
    goals = goal_lines(by)
    if goals:
        lines += ['', '## Against the goals (1 kHz, this run)', ''] + goals
    if results['latency']:
        lines += ['', '## Input-to-output latency', '',
                  f'From publishing a step of target_pose ({LATENCY_STEP_M * 1e6:g} um along the '
                  'advance axis, at a random phase of the tick grid, from this process) to '
                  'receiving the first setpoint that moves toward it (in this process, whose '
                  'own receive latency is included), microseconds:', '',
                  '| node | samples | lost | p50 / p99 / max |', '|---|---|---|---|']
        for config, r in results['latency']:
            lines.append(f"| {config.name} | {r['samples']} | {r['lost']} | "
                         f"{fmt(r['latency_us'])} |")
    return '\n'.join(lines) + '\n'


def main():
    global LIB, PARAMS, BASELINE, BASELINE_NAME, CONFIGS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measured seconds per configuration, all rounds (default 30)')
    parser.add_argument('--rounds', type=int, default=None, help='interleaved rounds (3)')
    parser.add_argument('--latency-samples', type=int, default=None, help='per latency run (40)')
    parser.add_argument('--quick', action='store_true',
                        help='a short look: 8 s per configuration in 2 rounds, 10 latency samples')
    parser.add_argument('--configs', default='default',
                        help="comma-separated fnmatch patterns of configuration keys (--list)")
    parser.add_argument('--list', action='store_true', help='list the configurations and exit')
    parser.add_argument('--output', default=str(ROOT / 'bench' / 'results_node.md'))
    parser.add_argument('--install', default=str(ROOT / 'install'),
                        help='colcon install prefix to run (source its setup.bash first), for '
                        'example a copy that a rebuild cannot change during the run')
    parser.add_argument('--baseline', metavar='INSTALL', default=None,
                        help='install prefix of another build of the node (e.g. of an earlier '
                        'commit): adds its baseline-* rows beside the chosen rows of the same '
                        'mode and rate')
    parser.add_argument('--baseline-name', default='baseline',
                        help="what the baseline is, for the report (e.g. 'without the stream "
                        "(2d82c4e)')")
    parser.add_argument('--bare', nargs=3, metavar=('RATE', 'SECONDS', 'OUT'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--bare-deadline', nargs=3, metavar=('RATE', 'SECONDS', 'OUT'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--flood', nargs=2, metavar=('SECONDS', 'OUT'), help=argparse.SUPPRESS)
    argv = sys.argv[1:]
    args = parser.parse_args(argv)
    if args.flood:
        return run_flood(float(args.flood[0]), args.flood[1])
    if args.bare or args.bare_deadline:
        gc.freeze()
        fn, a = (bare_timer, args.bare) if args.bare else (bare_deadline, args.bare_deadline)
        return fn(float(a[0]), float(a[1]), a[2])
    if args.list:
        for c in CONFIGS:
            print(f'{c.key:22s} {c.name}{"" if c.default else "  (not in the default set)"}')
        return 0
    quick = (8.0, 2, 10) if args.quick else (30.0, 3, 40)
    args.seconds = quick[0] if args.seconds is None else args.seconds
    args.rounds = quick[1] if args.rounds is None else args.rounds
    args.latency_samples = quick[2] if args.latency_samples is None else args.latency_samples
    args.argv = [a for i, a in enumerate(argv)       # the command, minus where it wrote
                 if not a.startswith('--output') and (i == 0 or argv[i - 1] != '--output')]
    LIB, PARAMS = install_paths(args.install)
    BASELINE, BASELINE_NAME = args.baseline, args.baseline_name
    CONFIGS = [dataclasses.replace(c, name=f'node {BASELINE_NAME}, {c.name}') if c.baseline
               else c for c in CONFIGS]
    if not (LIB / 'shield_ik_node').exists():
        raise SystemExit(f'{LIB}/shield_ik_node missing: build first (. scripts/env.sh)')
    import shield_ik_ros
    if not Path(shield_ik_ros.__file__).resolve().is_relative_to(Path(args.install).resolve()):
        raise SystemExit(f'shield_ik_ros is imported from {shield_ik_ros.__file__}, not from '
                         f'{args.install}: source {args.install}/setup.bash')
    results = {'ticks': [], 'latency': []}
    chosen = select(args.configs)
    if BASELINE is not None:
        install_env(BASELINE)               # fails early if its packages would not be used
        keys = {c.key for c in chosen}
        chosen = [c for c in CONFIGS if c in chosen
                  or (c.baseline and c.key.removeprefix('baseline-') in keys)]
    ticks = [c for c in chosen if c.kind != 'latency']
    latency = [c for c in chosen if c.kind == 'latency']
    started = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M')
    results['build'] = build_text()         # at the start: the tree may change during the run
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # Interleaved rounds, so that a noisy spell of the shared machine hits every
        # configuration alike; each configuration gets `seconds` in total.
        files = {c.key: [] for c in ticks}
        per_round = args.seconds / args.rounds + WARMUP_S
        for r in range(args.rounds):
            for c in ticks:
                print(f'[{time.monotonic() - t_start:5.0f} s] round {r + 1}/{args.rounds}: '
                      f'{c.name} for {per_round:g} s', flush=True)
                files[c.key].append(run_config(c, per_round, tmp, r))
        results['ticks'] = [(c, tick_stats(files[c.key])) for c in ticks]
        for c in latency:
            print(f'[{time.monotonic() - t_start:5.0f} s] latency: {c.name}', flush=True)
            results['latency'].append((c, run_latency(c, args.latency_samples, tmp)))
    results['minutes'] = (time.monotonic() - t_start) / 60.0
    text = report(results, args, started)
    Path(args.output).write_text(text, encoding='utf-8')
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
