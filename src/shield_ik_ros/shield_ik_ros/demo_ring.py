"""Summary and plot of a recorded ring-cycle run (``python -m shield_ik_ros.demo_ring BAG PNG``).

Reads the MCAP bag ``record_bag`` wrote while ``fake_guidance`` (mode ring_cycle) pushed,
``fake_erector`` built the rings and ``fake_hydraulics`` closed the loop (scripts/demo.sh ring),
and prints: each push and each ring build (start, duration, segments), the changes of reference
on ``ring_transforms``, the smallest tail gap (the node's 'ring build' diagnostics) with where
and when, the engaged cylinders during the builds. The plot: the mean measured stroke of each
group, the number of cylinders bearing on a ring, the smallest tail gap over the cylinders, and
the shield's pose relative to the FIRST ring, composed from ``ring_transforms`` (the guidance
targets, and the node's estimate from the strokes), continuous across the changes. matplotlib
is needed for the plot only; no ROS.
"""

import argparse
from dataclasses import dataclass, field
import math
import shutil
import sys

import numpy as np
from shield_ik_core import (euler_zyx_from_matrix, load_machine, matrix_from_quaternion,
                            rotation_log)

from .bag import read_bag

__all__ = ['RingRun', 'load_run', 'summarize', 'plot', 'main']

#: A pause of the guidance target longer than this ends a push, s.
PUSH_GAP_S = 0.5


def _stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _ring_number(frame_id):
    tail = frame_id.rsplit('_', 1)[-1]
    return int(tail) if '_' in frame_id and tail.isdigit() else None


@dataclass
class RingRun:
    """What a ring-cycle bag holds, as arrays on one clock (s, the stamps' epoch)."""

    changes: list = field(default_factory=list)       # (stamp, parent, child, origin, R, log)
    targets: list = field(default_factory=list)       # (stamp, frame_id, P, R, log time)
    estimates: list = field(default_factory=list)     # (stamp, frame_id, P, R, log time)
    measured_t: np.ndarray = None
    measured: np.ndarray = None                       # (M, n) strokes, joint order of names
    names: list = None
    status: list = field(default_factory=list)        # (stamp, {key: value}) 'ring build'
    topics: dict = field(default_factory=dict)        # topic -> count

    @property
    def first_ring(self):
        """The first ring's number: the oldest change's parent, else the targets' frame."""
        if self.changes:
            return self.changes[0][1]
        numbers = [_ring_number(target[1]) for target in self.targets]
        numbers = [n for n in numbers if n is not None]
        if numbers:
            return min(numbers)
        return int(self.status[0][1]['ring']) if self.status else 1

    def chain(self):
        """{N: (R, p)}: ring N's frame in the first ring's, composed from ring_transforms."""
        out = {self.first_ring: (np.eye(3), np.zeros(3))}
        for _, parent, child, origin, rotation, _ in self.changes:
            if parent not in out:
                raise ValueError(f'ring_transforms ring_{parent} -> ring_{child}: ring {parent} '
                                 'is not known (a change missing from the recording)')
            r, p = out[parent]
            out[child] = (r @ rotation, r @ origin + p)
        return out

    def in_first_ring(self, poses):
        """(t (K,), P (K, 3), R (K, 3, 3)) of poses, each in the first ring's frame.

        A pose in ``ring_<N>`` is converted with ring N's frame. One in the plain ring frame
        (``ring``: the node's ``estimated_pose``) is ambiguous for a few ticks around a change:
        its stamp is the measurement's and it is computed on the estimate's own thread, so one
        received just after the change may still be in the old ring, one stamped just before it
        already in the new. Such a pose is taken in the ring current when it was received or
        the one before, whichever keeps the series continuous (rings are a width apart).
        """
        chain = self.chain()
        change_log = np.array([c[5] for c in self.changes])
        t, ps, rs = [], [], []
        for stamp, frame_id, position, rotation, log_time in poses:
            number = _ring_number(frame_id)
            if number is None:
                current = self.first_ring + int(np.searchsorted(change_log, log_time,
                                                               side='right'))
                candidates = [n for n in (current, current - 1) if n in chain]
                if ps and len(candidates) == 2:
                    number = min(candidates, key=lambda n: float(np.linalg.norm(
                        chain[n][0] @ position + chain[n][1] - ps[-1])))
                else:
                    number = current
            if number not in chain:
                continue
            r, p = chain[number]
            t.append(stamp)
            ps.append(r @ position + p)
            rs.append(r @ rotation)
        return np.array(t), np.array(ps).reshape(-1, 3), np.array(rs).reshape(-1, 3, 3)

    def status_series(self, key, convert=float):
        """(t, values) of one 'ring build' diagnostics key (entries without it skipped)."""
        rows = [(t, convert(kv[key])) for t, kv in self.status if kv.get(key) not in (None, '')]
        if not rows:
            return np.zeros(0), np.zeros(0)
        t, v = zip(*rows)
        return np.array(t), np.array(v)


