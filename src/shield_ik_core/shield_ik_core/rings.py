"""Segment rings: the next ring's frame, where the shoes touch it, and shoes on two rings.

The ring cycle (docs/rings.md): during a push every shoe bears on the front face of ring k, the
plane x = 0 of its frame {A_k}. In a ring build the cylinders behind each new segment retract,
the segment is placed, and they extend onto the new ring k+1's face. A ring is tapered (its
width differs around the circumference, so that a tunnel can curve); its front face is tilted
against ring k's by the taper angle atan(t / D_r).

* :class:`Ring` -- one ring's width, taper, widest side and diameter, and {A_k+1} in {A_k}
  (:func:`~shield_ik_core.ring_from_parameters` reads it from the ``ring.*`` parameters);
* :func:`next_ring_pose` -- the shield pose relative to the new ring;
* :func:`contact_strokes` -- the stroke at which each shoe touches the new ring's face;
* :func:`attached_machine` -- a :class:`~shield_ik_core.Machine` whose shoes bear partly on
  ring k and partly on ring k+1, so that :func:`~shield_ik_core.solve` handles a pose during a
  ring build;
* :func:`key_position` -- the clock angle of the next ring's widest side that squares its face
  to the shield's axis best (the stroke-difference rule of ring selection).

Frames: everything is in {A_k}, the current reference ring (SI units, clock angles as in
docs/conventions.md). The tail gap (the paper's Delta r_i) is in :mod:`.kinematics`
(:func:`~shield_ik_core.tail_gaps`).
"""

from dataclasses import dataclass
import math

import numpy as np

from .kinematics import as_rotation, strokes
from .machine import ConfigError, Machine

__all__ = ['Ring', 'next_ring_pose', 'contact_strokes', 'attached_machine', 'key_position']


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(name, value, 'a number')
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(name, value, 'a finite number')
    return value


@dataclass(frozen=True)
class Ring:
    """One segment ring: width, taper, widest side and outer diameter.

    Parameters
    ----------
    width_m : float
        w, mean width along the ring axis (m), > 0.
    taper_m : float
        t, widest minus narrowest width, measured at the outer diameter (m), 0 <= t < w; 0 is
        a parallel ring.
    widest_angle_deg : float
        beta_w, clock angle of the widest side (deg, from 12 o'clock toward the left, +y).
    outer_diameter_m : float
        D_r, outer diameter (m), > 0.

    Raises
    ------
    ConfigError
        Naming ``ring.width_m``, ``ring.taper_m``, ``ring.widest_angle_deg`` or
        ``ring.outer_diameter_m`` for a value that is not finite or not physical.

    Examples
    --------
    >>> ring = Ring(1.5, 0.04, 90.0, 6.3)
    >>> origin, rotation = ring.transform()
    >>> origin.tolist(), round(math.degrees(ring.taper_angle_rad), 4)
    ([1.5, 0.0, 0.0], 0.3638)
    """

    width_m: float
    taper_m: float
    widest_angle_deg: float
    outer_diameter_m: float

    def __post_init__(self):
        width = _number('ring.width_m', self.width_m)
        if not width > 0:
            raise ConfigError('ring.width_m', width, 'a positive width in m')
        taper = _number('ring.taper_m', self.taper_m)
        if not 0 <= taper < width:
            raise ConfigError('ring.taper_m', taper, 'a taper in m in [0, ring.width_m = '
                              f'{width:g}) (widest minus narrowest width)')
        angle = _number('ring.widest_angle_deg', self.widest_angle_deg)
        diameter = _number('ring.outer_diameter_m', self.outer_diameter_m)
        if not diameter > 0:
            raise ConfigError('ring.outer_diameter_m', diameter, 'a positive diameter in m')
        for name, value in (('width_m', width), ('taper_m', taper),
                            ('widest_angle_deg', angle), ('outer_diameter_m', diameter)):
            object.__setattr__(self, name, value)

    @property
    def taper_angle_rad(self):
        """atan(t / D_r): the angle between ring k's face and ring k+1's (rad)."""
        return math.atan(self.taper_m / self.outer_diameter_m)

    def transform(self):
        """The next ring's frame {A_k+1} in this ring's frame {A_k}.

        The origin is (w, 0, 0); the rotation R_r turns by ``-atan(t / D_r)`` about the unit
        axis ``x x r(beta_w) = (0, -cos beta_w, sin beta_w)``, with
        ``r(beta) = (0, sin beta, cos beta)``, so that the new face lies ``w + t/2`` ahead at
        the widest side and ``w - t/2`` at the narrowest (at the outer diameter). A point X
        given in {A_k+1} is ``origin + rotation @ X`` in {A_k}.

        Returns
        -------
        origin : ndarray, shape (3,)
            Origin of {A_k+1} in {A_k} (m).
        rotation : ndarray, shape (3, 3)
            R_r = ``ringk_R_ringk+1``.
        """
        beta = math.radians(self.widest_angle_deg)
        kx, ky, kz = 0.0, -math.cos(beta), math.sin(beta)
        angle = -self.taper_angle_rad
        c, s = math.cos(angle), math.sin(angle)
        # Rodrigues: R = c I + s [k]x + (1 - c) k k^T.
        rotation = np.array([
            [c + (1 - c) * kx * kx, (1 - c) * kx * ky - s * kz, (1 - c) * kx * kz + s * ky],
            [(1 - c) * ky * kx + s * kz, c + (1 - c) * ky * ky, (1 - c) * ky * kz - s * kx],
            [(1 - c) * kz * kx - s * ky, (1 - c) * kz * ky + s * kx, c + (1 - c) * kz * kz]])
        return np.array([self.width_m, 0.0, 0.0]), rotation


