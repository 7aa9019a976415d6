"""What an estimate starts from: the settings, the checked inputs and the observed DOFs."""

from dataclasses import replace

import numpy as np

from ..kinematics import as_rotation, rotation_entries
from ..rotations import QUATERNION_NORM_TOLERANCE
from .settings import DOF_NAMES, ForwardKinematicsError, ForwardSettings, MIN_VALID_CYLINDERS

__all__ = ['REDECIDE_M', 'Problem', 'resolve_settings', 'check_strokes', 'check_pose',
           'decide_dofs']

#: The estimator re-decides the observed DOFs after moving this far (m, or rad x length).
REDECIDE_M = 0.05
_DEFAULT_SETTINGS = ForwardSettings()


class Problem:
    """What one estimate needs, computed once: machine, settings, scales, stroke bounds.

    Parameters
    ----------
    machine : Machine
    settings : ForwardSettings
    """

    def __init__(self, machine, settings):
        self.machine = machine
        self.settings = settings
        self.scale = _scale(machine)
        self.length = float(self.scale[3])
        self.n = machine.cylinder_count
        self.prior_variances = settings.prior_variances
        margin = settings.stroke_margin_m
        self.stroke_lo = machine.stroke_min - margin
        self.stroke_hi = machine.stroke_max + margin
        #: The mask of one sample with every cylinder valid (shared, read-only).
        self.all_valid = np.ones(self.n, dtype=bool)
        self.all_valid.setflags(write=False)


def resolve_settings(settings, options):
    """The settings in force: ``settings`` (default :class:`ForwardSettings`) with ``options``.

    Parameters
    ----------
    settings : ForwardSettings or None
    options : dict
        Fields of :class:`ForwardSettings` overriding those of ``settings``.

    Returns
    -------
    ForwardSettings

    Raises
    ------
    ForwardKinematicsError
        For ``settings`` not a ForwardSettings, or a bad option.
    """
    if settings is None:
        return ForwardSettings(**options) if options else _DEFAULT_SETTINGS
    if not isinstance(settings, ForwardSettings):
        raise ForwardKinematicsError(f'settings = {_short(settings)}: expected a '
                                     'ForwardSettings')
    return replace(settings, **options) if options else settings


def check_strokes(problem, strokes, valid):
    """The measured strokes as floats, checked against the machine's stroke range.

    Parameters
    ----------
    problem : Problem
    strokes : array-like, shape (n,), (N, n) or (N, k, n)
        Measured strokes (m); NaN allowed where ``valid`` is False.
    valid : array-like of bool or None
        Cylinders whose stroke may be used: shape (n,), the strokes' shape, or (N, n) for
        windows (N, k, n); None for all.

    Returns
    -------
    strokes : ndarray
        The strokes, invalid entries set to 0.
    mask : ndarray of bool
        The strokes' shape (:attr:`Problem.all_valid` for one sample with all valid).

    Raises
    ------
    ForwardKinematicsError
        Naming the sample and cylinder: a non-finite valid stroke, one beyond the stroke
        range by more than ``stroke_margin_m``, fewer than 3 valid cylinders, a bad shape.
    """
    machine = problem.machine
    n = problem.n
    try:
        s = np.array(strokes, dtype=float)
    except (TypeError, ValueError):
        raise ForwardKinematicsError(f'strokes = {_short(strokes)}: expected {n} numbers '
                                     '(m)') from None
    if s.shape[-1:] != (n,):
        raise ForwardKinematicsError(f'strokes has shape {s.shape}: expected ({n},) or '
                                     f'(N, {n}), one per cylinder')
    lo, hi = problem.stroke_lo, problem.stroke_hi
    if valid is None:
        # One comparison pass for the usual case; NaN fails it and is diagnosed below.
        within = (s >= lo) & (s <= hi)
        if np.count_nonzero(within) == within.size:
            return s, (problem.all_valid if s.ndim == 1 else np.ones(s.shape, dtype=bool))
        mask = np.ones(s.shape, dtype=bool)
    else:
        mask = np.asarray(valid)
        if mask.dtype != bool:
            raise ForwardKinematicsError(f'valid = {_short(valid)}: expected booleans, one per '
                                         'cylinder')
        if s.ndim == 3 and mask.shape == s.shape[:1] + s.shape[2:]:
            mask = mask[:, None, :]             # a window's messages share their valid set
        elif mask.shape not in ((n,), s.shape):
            raise ForwardKinematicsError(f'valid has shape {mask.shape}: expected ({n},) or '
                                         f'the strokes\' shape {s.shape}')
        mask = np.broadcast_to(mask, s.shape).copy()
    bad = mask & ~np.isfinite(s)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ForwardKinematicsError(f'{_where(idx)} = {float(s[tuple(idx)])!r}: expected a '
                                     'finite stroke (m), or mark the cylinder invalid')
    with np.errstate(invalid='ignore'):
        bad = mask & ((s < lo) | (s > hi))
    if bad.any():
        idx = np.argwhere(bad)[0]
        i = idx[-1]
        raise ForwardKinematicsError(
            f'{_where(idx)} = {float(s[tuple(idx)])!r} m: outside the stroke range '
            f'[{machine.stroke_min[i]:g}, {machine.stroke_max[i]:g}] m by more than '
            f'stroke_margin_m = {problem.settings.stroke_margin_m:g} m')
    count = mask.sum(axis=-1)
    if np.any(count < MIN_VALID_CYLINDERS):
        k = np.unravel_index(np.argmin(count), count.shape) if count.ndim else None
        got = int(np.min(count))
        at = '' if k is None else (f' in sample {k[0]}' if len(k) == 1
                                   else f' in sample {k[0]}, message {k[1]}')
        raise ForwardKinematicsError(f'valid: {got} valid cylinders{at}: at least '
                                     f'{MIN_VALID_CYLINDERS} are needed')
    s[~mask] = 0.0
    return s, mask


