"""Summary and plot of a recorded demo run (``python -m shield_ik_ros.demo_report FILE PNG``).

Reads the .npz written by ``record_setpoints`` while ``fake_guidance`` played the paper's Eq. 37
run ``--time-scale`` times faster and ``fake_hydraulics`` closed the loop. Prints the final
stroke per group, the largest stroke velocity and acceleration with their cylinders, the
largest following error (setpoint minus measured, matched in time), the rejected inputs and the
achieved rate, compares the final strokes (setpoint and measured) with the core's offline
solution, and writes the plot: group mean strokes, cylinders 4, 11, 18, 25 (setpoints and
measured) and their following error over trajectory time. matplotlib is needed for the plot
only. :func:`following_error` is also used by the closed-loop test (test/test_closed_loop.py).
"""

import argparse
import json
import sys

import numpy as np
from shield_ik_core import load_machine, paper_trajectory

__all__ = ['summarize', 'plot', 'main', 'setpoint_times_ns', 'measured_in_order',
           'interpolate_stream', 'following_error']

PLOTTED_CYLINDERS = (4, 11, 18, 25)


def _load(path):
    data = np.load(path)
    if len(data['stamp_ns']) < 2:
        raise SystemExit(f'{path}: fewer than 2 setpoints recorded')
    return data


def setpoint_times_ns(data):
    """The time each recorded setpoint is for: ``stamp_ns + time_from_start_ns`` (ns, (N,)).

    The node stamps a message with its tick and computes its point for the tick plus
    ``trajectory_lead_s`` (its ``time_from_start``); the cylinders are due there.
    """
    lead = data['time_from_start_ns'] if 'time_from_start_ns' in data else 0
    return np.asarray(data['stamp_ns'], np.int64) + lead


def measured_in_order(data):
    """(stamps ns (M,), positions (M, n)) of ``joint_states``, columns in setpoint joint order.

    None when nothing was measured (a recording without feedback) or a cylinder is missing.
    """
    if 'measured_stamp_ns' not in data or len(data['measured_stamp_ns']) == 0:
        return None
    names = [str(n) for n in data['measured_joint_names']]
    index = {name: i for i, name in enumerate(names)}
    try:
        order = [index[str(n)] for n in data['joint_names']]
    except KeyError:
        return None
    return np.asarray(data['measured_stamp_ns'], np.int64), data['measured_positions'][:, order]


def interpolate_stream(times, positions, velocities, at):
    """The setpoint stream at the times ``at``: cubic Hermite between consecutive setpoints.

    Consecutive setpoints carry their strokes and velocities, and the stream rules make the
    stroke step agree with them, so the cubic through both ends is the stream's own motion
    between two ticks (exact for strokes up to cubic in time; linear interpolation would err by
    up to a dt^2 / 8).

    Parameters
    ----------
    times : array_like, shape (N,)
        Setpoint times, s, strictly increasing.
    positions, velocities : array_like, shape (N, n)
        Strokes (m) and stroke velocities (m/s).
    at : array_like, shape (M,)
        Times within ``[times[0], times[-1]]``, s.

    Returns
    -------
    numpy.ndarray, shape (M, n)
        Strokes at ``at``, m.
    """
    t = np.asarray(times, float)
    x, v = np.asarray(positions, float), np.asarray(velocities, float)
    at = np.asarray(at, float)
    i = np.clip(np.searchsorted(t, at, side='right') - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((at - t[i])[:, None]) / h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * x[i] + (s3 - 2 * s2 + s) * h * v[i]
            + (-2 * s3 + 3 * s2) * x[i + 1] + (s3 - s2) * h * v[i + 1])


def following_error(times, positions, velocities, measured_times, measured_positions):
    """Setpoint minus measured stroke, each measurement compared with the setpoint for its time.

    A measurement stamped t is compared with the setpoint stream interpolated at t
    (:func:`interpolate_stream`); measurements outside the stream's span are left out.

    Parameters
    ----------
    times : array_like, shape (N,)
        Setpoint times, s (the time each setpoint is for).
    positions, velocities : array_like, shape (N, n)
        Setpoint strokes (m) and velocities (m/s).
    measured_times : array_like, shape (M,)
        Measurement stamps, s, on the same clock and origin as ``times``.
    measured_positions : array_like, shape (M, n)
        Measured strokes, m, columns in the setpoints' order.

    Returns
    -------
    at : numpy.ndarray, shape (K,)
        The measurement times inside the stream's span, s.
    errors : numpy.ndarray, shape (K, n)
        Setpoint minus measured, m.
    """
    t = np.asarray(times, float)
    mt = np.asarray(measured_times, float)
    inside = (mt >= t[0]) & (mt <= t[-1])
    at = mt[inside]
    if len(t) < 2 or not len(at):
        return at, np.zeros((0, np.shape(positions)[1]))
    setpoints = interpolate_stream(t, positions, velocities, at)
    return at, setpoints - np.asarray(measured_positions, float)[inside]


def motion_origin_ns(data):
    """The time of the last setpoint at rest before the stream first moves (ns).

    The node publishes the measured strokes at rest until the first target arrives; the Eq. 37
    run starts there (trajectory time 0). The first setpoint's time if the stream never moves.
    """
    due = setpoint_times_ns(data)
    moving = np.flatnonzero(np.any(data['velocities'] != 0.0, axis=1))
    return int(due[max(moving[0] - 1, 0)]) if len(moving) else int(due[0])


