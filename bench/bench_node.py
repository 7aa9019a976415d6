#!/usr/bin/env python3
"""Benchmark of shield_ik_node's tick timing (issue 3, section 6); writes bench/results_node.md.

Run after building, in the project environment::

    . scripts/env.sh && python bench/bench_node.py            # about 6 minutes
    python bench/bench_node.py --seconds 6 --rounds 2           # quick look

Configurations, each ``--seconds`` in total (default 30), run in ``--rounds`` interleaved rounds
(default 3) so that a noisy spell of the shared machine hits all of them alike:

1. a bare rclpy timer (SingleThreadedExecutor, empty callback that only records its timing) and
   the installed node fed by ``fake_guidance`` (Eq. 37, 10 Hz, looping), at 100 Hz and 1 kHz;
2. the node at 1 kHz with ``gc_freeze:=false``;
3. the node at 100 Hz and 1 kHz with a reliable subscriber of its setpoints (``record_setpoints``);

then the input-to-output latency at 1 kHz and 100 Hz: this script publishes a new target pose
and times the first setpoint that carries its strokes (seen from this process, so the number
includes this process's own receive latency: an upper bound).

The node writes its raw per-tick timing (callback start on the node clock, start latency after
the scheduled time, compute time) and every garbage-collector pause to ``stats_file`` at
shutdown; the bare timer records the same quantities the same way, so the jitter ratio compares
like with like. Jitter is |period - nominal period| between successive callback starts.
"""

import argparse
import datetime
import gc
import os
from pathlib import Path
import platform
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / 'install' / 'shield_ik_ros' / 'lib' / 'shield_ik_ros'
PARAMS = ROOT / 'install' / 'shield_ik_ros' / 'share' / 'shield_ik_ros' / 'config' / \
    'paper_machine.yaml'
WARMUP_S = 2.0


def env():
    e = dict(os.environ)
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    e.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    return e


# ---------------------------------------------------------------------------- bare timer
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
    k = count[0]
    np.savez(out, start_ns=start[:k], latency_ns=latency[:k], compute_ns=compute[:k],
             period_ns=np.int64(timer.timer_period_ns), gc_pauses=np.zeros((0, 2), np.int64),
             missed_total=np.int64(-1))
    node.destroy_node()
    rclpy.try_shutdown()


# ---------------------------------------------------------------------------- statistics
def tick_stats(paths):
    """Statistics of the stats files of one configuration's rounds (warm-up dropped)."""
    jitter, latency, compute, gc_pauses = [], [], [], []
    ticks = expected = missed = 0
    span_s = 0.0
    for path in paths:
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
        ticks += len(start) - 1
        expected += int(round(span * 1e9 / period))
        # Grid points with no callback: from the scheduled times (start - latency).
        gaps = np.rint(np.diff(start - lat) / period).astype(np.int64)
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
        'gc_p50_us': float(np.median(gc_pauses[:, 1]) * 1e-3) if len(gc_pauses) else 0.0,
        'gc_total_ms': float(gc_pauses[:, 1].sum() * 1e-6) if len(gc_pauses) else 0.0,
    }


# ---------------------------------------------------------------------------- phases
def stop(proc, timeout=10):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_bare(rate_hz, seconds, tmp, tag):
    out = tmp / f'bare_{rate_hz:g}_{tag}.npz'
    subprocess.run([sys.executable, __file__, '--bare', str(rate_hz), str(seconds), str(out)],
                   env=env(), check=True)
    return out


def run_node(rate_hz, seconds, tmp, tag, gc_freeze=True, subscriber=False):
    out = tmp / f'node_{rate_hz:g}_{gc_freeze}_{subscriber}_{tag}.npz'
    log = open(tmp / f'node_{rate_hz:g}_{gc_freeze}_{subscriber}_{tag}.log', 'w')
    recorder = None
    if subscriber:
        # A reliable subscriber of cylinder_setpoints (and best effort of the joint states), in
        # its own process on the same 2 cores, as a controller would be.
        recorder = subprocess.Popen(
            [str(LIB / 'record_setpoints'), '--ros-args', '-p', f'output:={tmp / "rec.npz"}'],
            env=env(), stdout=log, stderr=subprocess.STDOUT)
    node = subprocess.Popen(
        [str(LIB / 'shield_ik_node'), '--ros-args', '--params-file', str(PARAMS),
         '-p', f'rate_hz:={rate_hz}', '-p', f'stats_file:={out}',
         '-p', f'gc_freeze:={"true" if gc_freeze else "false"}'],
        env=env(), stdout=log, stderr=subprocess.STDOUT)
    guidance = subprocess.Popen(
        [str(LIB / 'fake_guidance'), '--ros-args', '-p', 'loop:=true',
         '-p', 'wait_for_subscribers:=1'], env=env(), stdout=log, stderr=subprocess.STDOUT)
    try:
        time.sleep(seconds + 1.0)      # start-up, then the measured window
    finally:
        stop(guidance)
        stop(node)
        if recorder is not None:
            stop(recorder)
        log.close()
    return out


