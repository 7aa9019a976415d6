"""Workspace of the thrust mechanism: reachable attitudes, and how far a pose is from the edge.

The paper leaves "the determination of solvable target pose space" open (Sec. 6). This module
answers it for the attitude that steering cares about, pitch and yaw, at a given advance:

* :func:`workspace_envelope` -- for a mean stroke (the *advance*), the boundary of the reachable
  (pitch, yaw) set, one point per direction in the pitch-yaw plane, and the limit that stops it;
* :func:`steering_margin` -- for a target pose, the signed angular distance (rad) from its
  attitude to that boundary, and the smallest normalised slack over all limits.

Pose family (the assumptions, stated once)
------------------------------------------
Attitudes are the paper's Z-Y-X angles (Eq. 2) with ``pitch = pitch_0 + rho cos(phi)`` and
``yaw = yaw_0 + rho sin(phi)``, roll held. ``phi`` is the *direction* (0 = positive pitch, nose
down; 90 deg = positive yaw, nose left; 180 deg = nose up; 270 deg = nose right) and ``rho`` the
magnitude (rad). The lateral position (y, z) of the shield origin is held -- on the ring axis
(0, 0) for the envelope -- and the axial position x is solved so that the mean stroke over all
cylinders equals the advance. Because of that the pitch and yaw turn the shield about its own
origin at a constant mean stroke, which is how steering by group pressure differences works.

For speed limits the envelope moves the shield at ``advance_rate_m_s`` along its own axis
(``v = advance_rate R x_B``) and, optionally, turns it at ``steering_rate_rad_s`` outward along
the same direction (Euler rates ``(0, cos phi, sin phi) * rate``, mapped by Eq. 28). Accelerations
are zero, so the acceleration limit only sees the velocity-product terms.

Limits are those of :func:`shield_ik_core.solve` (strokes with their 1 nm tolerance, speed and
acceleration with their relative 1e-9, ring and shield sway, tail gap with 1 nm, steering
condition number). Each has a *normalised slack* (positive inside, zero on the limit, negative
beyond, dimensionless): the distance to the limit divided by the stroke range (strokes), the
limit value (speed, acceleration, sway angle, minimum tail gap, condition number). A NaN value
has slack -inf (infeasible, as in ``solve``); only a disabled limit has +inf. The tail gap
binds early when the shield turns about its origin: the tail end, ``tail_length`` behind,
swings sideways by about ``tail_length`` x the angle (docs/rings.md).

Search: along each ray, a scan of ``scan_steps`` magnitudes up to ``max_angle_rad`` finds the
first change of feasibility, and bisection narrows it to ``tolerance_rad``. A feasible region
thinner than one scan step along a ray could be missed; none of the machine's limits makes one.
"""

from dataclasses import dataclass
import math

import numpy as np

from .kinematics import as_rotation, LIMITS, solve, strokes
from .machine import RATE_TOLERANCE, STROKE_TOLERANCE_M
from .rotations import (angular_velocity_from_euler_rates, euler_zyx_from_matrix,
                        matrix_from_euler_zyx)

__all__ = ['Envelope', 'SteeringMargin', 'LIMIT_NAMES', 'axial_positions', 'limit_slacks',
           'plot_envelope', 'steering_margin', 'workspace_envelope']

#: Limits in the order of the slack columns (:data:`shield_ik_core.kinematics.LIMITS`).
LIMIT_NAMES = LIMITS
#: Default search bound on the attitude magnitude, for the functions and the command line.
DEFAULT_MAX_ANGLE_DEG = 30.0
_DEFAULT_MAX_ANGLE_RAD = math.radians(DEFAULT_MAX_ANGLE_DEG)
#: Most directions per envelope (each holds a solution of all cylinders while searching).
MAX_DIRECTIONS = 10000
_RATE_FACTOR = 1.0 + RATE_TOLERANCE
#: Name reported when a ray reaches ``max_angle_rad`` without meeting a limit.
SEARCH_BOUND = 'search_bound'


def _slack(gap, scale):
    """``gap / scale``; +inf where the limit is disabled (scale inf), -inf where gap is NaN.

    A NaN value (from a NaN input) is infeasible, as in :func:`shield_ik_core.solve`; only a
    disabled limit with a defined value has unlimited slack.
    """
    gap = np.asarray(gap, float)
    scale = np.broadcast_to(scale, gap.shape)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = gap / scale
    ratio = np.where(np.isinf(scale), np.inf, ratio)
    return np.where(np.isnan(gap), -np.inf, ratio)


