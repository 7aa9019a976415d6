#!/usr/bin/env python3
"""Per-tick cost of the node from two installs, interleaved in one run (before/after a change).

    . scripts/env.sh && python bench/bench_tick_cost.py --baseline /tmp/old/install \
        --param require_feedback:=false --param tick_mode:=timer

Builds nothing: give it a second colcon install tree (for example of an earlier commit:
``git worktree add /tmp/old <commit> && cd /tmp/old && colcon build --base-paths src``).
Each round starts the node of each install (its own packages first on PYTHONPATH) at
``--rate`` Hz in its default tick mode (the default changed at 2d82c4e: give ``--param
tick_mode:=...`` to compare like with like), fed by the ``--current`` install's
``fake_guidance`` (Eq. 37, 10 Hz, looping), for ``--seconds``; the node's own ``stats_file``
gives the callback compute time of every tick (first 2 s dropped). Prints medians and p99 of
the pooled rounds and the ratio after / before.
"""

import argparse
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench_node import install_env     # (this script's directory is on the path)

ROOT = Path(__file__).resolve().parents[1]


def _run(install, rate_hz, seconds, out, guidance_install, extra=()):
    lib = Path(install) / 'shield_ik_ros' / 'lib' / 'shield_ik_ros'
    params = Path(install) / 'shield_ik_ros' / 'share' / 'shield_ik_ros' / 'config' / \
        'paper_machine.yaml'
    env = install_env(install)      # else both would import this tree's shield_ik_ros
    procs = [subprocess.Popen([str(lib / 'shield_ik_node'), '--ros-args', '--params-file',
                               str(params), '-p', f'rate_hz:={rate_hz}', '-p',
                               f'stats_file:={out}'] + [x for p in extra for x in ('-p', p)],
                              env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL),
             subprocess.Popen([str(Path(guidance_install) / 'shield_ik_ros' / 'lib' /
                                   'shield_ik_ros' / 'fake_guidance'), '--ros-args', '-p',
                                   'loop:=true'],
                              env=install_env(guidance_install),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    time.sleep(seconds)
    for p in reversed(procs):
        p.send_signal(signal.SIGINT)
        p.wait(20)
    d = np.load(out)
    keep = d['start_ns'] >= d['start_ns'][0] + 2e9
    return d['compute_ns'][keep] * 1e-3


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--baseline', required=True, help='install tree of the "before" node')
    parser.add_argument('--current', default=str(ROOT / 'install'))
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--seconds', type=float, default=12.0)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--current-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='a -p argument for the current node only (e.g. '
                        'require_feedback:=false when the baseline predates it)')
    parser.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='a -p argument for both nodes (e.g. require_feedback:=false, '
                        'without which a node with no joint_states publishes nothing)')
    args = parser.parse_args()
    pooled = {'before': [], 'after': []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, install, extra in (('before', args.baseline, args.param),
                                         ('after', args.current,
                                          args.param + args.current_param)):
                pooled[name].append(_run(install, args.rate, args.seconds,
                                         Path(tmp) / f'{name}{r}.npz', args.current,
                                         extra))
    stats = {k: np.percentile(np.concatenate(v), [50, 99]) for k, v in pooled.items()}
    for name, (p50, p99) in stats.items():
        print(f'{name:6s} compute p50 {p50:7.1f} us  p99 {p99:7.1f} us  '
              f'({sum(map(len, pooled[name]))} ticks)')
    print(f'after / before: p50 {stats["after"][0] / stats["before"][0]:.2f}x, '
          f'p99 {stats["after"][1] / stats["before"][1]:.2f}x')
    return 0


if __name__ == '__main__':
    sys.exit(main())
