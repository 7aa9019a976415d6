"""The correction curve split into pushes, one ring each; IK targets; the machine's limits.

During push k every shoe bears on ring k (docs/rings.md), so the shield's pose is taken
relative to that ring's frame {A_k}: ``P = R_k^T (Q - o_k)``, ``R = R_k^T tunnel_R_shield``,
and the twist and accel are rotated the same way (the ring is fixed in the tunnel). A push
ends, and ring k+1 is built, when B's x in {A_k} reaches ``push_end_x_m``; the shield then
stands on ring k+1 at about ``push_end_x_m - w``, and pushes on. So rings are built every ring
width of B's advance along its ring's axis, not at fixed chainages.

Ring k+1's frame in ring k's comes from ``ring_transforms``: a ring geometry (an object with
``transform()`` returning ``(origin, rotation)``, such as ``shield_ik_core.rings.Ring``), a
callable ``k -> (origin, rotation)``, or a sequence of ``(origin, rotation)``. None builds
**following rings**, the ideal a sequence of tapered rings approximates: origin ``(w, 0, 0)``
in ring k (against its face), the axis turned (the least rotation, no roll) to aim at the
point of B's path ``FOLLOW_AIM_RINGS`` ring widths ahead of that face, so that the next ring's
face centre lands on the path the shield took (before the plan's start, the start pose's axis
extended back stands for the path). Turning the rings onto the shield's axis instead would let
the ring chain drift off the shield on a curve (each ring aimed at where B is, 2.7 m further
on): on the demo's 350 m curve by 0.16 m in 40 rings, into the tail skin; aimed at the path
the chain stays within about 20 mm of it. :attr:`PushPlan.ring_tilts_deg` says what taper each
ring would need. Ring 0's pose in the tunnel frame is an input (survey); by default it stands square
behind the shield at the start of a push (B at ``(push_end_x_m - w, 0, 0)``, no rotation).

Every sample of every push (and the build points, on both rings) is checked with
:func:`shield_ik_core.solve` against the machine's limits at the plan's twist and accel; a
violation is a :class:`~.errors.SteeringError` naming the limit (``stroke_max``, ``ring_sway``,
``tail_gap`` ...), the ring and the chainage, never a clipped plan.
"""

from dataclasses import dataclass
import math

import numpy as np

from ..kinematics import as_rotation, solve
from ..motion import Target
from .errors import SteeringError

__all__ = ['PushPlan', 'plan_pushes', 'BUILD_CLEARANCE_M', 'FOLLOW_AIM_RINGS']

#: ASSUMPTION: stroke (m) left beyond the retracted one when a push starts, so that a segment
#: of the ring width fits behind the retracted cylinders; sets the default ``push_end_x_m``.
BUILD_CLEARANCE_M = 0.1

#: A following ring's axis aims at the point of B's path this many ring widths ahead of its
#: face: 1 puts the next ring's face centre on the path (see the module docstring).
FOLLOW_AIM_RINGS = 1.0


def _least_rotation(d):
    """The rotation that turns x = (1, 0, 0) onto the direction d about an axis normal to x."""
    x, y, z = (float(v) for v in d)
    n = math.sqrt(x * x + y * y + z * z)
    x, y, z = x / n, y / n, z / n
    # Rodrigues with axis (0, -z, y) / s, sin = s, cos = x: R = I + [k]x s + [k]x^2 (1 - x).
    f = 1.0 / (1.0 + x) if x > -1.0 else 0.0
    return np.array([[x, -y, -z],
                     [y, 1.0 - f * y * y, -f * y * z],
                     [z, -f * y * z, 1.0 - f * z * z]])


