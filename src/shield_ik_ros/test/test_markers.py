"""The machine picture on machine_markers: its content, from plain objects (no DDS)."""

import numpy as np
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from controller_rig import Rig
from logic_harness import feasible_position, MACHINE, N
from shield_ik_ros.markers import CIRCLE_POINTS, gap_colour, machine_markers, STATE_COLOURS

STAMP = Time(sec=1_700_000_000, nanosec=5)


def _rig_in_build():
    rig = Rig(require_feedback=False)
    p = feasible_position(1.75)
    rig.c.decider.start(rig.c.decider.held if rig.c.decider.held is not None else
                        np.full(N, 1.75))
    for _ in range(5):
        rig.pose(p)
        rig.tick()
    return rig


def _by_ns(array):
    return {m.ns: m for m in array.markers}


def test_markers_show_rings_shield_cylinders_by_state_and_gaps():
    rig = _rig_in_build()
    msg = machine_markers(rig.c.picture(), 'ring', STAMP)
    ns = _by_ns(msg)
    assert set(ns) == {'rings', 'shield', 'cylinders', 'tail_gap', 'label'}
    assert all(m.header.frame_id == 'ring' and m.header.stamp == STAMP for m in msg.markers)
    cyl = ns['cylinders']
    assert cyl.type == Marker.LINE_LIST and len(cyl.points) == 2 * N
    # Shoes at the ring points, hinges at P + R B_i.
    np.testing.assert_allclose([cyl.points[0].x, cyl.points[0].y, cyl.points[0].z],
                               MACHINE.ring_points[0])
    assert {tuple(round(c, 3) for c in (k.r, k.g, k.b)) for k in cyl.colors} == {
        tuple(round(c, 3) for c in STATE_COLOURS['engaged'][:3])}
    ring = ns['rings']
    assert ring.type == Marker.LINE_STRIP and len(ring.points) == CIRCLE_POINTS + 1
    radius = np.hypot(ring.points[5].y, ring.points[5].z)
    assert abs(radius - 0.5 * rig.c.build_config.ring.outer_diameter_m) < 1e-12
    assert len(ns['tail_gap'].points) == N == len(ns['tail_gap'].colors)
    assert 'ring 1: pushing' in ns['label'].text
    # During a build: the released segment in the retracting colour, the new ring's face drawn.
    assert rig.c.ring_command('start', rig.now_ns)[0]
    assert rig.c.ring_command('release_next', rig.now_ns)[0]
    rig.tick()
    msg = machine_markers(rig.c.picture(), 'ring', STAMP)
    ns = _by_ns(msg)
    first = rig.c.build_config.settings.segments[0][0] - 1
    colour = ns['cylinders'].colors[2 * first]
    assert (colour.r, colour.g, colour.b) == tuple(np.float32(STATE_COLOURS['retracting'][:3]))
    faces = [m for m in msg.markers if m.ns == 'rings']
    assert len(faces) == 2
    front = np.mean([p.x for p in faces[-1].points[:-1]])      # (the last closes the circle)
    assert abs(front - rig.c.build_config.ring.width_m) < 1e-9


def test_gap_colours():
    assert gap_colour(0.01, 0.02)[:3] == (1.0, 0.0, 0.0)
    assert gap_colour(0.03, 0.02)[:3] == (1.0, 0.8, 0.0)
    assert gap_colour(0.05, 0.02)[:3] == (0.0, 0.8, 0.0)
    assert gap_colour(None, 0.02)[:3] == (0.5, 0.5, 0.5)
