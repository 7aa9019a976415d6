"""Deviation of the shield from the designed tunnel axis, and the pose at given deviations.

The shield's pose is that of {B} (docs/conventions.md) in ``tunnel``: the position P of its
origin and ``tunnel_R_shield``, whose first column is the shield axis. Its reference points,
as guidance systems show them:

* front: the cutterhead centre, ``front_length_m`` ahead of B on the shield axis,
  ``F = P + front_length_m R x`` (``geometry.front_length_m``; 1.8 m, L_BC of the paper's
  machine);
* rear: the tail end, ``tail_length_m`` behind B, ``T = P - tail_length_m R x``
  (``geometry.tail_length_m``; 6.2 m, so that F - T is the 8.0 m shield body).

Each point's deviation is that of :meth:`Alignment.deviation`: chainage c of the foot of the
perpendicular in plan, horizontal = signed plan distance positive to the right looking toward
increasing chainage, vertical = height above the axis at c, positive up. Trend = (front -
rear) / (front_length_m + tail_length_m), in mm/m: positive when the shield heads to the right
of (above) the axis. Attitude relative to the axis: ``R_rel = frame(c_front)^T R`` in the
paper's Z-Y-X angles (Eq. 2), with the DTA frame of :meth:`Alignment.frame` at the front's
chainage; positive pitch turns the nose down, positive yaw turns it left.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brentq

from ..kinematics import as_rotation
from ..rotations import euler_zyx_from_matrix, matrix_from_euler_zyx, quaternion_from_matrix
from .errors import AlignmentError

__all__ = ['PointDeviation', 'ShieldDeviation', 'ShieldPose', 'shield_deviation',
           'shield_pose_from_deviation', 'shield_reference_points', 'DEFAULT_FRONT_LENGTH_M',
           'DEFAULT_TAIL_LENGTH_M', 'DEFAULT_MAX_DEVIATION_M']

#: Cutterhead centre ahead of B (m): the paper's front shield length L_BC (Table 1).
DEFAULT_FRONT_LENGTH_M = 1.8
#: Tail end behind B (m): the rest of the paper's 8.0 m shield body.
DEFAULT_TAIL_LENGTH_M = 6.2
#: ASSUMPTION: a reference point farther than this from the axis (m) means a wrong file, frame
#: or pose, not a shield off course (the config names it ``steering.max_deviation_m``).
DEFAULT_MAX_DEVIATION_M = 1.0


@dataclass(frozen=True)
class PointDeviation:
    """Deviation of one point from the axis.

    Attributes
    ----------
    chainage : float
        Chainage of the foot of the perpendicular in plan (m).
    horizontal_m : float
        Plan offset, positive to the right looking toward increasing chainage (m).
    vertical_m : float
        Height above the axis at that chainage, positive up (m).
    """

    chainage: float
    horizontal_m: float
    vertical_m: float

    def to_dict(self):
        """``{'chainage', 'horizontal_m', 'vertical_m'}`` as plain floats."""
        return {'chainage': self.chainage, 'horizontal_m': self.horizontal_m,
                'vertical_m': self.vertical_m}


@dataclass(frozen=True)
class ShieldDeviation:
    """The shield's deviation from the axis, as a guidance display shows it.

    Attributes
    ----------
    front, rear : PointDeviation
        Of the cutterhead centre and of the tail end.
    trend_horizontal_mm_per_m, trend_vertical_mm_per_m : float
        ``(front - rear) / (front_length_m + tail_length_m)`` (mm/m).
    chainage : float
        The front's chainage (m): where the tunnel is being cut.
    roll_deg, pitch_deg, yaw_deg : float
        The shield's Z-Y-X angles relative to the DTA frame at ``chainage`` (deg).
    front_point, rear_point : ndarray, shape (3,)
        The two reference points in ``tunnel`` (m).
    """

    front: PointDeviation
    rear: PointDeviation
    trend_horizontal_mm_per_m: float
    trend_vertical_mm_per_m: float
    chainage: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    front_point: np.ndarray
    rear_point: np.ndarray

    def to_dict(self):
        """Plain-JSON form (nested dicts of floats)."""
        return {'chainage': self.chainage, 'front': self.front.to_dict(),
                'rear': self.rear.to_dict(),
                'trend_horizontal_mm_per_m': self.trend_horizontal_mm_per_m,
                'trend_vertical_mm_per_m': self.trend_vertical_mm_per_m,
                'roll_deg': self.roll_deg, 'pitch_deg': self.pitch_deg, 'yaw_deg': self.yaw_deg,
                'front_point': self.front_point.tolist(), 'rear_point': self.rear_point.tolist()}


@dataclass(frozen=True)
class ShieldPose:
    """A pose of {B} in ``tunnel``.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Origin of {B} (m).
    rotation : ndarray, shape (3, 3)
        ``tunnel_R_shield``.
    quaternion : ndarray, shape (4,)
        The same rotation, ROS order (x, y, z, w), w >= 0.
    """

    position: np.ndarray
    rotation: np.ndarray
    quaternion: np.ndarray


def _lengths(front_length_m, tail_length_m):
    for name, value in (('front_length_m', front_length_m), ('tail_length_m', tail_length_m)):
        if not (math.isfinite(value) and value >= 0):
            raise AlignmentError(f'{name} = {value!r}: expected a finite length >= 0 (m)')
    if not front_length_m + tail_length_m > 0:
        raise AlignmentError('front_length_m + tail_length_m = 0: the reference points '
                             'coincide, no trend is defined')
    return float(front_length_m), float(tail_length_m)


def _check_max(max_deviation_m):
    if not (max_deviation_m > 0):          # NaN fails too; inf disables the check
        raise AlignmentError(f'max_deviation_m = {max_deviation_m!r}: expected a positive '
                             'distance (m)')


def shield_reference_points(position, rotation, front_length_m=DEFAULT_FRONT_LENGTH_M,
                            tail_length_m=DEFAULT_TAIL_LENGTH_M):
    """The cutterhead centre and the tail end of a shield pose.

    Parameters
    ----------
    position : array-like, shape (3,)
        Origin of {B} in ``tunnel`` (m).
    rotation : array-like, shape (4,) or (3, 3)
        ``tunnel_R_shield``: quaternion (x, y, z, w) or rotation matrix.
    front_length_m : float
        Cutterhead centre ahead of B on the shield axis (m).
    tail_length_m : float
        Tail end behind B (m).

    Returns
    -------
    front, rear : ndarray, shape (3,)
        ``P + front_length_m R x`` and ``P - tail_length_m R x`` (m).

    Raises
    ------
    AlignmentError
        For a non-finite position or negative lengths.
    QuaternionError, ValueError
        For a rotation that is not one (kinematics.as_rotation).
    """
    front_length_m, tail_length_m = _lengths(front_length_m, tail_length_m)
    p = np.asarray(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise AlignmentError(f'position must be 3 finite numbers (x, y, z in tunnel, m), got '
                             f'{p.tolist()}')
    axis = as_rotation(rotation)[:, 0]
    return p + front_length_m * axis, p - tail_length_m * axis


def _point_deviation(alignment, point, what, max_deviation_m):
    c, h, v = alignment.deviation(point)
    distance = math.hypot(h, v)
    if distance > max_deviation_m:
        raise AlignmentError(f'the {what} is {distance:.3f} m from the axis at chainage {c:.3f} '
                             f'(horizontal {h:+.3f} m, vertical {v:+.3f} m): more than '
                             f'max_deviation_m = {max_deviation_m:g} m; wrong alignment file, '
                             'frame or pose?')
    return PointDeviation(c, h, v)


def shield_deviation(alignment, position, rotation, front_length_m=DEFAULT_FRONT_LENGTH_M,
                     tail_length_m=DEFAULT_TAIL_LENGTH_M, max_deviation_m=DEFAULT_MAX_DEVIATION_M):
    """Deviation of the shield's cutterhead centre and tail end from the axis, and its trend.

    Parameters
    ----------
    alignment : Alignment
        The designed tunnel axis.
    position : array-like, shape (3,)
        Origin of {B} in ``tunnel`` (m).
    rotation : array-like, shape (4,) or (3, 3)
        ``tunnel_R_shield``: quaternion (x, y, z, w) or rotation matrix.
    front_length_m : float
        Cutterhead centre ahead of B (m; the config's ``geometry.front_length_m``).
    tail_length_m : float
        Tail end behind B (m; ``geometry.tail_length_m``).
    max_deviation_m : float
        Largest accepted distance of either point from the axis (m; ``steering.max_deviation_m``).

    Returns
    -------
    ShieldDeviation
        Front and rear deviations, trends, and the attitude relative to the DTA frame at the
        front's chainage (module docstring).

    Raises
    ------
    AlignmentError
        For a non-finite pose, a reference point beyond the alignment's ends, or farther than
        ``max_deviation_m`` from the axis.
    """
    _check_max(max_deviation_m)
    front_length_m, tail_length_m = _lengths(front_length_m, tail_length_m)
    front_point, rear_point = shield_reference_points(position, rotation, front_length_m,
                                                      tail_length_m)
    front = _point_deviation(alignment, front_point, 'cutterhead centre (front)',
                             max_deviation_m)
    rear = _point_deviation(alignment, rear_point, 'tail end (rear)', max_deviation_m)
    span = front_length_m + tail_length_m
    relative = alignment.frame(front.chainage).T @ as_rotation(rotation)
    roll, pitch, yaw = np.degrees(euler_zyx_from_matrix(relative))
    return ShieldDeviation(
        front, rear, 1000.0 * (front.horizontal_m - rear.horizontal_m) / span,
        1000.0 * (front.vertical_m - rear.vertical_m) / span, front.chainage, float(roll),
        float(pitch), float(yaw), front_point, rear_point)


def _as_deviation(value, what):
    if isinstance(value, PointDeviation):
        return value.chainage, value.horizontal_m, value.vertical_m
    values = list(value)
    if len(values) == 2:
        values = [None] + values
    if len(values) != 3:
        raise AlignmentError(f'{what} must be a PointDeviation or (chainage, horizontal_m, '
                             f'vertical_m), got {value!r}')
    for name, v in zip(('chainage', 'horizontal_m', 'vertical_m'), values):
        if v is None and name == 'chainage':
            continue
        if not math.isfinite(float(v)):
            raise AlignmentError(f'{what} {name} = {v!r}: expected a finite number')
    return (None if values[0] is None else float(values[0])), float(values[1]), float(values[2])


def shield_pose_from_deviation(alignment, front, rear, roll_deg=0.0,
                               front_length_m=DEFAULT_FRONT_LENGTH_M,
                               tail_length_m=DEFAULT_TAIL_LENGTH_M,
                               max_deviation_m=DEFAULT_MAX_DEVIATION_M, length_tolerance_m=1e-3):
    """The shield pose whose cutterhead centre and tail end have the given deviations.

    The inverse of :func:`shield_deviation`: the two points fix the shield axis, ``roll_deg``
    (relative to the DTA frame at the front's chainage) the rotation about it.

    Parameters
    ----------
    alignment : Alignment
        The designed tunnel axis.
    front : PointDeviation or (chainage, horizontal_m, vertical_m)
        Of the cutterhead centre.
    rear : PointDeviation or (chainage, horizontal_m, vertical_m) or (horizontal_m, vertical_m)
        Of the tail end. Without a chainage (or with None), the chainage is found that puts the
        tail end ``front_length_m + tail_length_m`` behind the cutterhead.
    roll_deg : float
        Roll about the shield axis relative to the DTA frame at the front's chainage (deg).
    front_length_m, tail_length_m : float
        The reference points' distances from B (m).
    max_deviation_m : float
        Largest accepted distance of either point from the axis (m).
    length_tolerance_m : float
        How much the distance of the two points given with chainages may differ from
        ``front_length_m + tail_length_m`` (m).

    Returns
    -------
    ShieldPose
        Position and rotation of {B} in ``tunnel`` (quaternion (x, y, z, w)). B is placed
        ``front_length_m`` behind the cutterhead along the axis through the two points.

    Raises
    ------
    AlignmentError
        For a non-finite value, a chainage outside the alignment, a deviation beyond
        ``max_deviation_m``, or points whose distance is not the shield's length.
    """
    _check_max(max_deviation_m)
    front_length_m, tail_length_m = _lengths(front_length_m, tail_length_m)
    if not math.isfinite(roll_deg):
        raise AlignmentError(f'roll_deg = {roll_deg!r}: expected a finite angle (deg)')
    span = front_length_m + tail_length_m
    cf, hf, vf = _as_deviation(front, 'front')
    cr, hr, vr = _as_deviation(rear, 'rear')
    if cf is None:
        raise AlignmentError('front needs a chainage')
    for what, h, v in (('front', hf, vf), ('rear', hr, vr)):
        if math.hypot(h, v) > max_deviation_m:
            raise AlignmentError(f'{what} deviation ({h:+.3f}, {v:+.3f}) m is more than '
                                 f'max_deviation_m = {max_deviation_m:g} m from the axis')
    # Local coordinates (origin subtracted): the axis direction keeps every digit.
    f_point = alignment.point_at(cf, hf, vf, local=True)
    if cr is None:
        cr = _rear_chainage(alignment, f_point, cf, hr, vr, span, max_deviation_m)
    r_point = alignment.point_at(cr, hr, vr, local=True)
    distance = float(np.linalg.norm(f_point - r_point))
    if abs(distance - span) > length_tolerance_m:
        raise AlignmentError(f'the points at chainages {cf:.3f} and {cr:.3f} are {distance:.4f} m '
                             f'apart, not front_length_m + tail_length_m = {span:g} m (tolerance '
                             f'{length_tolerance_m:g} m)')
    axis = (f_point - r_point) / distance
    frame = alignment.frame(cf)
    a = frame.T @ axis
    yaw = math.atan2(a[1], a[0])
    pitch = math.atan2(-a[2], math.hypot(a[0], a[1]))
    rotation = frame @ matrix_from_euler_zyx(math.radians(roll_deg), pitch, yaw)
    position = (f_point - front_length_m * axis) + alignment.origin
    return ShieldPose(position, rotation, quaternion_from_matrix(rotation))


def _rear_chainage(alignment, f_point, cf, hr, vr, span, max_deviation_m):
    """The chainage at which the rear point (hr, vr) is ``span`` from the front point."""
    def gap(c):
        return float(np.linalg.norm(f_point - alignment.point_at(c, hr, vr, local=True))) - span

    low = max(alignment.start, cf - 2.0 * (span + 2.0 * max_deviation_m))
    if gap(low) < 0:
        raise AlignmentError(f'the tail end, {span:g} m behind the cutterhead at chainage '
                             f'{cf:.3f}, would lie before the start of the {alignment.label} '
                             f'({alignment.start:.3f} m)')
    if gap(cf) > 0:
        raise AlignmentError(f'no tail end position with deviations ({hr:+.3f}, {vr:+.3f}) m '
                             f'lies {span:g} m behind the cutterhead')
    return brentq(gap, low, cf, xtol=1e-12, rtol=4 * np.finfo(float).eps)
