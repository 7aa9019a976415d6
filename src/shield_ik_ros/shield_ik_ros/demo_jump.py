"""The jump scenario of scripts/demo.sh: a target jump, a controlled stop and a recovery.

``python -m shield_ik_ros.demo_jump NPZ PNG`` runs with shield_ik_node (the paper machine's real
limits: 0.1 m/s, 0.02 m/s^2, 100 Hz, ``require_feedback`` true) and ``fake_hydraulics`` at rest at
a 0.6 m stroke. At 10 Hz it publishes ``target_pose``:

1. ``rest``: the pose of the measured strokes (the stream starts there, bumpless);
2. ``jump``: 50 mm further along the axis (a re-initialised guidance system): a limited
   transition starts;
3. ``unreachable``: 0.4 m to the side (beyond the 5 deg sway limit), while the cylinders still
   move: a controlled stop within max_accel, then a hold;
4. ``recovery``: 80 mm further than where the stream stopped, pitched 0.3 deg (so the cylinders'
   strokes change by 65-95 mm): a time-synchronised transition back to exact tracking.

It records the setpoints and the measured ``joint_states`` to NPZ (the fields of
``record_setpoints``, plus the phases), prints a summary (the time of each transition against
the minimal time under the limits, the largest stroke step / (max_speed dt) and velocity step /
(max_accel dt) of the stream, its violations of the stream rules, the largest following error)
and writes PNG. ``--record-only`` stops after recording; ``--from`` summarises and plots a
recording without ROS.
"""

import argparse
import math
import sys

import numpy as np
from shield_ik_core import default_machine, load_machine, solve, stream_violations
from shield_ik_core.rotations import matrix_from_euler_zyx, quaternion_from_matrix

from .demo_report import following_error, measured_in_order, setpoint_times_ns

__all__ = ['PHASES', 'phase_targets', 'transitions', 'summarize', 'plot', 'run', 'main']

#: Start stroke of every cylinder (fake_hydraulics' initial_stroke_m in scripts/demo.sh), m.
START_STROKE_M = 0.6
#: (name, seconds the target is published; None = until exact tracking for SETTLE_S).
PHASES = (('rest', 1.0), ('jump', 1.2), ('unreachable', 2.5), ('recovery', None))
JUMP_M = 0.05
SIDEWAYS_M = 0.4
RECOVERY_M = 0.08
RECOVERY_PITCH_DEG = 0.3
SETTLE_S = 1.0
PUBLISH_HZ = 10.0
PLOTTED_CYLINDERS = (1, 7, 14)
#: A setpoint within this of the target's strokes is exact tracking, m (the node's is 1e-9).
EXACT_M = 1e-9
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def phase_targets(machine, stopped_strokes=None):
    """The target pose of each phase: {name: (position (3,), quaternion (4,) xyzw)}.

    ``stopped_strokes`` ((n,), m): where the stream stands when the recovery starts (its mean
    stroke sets the recovery's advance); None = after the full jump.
    """
    base = machine.retracted_position() + np.array([START_STROKE_M, 0.0, 0.0])
    jumped = base + [JUMP_M, 0.0, 0.0]
    # The paper's cylinders are parallel to the axis: an advance moves every stroke by as much.
    stopped = START_STROKE_M + JUMP_M if stopped_strokes is None else \
        float(np.mean(stopped_strokes))
    recovered = machine.retracted_position() + [stopped + RECOVERY_M, 0.0, 0.0]
    pitched = quaternion_from_matrix(matrix_from_euler_zyx(
        0.0, math.radians(RECOVERY_PITCH_DEG), 0.0))
    return {'rest': (base, np.array(IDENTITY)), 'jump': (jumped, np.array(IDENTITY)),
            'unreachable': (jumped + [0.0, SIDEWAYS_M, 0.0], np.array(IDENTITY)),
            'recovery': (recovered, np.asarray(pitched, float))}


def _minimal_time(distance, max_speed, max_accel):
    """Rest-to-rest time of one axis over ``distance`` under the speed and accel limits, s."""
    d = abs(distance)
    if d <= max_speed ** 2 / max_accel:
        return 2.0 * math.sqrt(d / max_accel)
    return d / max_speed + max_speed / max_accel