def _tail_slack(machine, solution):
    """Tail-gap slack: (gap - min gap) / min gap, the 1 nm tolerance included; +inf when off."""
    tail = machine.tail_clearance
    if tail is None or tail.min_gap_m is None:
        return np.full(np.shape(solution.strokes), np.inf)
    gap = tail.min_gap_m
    return _slack(solution.tail_gaps - (gap - STROKE_TOLERANCE_M), gap)


def limit_slacks(solution):
    """Normalised slack of every limit, the minimum over cylinders, and the cylinder it is at.

    Parameters
    ----------
    solution : IKSolution
        For N poses (arrays (N, n)) or one.

    Returns
    -------
    slacks : ndarray, shape (..., 8)
        Columns in :data:`LIMIT_NAMES` order; +inf for a disabled limit. Dimensionless.
    cylinders : ndarray of int, shape (..., 8)
        1-based cylinder of each minimum (0 for the mechanism-wide condition number).
    """
    m = solution.machine
    der = m.derived
    span = m.stroke_max - m.stroke_min
    sway = m.max_sway_angle_deg
    sway_bound = math.inf if sway is None else sway
    per_cylinder = [
        _slack(solution.strokes - der['stroke_lo'], span),
        _slack(der['stroke_hi'] - solution.strokes, span),
        # Rates count as within up to the relative RATE_TOLERANCE, as in solve.
        _slack(der['vmax'] * _RATE_FACTOR - np.abs(solution.velocities), der['vmax']),
        _slack(der['amax'] * _RATE_FACTOR - np.abs(solution.accelerations), der['amax']),
        _slack(sway_bound - solution.ring_sway_deg, sway_bound),
        _slack(sway_bound - solution.shield_sway_deg, sway_bound),
        _tail_slack(m, solution),
    ]
    stacked = np.stack(per_cylinder, axis=-2)                     # (..., 7, n)
    slacks = stacked.min(axis=-1)
    cylinders = stacked.argmin(axis=-1) + 1
    cond = np.asarray(solution.steering_condition, float)
    cmax = m.max_condition_number
    if cmax:
        cond_slack = (cmax - cond) / cmax
    else:
        cond_slack = np.where(np.isfinite(cond), np.inf, -np.inf)
    cond_slack = np.where(np.isnan(cond_slack), -np.inf, cond_slack)
    slacks = np.concatenate([slacks, cond_slack[..., None]], axis=-1)
    cylinders = np.concatenate([cylinders, np.zeros(cond.shape + (1,), int)], axis=-1)
    return slacks, cylinders


def axial_positions(machine, rotations, lateral_m, mean_stroke_m, guess=None, tolerance_m=1e-13,
                    max_iterations=60):
    """Axial positions x (m) that give each attitude the mean stroke ``mean_stroke_m``.

    Parameters
    ----------
    machine : Machine
    rotations : array-like, shape (N, 3, 3)
        ``ring_R_shield`` of each pose.
    lateral_m : array-like, shape (2,) or (N, 2)
        (y, z) of the shield origin in {A} (m), held fixed.
    mean_stroke_m : float
        Target mean stroke over all cylinders (m).
    guess : array-like, shape (N,), optional
        Starting x (m); default the retracted x plus the mean stroke.
    tolerance_m : float
        Stop when every |mean stroke - mean_stroke_m| is below this (m).
    max_iterations : int
        Most secant steps.

    Returns
    -------
    ndarray, shape (N,)
        Secant iterations on the mean of :func:`~shield_ik_core.strokes` (the mean stroke grows
        with x at a rate of the mean axial cosine, close to 1).
    """
    rotations = np.asarray(rotations, float)
    count = rotations.shape[0]
    lateral = np.broadcast_to(np.asarray(lateral_m, float), (count, 2))

    def residual(x):
        position = np.concatenate([x[:, None], lateral], axis=1)
        return strokes(machine, position, rotations).mean(axis=-1) - mean_stroke_m

    if guess is None:
        start = machine.retracted_position()[0] - float(np.mean(machine.stroke_min))
        guess = np.full(count, start + mean_stroke_m)
    x0 = np.array(guess, float)
    g0 = residual(x0)
    x1 = x0 - g0
    for _ in range(max_iterations):
        g1 = residual(x1)
        if np.all(np.abs(g1) <= tolerance_m):
            return x1
        denom = g1 - g0
        safe = np.abs(denom) > 0
        step = np.where(safe, g1 * (x1 - x0) / np.where(safe, denom, 1.0), g1)
        x0, g0 = x1, g1
        x1 = x1 - step
    return x1


