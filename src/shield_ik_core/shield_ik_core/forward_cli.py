"""``shield-ik forward`` and ``shield-ik forward-batch``: forward kinematics and sensor faults.

Registered by :mod:`shield_ik_core.cli` (``add_cli_commands``); the estimator is
:mod:`shield_ik_core.forward`.

* ``forward --strokes S1 ... Sn``: JSON with position, quaternion (x, y, z, w), estimated_dofs,
  covariance, residuals, iterations and fault (null; ``{isolated: true, cylinder, bias_m}``;
  or ``{isolated: false}``). Exit 0; 2 for a bad input; 1 with ``--strict`` if a fault.
* ``forward-batch IN.csv -o OUT.csv``: one estimate per row. Input header: ``stroke_01`` ...
  ``stroke_NN`` (the setpoints CSV's names), optionally ``t`` first and a prior pose
  ``x,y,z,qx,qy,qz,qw`` per row. An empty or ``nan`` stroke marks that cylinder invalid in that
  row. Output: pose, estimated DOFs, fault flags, standard deviations.
"""

import csv
import json
import math
import re
import sys

import numpy as np

from .config import load_machine
from .forward import (DETECTORS, DOF_NAMES, forward, forward_batch, ForwardKinematicsError,
                      ForwardSettings)
from .trajectory_csv import output_path

PRIOR_COLUMNS = ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']


class ForwardInputError(ValueError):
    """A bad argument or strokes file: a ValueError, which ``cli.main`` reports as one line with
    exit 2 like its own CliError (this module does not import cli: cli imports it)."""


def add_cli_commands(subparsers, add_config, finite_float):
    """Register ``forward`` and ``forward-batch`` (called by :mod:`shield_ik_core.cli`)."""
    p = subparsers.add_parser('forward', help='measured strokes -> JSON pose estimate and '
                              'sensor fault test')
    add_config(p)
    p.add_argument('--strokes', nargs='+', type=finite_float, required=True, metavar='S',
                   help='measured strokes (m), one per cylinder in cylinder order')
    p.add_argument('--invalid', nargs='+', type=int, default=[], metavar='I',
                   help='1-based numbers of cylinders whose stroke is not to be used')
    _add_common(p, finite_float)
    p.set_defaults(handler=_cmd_forward)

    p = subparsers.add_parser('forward-batch', help='strokes CSV -> pose estimates CSV')
    add_config(p)
    p.add_argument('input', metavar='STROKES.csv', help='header [t,]stroke_01,...,stroke_NN'
                   '[,' + ','.join(PRIOR_COLUMNS) + '] (an empty stroke: cylinder invalid)')
    p.add_argument('-o', '--output', metavar='POSES.csv', help='default: standard output')
    _add_common(p, finite_float)
    p.set_defaults(handler=_cmd_forward_batch)


def _add_common(p, finite_float):
    p.add_argument('--prior-pose', nargs=7, type=finite_float,
                   metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   help='prior pose for the DOFs the strokes do not observe (ring frame, m); '
                        'default: the retracted pose, zero attitude')
    defaults = ForwardSettings()
    p.add_argument('--sigma', type=finite_float, default=defaults.sigma_m, metavar='M',
                   help=f'stroke sensor noise standard deviation (m, default '
                        f'{defaults.sigma_m:g})')
    p.add_argument('--alpha', type=finite_float, default=defaults.alpha, metavar='A',
                   help=f'false-alarm probability of the fault test (default {defaults.alpha:g})')
    p.add_argument('--detector', choices=DETECTORS, default=defaults.detector,
                   help='fault test (default chi2)')
    p.add_argument('--strict', action='store_true', help='exit 1 if a fault is detected')


def _settings(args):
    return ForwardSettings(sigma_m=args.sigma, alpha=args.alpha, detector=args.detector)


def _prior(args):
    if args.prior_pose is None:
        return None, None
    return args.prior_pose[:3], args.prior_pose[3:]


def _cmd_forward(args, out):
    machine = load_machine(args.config)
    n = machine.cylinder_count
    if len(args.strokes) != n:
        raise ForwardInputError(f'--strokes: {len(args.strokes)} values, expected {n} (one per '
                                'cylinder)')
    valid = np.ones(n, dtype=bool)
    for i in args.invalid:
        if not 1 <= i <= n:
            raise ForwardInputError(f'--invalid {i}: expected cylinder numbers 1..{n}')
        valid[i - 1] = False
    position, orientation = _prior(args)
    result = forward(machine, args.strokes, position, orientation, valid=valid,
                     settings=_settings(args))
    text = json.dumps(result.to_dict(), indent=2, allow_nan=False)
    out.write(text + '\n')
    return 1 if (args.strict and result.fault is not None) else 0


