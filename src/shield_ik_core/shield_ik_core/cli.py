"""``shield-ik``: the core's command-line tool for offline work, SI units throughout.

Subcommands:

* ``solve``: one pose (+ optional twist and accel) -> JSON with strokes, velocities, accelerations,
  tail gaps, feasibility and violations.
* ``batch``: a trajectory CSV -> setpoints CSV (strokes, velocities, accelerations and tail gaps
  per cylinder; derives twist and accel when the file lacks them).
  ``--limited``: the limited stream a machine would execute instead (see stream_cli.py).
* ``paper``: the paper's Eq. 37 run on the configured machine: summary, plot, CSV files.
* ``workspace``: the envelope of reachable pitch and yaw at a mean stroke (workspace.py).
* ``forward`` / ``forward-batch``: measured strokes -> pose estimate and stroke-sensor fault test
  (see forward_cli.py).
* ``hold``: the ring-build hold check at one pose -> JSON (see hold_cli.py, docs/statics.md).
* ``alignment`` / ``deviation``: the designed tunnel axis at a chainage, and a shield pose's
  deviation from it (see alignment_cli.py).
* ``steer``: a shield pose and the designed tunnel axis -> the correction curve (see
  steer_cli.py).

Errors are one line on stderr and a non-zero exit: 2 for bad arguments or files, 1 when a
trajectory contains unreachable poses and ``--strict`` is given, 3 for an internal error (a bug:
reported as one line too, with the exception type). Output files get their directory created.
JSON output is standard JSON: non-finite numbers (NaN, inf) are written as null.
"""

import argparse
import json
import math
import os
import re
import sys

import numpy as np

from . import alignment_cli, forward_cli, hold_cli, steer_cli, stream_cli
from .config import default_config_path, load_machine
from .kinematics import paper_stroke_accelerations, solve
from .machine import ConfigError
from .rotations import matrix_from_quaternion, QuaternionError
from .trajectories import PAPER_ATTITUDE_DEG, PAPER_DURATION_S, paper_trajectory
from .trajectory_csv import (ACCEL_COLUMNS, load_trajectory_csv, output_path as _output_path,
                             POSE_COLUMNS, TWIST_COLUMNS, write_csv, write_trajectory_csv)
from .workspace import DEFAULT_MAX_ANGLE_DEG, plot_envelope, workspace_envelope

#: Most samples ``paper`` will compute (each holds all cylinders' setpoints in memory).
MAX_SAMPLES = 1_000_000


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


# Anything float() reads that starts with '-': argparse's own pattern (-1, -.5) misses -1e-4
# and -3E2 and takes them for options. -inf and -nan count too, so that the value check, not
# the option parser, refuses them with a message naming the value.
_NEGATIVE_NUMBER = re.compile(r'^-((\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?|inf(inity)?|nan)$',
                              re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        raise CliError(message)


def _finite_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text!r} is not finite')
    return value


def _add_config(parser):
    default = os.path.basename(default_config_path())
    parser.add_argument('--config', metavar='FILE',
                        help='ROS 2 parameters YAML (shield_ik_node: ros__parameters:); '
                             f"default: the paper's machine, {default}")


