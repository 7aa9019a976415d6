"""MuJoCo check of the ring geometry: contact strokes on a tapered ring, and tail gaps.

An independent model of what :mod:`shield_ik_core.rings` and the tail gap compute, built from
the physical description, with MuJoCo placing every body and measuring every distance:

* the world is ring k's frame {A_k}; the next ring k+1 is a body whose orientation is made from
  three points of its front face (widest side w + t/2 ahead, narrowest w - t/2, a quarter turn
  away w, at the outer diameter; MuJoCo turns the axis-angle into its quaternion), with a
  cylinder geom for the ring, a plane geom for its front face and a site at every layout ring
  point A_i;
* the shield is a body at the pose (P, R), with a site at every shield point B_i, a site at the
  tail end (``tail_length`` behind B along its axis) and its skin as a cylinder geom of the
  inner radius about its axis, long enough that its caps are metres from every ring point;
* the ring surface points (the ring's outer circle at each cylinder's clock angle, at the ring
  face x = 0 and at the x of the tail-end site that MuJoCo computed) are small sphere geoms.

Measured, per pose:

(a) contact strokes: the distance MuJoCo gives between each B_i site and its A_i site on the new
    ring, minus the closed length; and, at the core's contact stroke, the signed distance (MuJoCo
    ``mj_geomDistance``) of the shoe from the new ring's face, the shoe taken on the line from
    B_i toward its A_i site at the closed length plus that stroke;
(b) tail gaps: the penetration depth MuJoCo reports between each surface sphere and the skin
    cylinder, less the sphere's radius, the smaller of the face and tail-end stations.

Run as a script for a table over a few poses and rings; ``test/test_ring_vp.py`` runs it.
"""

from dataclasses import dataclass
import math

import numpy as np

try:
    import mujoco
except ImportError:  # pragma: no cover - the test skips with this reason
    mujoco = None

from shield_ik_core import contact_strokes, Ring, tail_gaps

__all__ = ['RingCheck', 'build_ring_mjcf', 'check_pose', 'face_axis_angle', 'main']

#: Radius of the sphere geoms standing for points (m); subtracted from MuJoCo's distances.
POINT_RADIUS_M = 1e-3
#: How far the skin cylinder reaches beyond the shield at both ends (m): its caps stay far
#: from the ring surface points, so the nearest surface is the skin itself.
SKIN_MARGIN_M = 3.0


def _clock(beta_rad):
    return np.array([0.0, math.sin(beta_rad), math.cos(beta_rad)])


def face_axis_angle(ring):
    """Axis and angle (rad) that turn ring k's axis x onto the next ring's face normal.

    The normal comes from three face points at the ring's outer diameter: the widest side
    ``w + t/2`` ahead, the narrowest ``w - t/2``, and a quarter turn from both, ``w``.
    """
    rho = ring.outer_diameter_m / 2
    beta = math.radians(ring.widest_angle_deg)
    widest = np.array([ring.width_m + ring.taper_m / 2, 0, 0]) + rho * _clock(beta)
    narrowest = np.array([ring.width_m - ring.taper_m / 2, 0, 0]) - rho * _clock(beta)
    side = np.array([ring.width_m, 0, 0]) + rho * _clock(beta + math.pi / 2)
    normal = np.cross(side - narrowest, widest - narrowest)
    normal *= np.sign(normal[0]) / np.linalg.norm(normal)
    axis = np.cross([1.0, 0.0, 0.0], normal)
    size = np.linalg.norm(axis)
    if size < 1e-15:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return axis / size, math.atan2(size, normal[0])


def _fmt(values):
    return ' '.join(f'{float(v):.17g}' for v in np.ravel(values))


