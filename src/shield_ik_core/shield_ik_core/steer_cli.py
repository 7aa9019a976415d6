"""``shield-ik steer``: the correction curve from a shield pose back onto the designed axis.

See docs/steering.md. Registered by :mod:`shield_ik_core.cli` (``add_cli_commands``); the
library is :mod:`shield_ik_core.steering`, the DTA :mod:`shield_ik_core.alignment`.

``steer FILE --pose X Y Z QX QY QZ QW --rings N [-o PLAN.csv] [--plot PLAN.png]``: FILE is the
DTA (LandXML 1.2 or a ``chainage,x,y,z`` table), the pose that of the shield {B} in the tunnel
frame (x east, y north, z up; m; quaternion x, y, z, w). The CSV has the header
``chainage,x,y,z,qx,qy,qz,qw``: {B} on the curve in the tunnel frame, ``--samples-per-ring``
rows per ring width (default 10) over N ring widths from the pose's chainage. A summary (rings
per plane, binding limits, where the tolerance is reached, the rings built and the machine's
margins) goes to standard output, or to standard error when the CSV does. The plot shows the
plan and profile deviations (and trends) against chainage.

The limits are the ``steering.*`` parameters and ``ring.width_m`` of ``--config``'s
``shield_steering`` section (as the steering node reads them; defaults: docs/steering.md), or
of its ``shield_ik_node`` section for files without one; the machine of the same file checks every pose of the pushes relative to its
ring (ring 0 at ``--ring-pose``, default square behind the shield at the start of a push; the
next rings following the shield). Exit 0; 1 when the limits make the plan impossible (the line
names the limit); 2 for a bad file or argument (as the other commands).
"""

import sys

import numpy as np

from .config import default_config_path, load_parameters, machine_from_parameters
from .machine import ConfigError
from .rotations import matrix_from_quaternion, quaternion_from_matrix
from .steering import plan_correction, plan_pushes, SteeringError, SteeringSettings
from .steering.settings import STEERING_NODE_NAME
from .trajectory_csv import output_path, write_csv