def _stream(data):
    """(times s from the first setpoint, origin ns, x, v, a) of a recording."""
    due = setpoint_times_ns(data)
    origin = int(due[0])
    return ((due - origin) * 1e-9, origin, data['positions'], data['velocities'],
            data['accelerations'])


def transitions(data):
    """One dict per phase: what the stream did after the phase's target was published.

    Keys: ``name``, ``published`` (s from the first setpoint), ``next`` (the next phase's
    ``published``, None for the last), ``feasible``, ``violation``, ``end`` (s: the first
    setpoint exactly on the target, or at rest for an unreachable target; None if never),
    ``duration`` (end - published, s), ``distance`` (largest stroke distance to cover, m),
    ``speed`` (largest |velocity| when the target came, m/s), ``minimal`` (the minimal time for
    ``distance`` from rest, or to stop from ``speed``, under the limits, s; None for a
    reachable target that came while the cylinders moved).
    """
    t, origin, x, v, _ = _stream(data)
    vmax = float(np.min(data['max_speed']))
    amax = float(np.min(data['max_accel']))
    out = []
    starts = (np.asarray(data['phase_start_ns'], np.int64) - origin) * 1e-9
    for p, name in enumerate(str(s) for s in data['phase_names']):
        k = int(np.searchsorted(t, starts[p]))
        k0 = max(k - 1, 0)
        item = dict(name=name, published=float(starts[p]),
                    feasible=bool(data['phase_feasible'][p]),
                    violation=str(data['phase_violation'][p]), end=None, duration=None,
                    speed=float(np.max(np.abs(v[k0]))), distance=None, minimal=None)
        last = p + 1 == len(starts)
        item['next'] = None if last else float(starts[p + 1])
        later = slice(k, len(t) if last else int(np.searchsorted(t, starts[p + 1])))
        if item['feasible']:
            target = data['phase_target_strokes'][p]
            item['distance'] = float(np.max(np.abs(target - x[k0])))
            hit = np.flatnonzero(np.all(np.abs(x[later] - target) <= EXACT_M, axis=1))
            if item['speed'] == 0.0:
                item['minimal'] = _minimal_time(item['distance'], vmax, amax)
        else:
            hit = np.flatnonzero(np.all(v[later] == 0.0, axis=1))
            item['minimal'] = item['speed'] / amax
        if len(hit):
            item['end'] = float(t[later][hit[0]])
            item['duration'] = item['end'] - item['published']
        out.append(item)
    return out