def build_ring_mjcf(machine, ring, position, rotation, tail_x=0.0, probes=None):
    """MJCF of the next ring, the shield at (P, R) and the ring surface points.

    ``tail_x`` is the x of the tail station, ``probes`` (n, 3) the shoe probes' centres (m):
    world-body geoms are placed once, when MuJoCo compiles the model, so the check builds the
    model twice, first to measure where they go.
    """
    tail = machine.tail_clearance
    axis, angle = face_axis_angle(ring)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, float).ravel())
    names = [c[len('cylinder_'):] for c in machine.cylinder_names]
    rho = tail.ring_outer_radius_m
    lines = [
        '<mujoco model="ring_check">',
        '  <compiler angle="radian"/>',
        '  <option><flag contact="disable" gravity="disable"/></option>',
        '  <default><geom contype="0" conaffinity="0"/></default>',
        '  <worldbody>',
        f'    <body name="next_ring" pos="{ring.width_m:.17g} 0 0" '
        f'axisangle="{_fmt(axis)} {angle:.17g}">',
        f'      <geom name="next_ring" type="cylinder" fromto="{-ring.width_m:.17g} 0 0 0 0 0" '
        f'size="{rho:.17g}"/>',
        # Its front face as a plane (normal forward) for the shoes' signed distances.
        f'      <geom name="next_face" type="plane" zaxis="1 0 0" size="{rho:.17g} '
        f'{rho:.17g} 0.1"/>',
    ]
    lines += [f'      <site name="shoe_{k}" pos="{_fmt(a)}"/>'
              for k, a in zip(names, machine.ring_points)]
    length = tail.tail_length_m
    lines += [
        '    </body>',
        f'    <body name="shield" pos="{_fmt(position)}" quat="{_fmt(quat)}">',
        f'      <geom name="skin" type="cylinder" fromto="{-(length + SKIN_MARGIN_M):.17g} 0 0 '
        f'{SKIN_MARGIN_M:.17g} 0 0" size="{tail.shield_inner_radius_m:.17g}"/>',
        f'      <site name="tail_end" pos="{-length:.17g} 0 0"/>',
    ]
    lines += [f'      <site name="hinge_{k}" pos="{_fmt(b)}"/>'
              for k, b in zip(names, machine.shield_points)]
    lines.append('    </body>')
    beta = np.radians(machine.clock_angles_deg)
    for station, x in (('face', 0.0), ('tail', tail_x)):
        for k, b in zip(names, beta):
            lines.append(f'    <geom name="{station}_{k}" type="sphere" '
                         f'pos="{x:.17g} {rho * math.sin(b):.17g} {rho * math.cos(b):.17g}" '
                         f'size="{POINT_RADIUS_M:g}"/>')
    probes = np.zeros((len(names), 3)) if probes is None else probes
    lines += [f'    <geom name="probe_{k}" type="sphere" pos="{_fmt(p)}" '
              f'size="{POINT_RADIUS_M:g}"/>' for k, p in zip(names, probes)]
    lines += ['  </worldbody>', '</mujoco>']
    return '\n'.join(lines) + '\n'


@dataclass(frozen=True)
class RingCheck:
    """MuJoCo against the core at one pose and ring (all in m, arrays of shape (n,)).

    Attributes
    ----------
    contact_sim, contact_core : ndarray
        Contact strokes: MuJoCo's hinge-to-shoe site distance minus the closed length, and
        :func:`shield_ik_core.contact_strokes`.
    shoe_face_distance : ndarray
        Signed distance (MuJoCo) from the new ring's face of the shoe at the core's contact
        stroke (0: on the face; negative: inside the ring).
    gaps_sim, gaps_core : ndarray
        Tail gaps: from MuJoCo's skin-to-point distances, and :func:`shield_ik_core.tail_gaps`.
    face_gaps_sim, tail_gaps_sim : ndarray
        MuJoCo's gaps at each station (ring face, tail end); ``gaps_sim`` is the smaller.
    tail_x : float
        x of the tail station, from MuJoCo's tail-end site (m).
    """

    contact_sim: np.ndarray
    contact_core: np.ndarray
    shoe_face_distance: np.ndarray
    gaps_sim: np.ndarray
    gaps_core: np.ndarray
    face_gaps_sim: np.ndarray
    tail_gaps_sim: np.ndarray
    tail_x: float

    @property
    def contact_error_m(self):
        """Largest |MuJoCo - core| contact stroke (m)."""
        return float(np.max(np.abs(self.contact_sim - self.contact_core)))

    @property
    def face_error_m(self):
        """Largest |distance of a shoe from the face| at the core's contact stroke (m)."""
        return float(np.max(np.abs(self.shoe_face_distance)))

    @property
    def gap_error_m(self):
        """Largest |MuJoCo - core| tail gap (m)."""
        return float(np.max(np.abs(self.gaps_sim - self.gaps_core)))


def _distance(model, data, geom1, geom2):
    return mujoco.mj_geomDistance(model, data, geom1, geom2, 10.0, None)