#: The CSV's columns.
PLAN_COLUMNS = ['chainage', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']


class SteerInputError(ValueError):
    """A bad argument: a ValueError, which ``cli.main`` reports as one line with exit 2 (this
    module does not import cli: cli imports it)."""


def add_cli_commands(subparsers, add_config, finite_float):
    """Register ``steer`` (called by :mod:`shield_ik_core.cli`)."""
    p = subparsers.add_parser('steer', help='a shield pose -> the correction curve back onto '
                              'the designed tunnel axis (CSV, plot)')
    add_config(p)
    p.add_argument('file', metavar='FILE', help='the DTA: LandXML 1.2 file, or a CSV table '
                   'with the header chainage,x,y,z')
    p.add_argument('--name', metavar='NAME', help='LandXML: the Alignment (default the first)')
    p.add_argument('--pose', nargs=7, type=finite_float, required=True,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help='shield origin {B} in the tunnel frame (x east, y north, z up; m) and '
                        'orientation quaternion tunnel_R_shield')
    p.add_argument('--rings', type=int, required=True, metavar='N',
                   help='horizon: ring widths of chainage to plan and write')
    p.add_argument('-o', '--output', metavar='PLAN.csv', help='default: standard output')
    p.add_argument('--plot', metavar='PLAN.png', help='write a plot (needs matplotlib)')
    p.add_argument('--samples-per-ring', type=int, default=10, metavar='K',
                   help='CSV rows per ring width (default 10)')
    p.add_argument('--ring-pose', nargs=7, type=finite_float,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help="the current ring's frame {A} in the tunnel frame (default: square "
                        'behind the shield at the start of a push)')
    p.add_argument('--allow-overshoot', action='store_true',
                   help='plan the least overshoot when the start trend forces one beyond the '
                        'tolerance, instead of refusing')
    p.set_defaults(handler=_cmd_steer)


def steering_parameters(path, machine_params):
    """The steering limits of a parameters file: its ``shield_steering`` section over the
    machine's (``ring.width_m``), or the machine's section alone without one."""
    try:
        return {**machine_params, **load_parameters(path, STEERING_NODE_NAME)}
    except ConfigError:            # no shield_steering section: the machine's (older files)
        return machine_params


def _cmd_steer(args, out):
    # Imported here: the alignment package is the heaviest import of the tool (scipy).
    from .alignment import load_alignment

    if not 1 <= args.rings <= 10000:
        raise SteerInputError(f'--rings {args.rings}: expected 1 .. 10000 ring widths')
    if not 1 <= args.samples_per_ring <= 1000:
        raise SteerInputError(f'--samples-per-ring {args.samples_per_ring}: expected 1 .. 1000')
    path = args.config or default_config_path()
    params = load_parameters(path)
    settings = SteeringSettings.from_parameters(steering_parameters(path, params))
    machine = machine_from_parameters(params)
    alignment = load_alignment(args.file, name=args.name)
    rotation = matrix_from_quaternion(args.pose[3:])
    ring_pose = None
    if args.ring_pose is not None:
        ring_pose = (args.ring_pose[:3], matrix_from_quaternion(args.ring_pose[3:]))
    try:
        curve = plan_correction(alignment, args.pose[:3], rotation, settings,
                                horizon_rings=args.rings, samples_per_ring=args.samples_per_ring,
                                allow_overshoot=args.allow_overshoot)
        pushes = plan_pushes(curve, machine, ring_pose=ring_pose)
    except SteeringError as exc:
        print(f'shield-ik: steering: {exc}', file=sys.stderr)
        return 1
    s = curve.samples
    last = s.chainage[0] + args.rings * settings.ring_width_m + 1e-9
    keep = s.chainage <= last
    rows = np.hstack([s.chainage[keep, None], s.tunnel_positions[keep],
                      quaternion_from_matrix(s.rotation[keep])])
    write_csv(args.output or out, PLAN_COLUMNS, rows)
    report = out if args.output else sys.stderr
    report.write(summary(curve, pushes, machine) + '\n')
    if args.output:
        report.write(f'wrote {args.output}\n')
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError as exc:
            raise SteerInputError(f'--plot needs matplotlib, which is not installed ({exc})'
                                  ) from None
        plot_plan(curve, pushes, output_path(args.plot))
        report.write(f'wrote {args.plot}\n')
    return 0


def summary(curve, pushes, machine):
    """The plan in a few lines of text (rings, limits, tolerance, rings built, margins).

    Parameters
    ----------
    curve : CorrectionCurve
    pushes : PushPlan
    machine : Machine

    Returns
    -------
    str
    """
    st, s = curve.start, curve.settings
    lines = [f'start: chainage {st.chainage:.3f} m, offset {1000 * st.horizontal_m:+.1f} mm '
             f'(plan, + right) {1000 * st.vertical_m:+.1f} mm (profile, + up), trend '
             f'{1000 * st.trend_horizontal:+.2f} / {1000 * st.trend_vertical:+.2f} mm/m']
    for name, plan, k in (('plan', curve.planes.horizontal, curve.planes.budget[0]),
                          ('profile', curve.planes.vertical, curve.planes.budget[1])):
        if not len(plan.curvatures):
            lines.append(f'{name}: on the DTA')
            continue
        lines.append(f'{name}: {plan.rings} rings ({plan.length_m:.2f} m), curvature budget '
                     f'{k:.4g} 1/m (R {1 / k:.0f} m relative), binding {plan.limit}; within '
                     f'{1000 * s.tolerance_m:g} mm after {plan.tolerance_reached_m:.2f} m'
                     + (f'; overshoot {1000 * plan.overshoot_m:.1f} mm' if plan.overshoot_m
                        else ''))
    c_h, c_v = curve.planes.dta_curvature
    lines.append(f'correction: {curve.rings} rings; DTA curvature along it up to {c_h:.4g} 1/m '
                 f'(plan), {c_v:.4g} 1/m (profile); smallest 3-D radius '
                 f'{1 / np.max(curve.samples.curvature):.0f} m (limit {s.min_radius_m:g} m)')
    sol = pushes.solution
    tilts = pushes.ring_tilts_deg
    gaps = getattr(sol, 'tail_gaps', None)       # with the ring geometry of the machine
    lines.append(f'pushes: {len(pushes.build_chainages)} rings built over the horizon'
                 + (f', largest ring tilt {np.max(tilts):.3f} deg' if len(tilts) else '')
                 + f'; strokes {np.min(sol.strokes):.3f} .. {np.max(sol.strokes):.3f} m '
                 f'(limits {float(np.min(machine.stroke_min)):g} .. '
                 f'{float(np.max(machine.stroke_max)):g})'
                 + (f', smallest tail gap {1000 * float(np.min(gaps)):.1f} mm'
                    if gaps is not None and np.size(gaps) else '')
                 + '; all poses feasible')
    return '\n'.join(lines)


def plot_plan(curve, pushes, path):
    """Plan and profile deviations (and trends) against chainage, as a PNG.

    Parameters
    ----------
    curve : CorrectionCurve
    pushes : PushPlan
    path : str
        The PNG file.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    s = curve.samples
    tol = 1000 * curve.settings.tolerance_m
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, constrained_layout=True)
    for ax, name, e, g in ((axes[0], 'plan (+ right)', s.horizontal_m, s.trend_horizontal),
                           (axes[1], 'profile (+ up)', s.vertical_m, s.trend_vertical)):
        ax.axhspan(-tol, tol, color='tab:green', alpha=0.12, label=f'tolerance +-{tol:g} mm')
        ax.plot(s.chainage, 1000 * e, color='tab:blue', label='deviation of B (mm)')
        ax.set_ylabel(f'{name}\ndeviation (mm)')
        twin = ax.twinx()
        twin.plot(s.chainage, 1000 * g, color='tab:orange', ls='--', label='trend (mm/m)')
        twin.set_ylabel('trend (mm/m)')
        for c in pushes.build_chainages:
            ax.axvline(c, color='0.6', lw=0.6)
        ax.grid(True, alpha=0.3)
        lines = ax.get_legend_handles_labels()
        more = twin.get_legend_handles_labels()
        ax.legend(lines[0] + more[0], lines[1] + more[1], loc='upper right', fontsize=8)
    axes[1].set_xlabel('chainage (m); grey lines: ring builds')
    fig.suptitle(f'shield_ik steer: correction over {curve.rings} rings (R >= '
                 f'{curve.settings.min_radius_m:g} m, <= '
                 f'{curve.settings.max_trend_change_mm_per_m:g} mm/m per ring)')
    fig.savefig(path, dpi=110)
    plt.close(fig)
