"""The simulated drive's world without ROS: the shield's true pose, the ground, the guidance.

``fake_tunnel`` (fake_tunnel.py) turns fake_hydraulics' strokes into what a guidance system
would measure; this module holds the model (docs/demo.md, "The drive"):

- **Rings** sit where the ring geometry puts them (docs/rings.md): ring 1 at its surveyed pose
  in ``tunnel``, each next one from ``ring_transforms``.
- **The shield relative to the current ring.** Its advance, pitch and yaw are what the strokes
  say (forward kinematics, :func:`shield_ik_core.forward`, fitted to every stroke while all of
  them bear on one ring; during a ring build, when some do not, the shield stands still). Its
  lateral and vertical offset and its roll, which the strokes hardly observe, are the world's
  own state: the shield moves along its own axis, so each advance dx moves B by
  dx * (the axis's lateral and vertical slope in the ring), **plus the ground's drift**.
- **The ground** pushes the shield sideways as it advances: in ring k, a drift of
  ``(g_h, g_v)`` mm per metre advanced (horizontal positive to the right, vertical positive up,
  as the deviations), drawn per ring as ``bias + N(0, sigma)`` from a seeded generator.
- **The guidance** measures B's pose in ``tunnel`` with noise: position N(0, sigma) per axis,
  the attitude by a small rotation with N(0, sigma) per axis of the shield frame.

Everything is in float64 with survey-size coordinates; rotations are proper matrices.
No rclpy.
"""

from dataclasses import dataclass

import numpy as np
from shield_ik_core import (forward, ForwardKinematicsError, matrix_from_quaternion,
                            strokes as stroke_equation)
from shield_ik_core import tail_gaps

__all__ = ['Ground', 'GuidanceNoise', 'TunnelWorld', 'small_rotation']


def small_rotation(v):
    """The rotation matrix of rotation vector ``v`` (rad), by Rodrigues' formula."""
    v = np.asarray(v, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle == 0.0:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


@dataclass(frozen=True)
class Ground:
    """The ground's sideways drift of the shield, per ring (mm per metre advanced).

    Parameters
    ----------
    bias_h_mm_per_m, bias_v_mm_per_m : float
        Mean drift, horizontal (positive right) and vertical (positive up): a heavy shield in
        soft ground sinks (negative vertical bias).
    sigma_mm_per_m : float
        Standard deviation of each ring's drift about the bias (>= 0).
    seed : int
        Of the generator: the same seed gives the same ground.
    """

    bias_h_mm_per_m: float = 0.5
    bias_v_mm_per_m: float = -1.0
    sigma_mm_per_m: float = 1.0
    seed: int = 1

    def __post_init__(self):
        for name in ('bias_h_mm_per_m', 'bias_v_mm_per_m', 'sigma_mm_per_m'):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f'{name} = {value!r}: expected a finite number')
        if self.sigma_mm_per_m < 0.0:
            raise ValueError(f'sigma_mm_per_m = {self.sigma_mm_per_m!r}: expected >= 0')

    def drifts(self, rings):
        """``(rings, 2)`` drifts (h, v) in mm/m of rings 0..rings-1 (the first ring first)."""
        rng = np.random.default_rng(self.seed)
        bias = np.array([self.bias_h_mm_per_m, self.bias_v_mm_per_m])
        return bias + self.sigma_mm_per_m * rng.standard_normal((int(rings), 2))


@dataclass(frozen=True)
class GuidanceNoise:
    """The guidance system's measurement noise (standard deviations; 0 = exact)."""

    position_m: float = 0.001
    attitude_rad: float = 2e-4
    seed: int = 2

    def __post_init__(self):
        for name in ('position_m', 'attitude_rad'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} = {value!r}: expected a finite number >= 0')


