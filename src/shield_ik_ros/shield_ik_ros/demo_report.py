"""Summary and plot of a recorded demo run (``python -m shield_ik_ros.demo_report FILE PNG``).

Reads the .npz written by ``record_setpoints`` while ``fake_guidance`` played the paper's Eq. 37
run ``--time-scale`` times faster, prints the final stroke per group, the largest stroke velocity
and acceleration with their cylinders, the rejected inputs and the achieved rate, compares the
final strokes with the core's offline solution, and writes the plot (group mean strokes and
cylinders 4, 11, 18, 25 over trajectory time). matplotlib is needed for the plot only.
"""

import argparse
import json
import sys

import numpy as np
from shield_ik_core import load_machine, paper_trajectory

__all__ = ['summarize', 'plot', 'main']

PLOTTED_CYLINDERS = (4, 11, 18, 25)


def _load(path):
    data = np.load(path)
    if len(data['stamp_ns']) < 2:
        raise SystemExit(f'{path}: fewer than 2 setpoints recorded')
    return data


def summarize(path, machine, time_scale):
    """Summary lines (list of str) of a recording."""
    data = _load(path)
    stamps = data['stamp_ns']
    t = (stamps - stamps[0]) * 1e-9
    positions, velocities, accelerations = (data[k] for k in ('positions', 'velocities',
                                                              'accelerations'))
    names = [str(n) for n in data['joint_names']]
    lines = [f'recorded {len(t)} setpoints over {t[-1]:.2f} s ({t[-1] * time_scale:.1f} s of '
             f'trajectory time at {time_scale:g}x)']
    final = positions[-1]
    groups = ', '.join(f'{g} {np.mean(final[np.array(m) - 1]):.4f} m'
                       for g, m in machine.groups.items())
    lines.append(f'final mean stroke per group: {groups}')
    i, k = np.unravel_index(np.argmax(np.abs(velocities)), velocities.shape)
    v = velocities[i, k]
    lines.append(f'largest |stroke velocity|: {abs(v):.4f} m/s on {names[k]} at '
                 f'{t[i] * time_scale:.1f} s (= {abs(v) / time_scale:.4f} m/s at 1x)')
    i, k = np.unravel_index(np.argmax(np.abs(accelerations)), accelerations.shape)
    a = accelerations[i, k]
    lines.append(f'largest |stroke acceleration|: {abs(a):.4f} m/s^2 on {names[k]} at '
                 f'{t[i] * time_scale:.1f} s (= {abs(a) / time_scale ** 2:.6f} m/s^2 at 1x)')
    reference = paper_trajectory([50.0], machine.retracted_position()).solve(machine)
    lines.append("final strokes vs the core's offline Eq. 37 solution at 50 s: max |difference| "
                 f'{np.max(np.abs(final - reference.strokes[0])):.2e} m')
    span = (stamps[-1] - stamps[0]) * 1e-9
    gaps = np.diff(stamps)
    lines.append(f'achieved rate (setpoint stamps): {(len(stamps) - 1) / span:.2f} Hz; '
                 f'largest gap {gaps.max() * 1e-6:.2f} ms')
    diagnostics = json.loads(str(data['diagnostics']))
    for status in diagnostics or []:
        kv = {d['key']: d['value'] for d in status['values']}
        if status['name'].endswith(': inputs'):
            lines.append(f"rejected inputs: {kv.get('rejected total')} (last: "
                         f"{kv.get('last rejected')}); received target_pose "
                         f"{kv.get('received target_pose')}")
        elif status['name'].endswith(': timing'):
            lines.append(f"node report: {kv.get('achieved rate Hz')} Hz, missed ticks total "
                         f"{kv.get('missed ticks total')}, compute p50/p99 "
                         f"{kv.get('compute p50 us')}/{kv.get('compute p99 us')} us")
        elif status['name'].endswith(': feasibility'):
            lines.append(f"feasibility: {status['message']}")
    return lines


def plot(path, png, machine, time_scale):
    """Group mean strokes and cylinders 4, 11, 18, 25 over trajectory time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    data = _load(path)
    tau = (data['stamp_ns'] - data['stamp_ns'][0]) * 1e-9 * time_scale
    positions = data['positions']
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for g, members in machine.groups.items():
        top.plot(tau, positions[:, np.array(members) - 1].mean(axis=1), label=f'group {g}')
    top.set_ylabel('group mean stroke (m)')
    top.set_title(f'shield_ik_node setpoints, Eq. 37 played at {time_scale:g}x')
    top.legend()
    for c in PLOTTED_CYLINDERS:
        bottom.plot(tau, positions[:, c - 1], label=f'cylinder {c}')
    bottom.set_ylabel('stroke (m)')
    bottom.set_xlabel('trajectory time (s)')
    bottom.legend()
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv=None):
    """Command line: recording, PNG path, --time-scale, --config."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('recording')
    parser.add_argument('png')
    parser.add_argument('--time-scale', type=float, default=10.0)
    parser.add_argument('--config', default=None, help='machine parameters YAML')
    args = parser.parse_args(argv)
    machine = load_machine(args.config)
    for line in summarize(args.recording, machine, args.time_scale):
        print(line)
    plot(args.recording, args.png, machine, args.time_scale)
    print(f'plot: {args.png}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