def build_parser():
    """The argument parser (exposed for documentation and tests)."""
    parser = _Parser(prog='shield-ik', description='Inverse kinematics of a shield machine\'s '
                     'thrust cylinders (ring frame, SI units, quaternions x y z w).')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    sub.required = True

    p = sub.add_parser('solve', help='one pose -> JSON setpoints and feasibility')
    _add_config(p)
    p.add_argument('--pose', nargs=7, type=_finite_float, required=True,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help='shield origin in the ring frame (m) and orientation quaternion')
    p.add_argument('--twist', nargs=6, type=_finite_float,
                   metavar=('VX', 'VY', 'VZ', 'WX', 'WY', 'WZ'),
                   help='linear (m/s) and angular (rad/s) velocity in the ring frame')
    p.add_argument('--accel', nargs=6, type=_finite_float,
                   metavar=('AX', 'AY', 'AZ', 'BX', 'BY', 'BZ'),
                   help='linear (m/s^2) and angular (rad/s^2) acceleration in the ring frame')
    p.add_argument('--paper-accel', action='store_true',
                   help="also print the paper's Eq. 32/34 accelerations for comparison")
    p.set_defaults(handler=_cmd_solve)

    p = sub.add_parser('batch', help='trajectory CSV -> setpoints CSV')
    _add_config(p)
    p.add_argument('input', metavar='TRAJECTORY.csv',
                   help='header ' + ','.join(POSE_COLUMNS) + '[,' + ','.join(TWIST_COLUMNS)
                   + '[,' + ','.join(ACCEL_COLUMNS) + ']]')
    p.add_argument('-o', '--output', metavar='SETPOINTS.csv', help='default: standard output')
    p.add_argument('--strict', action='store_true', help='exit 1 if any pose is infeasible')
    stream_cli.add_batch_options(p, _finite_float)
    p.set_defaults(handler=_cmd_batch)

    p = sub.add_parser('paper', help="the paper's Eq. 37 run: summary, plot and CSV files")
    _add_config(p)
    p.add_argument('--duration', type=_finite_float, default=PAPER_DURATION_S, metavar='S')
    p.add_argument('--step', type=_finite_float, default=0.1, metavar='S', help='sample period')
    p.add_argument('--plot', metavar='FILE.png', help='write a plot (needs matplotlib)')
    p.add_argument('--trajectory-csv', metavar='FILE',
                   help='write the target trajectory in the batch input format')
    p.add_argument('--setpoints-csv', metavar='FILE', help='write the setpoints CSV')
    p.set_defaults(handler=_cmd_paper)

    p = sub.add_parser('workspace', help='reachable pitch/yaw envelope at an advance')
    _add_config(p)
    p.add_argument('--advance', type=_finite_float, required=True, metavar='M',
                   help='mean stroke over all cylinders (m)')
    p.add_argument('--speed', type=_finite_float, default=0.0, metavar='M_S',
                   help='advance rate along the shield axis for the speed limit (m/s)')
    p.add_argument('--steering-rate', type=_finite_float, default=0.0, metavar='DEG_S',
                   help='attitude rate outward along each direction (deg/s)')
    p.add_argument('--directions', type=int, default=72, metavar='N',
                   help='number of directions in the pitch-yaw plane (default 72)')
    p.add_argument('--max-angle', type=_finite_float, default=DEFAULT_MAX_ANGLE_DEG,
                   metavar='DEG', help='search bound on the attitude magnitude (deg, default '
                   f'{DEFAULT_MAX_ANGLE_DEG:g})')
    p.add_argument('--csv', metavar='FILE', help='write one row per direction')
    p.add_argument('--plot', metavar='FILE.png', help='write a plot (needs matplotlib)')
    p.set_defaults(handler=_cmd_workspace)

    forward_cli.add_cli_commands(sub, _add_config, _finite_float)
    hold_cli.add_cli_commands(sub, _add_config, _finite_float)
    alignment_cli.add_cli_commands(sub, _finite_float)
    steer_cli.add_cli_commands(sub, _add_config, _finite_float)
    return parser


def _load(args):
    return load_machine(args.config)


def _cmd_solve(args, out):
    machine = _load(args)
    x, y, z, *quat = args.pose
    twist = args.twist or [0.0] * 6
    accel = args.accel or [0.0] * 6
    rotation = matrix_from_quaternion(quat)
    motion = {'velocity': twist[:3], 'angular_velocity': twist[3:], 'acceleration': accel[:3],
              'angular_acceleration': accel[3:]}
    sol = solve(machine, [x, y, z], rotation, **motion)
    result = sol.to_dict()
    if args.paper_accel:
        result['paper_accelerations'] = paper_stroke_accelerations(
            machine, [x, y, z], rotation, **motion).tolist()
    out.write(json.dumps(_json_safe(result), indent=2, allow_nan=False) + '\n')
    return 0


