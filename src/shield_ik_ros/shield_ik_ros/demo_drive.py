"""The simulated drive (``scripts/demo.sh drive``): its start pose, and its report from the bag.

``python -m shield_ik_ros.demo_drive first-ring-pose --chainage C --right H --up V`` prints ring
1's frame in ``tunnel`` (x y z qx qy qz qw, a YAML list for ``steering.first_ring_pose`` and
fake_tunnel's ``first_ring_pose``): square to the DTA's tangent at chainage C, its origin H m
right of and V m above the DTA. ``python -m shield_ik_ros.demo_drive report BAG PNG`` reads the
bag record_bag wrote and prints the deviations the drive reached, against published field
results, and plots them (docs/demo.md, "The drive"). matplotlib is needed for the plot only;
no ROS.
"""

import argparse
from dataclasses import dataclass
import json
import shutil
import sys

import numpy as np
from shield_ik_core import matrix_from_quaternion, quaternion_from_matrix
from shield_ik_core.alignment import demo_alignment_path, load_alignment, shield_deviation

from .bag import read_bag

__all__ = ['first_ring_pose', 'DriveRun', 'load_drive', 'summarize', 'plot', 'main']

#: Published field results of automatic steering, for comparison (mean |error|, m): Appl. Sci.
#: 15(4):2244 (2025), horizontal < 20 mm and vertical < 22 mm.
FIELD_MEAN_H_M, FIELD_MEAN_V_M = 0.020, 0.022
FIELD_SOURCE = 'Appl. Sci. 15(4):2244 (2025)'


def first_ring_pose(alignment, chainage, right_m, up_m):
    """Ring 1's frame in tunnel: square to the DTA at ``chainage``, offset right and up.

    Returns
    -------
    list of float
        x y z qx qy qz qw (survey coordinates).
    """
    frame = alignment.frame(chainage)
    origin = alignment.position(chainage) - right_m * frame[:, 1] + up_m * frame[:, 2]
    return [float(x) for x in (*origin, *quaternion_from_matrix(frame))]


def _stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _pose(msg):
    p, o = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), matrix_from_quaternion([o.x, o.y, o.z, o.w])


@dataclass
class DriveRun:
    """A drive bag's series on one clock (s, the stamps' epoch)."""

    true_t: np.ndarray          # (K,) the true pose's stamps
    true_p: np.ndarray          # (K, 3) B in tunnel
    true_r: np.ndarray          # (K, 3, 3)
    fix_t: np.ndarray           # guidance fixes (what the steering saw)
    fix_p: np.ndarray
    gaps_t: np.ndarray
    gaps_ring: np.ndarray       # (G,) the ring each gap row is against
    gaps: np.ndarray            # (G, n) true tail gaps, m
    ground: dict                # ring -> (drift h, drift v) mm/m
    changes: list               # (stamp, child ring number, widest-side angle or None)
    refusals: int               # guidance fixes the steering refused (its last status)


def load_drive(path, namespace=''):
    """Read a drive bag (record_bag's topic names, under ``namespace``)."""
    ns = f'/{namespace.strip("/")}' if namespace.strip('/') else ''
    true_t, true_p, true_r, fix_t, fix_p = [], [], [], [], []
    gaps_t, gaps_ring, gaps = [], [], []
    ground, changes, refusals = {}, [], 0
    for topic, _, _, msg in read_bag(path):
        name = topic[len(ns):] if ns and topic.startswith(ns) else topic
        if name == '/drive/true_pose':
            p, r = _pose(msg)
            true_t.append(_stamp(msg.header))
            true_p.append(p)
            true_r.append(r)
        elif name == '/guidance_pose':
            fix_t.append(_stamp(msg.header))
            fix_p.append(_pose(msg)[0])
        elif name == '/drive/tail_gaps':
            labels = [d.label for d in msg.layout.dim]
            row = dict(zip(labels, msg.data))
            gaps_ring.append(int(row['ring']))
            gaps.append([v for k, v in zip(labels, msg.data) if k.startswith('gap_')])
            gaps_t.append(true_t[-1] if true_t else np.nan)
        elif name == '/drive/ground':
            row = dict(zip([d.label for d in msg.layout.dim], msg.data))
            ground[int(row['ring'])] = (row['drift_h_mm_per_m'], row['drift_v_mm_per_m'])
        elif name == '/ring_transforms':
            changes.append((_stamp(msg.header), int(msg.child_frame_id.rsplit('_', 1)[1])))
        elif name == '/diagnostics':
            for status in msg.status:
                if status.name.endswith(': steering'):
                    values = {kv.key: kv.value for kv in status.values}
                    refusals = sum(int(v) for k, v in values.items() if k.startswith('refused_'))
    if not true_t:
        raise ValueError(f'{path}: no drive/true_pose messages (was fake_tunnel running?)')
    return DriveRun(np.array(true_t), np.array(true_p), np.array(true_r), np.array(fix_t),
                    np.array(fix_p).reshape(-1, 3), np.array(gaps_t), np.array(gaps_ring),
                    np.array(gaps), ground, changes, refusals)