def next_ring_pose(ring, position, rotation):
    """The shield pose relative to the next ring: {B} in {A_k+1} from {B} in {A_k}.

    ``P' = R_r^T (P - w x)``, ``R' = R_r^T R`` (:meth:`Ring.transform`).

    Parameters
    ----------
    ring : Ring
        The next ring k+1 (placed on ring k).
    position : array-like, shape (3,) or (..., 3)
        P, the shield origin in {A_k} (m).
    rotation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ringk_R_shield``, quaternion (x, y, z, w) or rotation matrix.

    Returns
    -------
    position : ndarray, shape (3,) or (..., 3)
        P' in {A_k+1} (m).
    rotation : ndarray, shape (3, 3) or (..., 3, 3)
        R' = ``ringk+1_R_shield``.
    """
    origin, turn = ring.transform()
    position = np.asarray(position, float)
    rotation = as_rotation(rotation)
    return (position - origin) @ turn, turn.T @ rotation


def _layout_machine(machine, function):
    if machine.ring_axes is not None:
        raise ValueError(f'{function} needs the layout machine (every shoe on one ring, '
                         'ring_axes None), not one from attached_machine')


def contact_strokes(machine, ring, position, rotation):
    """Stroke at which each shoe touches the next ring's face, at a shield pose in {A_k}.

    The shoe of cylinder i lands on the layout's ring point A_i given in {A_k+1}; its stroke is
    the ordinary stroke equation (Eq. 8) at the pose relative to the new ring
    (:func:`next_ring_pose`).

    Parameters
    ----------
    machine : Machine
        The layout (ring points A_i on the face of the ring they bear on).
    ring : Ring
        The next ring.
    position : array-like, shape (3,) or (..., 3)
        P in {A_k} (m).
    rotation : array-like, shape (4,), (3, 3), (..., 4) or (..., 3, 3)
        ``ringk_R_shield``.

    Returns
    -------
    ndarray, shape (n,) or (..., n)
        Strokes (m); a cylinder retracted by more than ``stroke - contact stroke`` is clear of
        the new face.

    Raises
    ------
    ValueError
        For a machine from :func:`attached_machine` (its ring points are not the layout's).
    """
    _layout_machine(machine, 'contact_strokes')
    p, r = next_ring_pose(ring, position, rotation)
    return strokes(machine, p, r)


def attached_machine(machine, ring, on_next):
    """The machine with some shoes on the next ring: for :func:`~shield_ik_core.solve` during
    a ring build.

    The ring points of the cylinders in ``on_next`` become the layout's A_i placed on ring k+1
    and expressed in {A_k} (``origin + R_r A_i``); the others stay on ring k. Limits, groups and
    tail clearance are the same. Poses stay in {A_k}.

    Ring sway: a shoe on ring k+1 is measured from ring k+1's axis ``R_r x``
    (``Machine.ring_axes``), exactly; the others from ring k's x. Tail gaps are measured around
    ring k's surface at each cylinder's ring point clock angle; for a shoe on ring k+1 that
    angle differs from its layout angle by less than ``(1 - cos(taper angle)) / 2`` (1e-5 rad
    with the default ring).

    Parameters
    ----------
    machine : Machine
        The layout: every shoe on ring k (ring_axes None).
    ring : Ring
        The next ring k+1.
    on_next : array-like of bool, shape (n,)
        True for the cylinders whose shoes bear on ring k+1.

    Returns
    -------
    Machine
        A new machine (the input itself when ``on_next`` is all False).

    Raises
    ------
    ValueError
        For a mask of the wrong shape or type, or a machine that is already attached.
    """
    _layout_machine(machine, 'attached_machine')
    mask = np.asarray(on_next)
    n = machine.cylinder_count
    if mask.shape != (n,) or mask.dtype != bool:
        raise ValueError(f'on_next must be {n} booleans, one per cylinder; got dtype '
                         f'{mask.dtype} and shape {mask.shape}')
    if not mask.any():
        return machine
    origin, turn = ring.transform()
    args = machine.constructor_arguments()
    args['ring_points'][mask] = origin + machine.ring_points[mask] @ turn.T
    axes = np.tile([1.0, 0.0, 0.0], (n, 1))
    axes[mask] = turn[:, 0]
    args['ring_axes'] = axes
    return Machine(**args)