def summarize(data):
    """Summary lines (list of str) of a jump-scenario recording (an ``np.load`` result)."""
    t, origin, x, v, a = _stream(data)
    names = [str(n) for n in data['joint_names']]
    vmax, amax = data['max_speed'], data['max_accel']
    lines = [f'recorded {len(t)} setpoints over {t[-1]:.2f} s at the real limits (max_speed '
             f'{float(np.min(vmax)):g} m/s, max_accel {float(np.min(amax)):g} m/s^2); times from '
             'the first setpoint']
    first = measured_in_order(data)
    if first is not None:
        stamps, measured = first
        before = np.flatnonzero(stamps <= setpoint_times_ns(data)[0])
        if len(before):
            lines.append('first setpoint vs the measured strokes then: max |difference| '
                         f'{np.max(np.abs(x[0] - measured[before[-1]])):.1e} m (bumpless start, '
                         f'velocity {np.max(np.abs(v[0])):g} m/s)')
    for item in transitions(data):
        head = f"t = {item['published']:6.2f} s  {item['name']:<11}"
        if item['name'] == 'rest':
            exact = 'exact tracking' if item['end'] is not None else 'not reached'
            lines.append(f'{head} target at the measured strokes: {exact} from '
                         f"{item['end'] if item['end'] is not None else float('nan'):.2f} s")
            continue
        if item['end'] is None and item['feasible'] and item['next'] is not None:
            minimal = '' if item['minimal'] is None else \
                f", minimal from rest {item['minimal']:.2f} s"
            lines.append(f"{head} target {item['distance'] * 1e3:.1f} mm away (largest stroke "
                         f"distance{minimal}): limited transition, interrupted by the next "
                         f"target at {item['next']:.2f} s")
            continue
        if item['end'] is None:
            lines.append(f'{head} NOT {"reached" if item["feasible"] else "stopped"}')
            continue
        if item['feasible']:
            minimal = '' if item['minimal'] is None else (
                f"; minimal from rest {item['minimal']:.2f} s, "
                f"x{item['duration'] / item['minimal']:.2f}")
            lines.append(f"{head} limited transition over {item['distance'] * 1e3:.1f} mm "
                         f"(largest stroke distance): exact tracking again at {item['end']:.2f} s "
                         f"({item['duration']:.2f} s after the target{minimal})")
        else:
            lines.append(f"{head} unreachable ({item['violation']}): controlled stop from "
                         f"{item['speed'] * 1e3:.1f} mm/s, at rest at {item['end']:.2f} s "
                         f"({item['duration']:.2f} s; minimal {item['minimal']:.2f} s)")
    dt = np.diff(t)[:, None]
    step = np.max(np.abs(np.diff(x, axis=0)) / (vmax * dt))
    vstep = np.max(np.abs(np.diff(v, axis=0)) / (amax * dt))
    lines.append(f'largest stroke step / (max_speed dt): {step:.4f}; largest velocity step / '
                 f'(max_accel dt): {vstep:.4f} (both must be <= 1)')
    jump = next((i for i in transitions(data) if i['name'] == 'jump'), None)
    if jump is not None:
        ratio = JUMP_M / (float(np.min(vmax)) * float(np.median(dt)))
        lines.append(f'(without the generator the {JUMP_M * 1e3:.0f} mm jump would be one tick: '
                     f'{ratio:.0f} x max_speed dt)')
    violations = stream_violations(t, x, v, a, vmax, amax, data['stroke_min'],
                                   data['stroke_max'], limit=10 ** 9)
    lines.append(f'stream-rule violations (shield_ik_core.stream.stream_violations): '
                 f'{len(violations)}' + (f'; first: {violations[0]}' if violations else ''))
    if first is not None:
        stamps, measured = first
        at, errors = following_error(t, x, v, (stamps - origin) * 1e-9, measured)
        if len(at):
            size = np.abs(errors)
            i, k = np.unravel_index(np.argmax(size), size.shape)
            lines.append(f'largest following error (setpoint at each measurement stamp minus '
                         f'measured): {size[i, k] * 1e3:.3f} mm on {names[k]} at {at[i]:.2f} s')
    return lines