class _RayFamily:
    """Poses along rays ``rho`` in directions ``phi`` of the pitch-yaw plane around a base pose."""

    def __init__(self, machine, base_euler, lateral_m, mean_stroke_m, directions_rad,
                 advance_rate_m_s=0.0, steering_rate_rad_s=0.0, velocity=None,
                 angular_velocity=None):
        self.machine = machine
        self.base = np.asarray(base_euler, float)
        self.lateral = np.asarray(lateral_m, float)
        self.mean_stroke = float(mean_stroke_m)
        self.phi = np.asarray(directions_rad, float)
        self.advance_rate = float(advance_rate_m_s)
        self.steering_rate = float(steering_rate_rad_s)
        self.velocity = None if velocity is None else np.asarray(velocity, float)
        self.angular_velocity = (None if angular_velocity is None
                                 else np.asarray(angular_velocity, float))
        self._x = None

    def euler(self, rho):
        rho = np.asarray(rho, float)
        euler = np.empty((len(self.phi), 3))
        euler[:, 0] = self.base[0]
        euler[:, 1] = self.base[1] + rho * np.cos(self.phi)
        euler[:, 2] = self.base[2] + rho * np.sin(self.phi)
        return euler

    def evaluate(self, rho):
        """Solve at magnitudes ``rho`` (N,); returns (min slack (N,), slacks, cylinders, x)."""
        euler = self.euler(rho)
        rotations = matrix_from_euler_zyx(euler[:, 0], euler[:, 1], euler[:, 2])
        x = axial_positions(self.machine, rotations, self.lateral, self.mean_stroke, self._x)
        self._x = x
        count = len(self.phi)
        position = np.concatenate([x[:, None], np.broadcast_to(self.lateral, (count, 2))], 1)
        v = np.zeros((count, 3)) if self.velocity is None else np.broadcast_to(
            self.velocity, (count, 3)).copy()
        v += self.advance_rate * rotations[:, :, 0]
        w = np.zeros((count, 3)) if self.angular_velocity is None else np.broadcast_to(
            self.angular_velocity, (count, 3)).copy()
        if self.steering_rate:
            rates = np.stack([np.zeros(count), np.cos(self.phi), np.sin(self.phi)], axis=1)
            w += angular_velocity_from_euler_rates(euler, self.steering_rate * rates)
        sol = solve(self.machine, position, rotations, velocity=v, angular_velocity=w)
        slacks, cylinders = limit_slacks(sol)
        return slacks.min(axis=-1), slacks, cylinders, x


def _limit_at(slacks, cylinders):
    k = np.argmin(slacks, axis=-1)
    rows = np.arange(len(k))
    return [LIMIT_NAMES[j] for j in k], cylinders[rows, k]


def _first_change(family, max_angle_rad, scan_steps, tolerance_rad):
    """Along each ray, the first magnitude where feasibility differs from that at rho = 0.

    Returns (rho (N,), found (N,) bool, inside_at_zero (N,) bool, limit names, cylinders, x).
    ``limit``/``cylinder`` name the binding limit on the infeasible side of the change.
    """
    count = len(family.phi)
    slack0, slacks0, cyl0, x0 = family.evaluate(np.zeros(count))
    inside0 = slack0 >= 0
    lo = np.zeros(count)
    hi = np.full(count, max_angle_rad)
    found = np.zeros(count, bool)
    for k in range(1, scan_steps + 1):
        rho = np.where(found, hi, max_angle_rad * k / scan_steps)
        slack, *_ = family.evaluate(rho)
        changed = ((slack >= 0) != inside0) & ~found
        hi = np.where(changed, rho, hi)
        found |= changed
        lo = np.where(found, lo, rho)
        if found.all():
            break
    lo = np.where(found, lo, max_angle_rad)
    while np.any(found & (hi - lo > tolerance_rad)):
        mid = 0.5 * (lo + hi)
        slack, *_ = family.evaluate(np.where(found, mid, lo))
        same = (slack >= 0) == inside0
        lo = np.where(found & same, mid, lo)
        hi = np.where(found & ~same, mid, hi)
    # Report the boundary at the feasible side and the limit that binds on the other side.
    feasible_side = np.where(inside0, lo, hi)
    infeasible_side = np.where(inside0, hi, lo)
    _, slacks_out, cyl_out, _ = family.evaluate(np.where(found, infeasible_side, lo))
    limits, cylinders = _limit_at(slacks_out, cyl_out)
    _, _, _, x = family.evaluate(np.where(found, feasible_side, lo))
    for j in np.flatnonzero(~found):
        limits[j], cylinders[j] = SEARCH_BOUND, 0
    rho = np.where(found, feasible_side, max_angle_rad)
    if not inside0.all():
        zero_limits, zero_cyl = _limit_at(slacks0, cyl0)
    else:
        zero_limits, zero_cyl = limits, cylinders
    return rho, found, inside0, limits, cylinders, x, zero_limits, zero_cyl