def _closed_loop(data, origin):
    """(measured times s, measured (M, n), error times s, errors (K, n)); times from origin."""
    measured = measured_in_order(data)
    if measured is None:
        return None
    stamps, positions = measured
    t = (setpoint_times_ns(data) - origin) * 1e-9
    mt = (stamps - origin) * 1e-9
    at, errors = following_error(t, data['positions'], data['velocities'], mt, positions)
    return mt, positions, at, errors


def summarize(path, machine, time_scale):
    """Summary lines (list of str) of a recording."""
    data = _load(path)
    stamps = data['stamp_ns']
    origin = motion_origin_ns(data)
    t = (setpoint_times_ns(data) - origin) * 1e-9
    positions, velocities, accelerations = (data[k] for k in ('positions', 'velocities',
                                                              'accelerations'))
    names = [str(n) for n in data['joint_names']]
    lines = [f'recorded {len(t)} setpoints over {t[-1] - t[0]:.2f} s: {-t[0]:.2f} s at rest '
             f'(the measured strokes, waiting for guidance), then {t[-1]:.2f} s '
             f'({t[-1] * time_scale:.1f} s of trajectory time at {time_scale:g}x); times below '
             'are trajectory times from the first move']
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
    loop = _closed_loop(data, origin)
    if loop is None:
        lines.append('measured joint_states: none recorded (no closed loop)')
    else:
        mt, measured, at, errors = loop
        rate = (len(mt) - 1) / (mt[-1] - mt[0]) if len(mt) > 1 else 0.0
        lines.append(f'measured joint_states: {len(mt)} ({rate:.1f} Hz), {len(at)} of them '
                     'during the setpoint stream')
        if len(at):
            size = np.abs(errors)
            i, k = np.unravel_index(np.argmax(size), size.shape)
            lines.append(
                f'largest following error (setpoint at each measurement stamp minus measured): '
                f'{size[i, k] * 1e3:.3f} mm on {names[k]} at {at[i] * time_scale:.1f} s; '
                f'99th percentile {np.percentile(size.max(axis=1), 99) * 1e3:.3f} mm, '
                f'RMS {np.sqrt(np.mean(errors ** 2)) * 1e3:.3f} mm')
        lines.append('final measured strokes vs the offline solution: max |difference| '
                     f'{np.max(np.abs(measured[-1] - reference.strokes[0])):.2e} m')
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
            if 'following error max m' in kv:
                lines.append("node's own last following error (its latest setpoint minus the "
                             "latest measurement, not matched in time): "
                             f"{float(kv['following error max m']) * 1e3:.3f} mm")
    return lines


def plot(path, png, machine, time_scale):
    """Group mean strokes, cylinders 4, 11, 18, 25 and their following error over trajectory
    time: setpoints as lines, measured strokes (when recorded) as wide light lines beneath."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    data = _load(path)
    origin = motion_origin_ns(data)
    due = setpoint_times_ns(data)
    loop = _closed_loop(data, origin)
    # From 1 s of trajectory time before the first move (the wait at rest is not interesting).
    shown_sp = due >= origin - 1e9 / time_scale
    tau = (due[shown_sp] - origin) * 1e-9 * time_scale
    positions = data['positions'][shown_sp]
    panels = 3 if loop is not None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(9, 3.1 * panels + 0.6), sharex=True)
    top, middle = axes[0], axes[1]
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    if loop is not None:
        mt, measured, at, errors = loop
        shown = (mt * time_scale >= tau[0]) & (mt * time_scale <= tau[-1] + 0.5)
        measured = measured[shown]
        mtau = mt[shown] * time_scale
        shown_err = at * time_scale >= tau[0]
        at, errors = at[shown_err], errors[shown_err]
    for j, (g, members) in enumerate(machine.groups.items()):
        cols = np.array(members) - 1
        c = colors[j % len(colors)]
        if loop is not None:
            top.plot(mtau, measured[:, cols].mean(axis=1), color=c, lw=5, alpha=0.3)
        top.plot(tau, positions[:, cols].mean(axis=1), color=c, lw=1.3, label=f'group {g}')
    top.set_ylabel('group mean stroke (m)')
    what = 'setpoints (lines) and measured strokes (wide, light)' if loop is not None else \
        'setpoints'
    top.set_title(f'Eq. 37 played at {time_scale:g}x: shield_ik_node {what}', fontsize=11)
    top.legend(loc='upper left', fontsize=9)
    for j, c in enumerate(PLOTTED_CYLINDERS):
        color = colors[(j + 4) % len(colors)]
        if loop is not None:
            middle.plot(mtau, measured[:, c - 1], color=color, lw=5, alpha=0.3)
        middle.plot(tau, positions[:, c - 1], color=color, lw=1.3, label=f'cylinder {c}')
    middle.set_ylabel('stroke (m)')
    middle.legend(loc='upper left', fontsize=9)
    if loop is not None:
        bottom = axes[2]
        size = np.abs(errors)
        bottom.plot(at * time_scale, size.max(axis=1) * 1e3, color='0.2', lw=1.0,
                    label='largest |error| of the 27 cylinders')
        for j, c in enumerate(PLOTTED_CYLINDERS):
            bottom.plot(at * time_scale, errors[:, c - 1] * 1e3, color=colors[(j + 4) % len(
                colors)], lw=0.9, label=f'cylinder {c}')
        bottom.axhline(0.0, color='0.6', lw=0.6)
        bottom.set_ylabel('following error (mm)\nsetpoint - measured')
        bottom.legend(loc='upper right', fontsize=8, ncol=3)
    axes[-1].set_xlabel(f'trajectory time (s); wall-clock time x {time_scale:g}')
    for ax in axes:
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
