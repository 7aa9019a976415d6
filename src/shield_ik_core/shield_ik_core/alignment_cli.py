"""``shield-ik alignment`` and ``shield-ik deviation``: the designed tunnel axis.

See docs/alignment.md.

Registered by :mod:`shield_ik_core.cli` (``add_cli_commands``); the library is
:mod:`shield_ik_core.alignment`. FILE is a LandXML 1.2 file or a ``chainage,x,y,z`` table.

* ``alignment FILE --chainage C [--name NAME]``: JSON ``chainage``, ``position`` (tunnel: x
  east, y north, z up; m), ``tangent`` (unit), ``heading_deg`` (survey azimuth, clockwise from
  north), ``grade`` (dz/dc), ``curvature`` (plan, 1/m, positive left) and
  ``vertical_curvature`` (1/m, positive sag).
* ``deviation FILE --pose X Y Z QX QY QZ QW [--name NAME]``: the shield pose ({B} in tunnel) ->
  JSON ``front`` and ``rear`` (each ``chainage``, ``horizontal_m`` positive right,
  ``vertical_m`` positive up), ``trend_horizontal_mm_per_m``, ``trend_vertical_mm_per_m``,
  ``chainage`` (the front's) and ``roll_deg``, ``pitch_deg``, ``yaw_deg`` relative to the axis.

Errors (a bad file, a chainage outside the alignment, a shield off the axis) are
:class:`~shield_ik_core.alignment.AlignmentError`, a ValueError: ``cli.main`` prints them as one
line with exit 2 (this module does not import cli: cli imports it).
"""

import json

from .alignment import (DEFAULT_FRONT_LENGTH_M, DEFAULT_MAX_DEVIATION_M, DEFAULT_TAIL_LENGTH_M,
                        DEFAULT_TOLERANCE_M, load_alignment, shield_deviation)


def add_cli_commands(subparsers, finite_float):
    """Register ``alignment`` and ``deviation`` (called by :mod:`shield_ik_core.cli`)."""
    p = subparsers.add_parser('alignment', help='the designed tunnel axis at a chainage -> JSON')
    _add_file(p, finite_float)
    p.add_argument('--chainage', type=finite_float, required=True, metavar='C',
                   help='chainage (m)')
    p.set_defaults(handler=_cmd_alignment)

    p = subparsers.add_parser('deviation', help="a shield pose -> JSON deviations from the "
                              'designed tunnel axis')
    _add_file(p, finite_float)
    p.add_argument('--pose', nargs=7, type=finite_float, required=True,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help='shield origin {B} in the tunnel frame (x east, y north, z up; m) and '
                        'orientation quaternion tunnel_R_shield')
    p.add_argument('--front-length', type=finite_float, default=DEFAULT_FRONT_LENGTH_M,
                   metavar='M', help='cutterhead centre ahead of B (m, default '
                   f'{DEFAULT_FRONT_LENGTH_M:g})')
    p.add_argument('--tail-length', type=finite_float, default=DEFAULT_TAIL_LENGTH_M,
                   metavar='M', help=f'tail end behind B (m, default {DEFAULT_TAIL_LENGTH_M:g})')
    p.add_argument('--max-deviation', type=finite_float, default=DEFAULT_MAX_DEVIATION_M,
                   metavar='M', help='refuse a point farther from the axis (m, default '
                   f'{DEFAULT_MAX_DEVIATION_M:g})')
    p.set_defaults(handler=_cmd_deviation)


def _add_file(p, finite_float):
    p.add_argument('file', metavar='FILE', help='LandXML 1.2 file, or a CSV table with the '
                   'header chainage,x,y,z')
    p.add_argument('--name', metavar='NAME', help='LandXML: the Alignment (default the first)')
    p.add_argument('--tolerance', type=finite_float, default=DEFAULT_TOLERANCE_M, metavar='M',
                   help='consistency tolerance of the file (m, default '
                   f'{DEFAULT_TOLERANCE_M:g})')


def _load(args):
    return load_alignment(args.file, name=args.name, tolerance_m=args.tolerance)


def _cmd_alignment(args, out):
    s = _load(args).state(args.chainage)
    result = {'chainage': float(s.chainage), 'position': s.position.tolist(),
              'tangent': s.tangent.tolist(), 'heading_deg': float(s.heading_deg),
              'grade': float(s.grade), 'curvature': float(s.curvature),
              'vertical_curvature': float(s.vertical_curvature)}
    out.write(json.dumps(result, indent=2, allow_nan=False) + '\n')
    return 0


def _cmd_deviation(args, out):
    alignment = _load(args)
    d = shield_deviation(alignment, args.pose[:3], args.pose[3:], args.front_length,
                         args.tail_length, args.max_deviation)
    result = d.to_dict()
    out.write(json.dumps(result, indent=2, allow_nan=False) + '\n')
    return 0
