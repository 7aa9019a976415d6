"""``shield-ik hold``: the ring-build hold check at one pose (docs/statics.md).

Registered by :mod:`shield_ik_core.cli` (``add_cli_commands``); the check is
:func:`shield_ik_core.statics.hold_check`, its settings the configuration's
``thrust.max_cylinder_force_n``, ``ring_build.hold_force_n`` (or ``--force``) and
``ring_build.min_engaged``.

Prints JSON: ``feasible``, ``largest_force_n``, ``required_force_n``, ``binding``, ``reason``,
``engaged``, ``released``, ``max_force_n``, ``min_engaged`` and ``forces`` (``{cylinder_01: N,
...}``, null when infeasible). Exit 0 (also when infeasible, unless ``--strict``: then 1); 2 for
a bad argument, file or cylinder list.
"""

import json

from .config import (default_config_path, hold_settings_from_parameters, load_parameters,
                     machine_from_parameters)
from .rotations import matrix_from_quaternion
from .statics import hold_check


class HoldInputError(ValueError):
    """A bad ``--released`` list: a ValueError, which ``cli.main`` reports as one line with
    exit 2 (this module does not import cli: cli imports it)."""


def add_cli_commands(subparsers, add_config, finite_float):
    """Register ``hold`` (called by :mod:`shield_ik_core.cli`)."""
    p = subparsers.add_parser('hold', help='ring-build hold check: can the engaged cylinders '
                              'hold the shield while some are released?')
    add_config(p)
    p.add_argument('--pose', nargs=7, type=finite_float, required=True,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help='shield origin in the ring frame (m) and orientation quaternion')
    p.add_argument('--released', default='', metavar='I,J,...',
                   help='1-based numbers of the released cylinders, comma-separated '
                        '(default: none)')
    p.add_argument('--force', type=finite_float, metavar='N',
                   help='axial force to hold (N); default: ring_build.hold_force_n of the '
                        'configuration')
    p.add_argument('--strict', action='store_true', help='exit 1 if the check fails')
    p.set_defaults(handler=_cmd_hold)


def parse_released(text):
    """``'1,2, 27'`` -> [1, 2, 27]; '' -> []. Duplicates and range are checked by hold_check.

    Parameters
    ----------
    text : str
        Comma-separated 1-based cylinder numbers.

    Returns
    -------
    list of int

    Raises
    ------
    HoldInputError
        For an item that is not an integer, or an empty item between commas.
    """
    if not text.strip():
        return []
    out = []
    for item in text.split(','):
        item = item.strip()
        try:
            out.append(int(item))
        except ValueError:
            raise HoldInputError(f'--released {text!r}: {item!r} is not a cylinder number '
                                 '(expected comma-separated 1-based integers, e.g. 1,2,27)'
                                 ) from None
    return out


def _cmd_hold(args, out):
    params = load_parameters(args.config or default_config_path())
    machine = machine_from_parameters(params)
    settings = hold_settings_from_parameters(params, machine)
    released = parse_released(args.released)
    force = settings.hold_force_n if args.force is None else args.force
    if force < 0:
        raise HoldInputError(f'--force {force:g}: expected an axial force >= 0 (N)')
    check = hold_check(machine, args.pose[:3], matrix_from_quaternion(args.pose[3:]), released,
                       force, settings.max_force_n, settings.min_engaged)
    result = check.to_dict(machine.cylinder_names)
    result['max_force_n'] = settings.max_force_n
    result['min_engaged'] = settings.min_engaged
    out.write(json.dumps(result, indent=2, allow_nan=False) + '\n')
    return 1 if (args.strict and not check.feasible) else 0