@dataclass(frozen=True)
class Envelope:
    """Reachable (pitch, yaw) at one advance, one boundary point per direction.

    Attributes
    ----------
    advance_m : float
        Mean stroke over all cylinders (m).
    advance_rate_m_s, steering_rate_rad_s : float
        Rates used for the speed limits (m/s along the shield axis; rad/s outward).
    lateral_m : ndarray, shape (2,)
        (y, z) of the shield origin (m).
    directions_rad, radius_rad, pitch_rad, yaw_rad : ndarray, shape (N,)
        Direction phi, boundary magnitude rho and the boundary attitude (rad).
    limits : tuple of str, length N
        Limit that stops each ray (:data:`LIMIT_NAMES`, or 'search_bound').
    cylinders : ndarray of int, shape (N,)
        1-based cylinder of that limit (0: mechanism-wide or none).
    axial_position_m : ndarray, shape (N,)
        x of the shield origin at the boundary point (m).
    feasible_at_centre : bool
        Whether zero pitch and yaw itself is reachable (if not, every radius is 0).
    """

    advance_m: float
    advance_rate_m_s: float
    steering_rate_rad_s: float
    lateral_m: np.ndarray
    directions_rad: np.ndarray
    radius_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    limits: tuple
    cylinders: np.ndarray
    axial_position_m: np.ndarray
    feasible_at_centre: bool

    def _extreme(self, values):
        k = int(np.argmax(values))
        return float(values[k]), self.limits[k], int(self.cylinders[k])

    @property
    def extremes(self):
        """{'pitch_down', 'pitch_up', 'yaw_left', 'yaw_right'}: (angle rad, limit, cylinder)."""
        return {'pitch_down': self._extreme(self.pitch_rad),
                'pitch_up': self._extreme(-self.pitch_rad),
                'yaw_left': self._extreme(self.yaw_rad),
                'yaw_right': self._extreme(-self.yaw_rad)}

    def summary(self):
        """Human-readable lines (degrees)."""
        lines = [f'workspace at advance (mean stroke) {self.advance_m:.4g} m, advance rate '
                 f'{self.advance_rate_m_s:.4g} m/s, steering rate '
                 f'{math.degrees(self.steering_rate_rad_s):.4g} deg/s, shield origin at '
                 f'y = {self.lateral_m[0]:.4g} m, z = {self.lateral_m[1]:.4g} m, zero roll; '
                 f'{len(self.directions_rad)} directions']
        if not self.feasible_at_centre:
            rates = ' at these rates' if self.advance_rate_m_s or self.steering_rate_rad_s else ''
            lines.append(f'zero attitude itself is NOT reachable{rates}: {self.limits[0]}'
                         + (f' (cylinder {self.cylinders[0]})' if self.cylinders[0] else ''))
            return '\n'.join(lines)
        labels = {'pitch_down': 'max pitch down (+pitch)', 'pitch_up': 'max pitch up (-pitch)',
                  'yaw_left': 'max yaw left (+yaw)', 'yaw_right': 'max yaw right (-yaw)'}
        for key, (angle, limit, cylinder) in self.extremes.items():
            who = f', cylinder {cylinder}' if cylinder else ''
            lines.append(f'{labels[key]:24s} {math.degrees(angle):8.4f} deg  ({limit}{who})')
        counts = {}
        for limit in self.limits:
            counts[limit] = counts.get(limit, 0) + 1
        lines.append('limiting constraints: ' + ', '.join(
            f'{name} {count}/{len(self.limits)}' for name, count in counts.items()))
        return '\n'.join(lines)

    def rows(self):
        """CSV header and rows: one per direction (degrees and radians)."""
        header = ['direction_deg', 'radius_deg', 'pitch_deg', 'yaw_deg', 'radius_rad',
                  'pitch_rad', 'yaw_rad', 'axial_position_m', 'limit', 'cylinder']
        rows = [[math.degrees(p), math.degrees(r), math.degrees(a), math.degrees(b), r, a, b, x,
                 limit, str(int(c))]
                for p, r, a, b, x, limit, c in zip(
                    self.directions_rad, self.radius_rad, self.pitch_rad, self.yaw_rad,
                    self.axial_position_m, self.limits, self.cylinders)]
        return header, rows