def _json_safe(value):
    """``value`` with every non-finite float replaced by None (JSON has no NaN or Infinity)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _plot(plot, path, *args):
    """``plot(*args, path)`` (a matplotlib function); no matplotlib is a one-line user error."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise CliError(f'--plot needs matplotlib, which is not installed ({exc})') from None
    plot(*args, _output_path(path))


def _setpoint_table(machine, times, sol):
    """Header and rows of the setpoints CSV: strokes, velocities, accelerations, tail gaps."""
    names = [n.replace('cylinder_', '') for n in machine.cylinder_names]
    header = (['t', 'feasible'] + [f'stroke_{n}' for n in names]
              + [f'velocity_{n}' for n in names] + [f'acceleration_{n}' for n in names]
              + [f'tail_gap_{n}' for n in names])
    data = np.hstack([np.asarray(times)[:, None], np.asarray(sol.feasible, float)[:, None],
                      sol.strokes, sol.velocities, sol.accelerations, sol.tail_gaps])
    return header, data


def _cmd_batch(args, out):
    machine = _load(args)
    trajectory, derived = load_trajectory_csv(args.input)
    t = trajectory.times
    if derived:
        order = ('second order, one-sided at the ends' if len(t) > 3
                 else 'second order, the end accelerations first order with only 3 samples')
        print(f'shield-ik: {args.input} has no {derived} columns: derived by central finite '
              f'differences of the poses ({order})', file=sys.stderr)
    sol = trajectory.solve(machine)
    if args.limited:
        header, data, summary = stream_cli.limited_table(machine, t, sol, args.start_strokes)
        print(f'shield-ik: {summary}', file=sys.stderr)
    elif args.start_strokes is not None:
        raise CliError('--start-strokes needs --limited')
    else:
        header, data = _setpoint_table(machine, t, sol)
    write_csv(args.output or out, header, data)
    bad = int(np.count_nonzero(~sol.feasible))
    if bad:
        first = sol.violations[0]
        print(f'shield-ik: {bad} of {len(t)} poses infeasible; first: t = {t[first.sample]:g} s, '
              f'{first}', file=sys.stderr)
    return 1 if (bad and args.strict) else 0


def paper_summary(machine, times, sol):
    """Text summary of a trajectory solution (the paper's run)."""
    lines = []
    v = sol.velocities
    a = sol.accelerations
    iv = np.unravel_index(np.argmax(np.abs(v)), v.shape)
    ia = np.unravel_index(np.argmax(np.abs(a)), a.shape)
    lines.append(f'machine: {machine.cylinder_count} cylinders, groups '
                 + ', '.join(f'{g} {m[0]}..{m[-1]}' if m == list(range(m[0], m[-1] + 1))
                             else f'{g} {m}' for g, m in machine.groups.items()))
    lines.append(f'trajectory: Eq. 37 over {times[0]:g}..{times[-1]:g} s, {len(times)} samples; '
                 f'assumed attitude: pitch -{PAPER_ATTITUDE_DEG:.3f} deg, yaw '
                 f'+{PAPER_ATTITUDE_DEG:.3f} deg at 50 s, in proportion to the advance')
    lines.append('final mean stroke per group: ' + ', '.join(
        f'{g} {1000 * s:.1f} mm' for g, s in zip(machine.group_names, sol.group_mean_strokes[-1])))
    for k in (3, 10, 17, 24):
        if k < machine.cylinder_count:
            lines.append(f'cylinder {k + 1:2d}: final stroke {1000 * sol.strokes[-1, k]:.1f} mm, '
                         f'velocity {1000 * v[0, k]:.2f} -> {1000 * v[-1, k]:.2f} mm/s')
    lines.append(f'largest |velocity| {1000 * abs(v[iv]):.3f} mm/s (cylinder {iv[1] + 1} at '
                 f't = {times[iv[0]]:g} s); largest |acceleration| {1000 * abs(a[ia]):.4f} '
                 f'mm/s^2 (cylinder {ia[1] + 1} at t = {times[ia[0]]:g} s)')
    bad = int(np.count_nonzero(~np.asarray(sol.feasible)))
    lines.append(f'feasible: {len(times) - bad} of {len(times)} samples'
                 + ('' if not bad else f'; first violation: {sol.violations[0]}'))
    return '\n'.join(lines)