#: Candidates whose residuals differ by less than this (rad) are a tie: the first one wins.
KEY_TIE_RAD = 1e-12


def key_position(ring, rotation, key_positions=16, position=None):
    """The key position of the next ring: where its widest side goes so that its face is most
    nearly square to the shield's axis.

    The stroke-difference rule of ring selection: the shield's pitch and yaw against the ring
    axis (what the differences of the thrust cylinders' strokes show) are taken out by a
    tapered ring that turns the new ring's axis onto the shield's. Among ``key_positions``
    equally spaced clock angles ``beta_j = 360 j / key_positions`` deg, the chosen one
    minimises the angle between the new ring's axis and the shield's axis,

    ``R_r(beta) x = cos(a) x - sin(a) r(beta)``, ``a = atan(t / D_r)``,
    ``r(beta) = (0, sin beta, cos beta)`` (:meth:`Ring.transform`), against ``d = R x``.

    The new axis leans away from the widest side, so the best continuous angle is opposite
    the clock angle of the shield axis' lean: ``atan2(-d_y, -d_z)`` (a shield yawed left, d_y
    > 0, gets its widest side on the right, 270 deg; nose up, at the invert, 180 deg).

    Parameters
    ----------
    ring : Ring
        The next ring; its taper and outer diameter count, its ``widest_angle_deg`` is what
        the result replaces.
    rotation : array-like, shape (3, 3) or (4,)
        ``ringk_R_shield``: the shield {B} in the current ring's frame {A_k} (as the node's
        ``estimated_pose`` gives it), a rotation matrix or a quaternion (x, y, z, w).
    key_positions : int
        Number of equally spaced clock angles the ring can be keyed at (>= 1), the first at
        0 deg (12 o'clock).
    position : array-like, shape (3,), optional
        B in {A_k}. Given, the new ring's axis aims instead at where B gets after one more
        push of a ring width along the shield's axis, ``d = B + w R x - (w, 0, 0)`` from the
        new ring's origin: the rings then also follow the shield's lateral offset (the tail
        clearance), not only its attitude. Without it, ``d = R x``.

    Returns
    -------
    widest_angle_deg : float
        The chosen clock angle of the widest side, deg in [0, 360). Candidates within
        :data:`KEY_TIE_RAD` of the best residual are a tie, won by the smallest angle (a shield
        square to ring k, or a parallel ring, gets 0).
    residual_rad : float
        The angle left between the new ring's axis and the shield's axis, rad (>= 0).

    Raises
    ------
    TypeError
        For a ``ring`` that is not a :class:`Ring`.
    ValueError
        Naming ``key_positions`` (not an integer >= 1) or ``rotation`` (not one rotation
        matrix or unit quaternion).

    Examples
    --------
    >>> yaw = math.radians(1.0)     # the shield turned 1 deg to the left
    >>> rotation = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
    ...             [0, 0, 1]]
    >>> angle, residual = key_position(Ring(1.5, 0.04, 0.0, 6.3), rotation)
    >>> angle, round(math.degrees(residual), 4)
    (270.0, 0.6362)
    """
    if not isinstance(ring, Ring):
        raise TypeError(f'ring must be a Ring, not {type(ring).__name__}')
    if isinstance(key_positions, bool) or not isinstance(key_positions, (int, np.integer)) \
            or key_positions < 1:
        raise ValueError(f'key_positions = {key_positions!r}: expected an integer >= 1 '
                         '(equally spaced clock angles of the widest side)')
    matrix = np.asarray(rotation, dtype=float)
    if matrix.shape not in ((3, 3), (4,)):
        raise ValueError(f'rotation: expected one rotation matrix (3, 3) or quaternion (4,), '
                         f'got shape {matrix.shape}')
    try:
        matrix = as_rotation(matrix)
    except ValueError as exc:
        raise ValueError(f'rotation: {exc}') from exc
    axis = matrix[:, 0]
    if position is not None:
        b = np.asarray(position, dtype=float)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise ValueError(f'position = {np.asarray(position).tolist()}: expected B in the '
                             'ring frame, 3 finite numbers (m)')
        w = ring.width_m
        aim = b + w * axis - np.array([w, 0.0, 0.0])
        axis = aim / np.linalg.norm(aim)
    angles = np.arange(int(key_positions)) * (360.0 / int(key_positions))
    beta = np.radians(angles)
    a = ring.taper_angle_rad
    # The new ring's axis for every candidate (rows), as Ring.transform turns x.
    new = np.column_stack([np.full(beta.shape, math.cos(a)), -math.sin(a) * np.sin(beta),
                           -math.sin(a) * np.cos(beta)])
    # Angle between unit vectors, accurate near 0 (unlike acos of the dot product).
    residuals = np.arctan2(np.linalg.norm(np.cross(new, axis), axis=1), new @ axis)
    best = int(np.flatnonzero(residuals <= residuals.min() + KEY_TIE_RAD)[0])
    return float(angles[best]), float(residuals[best])