def _pose(msg):
    p, q = msg.position, msg.orientation
    return np.array([p.x, p.y, p.z]), matrix_from_quaternion((q.x, q.y, q.z, q.w))


def load_run(path):
    """Read a ring-cycle bag into a :class:`RingRun` (needs mcap-ros2-support)."""
    run = RingRun()
    measured_t, measured = [], []
    for topic, _, log_ns, msg in read_bag(path):
        log_time = log_ns * 1e-9
        run.topics[topic] = run.topics.get(topic, 0) + 1
        name = topic.rsplit('/', 1)[-1]
        if name == 'ring_transforms':
            t, q = msg.transform.translation, msg.transform.rotation
            parent, child = _ring_number(msg.header.frame_id), _ring_number(msg.child_frame_id)
            if parent is not None and child is not None:
                run.changes.append((_stamp(msg.header), parent, child,
                                    np.array([t.x, t.y, t.z]),
                                    matrix_from_quaternion((q.x, q.y, q.z, q.w)), log_time))
        elif name == 'target_pose':
            run.targets.append((_stamp(msg.header), msg.header.frame_id, *_pose(msg.pose),
                                log_time))
        elif name == 'estimated_pose':
            run.estimates.append((_stamp(msg.header), msg.header.frame_id,
                                  *_pose(msg.pose.pose), log_time))
        elif name == 'joint_states':
            names = list(msg.name)
            if run.names is None:
                run.names = names
            if names == run.names and len(msg.position) == len(names):
                measured_t.append(_stamp(msg.header))
                measured.append(list(msg.position))
        elif name == 'diagnostics':
            for status in msg.status:
                if status.name.endswith(': ring build'):
                    run.status.append((_stamp(msg.header),
                                       {kv.key: kv.value for kv in status.values}))
    # A transient-local history arrives once, in order; keep each change once, by stamp.
    run.changes = sorted({c[2]: c for c in run.changes}.values(), key=lambda c: c[0])
    run.targets.sort(key=lambda x: x[0])
    run.estimates.sort(key=lambda x: x[0])
    run.status.sort(key=lambda x: x[0])
    order = np.argsort(measured_t, kind='stable')
    run.measured_t = np.array(measured_t)[order]
    run.measured = np.array(measured).reshape(len(measured_t), -1)[order]
    return run


def builds(run):
    """One dict per ring build seen in the diagnostics: ``start``, ``end`` (the change's stamp,
    None if it did not end), ``ring`` (the new ring's number), ``segments`` ('k of n')."""
    out = []
    current = None
    change_t = {c[2]: c[0] for c in run.changes}
    for t, kv in run.status:
        phase = kv.get('phase')
        if phase is None:
            continue
        if phase != 'pushing' and current is None:
            current = dict(start=t, ring=int(kv.get('ring', 0)) + 1, end=None,
                           segments=kv.get('segments released'))
            out.append(current)
        elif current is not None:
            if phase != 'pushing':
                current['segments'] = kv.get('segments released', current['segments'])
            if int(kv.get('ring', 0)) >= current['ring']:
                current['end'] = change_t.get(current['ring'], t)
                current = None
    for b in out:
        if b['end'] is None and b['ring'] in change_t:
            b['end'] = change_t[b['ring']]
    return out