def _check_advance(machine, advance_m):
    lo, hi = float(np.mean(machine.stroke_min)), float(np.mean(machine.stroke_max))
    if not (math.isfinite(advance_m) and lo <= advance_m <= hi):
        raise ValueError(f'advance {advance_m!r} m is outside the mean stroke range '
                         f'[{lo:g}, {hi:g}] m')


def _directions(count):
    if (isinstance(count, bool) or not isinstance(count, (int, np.integer))
            or not 3 <= count <= MAX_DIRECTIONS):
        raise ValueError(f'directions must be an integer in [3, {MAX_DIRECTIONS}], got {count!r}')
    return 2.0 * math.pi * np.arange(count) / count


def workspace_envelope(machine, advance_m, advance_rate_m_s=0.0, steering_rate_rad_s=0.0, *,
                       directions=72, lateral_m=(0.0, 0.0), max_angle_rad=_DEFAULT_MAX_ANGLE_RAD,
                       scan_steps=64, tolerance_rad=1e-10):
    """Boundary of the reachable (pitch, yaw) set at mean stroke ``advance_m``.

    Parameters
    ----------
    machine : Machine
    advance_m : float
        Mean stroke over all cylinders (m), within the mean stroke range.
    advance_rate_m_s : float
        Speed along the shield axis for the speed limit (m/s); 0 ignores speeds.
    steering_rate_rad_s : float
        Attitude rate outward along each direction (rad/s).
    directions : int
        Number of equally spaced directions phi (see the module docstring), 3 to
        :data:`MAX_DIRECTIONS`.
    lateral_m : (float, float)
        (y, z) of the shield origin (m); default on the ring axis.
    max_angle_rad : float
        Search bound on the attitude magnitude (rad); default :data:`DEFAULT_MAX_ANGLE_DEG`.
    scan_steps, tolerance_rad : int, float
        Scan resolution and bisection tolerance (rad).

    Returns
    -------
    Envelope

    Examples
    --------
    >>> from shield_ik_core import default_machine
    >>> env = workspace_envelope(default_machine(), 1.0, directions=8)
    >>> env.limits[0], round(math.degrees(env.radius_rad[0]), 2)
    ('shield_sway', 4.82)
    """
    _check_advance(machine, float(advance_m))
    phi = _directions(directions)
    family = _RayFamily(machine, (0.0, 0.0, 0.0), lateral_m, advance_m, phi,
                        advance_rate_m_s, steering_rate_rad_s)
    rho, found, inside0, limits, cylinders, x, zero_limits, zero_cyl = _first_change(
        family, max_angle_rad, scan_steps, tolerance_rad)
    centre = bool(inside0.all())
    if not centre:
        rho = np.zeros_like(rho)
        limits, cylinders = zero_limits, zero_cyl
    return Envelope(float(advance_m), float(advance_rate_m_s), float(steering_rate_rad_s),
                    np.asarray(lateral_m, float), phi, rho, rho * np.cos(phi), rho * np.sin(phi),
                    tuple(limits), np.asarray(cylinders, int), x, centre)


@dataclass(frozen=True)
class SteeringMargin:
    """How far a target pose is from the edge of the workspace.

    Attributes
    ----------
    angle_rad : float
        Signed angular distance in the pitch-yaw plane (rad): inside, the smallest change of
        pitch and yaw (at the pose's mean stroke, lateral position, roll and twist) that
        reaches a limit; outside, minus the smallest change that makes the pose reachable
        (-inf if none within the search bound); 0 on the boundary. ``max_angle_rad`` when no
        limit lies within the search bound.
    direction_rad : float
        The direction phi of that change (0 nose down, pi/2 nose left).
    limit, cylinder : str, int
        The limit met there (on the infeasible side), 1-based cylinder or 0.
    slack : float
        Smallest normalised slack of the target itself over all limits (dimensionless, a
        fraction of each limit's range; positive inside, 0 on a limit, negative beyond).
    slack_limit, slack_cylinder : str, int
        Where that slack is.
    feasible : bool
        The target itself satisfies every limit.
    """

    angle_rad: float
    direction_rad: float
    limit: str
    cylinder: int
    slack: float
    slack_limit: str
    slack_cylinder: int
    feasible: bool

    @property
    def angle_deg(self):
        """``angle_rad`` in degrees."""
        return math.degrees(self.angle_rad)