def _path_point(path, start_axis, face, direction, length, window):
    """The point of B's path (samples in order, then the start pose's axis extended back) at
    ``length`` from ``face``, ahead of it along ``direction``, among the last ``window``
    samples."""
    recent = path[-min(len(path), window):]
    ahead = recent[(recent - face) @ direction > 0.0]
    dist = np.linalg.norm(ahead - face, axis=1)
    i = int(np.searchsorted(dist, length))      # distances grow along the path ahead of face
    if 0 < i < len(dist):
        t = (length - dist[i - 1]) / (dist[i] - dist[i - 1])
        return ahead[i - 1] + t * (ahead[i] - ahead[i - 1])
    if len(dist) and i == len(dist):            # the path so far is nearer: its last point
        return ahead[-1]
    if len(dist) and len(recent) < len(path):   # the window starts farther out: its first
        return ahead[0]
    # Before the plan's start: on the start pose's axis, u behind its first point, where
    # |path[0] - u a - face| = length (the root nearer path[0]).
    p = path[0] - face
    b = float(p @ start_axis)
    u = b - math.sqrt(max(b * b - float(p @ p) + length * length, 0.0))
    return path[0] - u * start_axis


def _transforms(ring_transforms):
    if ring_transforms is None:
        return None
    if hasattr(ring_transforms, 'transform'):
        fixed = ring_transforms.transform()
        return lambda k: fixed
    if callable(ring_transforms):
        return ring_transforms
    seq = list(ring_transforms)

    def pick(k):
        if k >= len(seq):
            raise ValueError(f'ring_transforms: {len(seq)} transforms given, the plan needs '
                             f'ring {k + 1}')
        return seq[k]
    return pick


def _as_pose(pose, name):
    origin, rotation = pose
    origin = np.asarray(origin, dtype=float)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise ValueError(f'{name}: origin must be 3 finite numbers (m), got {origin!r}')
    return origin, as_rotation(rotation)


@dataclass(frozen=True)
class PushPlan:
    """The correction curve as pushes: ring frames, samples per push, IK targets.

    Positions are in the alignment's local tunnel frame (its origin subtracted, as
    :class:`~.curve.CurveSamples`); add ``curve.alignment.origin`` for survey coordinates.

    Attributes
    ----------
    curve : CorrectionCurve
    samples : CurveSamples
        The samples in chainage order, build points included (each twice: end of one push,
        start of the next).
    ring : ndarray of int, shape (N,)
        Index k of the ring each sample pushes from (0 = the current ring).
    ring_origins : ndarray, shape (K, 3)
        o_k, ring k's origin in the local tunnel frame (m).
    ring_rotations : ndarray, shape (K, 3, 3)
        ``tunnel_R_ring_k``.
    build_chainages : ndarray, shape (K - 1,)
        Chainage of B when ring k+1 is built (m).
    push_end_x_m : float
        B's x in its ring frame at which a push ends (m).
    solution : IKSolution
        The machine's setpoints at every sample (all feasible).
    """

    curve: object
    samples: object
    ring: np.ndarray
    ring_origins: np.ndarray
    ring_rotations: np.ndarray
    build_chainages: np.ndarray
    push_end_x_m: float
    solution: object

    @property
    def ring_tilts_deg(self):
        """Angle between consecutive ring axes (deg), shape (K - 1,): the taper each ring
        needs is ``D_r tan(angle)`` at the ring's outer diameter D_r."""
        x = self.ring_rotations[:, :, 0]
        cos = np.clip(np.sum(x[1:] * x[:-1], axis=-1), -1.0, 1.0)
        return np.degrees(np.arccos(cos))

    def relative(self):
        """Pose, twist and accel of {B} in its ring's frame {A_k} at every sample.

        Returns
        -------
        dict of ndarray
            ``position`` (N, 3), ``rotation`` (N, 3, 3), ``velocity``, ``angular_velocity``,
            ``acceleration``, ``angular_acceleration`` (N, 3), all in {A_k}.
        """
        return _relative(self.samples, self.ring_origins[self.ring],
                         self.ring_rotations[self.ring])

    def targets(self):
        """The IK targets along the plan: ``(ring index, Target in {A_k})`` per sample.

        Returns
        -------
        list of (int, Target)
        """
        rel = self.relative()
        return [(int(k), Target(rel['position'][i], rel['rotation'][i], rel['velocity'][i],
                                rel['angular_velocity'][i], rel['acceleration'][i],
                                rel['angular_acceleration'][i]))
                for i, k in enumerate(self.ring)]