def deviations(alignment, positions, rotations):
    """``(K, 7)``: front chainage, front h, front v, rear h, rear v, trend h, trend v."""
    out = []
    for p, r in zip(positions, rotations):
        d = shield_deviation(alignment, p, r)
        out.append((d.front.chainage, d.front.horizontal_m, d.front.vertical_m,
                    d.rear.horizontal_m, d.rear.vertical_m, d.trend_horizontal_mm_per_m,
                    d.trend_vertical_mm_per_m))
    return np.array(out)


def summarize(run, alignment, converged_after_rings=5, width_m=1.5):
    """The drive's figures (a dict) and the lines that say them.

    "After convergence" is from ``converged_after_rings`` ring widths into the drive on (or
    its second half, if shorter).
    """
    dev = deviations(alignment, run.true_p, run.true_r)
    start = dev[0, 0]
    # A short run (fewer rings than that): its second half.
    skip = min(converged_after_rings, 0.5 * (dev[-1, 0] - start) / width_m)
    after = dev[:, 0] >= start + skip * width_m
    front_h, front_v = dev[after, 1], dev[after, 2]
    # The rear: on a curve of radius R a straight shield with B on the DTA has its tail end
    # 6.2^2 / (2 R) outside it (55 mm at 350 m): geometry, not a steering error.
    rear_h, rear_v = dev[after, 3], dev[after, 4]
    figures = {
        'rings built': len(run.changes), 'chainage from': float(start),
        'chainage to': float(dev[-1, 0]), 'fixes': len(run.fix_t),
        'fixes refused': run.refusals,
        'start front h / v (mm)': (1e3 * dev[0, 1], 1e3 * dev[0, 2]),
        'converged from chainage': float(start + skip * width_m),
        'largest |h| / |v| after convergence (mm), front':
            (1e3 * np.max(np.abs(front_h)), 1e3 * np.max(np.abs(front_v))),
        'largest |h| / |v| after convergence (mm), rear':
            (1e3 * np.max(np.abs(rear_h)), 1e3 * np.max(np.abs(rear_v))),
        'mean |h| / |v| after convergence (mm), front':
            (1e3 * np.mean(np.abs(front_h)), 1e3 * np.mean(np.abs(front_v))),
        'smallest tail gap (mm)': 1e3 * float(np.min(run.gaps)) if len(run.gaps) else np.nan,
    }
    lines = [f'{k}: ' + (' / '.join(f'{x:.1f}' for x in v) if isinstance(v, tuple)
                         else (f'{v:.1f}' if isinstance(v, float) else f'{v}'))
             for k, v in figures.items()]
    mean_h, mean_v = figures['mean |h| / |v| after convergence (mm), front']
    lines.append(f'against {FIELD_SOURCE} (field, automatic steering: mean horizontal error < '
                 f'{1e3 * FIELD_MEAN_H_M:.0f} mm, vertical < {1e3 * FIELD_MEAN_V_M:.0f} mm): '
                 f'{mean_h:.1f} / {mean_v:.1f} mm here -- a SIMULATION (kinematic world, '
                 'modelled ground and guidance), not a field result')
    return figures, lines


