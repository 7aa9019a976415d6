"""Reading a designed tunnel axis from a table ``chainage,x,y,z`` (CSV), and the file dispatch.

The table lists points of the axis in ``tunnel`` (x east, y north, z up; m) at increasing
chainages. It is interpolated by C2 cubic splines of x, y and z in chainage (scipy's
``CubicSpline``, not-a-knot ends): the axis passes through every row exactly, with continuous
heading, grade and curvature. A table cannot be exact between its rows: where the designer's
elements are known, read the LandXML file instead. Measured on a 350 m curve with clothoid
transitions: rows every 5 m give positions within 1.1e-6 m (10 m: 1.8e-5 m); where the
curvature jumps (a line straight into an arc) the spline rounds the jump off by up to 1.8 mm
(5 m rows; 7 mm with 10 m). The spline's plan speed |dP/dc| differs from 1 by about
``h^2 k^2 / 24``.
"""

import csv
import math
import os

import numpy as np

from .axis import Alignment
from .errors import AlignmentError
from .landxml import DEFAULT_TOLERANCE_M, read_landxml
from .plan import SplinePlan
from .profile import SplineProfile

__all__ = ['read_alignment_csv', 'load_alignment', 'demo_alignment_path', 'CSV_COLUMNS',
           'MAX_CHORD_SHORTFALL']

CSV_COLUMNS = ['chainage', 'x', 'y', 'z']
#: Rows so far apart that the plan chord is shorter than the chainage step by more than this
#: fraction (and the tolerance) are refused: between them the spline would be a guess.
MAX_CHORD_SHORTFALL = 1e-3


def read_alignment_csv(path, name='', tolerance_m=DEFAULT_TOLERANCE_M):
    """Read a table ``chainage,x,y,z`` (header required) as the designed tunnel axis.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (UTF-8; a byte-order mark is ignored).
    name : str
        The alignment's name, for messages (default: none).
    tolerance_m : float
        How much a row's plan distance from the previous one may exceed the chainage step (m).

    Returns
    -------
    Alignment
        Interpolated by cubic splines in chainage (module docstring).

    Raises
    ------
    AlignmentError
        ``file:LINE: ...`` for a wrong header, a value that is not a finite number, chainages
        that do not increase, fewer than two rows, or rows whose plan distance does not fit
        their chainage step (longer than it, or shorter by more than ``MAX_CHORD_SHORTFALL``).
    """
    path = str(path)
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise AlignmentError(f'tolerance_m = {tolerance_m!r}: expected a positive number (m)')
    try:
        with open(path, newline='', encoding='utf-8-sig') as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise AlignmentError(f'cannot read {path}: {exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise AlignmentError(f'{path}: not a UTF-8 text file ({exc.reason})') from None
    lines = [k + 1 for k, r in enumerate(rows) if r and any(c.strip() for c in r)]
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise AlignmentError(f'{path}: empty file, expected the header {",".join(CSV_COLUMNS)}')
    header = [h.strip() for h in rows[0]]
    if header != CSV_COLUMNS:
        raise AlignmentError(f'{path}:{lines[0]}: header {",".join(header)!r}: expected '
                             f'{",".join(CSV_COLUMNS)}')
    data = np.empty((len(rows) - 1, 4))
    for k, row in enumerate(rows[1:]):
        line = lines[k + 1]
        if len(row) != 4:
            raise AlignmentError(f'{path}:{line}: {len(row)} values, expected 4')
        for j, cell in enumerate(row):
            try:
                data[k, j] = float(cell)
            except ValueError:
                raise AlignmentError(f'{path}:{line}: {CSV_COLUMNS[j]} = {cell.strip()!r} is '
                                     'not a number') from None
            if not math.isfinite(data[k, j]):
                raise AlignmentError(f'{path}:{line}: {CSV_COLUMNS[j]} = {cell.strip()!r} is '
                                     'not finite')
    if len(data) < 2:
        raise AlignmentError(f'{path}: {len(data)} row(s) after the header: an axis needs at '
                             'least two')
    c = data[:, 0]
    step = np.diff(c)
    for k in np.flatnonzero(step <= 0)[:1]:
        raise AlignmentError(f'{path}:{lines[k + 2]}: chainage {c[k + 1]:.6f} does not increase '
                             f'(previous row {c[k]:.6f})')
    origin = data[0, 1:3].copy()
    xy = data[:, 1:3] - origin
    chord = np.hypot(*np.diff(xy, axis=0).T)
    for k in range(len(step)):
        if chord[k] > step[k] + tolerance_m:
            raise AlignmentError(f'{path}:{lines[k + 2]}: the plan distance {chord[k]:.6f} m '
                                 f'from the previous row exceeds the chainage step '
                                 f'{step[k]:.6f} m (a chainage is plan length along the axis)')
        if chord[k] < step[k] * (1.0 - MAX_CHORD_SHORTFALL) - tolerance_m:
            raise AlignmentError(f'{path}:{lines[k + 2]}: the plan distance {chord[k]:.6f} m '
                                 f'from the previous row is much shorter than the chainage step '
                                 f'{step[k]:.6f} m: rows too far apart on a curve, or a chainage '
                                 'jump')
    return Alignment(SplinePlan(c, xy), SplineProfile(c, data[:, 3]), origin=origin, name=name,
                     source=path, tolerance_m=tolerance_m)


def load_alignment(path, name=None, profile=None, tolerance_m=DEFAULT_TOLERANCE_M, **options):
    """Read a designed tunnel axis from a LandXML file or a ``chainage,x,y,z`` table.

    The content decides: a file whose first non-blank character is ``<`` is LandXML, anything
    else a CSV table.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    name : str, optional
        LandXML: the Alignment's name (default the first). CSV: the name used in messages.
    profile : str, optional
        LandXML: the ProfAlign's name (default the first). Not used for a table.
    tolerance_m : float
        Consistency tolerance (m).
    **options
        ``angle_tolerance_deg`` for LandXML (:func:`read_landxml`).

    Returns
    -------
    Alignment
        The axis.

    Raises
    ------
    AlignmentError
        As :func:`read_landxml` or :func:`read_alignment_csv`.
    """
    try:
        with open(path, 'rb') as f:
            head = f.read(4096)
    except OSError as exc:
        raise AlignmentError(f'cannot read {path}: {exc.strerror or exc}') from None
    text = head.lstrip(b'\xef\xbb\xbf \t\r\n')
    if text.startswith(b'<') or text.startswith(b'\xff\xfe') or text.startswith(b'\xfe\xff'):
        return read_landxml(path, name=name, profile=profile, tolerance_m=tolerance_m, **options)
    if profile is not None or options:
        raise AlignmentError(f'{path}: a chainage,x,y,z table has no profile name or angle '
                             'tolerance to choose')
    return read_alignment_csv(path, name=name or '', tolerance_m=tolerance_m)


def demo_alignment_path():
    """Path of the demo drive installed with the package (``data/demo_drive.xml``).

    Returns
    -------
    str
        A LandXML 1.2 file in survey-size coordinates: a line, a clothoid, a 350 m curve, a
        clothoid and a line, with a profile of grades joined by a ParaCurve and a CircCurve
        (docs/alignment.md).
    """
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'data',
                        'demo_drive.xml')