def _where(idx):
    if len(idx) == 1:
        return f'strokes[{idx[0]}] (cylinder {idx[0] + 1})'
    if len(idx) == 3:
        return (f'strokes[{idx[0]}, {idx[1]}, {idx[2]}] (sample {idx[0]}, message {idx[1]}, '
                f'cylinder {idx[2] + 1})')
    return f'strokes[{idx[0]}, {idx[1]}] (sample {idx[0]}, cylinder {idx[1] + 1})'


def _short(value):
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 80 else text[:77] + '...'


def check_pose(machine, position, orientation, name, batch=None):
    """A pose given by the caller, as arrays; default the retracted pose, zero attitude.

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,) or (..., 3), or None
        Shield origin in {A} (m).
    orientation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3), or None
        ``ring_R_shield``, quaternion (x, y, z, w) or matrix.
    name : str
        What the pose is (``'prior'``, ``'initial'``), for the messages.
    batch : int, optional
        Accept leading sample dimensions (``forward_batch``); default one pose.

    Returns
    -------
    position : ndarray, shape (3,) or (..., 3)
    rotation : ndarray, shape (3, 3) or (..., 3, 3)

    Raises
    ------
    ForwardKinematicsError
        For a bad shape, non-finite numbers or an orientation that is not a rotation.
    """
    if position is None:
        position = machine.retracted_position()
    p = np.asarray(position, dtype=float)
    if p.shape[-1:] != (3,) or (batch is None and p.shape != (3,)):
        raise ForwardKinematicsError(f'{name}_position has shape {p.shape}: expected (3,)'
                                     + ('' if batch is None else ' or (N, 3)'))
    if not np.all(np.isfinite(p)):
        raise ForwardKinematicsError(f'{name}_position = {_short(p)}: expected finite numbers')
    if orientation is None:
        r = np.eye(3)
    else:
        try:
            o = np.asarray(orientation, dtype=float)
            # One pose: the kinematics' cheap screen (the full check only when it fails).
            single = rotation_entries(o, QUATERNION_NORM_TOLERANCE) if o.ndim <= 2 else None
            r = as_rotation(o) if single is None else np.array(single).reshape(3, 3)
        except ValueError as exc:
            raise ForwardKinematicsError(f'{name}_orientation: {exc}') from None
        if batch is None and r.shape != (3, 3):
            raise ForwardKinematicsError(f'{name}_orientation has shape '
                                         f'{np.shape(orientation)}: expected one quaternion '
                                         '(4,) or matrix (3, 3)')
    return p, r


def _scale(machine):
    length = machine.derived['steering_length']
    return np.array([1.0, 1.0, 1.0, length, length, length])


def decide_dofs(gram, scale, settings):
    """Select the estimated DOFs from the Gram matrix J^T J of the valid cylinders.

    The DOFs best aligned with the directions whose scaled singular value is at least
    ``min_singular_ratio`` times the largest (module docstring of :mod:`.forward`).

    Parameters
    ----------
    gram : ndarray, shape (6, 6), or None
        J^T J of the valid cylinders (None when ``settings.estimated_dofs`` fixes them).
    scale : ndarray, shape (6,)
        Column scales: 1 for position, the steering length for rotation (:class:`Problem`).
    settings : ForwardSettings

    Returns
    -------
    select : ndarray of bool, shape (6,)
        The estimated DOFs, :data:`DOF_NAMES` order.
    singular : ndarray, shape (6,)
        Scaled singular values, largest first; empty when the settings fix the DOFs.
    """
    if settings.estimated_dofs is not None:
        return np.array([d in settings.estimated_dofs for d in DOF_NAMES]), np.empty(0)
    inv = 1.0 / scale
    scaled = gram * np.outer(inv, inv)
    values, vectors = np.linalg.eigh(scaled)           # ascending
    values = np.maximum(values[::-1], 0.0)
    vectors = vectors[:, ::-1]
    singular = np.sqrt(values)
    bound = settings.min_singular_ratio * singular[0]
    strong = singular >= bound
    k = int(np.count_nonzero(strong))
    # Leverage of each DOF on the observed subspace; take the k best-aligned DOFs, checking
    # that together they are observed (a mixed weak direction could otherwise slip in).
    leverage = np.sum(vectors[:, strong] ** 2, axis=1)
    order = np.argsort(-leverage, kind='stable')
    select = np.zeros(6, dtype=bool)
    select[order[:k]] = True
    if k < 6 and np.min(leverage[select]) < 0.99:
        select[:] = False
        for j in order:
            trial = select.copy()
            trial[j] = True
            sub = scaled[np.ix_(trial, trial)]
            if np.sqrt(max(np.linalg.eigvalsh(sub)[0], 0.0)) >= bound:
                select = trial
            if np.count_nonzero(select) == k:
                break
    return select, singular