class TunnelWorld:
    """The shield's true pose along a drive, from strokes, ring changes and the ground.

    Parameters
    ----------
    machine : Machine
        The shield (layout and tail clearance: :func:`shield_ik_core.tail_gaps`).
    first_ring : tuple
        ``(origin (3,), rotation (3, 3))`` of ring ``first_ring_number``'s frame in tunnel.
    position, rotation : array-like
        The shield {B} in the first ring at the start (P (3,), R (3, 3)).
    ground : Ground
    noise : GuidanceNoise
    first_ring_number : int
    bearing_tolerance_m : float
        The strokes fit one pose on one ring within this (largest residual): otherwise some
        cylinder does not bear (a ring build) and the shield stands still. Small: a segment's
        cylinders starting to retract would tilt a looser fit (2 mm on seven cylinders of the
        invert: 0.2 mrad). The node's moves from rest run straight in stroke space, off any
        rigid pose on the way: the shield then stands still until the strokes fit again, and
        moves on to the fit.
    max_step_m : float
        A fit this far behind the last pose is not a move (the shield does not back into its
        ring) but every shoe on the next ring before its change of reference arrived: the
        shield stands still.
    max_rings : int
        Rings whose drift is drawn in advance (the ground of one seed is the same whatever
        the run's length).
    """

    def __init__(self, machine, first_ring, position, rotation, ground=Ground(),
                 noise=GuidanceNoise(), first_ring_number=1, bearing_tolerance_m=0.002,
                 max_step_m=0.05, max_rings=10000):
        self.machine = machine
        self.ground = ground
        self.noise = noise
        self.tolerance = float(bearing_tolerance_m)
        self.max_step = float(max_step_m)
        self.first_ring = int(first_ring_number)
        self.ring = self.first_ring
        origin, turn = first_ring
        self.ring_origin = np.asarray(origin, dtype=float).copy()
        self.ring_rotation = np.asarray(turn, dtype=float).copy()
        self.position = np.asarray(position, dtype=float).copy()
        self.rotation = np.asarray(rotation, dtype=float).copy()
        self._drifts = ground.drifts(max_rings)
        self._rng = np.random.default_rng(noise.seed)
        self.bearing = True            # every cylinder bore on the current ring at the last update
        self.advanced_m = 0.0          # in the current ring

    # ------------------------------------------------------------------ inputs
    @property
    def drift(self):
        """The current ring's ground drift (h, v), mm per metre advanced."""
        return self._drifts[(self.ring - self.first_ring) % len(self._drifts)]

    def on_strokes(self, measured):
        """Measured strokes (m, the layout's order): the shield moves if they all bear.

        Returns
        -------
        bool
            True if the pose was updated (every cylinder bears on the current ring, and the
            pose they give is not ``max_step_m`` or more behind the last).
        """
        measured = np.asarray(measured, dtype=float)
        try:
            fit = forward(self.machine, measured, prior_position=self.position,
                          prior_orientation=self.rotation)
        except ForwardKinematicsError:
            # A stroke outside the range (a released cylinder overshooting while the
            # hydraulics ride through a stall): no pose of a shield on its ring.
            self.bearing = False
            return False
        # Every cylinder against the fitted pose (not the fit's own residuals, which leave out
        # a cylinder its fault test isolated).
        residual = measured - stroke_equation(self.machine, fit.position, fit.rotation)
        dx = float(fit.position[0] - self.position[0])
        self.bearing = bool(np.max(np.abs(residual)) <= self.tolerance) \
            and dx >= -self.max_step
        if not self.bearing:
            return False
        axis = self.rotation[:, 0]
        g_h, g_v = self.drift * 1e-3
        # Along the shield's own axis, and the ground's drift (right is -y in the ring).
        lateral = self.position[1:] + dx * (axis[1:] / axis[0] + np.array([-g_h, g_v]))
        self.position = np.array([fit.position[0], *lateral])
        self.rotation = fit.rotation
        self.advanced_m += dx
        return True

    def on_ring_transform(self, origin, quaternion):
        """The change of reference to the next ring: its frame in the current ring's."""
        o = np.asarray(origin, dtype=float)
        r = matrix_from_quaternion(np.asarray(quaternion, dtype=float))
        # P' = R_r^T (P - o), R' = R_r^T R (docs/rings.md); the ring's pose in tunnel composes.
        self.position = r.T @ (self.position - o)
        self.rotation = r.T @ self.rotation
        self.ring_origin = self.ring_origin + self.ring_rotation @ o
        self.ring_rotation = self.ring_rotation @ r
        self.ring += 1
        self.advanced_m = 0.0

    # ------------------------------------------------------------------ outputs
    def true_pose(self):
        """B's pose in tunnel, ``(position (3,), rotation (3, 3))``."""
        return (self.ring_origin + self.ring_rotation @ self.position,
                self.ring_rotation @ self.rotation)

    def guidance_fix(self):
        """A measurement of :meth:`true_pose` with the guidance noise."""
        p, r = self.true_pose()
        p = p + self.noise.position_m * self._rng.standard_normal(3)
        r = r @ small_rotation(self.noise.attitude_rad * self._rng.standard_normal(3))
        return p, r

    def tail_gaps(self):
        """The true tail gaps Delta r_i (m) against the current ring."""
        return tail_gaps(self.machine, self.position, self.rotation)
