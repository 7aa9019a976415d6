"""The machine picture on ``machine_markers``: rings, shield and cylinders for RViz or Foxglove.

One visualization_msgs/MarkerArray of a :class:`~.ring_build.MachinePicture`, in the current
ring's frame: the faces of the last rings (their spacing and tilt show width and taper; the new
ring's face during a build), the shield's outline at its pose, each cylinder as a line from
its shoe to its hinge coloured by its state, and a dot at each cylinder's clock angle on the
tail coloured by its tail gap. Namespaces and colours: docs/ring_build.md.
"""

import numpy as np
from std_msgs.msg import ColorRGBA
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

__all__ = ['machine_markers', 'STATE_COLOURS', 'gap_colour', 'CIRCLE_POINTS']

#: Points per drawn circle (closed: the first repeated at the end).
CIRCLE_POINTS = 72
#: RGBA of each cylinder state.
STATE_COLOURS = {
    'engaged': (0.20, 0.40, 1.00, 1.0),      # blue: bears on the current ring
    'retracting': (1.00, 0.55, 0.00, 1.0),   # orange
    'retracted': (1.00, 0.90, 0.00, 1.0),    # yellow: waiting for its segment
    'seating': (0.00, 0.85, 0.85, 1.0),      # cyan
    'seated': (0.10, 0.80, 0.20, 1.0),       # green: bears on the new ring
}
_RING = (0.6, 0.6, 0.6, 0.8)
_NEW_RING = (0.1, 0.8, 0.2, 0.9)
_SHIELD = (0.9, 0.9, 0.9, 0.6)


def gap_colour(gap, limit):
    """Green with room (above 2 x the limit), yellow near it, red below it; grey if unknown."""
    if gap is None or not np.isfinite(gap):
        return (0.5, 0.5, 0.5, 1.0)
    limit = limit or 0.0
    if gap < limit:
        return (1.0, 0.0, 0.0, 1.0)
    if gap < 2.0 * limit:
        return (1.0, 0.8, 0.0, 1.0)
    return (0.0, 0.8, 0.0, 1.0)


def _colour(rgba):
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _points(array):
    return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in array]


def _circle(radius, rotation=None, origin=None, x=0.0):
    """A closed circle of ``radius`` in the plane x of a frame (rotation, origin) -> (k, 3)."""
    t = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS + 1)
    pts = np.stack([np.full_like(t, x), radius * np.sin(t), radius * np.cos(t)], axis=1)
    if rotation is not None:
        pts = pts @ np.asarray(rotation).T + np.asarray(origin)
    return pts


def _marker(frame_id, stamp, ns, ident, kind, scale, rgba=None):
    m = Marker()
    m.header.frame_id, m.header.stamp = frame_id, stamp
    m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = float(scale)
    if rgba is not None:
        m.color = _colour(rgba)
    return m


def machine_markers(picture, frame_id, stamp):
    """The MarkerArray of a :class:`~.ring_build.MachinePicture` in ``frame_id`` at ``stamp``.

    Namespaces: 'rings' (one LINE_STRIP per ring face), 'shield' (LINE_LIST outline),
    'cylinders' (LINE_LIST, per-vertex colours by state), 'tail_gap' (SPHERE_LIST at the
    ring's outer surface, by gap), 'label' (TEXT_VIEW_FACING: ring number and phase).
    """
    p = picture
    m = p.machine
    out = MarkerArray()
    newest = max((face[0] for face in p.faces), default=None)
    for k, (number, rotation, origin, diameter) in enumerate(p.faces):
        rgba = _NEW_RING if (p.phase != 'pushing' and number == newest) else _RING
        ring = _marker(frame_id, stamp, 'rings', k, Marker.LINE_STRIP, 0.02, rgba)
        ring.points = _points(_circle(0.5 * diameter, rotation, origin))
        out.markers.append(ring)
    ring_points = np.asarray(m.ring_points)
    if p.pose is not None and m.tail_clearance is not None:
        position, rotation = (np.asarray(x, dtype=float) for x in p.pose)
        shield = _marker(frame_id, stamp, 'shield', 0, Marker.LINE_LIST, 0.02, _SHIELD)
        clearance = m.tail_clearance
        radius = 0.5 * clearance.shield_diameter_m
        front, tail = clearance.front_length_m or 0.0, -clearance.tail_length_m
        ends = [_circle(radius, rotation, position, x) for x in (front, tail)]
        segments = []
        for circle in ends:                       # each circle as segments
            segments += [circle[j] for i in range(CIRCLE_POINTS) for j in (i, i + 1)]
        for q in range(0, CIRCLE_POINTS, CIRCLE_POINTS // 8):   # eight lines along the skin
            segments += [ends[0][q], ends[1][q]]
        shield.points = _points(segments)
        out.markers.append(shield)
        hinges = position + np.asarray(m.shield_points) @ rotation.T
        cylinders = _marker(frame_id, stamp, 'cylinders', 0, Marker.LINE_LIST, 0.06)
        cylinders.points = _points([x for pair in zip(ring_points, hinges) for x in pair])
        cylinders.colors = [_colour(STATE_COLOURS[s]) for s in p.states for _ in (0, 1)]
        out.markers.append(cylinders)
    dots = _marker(frame_id, stamp, 'tail_gap', 0, Marker.SPHERE_LIST, 0.12)
    beta = np.radians(m.clock_angles_deg)
    r = 0.5 * p.faces[-1][3] if p.faces else float(np.max(np.hypot(ring_points[:, 1],
                                                                    ring_points[:, 2])))
    dots.points = _points(np.stack([np.zeros_like(beta), r * np.sin(beta), r * np.cos(beta)],
                                   axis=1))
    gaps = p.tail_gaps if p.tail_gaps is not None else [None] * len(beta)
    dots.colors = [_colour(gap_colour(g, p.min_tail_gap_m)) for g in gaps]
    out.markers.append(dots)
    label = _marker(frame_id, stamp, 'label', 0, Marker.TEXT_VIEW_FACING, 0.3, (1, 1, 1, 1))
    label.pose.position.z = float(r) + 0.6
    smallest = p.smallest_gap()
    label.text = f'ring {p.number}: {p.phase}' + (
        '' if smallest is None else f', min tail gap {smallest[0] * 1e3:.0f} mm '
        f'(cylinder {smallest[1]})')
    out.markers.append(label)
    return out