def plot_paper(machine, times, sol, path):
    """Group mean strokes and cylinders 4, 11, 18, 25 over time, as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    for g, name in enumerate(machine.group_names):
        axes[0].plot(times, 1000 * sol.group_mean_strokes[:, g], label=f'group {name}')
    axes[0].set(xlabel='time (s)', ylabel='mean stroke (mm)', title='Group mean strokes')
    picks = [k for k in (3, 10, 17, 24) if k < machine.cylinder_count]
    for k in picks:
        axes[1].plot(times, 1000 * sol.velocities[:, k], label=f'No. {k + 1}')
        axes[2].plot(times, 1000 * sol.accelerations[:, k], label=f'No. {k + 1}')
    axes[1].set(xlabel='time (s)', ylabel='stroke velocity (mm/s)', title='Velocities')
    axes[2].set(xlabel='time (s)', ylabel='stroke acceleration (mm/s$^2$)',
                title='Accelerations (exact form)')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle('shield_ik: Eq. 37 run on the configured machine')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cmd_paper(args, out):
    machine = _load(args)
    if not 0 < args.step <= args.duration:
        raise CliError(f'--step {args.step:g} must be in (0, --duration {args.duration:g}]')
    if args.duration / args.step + 1 > MAX_SAMPLES:
        raise CliError(f'--duration {args.duration:g} / --step {args.step:g} gives more than '
                       f'{MAX_SAMPLES} samples; use a larger --step')
    times = np.arange(0.0, args.duration + 0.5 * args.step, args.step)
    traj = paper_trajectory(times, machine.retracted_position())
    sol = traj.solve(machine)
    out.write(paper_summary(machine, times, sol) + '\n')
    if args.trajectory_csv:
        write_trajectory_csv(args.trajectory_csv, times, traj.positions, traj.rotations,
                             traj.velocities, traj.angular_velocities, traj.accelerations,
                             traj.angular_accelerations)
        out.write(f'wrote {args.trajectory_csv}\n')
    if args.setpoints_csv:
        write_csv(args.setpoints_csv, *_setpoint_table(machine, times, sol))
        out.write(f'wrote {args.setpoints_csv}\n')
    if args.plot:
        _plot(plot_paper, args.plot, machine, times, sol)
        out.write(f'wrote {args.plot}\n')
    return 0


def _cmd_workspace(args, out):
    if not 0 < args.max_angle < 90:
        raise CliError(f'--max-angle {args.max_angle:g} must be in (0, 90) deg')
    machine = _load(args)
    envelope = workspace_envelope(machine, args.advance, args.speed,
                                  math.radians(args.steering_rate), directions=args.directions,
                                  max_angle_rad=math.radians(args.max_angle))
    out.write(envelope.summary() + '\n')
    if args.csv:
        write_csv(args.csv, *envelope.rows())
        out.write(f'wrote {args.csv}\n')
    if args.plot:
        _plot(plot_envelope, args.plot, envelope)
        out.write(f'wrote {args.plot}\n')
    return 0


def main(argv=None, out=None):
    """Entry point; returns the exit code (errors as one line on stderr, never a traceback)."""
    out = out or sys.stdout
    try:
        args = build_parser().parse_args(argv)
        return args.handler(args, out)
    except CliError as exc:
        print(f'shield-ik: error: {exc}', file=sys.stderr)
        return 2
    except (ConfigError, QuaternionError, ValueError) as exc:
        print(f'shield-ik: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        where = f'{exc.filename}: ' if exc.filename else ''
        print(f'shield-ik: error: {where}{exc.strerror or exc}', file=sys.stderr)
        return 2
    except MemoryError:
        print('shield-ik: error: out of memory (the request is too large)', file=sys.stderr)
        return 2
    except Exception as exc:        # a bug: still one line, but not mistaken for a user error
        text = ' '.join(str(exc).split())
        print(f'shield-ik: internal error: {type(exc).__name__}: {text}', file=sys.stderr)
        return 3


if __name__ == '__main__':
    sys.exit(main())