def plot(run, alignment, png, figures):
    """Deviations against chainage, a plan view, the tail gaps; ring changes marked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    dev = deviations(alignment, run.true_p, run.true_r)
    c = dev[:, 0]
    fig = plt.figure(figsize=(10, 11))
    grid = fig.add_gridspec(4, 1, height_ratios=[1.0, 1.0, 1.3, 1.0])
    ax_h, ax_v = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    rings = _ring_chainages(run, c)
    for ax, k, name in ((ax_h, 1, 'horizontal (+ right)'), (ax_v, 2, 'vertical (+ up)')):
        ax.plot(c, 1e3 * dev[:, k], color=colors[0], lw=1.4, label='cutterhead (front)')
        ax.plot(c, 1e3 * dev[:, k + 2], color=colors[1], lw=1.0, label='tail (rear)')
        ax.axhline(0.0, color='k', lw=0.6)
        for sign in (-1, 1):
            ax.axhline(sign * 10.0, color='0.5', lw=0.6, ls='--')
        for x in rings:
            ax.axvline(x, color='0.85', lw=0.6, zorder=0)
        ax.set_ylabel(f'{name}\ndeviation (mm)')
        ax.legend(loc='upper right', fontsize=8)
    ax_h.set_title(f'Simulated drive: {figures["rings built"]} rings, shield_steering + '
                   'shield_ik_node in the loop (grey lines: ring changes; dashed: tolerance)',
                   fontsize=10)
    ax_v.set_xlabel('front chainage (m)')
    ax_plan = fig.add_subplot(grid[2])
    cc = np.linspace(c[0] - 5.0, c[-1] + 5.0, 400)
    dta = alignment.position(cc, local=True)
    ax_plan.plot(dta[:, 0], dta[:, 1], color='k', lw=0.8, label='DTA')
    # The cutterhead's horizontal deviation, exaggerated, beside the DTA at its chainage.
    exaggerate = 200.0
    base = alignment.position(c, local=True)[:, :2]
    right = -alignment.frame(c)[:, :2, 1]
    shown = base + exaggerate * dev[:, 1, None] * right
    ax_plan.plot(shown[:, 0], shown[:, 1], color=colors[0], lw=1.4,
                 label=f'cutterhead, horizontal deviation x {exaggerate:g}')
    if rings:
        at = alignment.position(np.array(rings), local=True)
        ax_plan.plot(at[:, 0], at[:, 1], 'k|', ms=10, label='ring changes')
    ax_plan.set_aspect('equal', adjustable='datalim')
    ax_plan.set_xlabel('east - origin (m)')
    ax_plan.set_ylabel('north - origin (m)')
    ax_plan.legend(loc='best', fontsize=8)
    ax_plan.set_title('Plan view', fontsize=10)
    ax_gap = fig.add_subplot(grid[3])
    if len(run.gaps):
        gc = np.interp(run.gaps_t, run.true_t, c)
        ax_gap.plot(gc, 1e3 * run.gaps.min(axis=1), color=colors[2], lw=1.2,
                    label='smallest over the cylinders')
        ax_gap.plot(gc, 1e3 * run.gaps.max(axis=1), color=colors[4], lw=0.8,
                    label='largest')
    ax_gap.axhline(70.0, color='0.5', lw=0.6, ls='--', label='centred (70 mm)')
    for x in rings:
        ax_gap.axvline(x, color='0.85', lw=0.6, zorder=0)
    ax_gap.set_ylabel('true tail gap (mm)')
    ax_gap.set_xlabel('front chainage (m)')
    ax_gap.legend(loc='lower left', fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _ring_chainages(run, chainages):
    return [float(np.interp(t, run.true_t, chainages)) for t, _ in run.changes]


def main(argv=None):
    """``first-ring-pose`` or ``report``; see the module docstring."""
    parser = argparse.ArgumentParser(prog='python -m shield_ik_ros.demo_drive',
                                     description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    pose = sub.add_parser('first-ring-pose', help="ring 1's frame in tunnel")
    for p in (pose,):
        p.add_argument('--alignment', default=str(demo_alignment_path()))
    pose.add_argument('--chainage', type=float, required=True)
    pose.add_argument('--right', type=float, default=0.0, help='offset right of the DTA, m')
    pose.add_argument('--up', type=float, default=0.0, help='offset above the DTA, m')
    report = sub.add_parser('report', help='summary and plot of a drive bag')
    report.add_argument('bag')
    report.add_argument('png')
    report.add_argument('--alignment', default=str(demo_alignment_path()))
    report.add_argument('--namespace', default='')
    report.add_argument('--converged-after-rings', type=int, default=5)
    report.add_argument('--copy', help='also copy the plot here')
    report.add_argument('--json', help='also write the figures here, as JSON')
    args = parser.parse_args(argv)
    alignment = load_alignment(args.alignment)
    if args.command == 'first-ring-pose':
        print('[' + ', '.join(repr(x) for x in first_ring_pose(
            alignment, args.chainage, args.right, args.up)) + ']')
        return 0
    try:
        run = load_drive(args.bag, args.namespace)
    except (OSError, ValueError) as exc:
        print(f'demo_drive: {exc}', file=sys.stderr)
        return 1
    figures, lines = summarize(run, alignment, args.converged_after_rings)
    for line in lines:
        print(f'  {line}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(figures, f, indent=1)
    plot(run, alignment, args.png, figures)
    print(f'  plot: {args.png}')
    if args.copy:
        shutil.copyfile(args.png, args.copy)
        print(f'  copied to {args.copy}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