def run_latency(rate_hz, samples, tmp):
    """Publish alternating targets; time the first setpoint that carries each new one."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from shield_ik_core import default_machine, solve
    from trajectory_msgs.msg import JointTrajectory

    log = open(tmp / f'latency_{rate_hz:g}.log', 'w')
    node_proc = subprocess.Popen(
        [str(LIB / 'shield_ik_node'), '--ros-args', '--params-file', str(PARAMS),
         '-p', f'rate_hz:={rate_hz}', '-p', 'input_timeout_s:=5.0',
         '-r', '__ns:=/latency'], env=env(), stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    probe = rclpy.create_node('latency_probe', namespace='/latency')
    pub = probe.create_publisher(PoseStamped, 'target_pose', 10)
    received = []
    probe.create_subscription(
        JointTrajectory, 'cylinder_setpoints',
        lambda m: received.append((time.perf_counter_ns(), m.points[0].positions[0])),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    machine = default_machine()
    p0 = machine.retracted_position()
    strokes = [float(solve(machine, p0 + [x, 0, 0], [0, 0, 0, 1]).strokes[0])
               for x in (0.5, 0.6)]
    latencies = []
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.05)
        for k in range(samples + 2):
            which = k % 2
            msg = PoseStamped()
            msg.header.frame_id = 'ring'
            msg.header.stamp = probe.get_clock().now().to_msg()
            msg.pose.position.x = float(p0[0] + (0.5, 0.6)[which])
            msg.pose.orientation.w = 1.0
            received.clear()
            t_pub = time.perf_counter_ns()
            pub.publish(msg)
            seen = None
            end = time.monotonic() + 2.0
            while seen is None and time.monotonic() < end:
                rclpy.spin_once(probe, timeout_sec=0.01)
                for t_rx, s0 in received:
                    if abs(s0 - strokes[which]) < 1e-9:
                        seen = t_rx
                        break
            if seen is not None and k >= 2:       # the first two also wait for discovery
                latencies.append((seen - t_pub) * 1e-3)
            # Let the node settle at the new target before the next change.
            t_wait = time.monotonic() + 0.15
            while time.monotonic() < t_wait:
                rclpy.spin_once(probe, timeout_sec=0.01)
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


def fmt(values, digits=0):
    return ' / '.join(f'{v:.{digits}f}' for v in values)


def report(results, seconds, rounds, started):
    lines = [
        '# shield_ik_node tick benchmark',
        '',
        f'Generated by `python bench/bench_node.py --seconds {seconds:g} --rounds {rounds}` on '
        f'{started} UTC.',
        f'Machine: {machine_text()}. The machine is shared (other jobs may run): compare the',
        'node with the bare timer measured in the same run, not with other runs.',
        '',
        'Node: installed `shield_ik_node`, default machine (27 cylinders), fed by `fake_guidance`',
        '(Eq. 37, 10 Hz, looping), stats from its own `stats_file`; no subscriber of its outputs',
        'unless the row says "with a subscriber" (`record_setpoints`: reliable on the setpoints,',
        'best effort on the joint states, a Python process on the same 2 cores). Bare: an rclpy',
        'timer with an empty callback measured the same way. The configurations run in',
        'interleaved rounds (each process started anew, its first 2 s dropped); statistics pool',
        'the rounds. Units: us.',
        '',
        '| run | ticks | missed (%) | achieved Hz | jitter p50 / p99 / max | start latency '
        'p50 / p99 / max | compute p50 / p99 / max | GC collections (gen 0/1/2), max pause |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for name, r in results['ticks']:
        gens = r['gc_by_generation']
        gc_text = (f"{r['gc_count']} ({gens.get(0, 0)}/{gens.get(1, 0)}/{gens.get(2, 0)}), "
                   f"{r['gc_max_us']:.0f} us" if name.startswith('node') else 'n/a')
        lines.append(f"| {name} | {r['ticks']} | {r['missed']} ({r['missed_pct']:.3f}) | "
                     f"{r['rate_hz']:.2f} | {fmt(r['jitter_us'])} | {fmt(r['latency_us'])} | "
                     f"{fmt(r['compute_us'], 1)} | {gc_text} |")
    lines += ['', '## Against the targets', '']
    by = dict(results['ticks'])
    for rate in ('100', '1000'):
        node, bare = by.get(f'node {rate} Hz'), by.get(f'bare {rate} Hz')
        if node and bare:
            ratio = node['jitter_us'][1] / bare['jitter_us'][1]
            lines.append(
                f"- {rate} Hz: missed {node['missed_pct']:.3f}% (target <= 0.1% at 1 kHz); "
                f"p99 jitter {node['jitter_us'][1]:.0f} us vs bare {bare['jitter_us'][1]:.0f} us"
                f" = {ratio:.2f}x (target <= 1.5x); callback p99 {node['compute_us'][1]:.0f} us"
                f" (target <= 200 us), {node['compute_over_200us']} ticks over 200 us.")
        sub = by.get(f'node {rate} Hz, with a subscriber')
        if node and bare and sub:
            ratio = sub['jitter_us'][1] / bare['jitter_us'][1]
            lines.append(
                f"- {rate} Hz with a subscriber: missed {sub['missed_pct']:.3f}%, p99 jitter "
                f"{sub['jitter_us'][1]:.0f} us = {ratio:.2f}x "
                f"the bare timer's, callback p50 / p99 {sub['compute_us'][0]:.0f} / "
                f"{sub['compute_us'][1]:.0f} us.")
    nf, ff = by.get('node 1000 Hz'), by.get('node 1000 Hz, gc_freeze false')
    if nf and ff:
        lines.append(f"- GC at 1 kHz: with gc.freeze {nf['gc_count']} collections, median "
                     f"{nf['gc_p50_us']:.0f} us, max {nf['gc_max_us']:.0f} us, total "
                     f"{nf['gc_total_ms']:.1f} ms; without {ff['gc_count']} collections, median "
                     f"{ff['gc_p50_us']:.0f} us, max {ff['gc_max_us']:.0f} us, total "
                     f"{ff['gc_total_ms']:.1f} ms.")
    lines += ['', '## Input-to-output latency', '',
              'From publishing a new target_pose (this process) to receiving the first setpoint '
              'that carries its strokes (this process), microseconds:', '',
              '| node rate | samples | lost | p50 / p99 / max |', '|---|---|---|---|']
    for rate, r in results['latency']:
        lines.append(f"| {rate} | {r['samples']} | {r['lost']} | {fmt(r['latency_us'])} |")
    return '\n'.join(lines) + '\n'


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--latency-samples', type=int, default=40)
    parser.add_argument('--output', default=str(ROOT / 'bench' / 'results_node.md'))
    parser.add_argument('--bare', nargs=3, metavar=('RATE', 'SECONDS', 'OUT'),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.bare:
        gc.freeze()
        return bare_timer(float(args.bare[0]), float(args.bare[1]), args.bare[2])
    if not (LIB / 'shield_ik_node').exists():
        raise SystemExit(f'{LIB}/shield_ik_node missing: build first (. scripts/env.sh)')
    started = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M')
    results = {'ticks': [], 'latency': []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        configs = [
            ('bare 100 Hz', lambda s, t: run_bare(100.0, s, tmp, t)),
            ('node 100 Hz', lambda s, t: run_node(100.0, s, tmp, t)),
            ('bare 1000 Hz', lambda s, t: run_bare(1000.0, s, tmp, t)),
            ('node 1000 Hz', lambda s, t: run_node(1000.0, s, tmp, t)),
            ('node 1000 Hz, gc_freeze false',
             lambda s, t: run_node(1000.0, s, tmp, t, gc_freeze=False)),
            ('node 100 Hz, with a subscriber',
             lambda s, t: run_node(100.0, s, tmp, t, subscriber=True)),
            ('node 1000 Hz, with a subscriber',
             lambda s, t: run_node(1000.0, s, tmp, t, subscriber=True)),
        ]
        # Interleaved rounds, so that a noisy spell of the shared machine hits every
        # configuration alike; each configuration gets `seconds` in total.
        files = {name: [] for name, _ in configs}
        per_round = args.seconds / args.rounds + WARMUP_S
        for r in range(args.rounds):
            for name, fn in configs:
                print(f'round {r + 1}/{args.rounds}: {name} for {per_round:g} s', flush=True)
                files[name].append(fn(per_round, r))
        results['ticks'] = [(name, tick_stats(files[name])) for name, _ in configs]
        for rate in (1000.0, 100.0):
            print(f'running latency at {rate:g} Hz', flush=True)
            results['latency'].append((f'{rate:g} Hz',
                                       run_latency(rate, args.latency_samples, tmp)))
    text = report(results, args.seconds, args.rounds, started)
    Path(args.output).write_text(text, encoding='utf-8')
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