def _read_strokes_csv(path, n):
    """(times or None, strokes (N, n) with NaN for invalid, priors (N, 7) or None)."""
    try:
        with open(path, newline='', encoding='utf-8-sig') as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ForwardInputError(f'cannot read {path}: {exc.strerror}') from None
    width = max(2, len(str(n)))
    names = [f'stroke_{i + 1:0{width}d}' for i in range(n)]
    expected = '[t,]' + ','.join(names[:2]) + ',...,' + names[-1] + '[,' + ','.join(
        PRIOR_COLUMNS) + ']'
    if not rows:
        raise ForwardInputError(f'{path}: empty file, expected a header {expected}')
    header = [h.strip() for h in rows[0]]
    timed = header[:1] == ['t']
    body = header[1:] if timed else header
    prior = body[n:] == PRIOR_COLUMNS
    if body[:n] != names or not (len(body) == n or prior):
        raise ForwardInputError(f'{path}: header {",".join(header)!r} is not {expected}')
    data = np.empty((len(rows) - 1, len(header)))
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise ForwardInputError(f'{path}:{k + 2}: {len(row)} values, expected {len(header)}')
        for j, cell in enumerate(row):
            stroke = (j - timed) in range(n)
            if stroke and cell.strip().lower() in ('', 'nan'):
                data[k, j] = math.nan
                continue
            try:
                data[k, j] = float(cell)
            except ValueError:
                raise ForwardInputError(f'{path}:{k + 2}: column {header[j]} = {cell!r} is '
                                        'not a number') from None
            if not math.isfinite(data[k, j]):
                raise ForwardInputError(f'{path}:{k + 2}: column {header[j]} = {cell!r} is not '
                                        'finite')
    if len(data) == 0:
        raise ForwardInputError(f'{path}: no samples after the header')
    times = data[:, 0] if timed else None
    strokes = data[:, int(timed):int(timed) + n]
    priors = data[:, int(timed) + n:] if prior else None
    return times, strokes, priors


OUTPUT_COLUMNS = (['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'estimated_dofs', 'detected',
                   'isolated', 'fault_cylinder', 'fault_bias_m', 'statistic', 'threshold',
                   'redundancy', 'iterations', 'converged']
                  + [f'sd_{d}' for d in DOF_NAMES])


def _cmd_forward_batch(args, out):
    machine = load_machine(args.config)
    times, strokes, priors = _read_strokes_csv(args.input, machine.cylinder_count)
    valid = np.isfinite(strokes)
    position, orientation = _prior(args)
    if priors is not None:
        if args.prior_pose is not None:
            raise ForwardInputError(f'{args.input} has prior pose columns: --prior-pose would be '
                                    'ignored')
        position, orientation = priors[:, :3], priors[:, 3:]
    try:
        result = forward_batch(machine, strokes, position, orientation, valid=valid,
                               settings=_settings(args))
    except ForwardKinematicsError as exc:
        # Name the CSV line of a bad sample ("sample k" is data row k, line k + 2).
        text = re.sub(r'sample (\d+)', lambda m: f'line {int(m.group(1)) + 2}', str(exc))
        raise ForwardInputError(f'{args.input}: {text}') from None
    sd = np.sqrt(np.maximum(np.diagonal(result.covariances, axis1=1, axis2=2), 0.0))
    header = (['t'] if times is not None else []) + OUTPUT_COLUMNS
    stream = open(output_path(args.output), 'w', newline='', encoding='utf-8') \
        if args.output else out
    try:
        w = csv.writer(stream)
        w.writerow(header)
        for k in range(len(result)):
            dofs = ' '.join(d for d, e in zip(DOF_NAMES, result.estimated[k]) if e)
            row = ([repr(float(times[k]))] if times is not None else [])
            row += [repr(float(v)) for v in result.positions[k]]
            row += [repr(float(v)) for v in result.quaternions[k]]
            row += [dofs, int(result.detected[k]), int(result.isolated[k]),
                    int(result.fault_cylinder[k]),
                    '' if not result.isolated[k] else repr(float(result.fault_bias_m[k])),
                    repr(float(result.statistic[k])),
                    '' if math.isinf(result.threshold[k]) else repr(float(result.threshold[k])),
                    int(result.redundancy[k]), int(result.iterations[k]),
                    int(result.converged[k])]
            row += [repr(float(v)) for v in sd[k]]
            w.writerow(row)
    finally:
        if args.output:
            stream.close()
    detected = int(np.count_nonzero(result.detected))
    unconverged = int(np.count_nonzero(~result.converged))
    if detected or unconverged:
        cylinders = sorted(set(result.fault_cylinder[result.isolated].tolist()))
        print(f'shield-ik: {detected} of {len(result)} rows inconsistent '
              f'({int(np.count_nonzero(result.isolated))} isolated'
              + (f': cylinders {", ".join(map(str, cylinders))}' if cylinders else '')
              + f'); {unconverged} rows did not converge', file=sys.stderr)
    return 1 if (args.strict and (detected or unconverged)) else 0