def steering_margin(machine, position, orientation, velocity=None, angular_velocity=None, *,
                    directions=72, max_angle_rad=_DEFAULT_MAX_ANGLE_RAD, scan_steps=64,
                    tolerance_rad=1e-10):
    """Signed distance of a target pose from the workspace boundary (see :class:`SteeringMargin`).

    The pose is moved in pitch and yaw only: roll, the lateral position (y, z), the mean stroke
    (x re-solved) and the twist (in {A}) are held. The minimum over ``directions`` rays is the
    distance to the boundary up to the ray spacing (relative error below
    ``1 - cos(pi / directions)``).

    Parameters
    ----------
    machine : Machine
    position : array-like, shape (3,)
    orientation : array-like, shape (4,) or (3, 3)
        Quaternion (x, y, z, w) or rotation matrix, ring frame.
    velocity, angular_velocity : array-like, shape (3,), optional
        Twist in {A} (zero when omitted), for the speed and acceleration limits.
    directions, max_angle_rad, scan_steps, tolerance_rad : int, float, int, float
        Search as in :func:`workspace_envelope`.

    Returns
    -------
    SteeringMargin
    """
    position = np.asarray(position, float)
    rotation = as_rotation(orientation)
    base = solve(machine, position, rotation, velocity=velocity,
                 angular_velocity=angular_velocity)
    slacks, cylinders = limit_slacks(base)
    k = int(np.argmin(slacks))
    euler = np.array(euler_zyx_from_matrix(rotation), float).ravel()
    phi = _directions(directions)
    family = _RayFamily(machine, euler, position[1:], float(np.mean(base.strokes)), phi,
                        velocity=velocity, angular_velocity=angular_velocity)
    rho, found, inside0, limits, cyls, _, _, _ = _first_change(
        family, max_angle_rad, scan_steps, tolerance_rad)
    feasible = bool(slacks[k] >= 0)
    if feasible:
        j = int(np.argmin(rho))
        angle = float(rho[j])
    else:
        candidates = np.where(found, rho, np.inf)
        j = int(np.argmin(candidates))
        angle = -float(candidates[j])
    return SteeringMargin(angle, float(phi[j]), limits[j], int(cyls[j]), float(slacks[k]),
                          LIMIT_NAMES[k], int(cylinders[k]), feasible)


def plot_envelope(envelopes, path, title=None):
    """Plot one or more envelopes as seen looking forward (nose up is up, nose left is left).

    Parameters
    ----------
    envelopes : Envelope or list of Envelope
        From :func:`workspace_envelope`; one closed curve each, with markers for the limit
        that stops each ray.
    path : str or os.PathLike
        Output PNG (needs matplotlib).
    title : str, optional
        Figure title.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if isinstance(envelopes, Envelope):
        envelopes = [envelopes]
    fig, ax = plt.subplots(figsize=(6.5, 6), constrained_layout=True)
    markers = dict(zip(LIMIT_NAMES + (SEARCH_BOUND,), 'v^sDoPhx*'))
    seen = set()
    for env in envelopes:
        left = np.degrees(np.append(env.yaw_rad, env.yaw_rad[0]))
        up = -np.degrees(np.append(env.pitch_rad, env.pitch_rad[0]))
        line, = ax.plot(left, up, label=f'advance {env.advance_m:g} m'
                        + (f', {env.advance_rate_m_s:g} m/s' if env.advance_rate_m_s else ''))
        for limit in sorted(set(env.limits)):
            k = [j for j, name in enumerate(env.limits) if name == limit]
            ax.plot(np.degrees(env.yaw_rad[k]), -np.degrees(env.pitch_rad[k]), markers[limit],
                    color=line.get_color(), ms=4,
                    label=None if limit in seen else f'limit: {limit}', mfc='none')
            seen.add(limit)
    ax.invert_xaxis()
    ax.axhline(0, color='k', lw=0.5)
    ax.axvline(0, color='k', lw=0.5)
    ax.set_aspect('equal')
    ax.set(xlabel='yaw (deg), nose left = +, drawn as seen looking forward',
           ylabel='nose up (deg) = -pitch', title=title or 'Reachable attitude envelope')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='best')
    fig.savefig(path, dpi=110)
    plt.close(fig)