def pushes(run):
    """(start, end, advance m) of each push: the guidance target moving in the first ring."""
    t, p, _ = run.in_first_ring(run.targets)
    if len(t) < 2:
        return []
    moving = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9
    out = []
    k = 0
    idx = np.flatnonzero(moving)
    while k < len(idx):
        first = last = idx[k]
        while k + 1 < len(idx) and t[idx[k + 1]] - t[last + 1] <= PUSH_GAP_S:
            k += 1
            last = idx[k]
        out.append((float(t[first]), float(t[last + 1]),
                    float(np.linalg.norm(p[last + 1] - p[first]))))
        k += 1
    return out


def summarize(run):
    """Summary lines (list of str) of a ring-cycle run."""
    if not run.status and not run.targets:
        raise ValueError('no target_pose and no ring build diagnostics in the recording')
    origin = min(x for x in [run.targets[0][0] if run.targets else math.inf,
                             run.status[0][0] if run.status else math.inf])
    lines = ['recorded: ' + ', '.join(f'{k} {v}' for k, v in sorted(run.topics.items()))]
    pushed = pushes(run)
    for j, (a, b, d) in enumerate(pushed):
        lines.append(f'push {j + 1}: {a - origin:.2f} s .. {b - origin:.2f} s ({b - a:.2f} s), '
                     f'{d:.4f} m')
    for b in builds(run):
        end = 'did not end' if b['end'] is None else \
            f'{b["end"] - origin:.2f} s ({b["end"] - b["start"]:.2f} s)'
        lines.append(f'ring build of ring {b["ring"]}: {b["start"] - origin:.2f} s .. {end}, '
                     f'segments released {b["segments"]}')
    for stamp, parent, child, o, r, _ in run.changes:
        angle = math.degrees(float(np.linalg.norm(rotation_log(r))))
        lines.append(f'ring_transforms at {stamp - origin:.2f} s: ring_{parent} -> '
                     f'ring_{child}, origin ({o[0]:.4f}, {o[1]:.4f}, {o[2]:.4f}) m, turned '
                     f'{angle:.4f} deg')
    gt, gaps = run.status_series('min_tail_gap_m')
    if len(gt):
        k = int(np.argmin(gaps))
        cylinder = run.status[[t for t, _ in run.status].index(gt[k])][1].get(
            'min_tail_gap_cylinder')
        lines.append(f'smallest tail gap {gaps[k] * 1e3:.1f} mm (cylinder {cylinder}) at '
                     f'{gt[k] - origin:.2f} s; largest of the per-report minima '
                     f'{gaps.max() * 1e3:.1f} mm')
    et, engaged = run.status_series('engaged count', int)
    if len(et):
        lines.append(f'cylinders bearing on a ring: {int(engaged.min())} to '
                     f'{int(engaged.max())}')
    if run.changes and run.targets:
        t, p, r = run.in_first_ring(run.targets)
        yaw = math.degrees(euler_zyx_from_matrix(r[-1])[2])
        lines.append(f'last target in ring_{run.first_ring}: P = ({p[-1, 0]:.4f}, '
                     f'{p[-1, 1]:.4f}, {p[-1, 2]:.4f}) m, yaw {yaw:.4f} deg')
    return lines


def _spans(ax, run, origin):
    for b in builds(run):
        end = b['end'] if b['end'] is not None else run.status[-1][0]
        ax.axvspan(b['start'] - origin, end - origin, color='0.85', lw=0)