def plot(data, png):
    """Target strokes, setpoints and measured strokes of a few cylinders; velocity setpoints."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t, origin, x, v, _ = _stream(data)
    starts = (np.asarray(data['phase_start_ns'], np.int64) - origin) * 1e-9
    phase_names = [str(s) for s in data['phase_names']]
    feasible = np.asarray(data['phase_feasible'], bool)
    targets = np.asarray(data['phase_target_strokes'])
    measured = measured_in_order(data)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 8), sharex=True,
                                      gridspec_kw={'height_ratios': [3, 2]})
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    ends = list(starts[1:]) + [t[-1]]
    for ax in (top, bottom):
        for p, name in enumerate(phase_names):
            if not feasible[p]:
                ax.axvspan(starts[p], ends[p], color='tab:red', alpha=0.08, lw=0)
            ax.axvline(starts[p], color='0.5', lw=0.8, ls=':')
    for j, c in enumerate(PLOTTED_CYLINDERS):
        color = colors[j]
        if measured is not None:
            mt = (measured[0] - origin) * 1e-9
            keep = (mt >= t[0]) & (mt <= t[-1])
            top.plot(mt[keep], measured[1][keep, c - 1] * 1e3, color=color, lw=6, alpha=0.25)
        for p in range(len(phase_names)):
            if feasible[p]:
                top.plot([starts[p], ends[p]], [targets[p, c - 1] * 1e3] * 2, color=color,
                         ls='--', lw=1.0)
        top.plot(t, x[:, c - 1] * 1e3, color=color, lw=1.5, label=f'cylinder {c}')
        bottom.plot(t, v[:, c - 1] * 1e3, color=color, lw=1.5, label=f'cylinder {c}')
    for item in transitions(data):
        if item['name'] != 'rest' and item['end'] is not None:
            k = int(np.searchsorted(t, item['end']))
            top.plot([t[k]] * len(PLOTTED_CYLINDERS), x[k, np.array(PLOTTED_CYLINDERS) - 1] * 1e3,
                     'o', color='k', ms=4, zorder=5)
    jump = phase_names.index('jump') if 'jump' in phase_names else None
    if jump is not None:
        top.annotate(f'jump target (+{JUMP_M * 1e3:.0f} mm)',
                     (starts[jump], targets[jump, PLOTTED_CYLINDERS[-1] - 1] * 1e3),
                     xytext=(2, 4), textcoords='offset points', fontsize=8, color='0.25')
    low, high = top.get_ylim()
    for p, name in enumerate(phase_names):
        label = name if feasible[p] else f'{name}:\ncontrolled stop,\nhold'
        top.text(starts[p] + 0.08, high - 0.02 * (high - low), label, va='top', fontsize=9,
                 color='tab:red' if not feasible[p] else '0.25')
    # Legend entries for the three kinds of line.
    top.plot([], [], color='0.3', ls='--', lw=1.0, label="target's strokes (IK)")
    top.plot([], [], color='0.3', lw=1.5, label='published setpoint')
    top.plot([], [], color='0.3', lw=6, alpha=0.25, label='measured (fake_hydraulics)')
    top.plot([], [], 'o', color='k', ms=4, label='exact tracking again / at rest')
    top.legend(loc='lower right', fontsize=9, ncol=2)
    top.set_ylabel('stroke (mm)')
    vmax = float(np.min(data['max_speed']))
    amax = float(np.min(data['max_accel']))
    top.set_title(f'Target jump, unreachable target, recovery at the real limits '
                  f'({vmax:g} m/s, {amax:g} m/s$^2$, 100 Hz)', fontsize=11)
    bottom.axhline(0.0, color='0.6', lw=0.6)
    bottom.set_ylabel('velocity setpoint (mm/s)')
    bottom.set_xlabel('time (s)')
    bottom.legend(loc='lower left', fontsize=9)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def run(output, machine, timeout_s=30.0):
    """Publish the phases to a running node, record its setpoints and joint_states to NPZ.

    Returns the exit status: 0, or 1 if the node did not answer within ``timeout_s``.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from .qos import INPUT_QOS, SETPOINT_QOS

    rclpy.init()
    node = rclpy.create_node('demo_jump')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    clock = node.get_clock()
    log = node.get_logger()
    setpoints, measured = [], []

    def on_setpoints(msg):
        p, d = msg.points[0], msg.points[0].time_from_start
        setpoints.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                          d.sec * 1_000_000_000 + d.nanosec, list(msg.joint_names),
                          np.array(p.positions), np.array(p.velocities),
                          np.array(p.accelerations)))

    def on_measured(msg):
        measured.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                         list(msg.name), np.array(msg.position)))

    node.create_subscription(JointTrajectory, 'cylinder_setpoints', on_setpoints, SETPOINT_QOS)
    node.create_subscription(JointState, 'joint_states', on_measured, INPUT_QOS)
    pose_pub = node.create_publisher(PoseStamped, 'target_pose', 10)
    targets = phase_targets(machine)
    current = {'pose': targets['rest']}

    def publish():
        position, quaternion = current['pose']
        msg = PoseStamped()
        msg.header.frame_id = 'ring'
        msg.header.stamp = clock.now().to_msg()
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(c) for c in position)
        q.x, q.y, q.z, q.w = (float(c) for c in quaternion)
        pose_pub.publish(msg)

    def spin_until(condition, seconds):
        end = clock.now().nanoseconds + int(seconds * 1e9)
        while clock.now().nanoseconds < end:
            if condition():
                return True
            executor.spin_once(timeout_sec=0.01)
        return condition()

    phases = []
    try:
        # The node publishes the measured strokes at rest as soon as it has feedback.
        if not spin_until(lambda: setpoints and pose_pub.get_subscription_count() > 0,
                          timeout_s):
            log.error(f'no setpoints from shield_ik_node within {timeout_s:g} s')
            return 1
        timer = node.create_timer(1.0 / PUBLISH_HZ, publish)
        for name, seconds in PHASES:
            if name == 'recovery':
                targets = phase_targets(machine, stopped_strokes=setpoints[-1][3])
            current['pose'] = targets[name]
            phases.append((name, clock.now().nanoseconds, targets[name]))
            publish()
            timer.reset()
            log.info(f'phase {name}')
            if seconds is not None:
                spin_until(lambda: False, seconds)
                continue
            exact = solve(machine, *targets[name]).strokes
            since = {'t': None}

            def settled():
                if not np.allclose(setpoints[-1][3], exact, rtol=0, atol=EXACT_M):
                    since['t'] = None
                    return False
                since['t'] = since['t'] or clock.now().nanoseconds
                return clock.now().nanoseconds - since['t'] >= SETTLE_S * 1e9
            if not spin_until(settled, timeout_s):
                log.warning(f'{name}: not back on exact tracking within {timeout_s:g} s')
        node.destroy_timer(timer)
        spin_until(lambda: False, 0.2)       # the last messages in flight
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    _write(output, machine, setpoints, measured, phases)
    return 0