def check_pose(machine, ring, position, rotation, *, sim_machine=None, sim_ring=None):
    """Build the model at one pose and compare contact strokes and tail gaps with the core.

    Parameters
    ----------
    machine : Machine
        A layout machine with tail clearance data.
    ring : Ring
        The next ring.
    position : array-like, shape (3,)
        P in ring k's frame (m).
    rotation : array-like, shape (3, 3)
        ``ringk_R_shield``.
    sim_machine, sim_ring : Machine, Ring, optional
        Build the MuJoCo model of these instead (to show that a wrong model disagrees).

    Returns
    -------
    RingCheck
    """
    if mujoco is None:
        raise RuntimeError('the ring check needs the mujoco package '
                           '(pip install -r requirements/dev.txt)')
    position, rotation = np.asarray(position, float), np.asarray(rotation, float)
    core_machine, core_ring = machine, ring
    machine, ring = sim_machine or machine, sim_ring or ring
    model = mujoco.MjModel.from_xml_string(build_ring_mjcf(machine, ring, position, rotation))
    data = mujoco.MjData(model)
    names = [c[len('cylinder_'):] for c in machine.cylinder_names]
    mujoco.mj_kinematics(model, data)
    # The tail station (the x of the tail-end site) and the shoes, as MuJoCo places them.
    tail_x = float(data.site('tail_end').xpos[0])
    contact_core = contact_strokes(core_machine, core_ring, position, rotation)
    hinges = np.array([data.site(f'hinge_{k}').xpos for k in names])
    shoes = np.array([data.site(f'shoe_{k}').xpos for k in names])
    reach = np.linalg.norm(shoes - hinges, axis=1)
    direction = (shoes - hinges) / reach[:, None]
    probes = hinges + (machine.closed_lengths + contact_core)[:, None] * direction
    model = mujoco.MjModel.from_xml_string(build_ring_mjcf(machine, ring, position, rotation,
                                                           tail_x, probes))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    ring_geom, skin = model.geom('next_face').id, model.geom('skin').id
    face = np.array([_distance(model, data, ring_geom, model.geom(f'probe_{k}').id)
                     + POINT_RADIUS_M for k in names])
    # A point inside the skin cylinder: MuJoCo's distance is minus (depth + sphere radius).
    face_gaps, tail_station = np.array([
        [-_distance(model, data, skin, model.geom(f'{s}_{k}').id) - POINT_RADIUS_M
         for k in names] for s in ('face', 'tail')])
    return RingCheck(reach - machine.closed_lengths, contact_core, face,
                     np.minimum(face_gaps, tail_station),
                     tail_gaps(core_machine, position, rotation),
                     face_gaps, tail_station, tail_x)


def _rotation(roll, pitch, yaw):
    from shield_ik_core import matrix_from_euler_zyx
    return matrix_from_euler_zyx(roll, pitch, yaw)


#: Poses of the check: (advance beyond retracted (m), y, z (m), roll, pitch, yaw (rad)).
POSES = ((1.8, 0.0, 0.0, 0.0, 0.0, 0.0),
         (1.7, 0.012, -0.008, 0.001, -0.003, 0.002),
         (2.0, -0.02, 0.015, -0.002, 0.004, -0.005),
         (1.6, 0.0, 0.03, 0.0, -0.008, 0.0))
#: Rings of the check: the default, a tapered one widest at 90 deg, a steep taper, parallel.
RINGS = (Ring(1.5, 0.04, 0.0, 6.3), Ring(1.5, 0.04, 90.0, 6.3), Ring(1.2, 0.3, 217.0, 6.3),
         Ring(1.5, 0.0, 0.0, 6.3))


def run(machine=None):
    """Every pose of :data:`POSES` with every ring of :data:`RINGS`: a list of
    ``(ring, pose, RingCheck)``."""
    from shield_ik_core import default_machine
    machine = machine or default_machine()
    start = machine.retracted_position()
    out = []
    for ring in RINGS:
        for pose in POSES:
            position = start + [pose[0], pose[1], pose[2]]
            out.append((ring, pose, check_pose(machine, ring, position, _rotation(*pose[3:]))))
    return out


def main(argv=None):
    """Print the agreement table (markdown)."""
    del argv
    rows = ['| ring (w, t, widest deg) | pose (dx, y, z m; roll, pitch, yaw mrad) | contact '
            'stroke MuJoCo - core | shoe off the face | tail gap MuJoCo - core | smallest gap |',
            '|---|---|---|---|---|---|']
    worst = [0.0, 0.0, 0.0]
    for ring, pose, check in run():
        worst = [max(worst[0], check.contact_error_m), max(worst[1], check.face_error_m),
                 max(worst[2], check.gap_error_m)]
        rows.append(f'| {ring.width_m:g}, {ring.taper_m:g}, {ring.widest_angle_deg:g} | '
                    f'{pose[0]:g}, {pose[1]:g}, {pose[2]:g}; '
                    + ', '.join(f'{1e3 * a:g}' for a in pose[3:])
                    + f' | {check.contact_error_m:.1e} m | {check.face_error_m:.1e} m | '
                    f'{check.gap_error_m:.1e} m | {1e3 * check.gaps_core.min():.2f} mm |')
    print('\n'.join(rows))
    print(f'largest: contact strokes {worst[0]:.1e} m, shoe off the face {worst[1]:.1e} m, '
          f'tail gaps {worst[2]:.1e} m')


if __name__ == '__main__':
    main()