def plot(run, png, machine):
    """The four panels (see the module docstring) to ``png``; ring builds shaded grey."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    origin = min(x for x in [run.targets[0][0] if run.targets else math.inf,
                             run.status[0][0] if run.status else math.inf,
                             run.measured_t[0] if len(run.measured_t) else math.inf])
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    ax = axes[0]
    if run.names:
        index = {name: i for i, name in enumerate(run.names)}
        t = run.measured_t - origin
        for j, (g, members) in enumerate(machine.groups.items()):
            cols = [index[machine.cylinder_names[m - 1]] for m in members
                    if machine.cylinder_names[m - 1] in index]
            ax.plot(t, run.measured[:, cols].mean(axis=1), color=colors[j % len(colors)],
                    lw=1.3, label=f'group {g}')
            ax.plot(t, run.measured[:, cols].min(axis=1), color=colors[j % len(colors)],
                    lw=0.6, ls=':')
    ax.set_ylabel('measured stroke (m)\nmean (line), min (dots)')
    ax.legend(loc='upper left', fontsize=8, ncol=4)
    ax.set_title(f'Ring cycle: {len(run.changes)} rings built, shield_ik_node in the loop '
                 '(ring builds shaded)', fontsize=11)
    ax = axes[1]
    et, engaged = run.status_series('engaged count', int)
    ax.step(et - origin, engaged, where='post', color='0.2')
    ax.set_ylabel('cylinders bearing\non a ring')
    ax = axes[2]
    gt, gaps = run.status_series('min_tail_gap_m')
    ax.plot(gt - origin, gaps * 1e3, color=colors[3], marker='.', ms=3, lw=1.0)
    limit = getattr(machine, 'min_tail_gap', None)
    if limit:
        ax.axhline(limit * 1e3, color='r', lw=0.8, ls='--', label='limits.min_tail_gap_m')
        ax.legend(loc='lower left', fontsize=8)
    ax.set_ylabel('smallest tail gap\nover the cylinders (mm)')
    ax = axes[3]
    t, p, r = run.in_first_ring(run.targets)
    ax.plot(t - origin, p[:, 0], color=colors[0], lw=3.0, alpha=0.5, label='x, target')
    right = ax.twinx()
    yaw = np.degrees([euler_zyx_from_matrix(m)[2] for m in r]) if len(r) else np.zeros(0)
    right.plot(t - origin, p[:, 1] * 1e3, color=colors[1], lw=1.3, label='y (mm), target')
    right.plot(t - origin, yaw * 100.0, color=colors[2], lw=1.3,
               label='yaw (deg) x 100, target')
    et_, ep, er = run.in_first_ring(run.estimates)
    if len(et_):
        ax.plot(et_ - origin, ep[:, 0], color=colors[0], lw=0, marker='.', ms=2,
                label='x, estimated')
        eyaw = np.degrees([euler_zyx_from_matrix(m)[2] for m in er])
        right.plot(et_ - origin, eyaw * 100.0, color=colors[2], lw=0, marker='.', ms=2,
                   label='yaw x 100, estimated')
    ax.set_ylabel(f'shield in ring_{run.first_ring}:\nx (m)')
    right.set_ylabel('y (mm), yaw (deg) x 100')
    lines = ax.get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc='upper left', fontsize=7, ncol=2)
    axes[-1].set_xlabel('time (s), time-compressed (see docs/demo.md)')
    for a in axes:
        _spans(a, run, origin)
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main(argv=None):
    """Command line: bag, PNG path, --copy (a second PNG path), --config."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag')
    parser.add_argument('png')
    parser.add_argument('--copy', default=None, help='also copy the PNG here')
    parser.add_argument('--config', default=None, help='machine parameters YAML')
    args = parser.parse_args(argv)
    machine = load_machine(args.config)
    run = load_run(args.bag)
    for line in summarize(run):
        print(line)
    plot(run, args.png, machine)
    print(f'plot: {args.png}')
    if args.copy:
        shutil.copyfile(args.png, args.copy)
        print(f'copied to {args.copy}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