def _write(output, machine, setpoints, measured, phases):
    names = setpoints[0][2]
    keep = [m for m in measured if m[1] == measured[0][1]] if measured else []
    solutions = [solve(machine, *pose) for _, _, pose in phases]
    b = machine.limit_bounds
    np.savez(output, stamp_ns=np.array([s[0] for s in setpoints], np.int64),
             time_from_start_ns=np.array([s[1] for s in setpoints], np.int64),
             positions=np.array([s[3] for s in setpoints]),
             velocities=np.array([s[4] for s in setpoints]),
             accelerations=np.array([s[5] for s in setpoints]), joint_names=np.array(names),
             measured_stamp_ns=np.array([m[0] for m in keep], np.int64),
             measured_positions=np.array([m[2] for m in keep]).reshape(len(keep), -1),
             measured_joint_names=np.array(keep[0][1] if keep else [], dtype=str),
             phase_names=np.array([p[0] for p in phases]),
             phase_start_ns=np.array([p[1] for p in phases], np.int64),
             phase_positions=np.array([p[2][0] for p in phases]),
             phase_quaternions=np.array([p[2][1] for p in phases]),
             phase_target_strokes=np.array([s.strokes for s in solutions]),
             phase_feasible=np.array([s.feasible for s in solutions]),
             phase_violation=np.array([', '.join(sorted({v.limit for v in s.violations}))
                                       for s in solutions]),
             max_speed=b.max_speed, max_accel=b.max_accel, stroke_min=b.stroke_min,
             stroke_max=b.stroke_max)


def main(argv=None):
    """Command line: NPZ PNG [--from] [--config]."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('recording', help='.npz to write (or to read with --from)')
    parser.add_argument('png')
    parser.add_argument('--from', dest='replay', action='store_true',
                        help='only summarise and plot an existing recording (no ROS)')
    parser.add_argument('--record-only', action='store_true',
                        help='only run and record (scripts/demo.sh stops the node, then plots)')
    parser.add_argument('--config', default=None, help='machine parameters YAML')
    parser.add_argument('--timeout', type=float, default=30.0, help='s to wait for the node')
    args = parser.parse_args(argv)
    machine = load_machine(args.config) if args.config else default_machine()
    if not args.replay:
        status = run(args.recording, machine, args.timeout)
        if status or args.record_only:
            return status
    data = np.load(args.recording)
    for line in summarize(data):
        print(line)
    plot(data, args.png)
    print(f'plot: {args.png}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