def _merge(base, builds, order, count):
    """The grid samples and each build sample twice, in ``order`` (see plan_pushes)."""
    if builds is None:
        return base
    fields = {}
    for name in base.__dataclass_fields__:
        a = getattr(base, name)
        if name == 'origin':
            fields[name] = a
            continue
        b = getattr(builds, name)
        fields[name] = np.concatenate([a, b, b])[order]
    return type(base)(**fields)


def _relative(samples, origins, rotations):
    rt = np.swapaxes(rotations, -1, -2)

    def turn(v):
        return np.einsum('nij,nj->ni', rt, v)
    return dict(position=turn(samples.position - origins), rotation=rt @ samples.rotation,
                velocity=turn(samples.velocity), angular_velocity=turn(samples.angular_velocity),
                acceleration=turn(samples.acceleration),
                angular_acceleration=turn(samples.angular_acceleration))


def plan_pushes(curve, machine, *, ring_pose=None, ring_transforms=None, push_end_x_m=None):
    """Split a correction curve into pushes and check every pose against the machine.

    Parameters
    ----------
    curve : CorrectionCurve
    machine : Machine
    ring_pose : tuple, optional
        ``(origin (3,), rotation)`` of ring 0's frame in the tunnel frame (survey coordinates;
        the rotation a matrix or a quaternion (x, y, z, w)). Default: square behind the
        shield at the start of a push (module docstring).
    ring_transforms : object, callable or sequence, optional
        Ring k+1's frame in ring k's (module docstring); None: following rings.
    push_end_x_m : float, optional
        B's x in its ring frame at which a push ends and the next ring is built (m);
        default ``machine.retracted_position()[0] + w + BUILD_CLEARANCE_M``.

    Returns
    -------
    PushPlan

    Raises
    ------
    SteeringError
        The first sample outside the machine's limits, naming the limit (``limit`` is one of
        ``shield_ik_core.kinematics.LIMITS``), the ring and the chainage; or a start already
        beyond ``push_end_x_m`` by more than a ring width.
    """
    w = curve.settings.ring_width_m
    if push_end_x_m is None:
        push_end_x_m = float(machine.retracted_position()[0]) + w + BUILD_CLEARANCE_M
    x_end = float(push_end_x_m)
    base = curve.samples
    grid = base.chainage
    origin0 = curve.alignment.origin
    if ring_pose is None:
        o = base.position[0] - base.rotation[0][:, 0] * (x_end - w)
        r = base.rotation[0].copy()
    else:
        o, r = _as_pose(ring_pose, 'ring_pose')
        o = o - origin0
    nxt = _transforms(ring_transforms)
    origins, rotations, builds = [o], [r], []
    first = 0                               # first grid sample of the current push
    axis = base.rotation[:, :, 0]
    # A push covers one ring width of chainage give or take the curve's obliquity: look a few
    # ring widths ahead of its first sample only.
    per_ring = max(int(math.ceil(w / (grid[1] - grid[0]))) if len(grid) > 1 else 1, 1)
    while len(builds) <= len(grid):         # a forward curve builds at most one ring a sample
        k = len(builds)
        o, r = origins[-1], rotations[-1]
        x = (base.position[first:first + 3 * per_ring + 2] - o) @ r[:, 0]
        if k == 0 and x[0] > x_end + 1e-9:
            raise SteeringError(
                'push_end_x_m', f'push_end_x_m = {x_end:g}: the shield is already at x '
                f'{x[0]:.3f} m in the current ring, beyond the end of a push', ring=0,
                chainage=float(grid[0]))
        past = np.flatnonzero(x >= x_end)
        if past.size == 0:
            if first + len(x) < len(grid):
                raise SteeringError(
                    'push_end_x_m', f'push_end_x_m = {x_end:g}: the shield advances less than '
                    f'a ring width along ring {k}\'s axis over three ring widths of chainage',
                    ring=k, chainage=float(grid[first]))
            break
        j = first + int(past[0])
        if j == first:                      # due right at the start (x = push_end_x_m)
            c_build, a = float(grid[j]), 0.0
            d = axis[j]
        else:
            # x along [c_{j-1}, c_j] as a cubic Hermite (x and dx/dc at both ends), solved
            # for x = x_end by Newton steps from the chord.
            i = j - first
            c0, step = float(grid[j - 1]), float(grid[j] - grid[j - 1])
            x0, x1 = float(x[i - 1]), float(x[i])
            m0, m1 = ((base.velocity[[j - 1, j]] @ r[:, 0]) / base.chainage_rate[[j - 1, j]]
                      * step).tolist()
            t = (x_end - x0) / (x1 - x0)
            for _ in range(6):
                t2, t3 = t * t, t * t * t
                val = ((2 * t3 - 3 * t2 + 1) * x0 + (t3 - 2 * t2 + t) * m0
                       + (-2 * t3 + 3 * t2) * x1 + (t3 - t2) * m1)
                der = ((6 * t2 - 6 * t) * x0 + (3 * t2 - 4 * t + 1) * m0
                       + (-6 * t2 + 6 * t) * x1 + (3 * t2 - 2 * t) * m1)
                t = min(max(t - (val - x_end) / der, 0.0), 1.0)
            c_build = float(c0 + t * step)
            d = (1.0 - t) * axis[j - 1] + t * axis[j]
        builds.append(c_build)
        if nxt is None:
            # Following ring: against ring k's face, its axis aimed at the point of B's path
            # one aim length ahead of that face (module docstring).
            step_o = np.array([w, 0.0, 0.0])
            face = o + r @ step_o
            aim = _path_point(base.position[:j + 1], axis[0], face, r[:, 0],
                              FOLLOW_AIM_RINGS * w, 3 * per_ring + 2)
            step_r = _least_rotation(r.T @ (aim - face))
        else:
            step_o, step_r = _as_pose(nxt(k), f'ring_transforms[{k}]')
        origins.append(o + r @ step_o)
        rotations.append(r @ step_r)
        first = j
    builds = np.array(builds)
    # The grid plus each build point twice: the end of push k and the start of push k + 1.
    count = len(builds)
    chain = np.concatenate([grid, builds, builds])
    ring = np.concatenate([np.searchsorted(builds, grid, side='right'), np.arange(count),
                           np.arange(1, count + 1)])
    order = np.lexsort((ring, chain))
    chain, ring = chain[order], ring[order]
    samples = _merge(base, curve.sample(builds) if count else None, order, count)
    origins, rotations = np.array(origins), np.array(rotations)
    rel = _relative(samples, origins[ring], rotations[ring])
    sol = solve(machine, rel['position'], rel['rotation'], velocity=rel['velocity'],
                angular_velocity=rel['angular_velocity'], acceleration=rel['acceleration'],
                angular_acceleration=rel['angular_acceleration'])
    bad = np.flatnonzero(~np.asarray(sol.feasible))
    if bad.size:
        first_bad = int(bad[0])
        v = [x for x in sol.violations if x.sample == first_bad][0]
        k = int(ring[first_bad])
        raise SteeringError(
            v.limit, f'{v.limit}: the push from ring {k} (0 = the current ring) at chainage '
            f'{chain[first_bad]:.3f}: {str(v).replace(f" at sample {first_bad}", "")}',
            ring=k, chainage=float(chain[first_bad]))
    return PushPlan(curve, samples, ring, origins, rotations, builds, x_end, sol)
