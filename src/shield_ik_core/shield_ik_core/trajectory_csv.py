"""Trajectory CSV files, read and written the same way by every tool (CLI, fake_guidance).

Format: header ``t,x,y,z,qx,qy,qz,qw``, optionally followed by ``vx,vy,vz,wx,wy,wz`` and then
``ax,ay,az,bx,by,bz``; one sample per row; SI units; everything in the ring frame {A}: the
shield origin (m), the orientation ``ring_R_shield`` as a quaternion in ROS order (x, y, z, w),
v (m/s), omega (rad/s), a (m/s^2) and alpha (rad/s^2). Times strictly increase.

A file without twist or accel columns gets them from the poses, by one rule for every tool
(:func:`~shield_ik_core.trajectories.trajectory_from_samples`).
"""

import csv
import math
import os

import numpy as np

from .rotations import matrix_from_quaternion, quaternion_from_matrix, QuaternionError
from .trajectories import trajectory_from_samples

__all__ = ['POSE_COLUMNS', 'TWIST_COLUMNS', 'ACCEL_COLUMNS', 'TrajectoryFileError',
           'read_trajectory_csv', 'load_trajectory_csv', 'write_trajectory_csv', 'write_csv',
           'output_path']

POSE_COLUMNS = ['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']
TWIST_COLUMNS = ['vx', 'vy', 'vz', 'wx', 'wy', 'wz']
ACCEL_COLUMNS = ['ax', 'ay', 'az', 'bx', 'by', 'bz']
_HEADERS = (POSE_COLUMNS, POSE_COLUMNS + TWIST_COLUMNS,
            POSE_COLUMNS + TWIST_COLUMNS + ACCEL_COLUMNS)


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read; the message names the file, line and column."""


def read_trajectory_csv(path):
    """Read a trajectory CSV file as it is, without deriving anything.

    Parameters
    ----------
    path : str or os.PathLike
        The file (UTF-8, a byte-order mark is ignored).

    Returns
    -------
    times : ndarray, shape (N,)
        t (s), strictly increasing.
    positions : ndarray, shape (N, 3)
        Shield origin in the ring frame {A} (m).
    rotations : ndarray, shape (N, 3, 3)
        ``ring_R_shield`` from the quaternions (x, y, z, w), normalised within the tolerance.
    twist : ndarray, shape (N, 6), or None
        ``(vx, vy, vz, wx, wy, wz)`` in {A} (m/s, rad/s); None without those columns.
    accel : ndarray, shape (N, 6), or None
        ``(ax, ay, az, bx, by, bz)`` in {A} (m/s^2, rad/s^2); None without those columns.

    Raises
    ------
    TrajectoryFileError
        Naming the file, line and column of the first bad value (unreadable file, wrong
        header, a value that is not a finite number, times that do not increase, a bad
        quaternion).
    """
    try:
        with open(path, newline='', encoding='utf-8-sig') as f:     # a BOM is not a column
            rows = list(csv.reader(f))
    except OSError as exc:
        raise TrajectoryFileError(f'cannot read {path}: {exc.strerror}') from None
    if not rows:
        raise TrajectoryFileError(f'{path}: empty file, expected a header '
                                  + ','.join(POSE_COLUMNS))
    header = [h.strip() for h in rows[0]]
    if header not in [list(a) for a in _HEADERS]:
        raise TrajectoryFileError(f'{path}: header {",".join(header)!r} is not one of '
                                  + ' | '.join(','.join(a) for a in _HEADERS))
    data = np.empty((len(rows) - 1, len(header)))
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise TrajectoryFileError(f'{path}:{k + 2}: {len(row)} values, expected '
                                      f'{len(header)}')
        for j, cell in enumerate(row):
            try:
                data[k, j] = float(cell)
            except ValueError:
                raise TrajectoryFileError(f'{path}:{k + 2}: column {header[j]} = {cell!r} is '
                                          'not a number') from None
            if not math.isfinite(data[k, j]):
                raise TrajectoryFileError(f'{path}:{k + 2}: column {header[j]} = {cell!r} is '
                                          'not finite')
    if len(data) == 0:
        raise TrajectoryFileError(f'{path}: no samples after the header')
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise TrajectoryFileError(f'{path}:{k + 3}: t = {t[k + 1]:g} does not increase '
                                  f'(previous {t[k]:g})')
    try:
        rotations = matrix_from_quaternion(data[:, 4:8])
    except QuaternionError as exc:
        norms = np.linalg.norm(data[:, 4:8], axis=1)
        k = int(np.argmax(np.abs(norms - 1.0)))
        raise TrajectoryFileError(f'{path}:{k + 2}: {exc}') from None
    twist = data[:, 8:14] if len(header) >= 14 else None
    accel = data[:, 14:20] if len(header) == 20 else None
    return t, data[:, 1:4], rotations, twist, accel


def load_trajectory_csv(path):
    """Read a trajectory CSV file and complete it: what every tool plays or solves.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    trajectory : Trajectory
        The file's samples (times as in the file), in the ring frame {A}; missing twist and
        accel derived from the poses by
        :func:`~shield_ik_core.trajectories.trajectory_from_samples`.
    derived : str
        What was derived: '' (nothing), 'accel' or 'twist and accel'.

    Raises
    ------
    TrajectoryFileError
        As :func:`read_trajectory_csv`; also for fewer than 3 samples when something must be
        derived.
    """
    times, positions, rotations, twist, accel = read_trajectory_csv(path)
    derived = 'twist and accel' if twist is None else ('accel' if accel is None else '')
    try:
        trajectory = trajectory_from_samples(times, positions, rotations, twist, accel)
    except ValueError as exc:
        raise TrajectoryFileError(f'{path}: {exc}') from None
    return trajectory, derived


def output_path(path):
    """Create the directory of an output file if needed.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    str or os.PathLike
        ``path`` itself.
    """
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    return path


def write_csv(path_or_file, header, rows):
    """Write a table as CSV: floats in full precision (``repr``), strings as they are.

    Parameters
    ----------
    path_or_file : str, os.PathLike or text file
        A path (its directory is created) or an open text file (left open).
    header : list of str
        Column names.
    rows : iterable of sequences
        One sequence of floats or strings per row, ``len(header)`` long.
    """
    own = isinstance(path_or_file, (str, os.PathLike))
    f = open(output_path(path_or_file), 'w', newline='', encoding='utf-8') if own \
        else path_or_file
    try:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(float(x)) if not isinstance(x, str) else x for x in row])
    finally:
        if own:
            f.close()


def write_trajectory_csv(path, times, positions, rotations, velocities=None,
                         angular_velocities=None, accelerations=None, angular_accelerations=None):
    """Write a trajectory in the format :func:`read_trajectory_csv` reads.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; its directory is created.
    times : array-like, shape (N,)
        t (s), increasing.
    positions : array-like, shape (N, 3)
        Shield origin in the ring frame {A} (m).
    rotations : array-like, shape (N, 3, 3)
        ``ring_R_shield``; written as quaternions (x, y, z, w) with w >= 0.
    velocities, angular_velocities : array-like, shape (N, 3), optional
        v (m/s) and omega (rad/s) in {A}: the twist columns, written when both are given.
    accelerations, angular_accelerations : array-like, shape (N, 3), optional
        a (m/s^2) and alpha (rad/s^2) in {A}: the accel columns, written after the twist.
    """
    header = list(POSE_COLUMNS)
    cols = [np.asarray(times)[:, None], positions, quaternion_from_matrix(rotations)]
    if velocities is not None:
        header += TWIST_COLUMNS
        cols += [velocities, angular_velocities]
        if accelerations is not None:
            header += ACCEL_COLUMNS
            cols += [accelerations, angular_accelerations]
    write_csv(path, header, np.hstack(cols))
