"""The simulated drive's world (shield_ik_ros.tunnel_world) against direct geometry.

Strokes come from the core's stroke equation at chosen poses; the world must recover the
advance and attitude from them, move B laterally along the shield's own axis plus the ground's
drift, stand still while a cylinder does not bear, and keep the tunnel pose continuous across a
change of reference.
"""

import numpy as np
import pytest
from shield_ik_core import default_machine, quaternion_from_matrix, strokes
from shield_ik_core.rings import Ring

from shield_ik_ros.tunnel_world import Ground, GuidanceNoise, small_rotation, TunnelWorld

MACHINE = default_machine()
START = MACHINE.retracted_position() + [0.1, 0.0, 0.0]
FIRST = (np.array([512000.0, 5401000.0, 500.0]), small_rotation([0.0, 0.0, 0.4]))
CALM = Ground(0.0, 0.0, 0.0)
EXACT = GuidanceNoise(0.0, 0.0)


def yaw(angle):
    return small_rotation([0.0, 0.0, angle])


def world(ground=CALM, noise=EXACT, rotation=np.eye(3)):
    return TunnelWorld(MACHINE, FIRST, START, rotation, ground, noise)


def push(w, dx, steps=50):
    """Advance B by dx along the ring's x with the world's own lateral offset and attitude."""
    x0 = w.position[0]
    for k in range(1, steps + 1):
        p = np.array([x0 + dx * k / steps, *w.position[1:]])
        assert w.on_strokes(strokes(MACHINE, p, quaternion_from_matrix(w.rotation)))


def test_a_straight_push_follows_the_strokes_and_stays_centred():
    w = world()
    push(w, 1.0)
    np.testing.assert_allclose(w.position, START + [1.0, 0.0, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(w.rotation, np.eye(3), rtol=0, atol=1e-9)
    assert w.advanced_m == pytest.approx(1.0, abs=1e-9)


def test_a_yawed_shield_moves_along_its_axis():
    angle = 0.004                         # 4 mrad to the left
    w = world(rotation=yaw(angle))
    push(w, 1.0, steps=200)
    # B moved along its axis: y grew by tan(angle) per metre of x.
    assert w.position[1] == pytest.approx(np.tan(angle) * 1.0, rel=1e-6)
    assert w.position[2] == pytest.approx(0.0, abs=1e-12)


def test_the_ground_drifts_the_shield_right_and_down():
    ground = Ground(bias_h_mm_per_m=2.0, bias_v_mm_per_m=-1.5, sigma_mm_per_m=0.0)
    w = world(ground)
    push(w, 1.5)
    # 2 mm/m to the right (-y in the ring) and 1.5 mm/m down over 1.5 m.
    np.testing.assert_allclose(w.position[1:], [-0.003, -0.00225], rtol=1e-6, atol=0)
    np.testing.assert_allclose(w.drift, [2.0, -1.5], rtol=0, atol=0)


def test_drifts_per_ring_are_seeded_bias_plus_noise():
    g = Ground(0.5, -1.0, 1.0, seed=7)
    d = g.drifts(4000)
    np.testing.assert_array_equal(d, Ground(0.5, -1.0, 1.0, seed=7).drifts(4000))
    assert not np.array_equal(d, Ground(0.5, -1.0, 1.0, seed=8).drifts(4000))
    np.testing.assert_allclose(d.mean(axis=0), [0.5, -1.0], atol=0.06)
    np.testing.assert_allclose(d.std(axis=0), [1.0, 1.0], rtol=0.05)
    with pytest.raises(ValueError, match='sigma_mm_per_m'):
        Ground(0.0, 0.0, -1.0)


def test_a_cylinder_off_the_ring_stops_the_shield():
    w = world()
    push(w, 0.5)
    before = w.position.copy(), w.rotation.copy()
    measured = strokes(MACHINE, w.position + [0.01, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    measured[4] -= 0.03                    # cylinder 5 retracting: not on the ring
    assert not w.on_strokes(measured) and not w.bearing
    np.testing.assert_array_equal(w.position, before[0])
    np.testing.assert_array_equal(w.rotation, before[1])


def test_a_stroke_out_of_range_is_no_pose_and_no_crash():
    w = world()
    push(w, 0.2)
    before = w.position.copy()
    measured = strokes(MACHINE, w.position, [0.0, 0.0, 0.0, 1.0])
    measured[3] = -0.05                    # below stroke_min by more than the fit's margin
    assert not w.on_strokes(measured) and not w.bearing
    np.testing.assert_array_equal(w.position, before)


def test_every_shoe_on_the_next_ring_before_its_change_is_no_move():
    w = world()
    push(w, 1.55)
    ring = Ring(width_m=1.5, taper_m=0.0, widest_angle_deg=0.0, outer_diameter_m=6.3)
    o, rr = ring.transform()
    before = w.position.copy()
    # Every shoe seated on ring 2: the strokes of the same pose relative to ring 2 fit a pose
    # 1.5 m back on ring 1 -- not a move.
    seated = strokes(MACHINE, rr.T @ (w.position - o), quaternion_from_matrix(rr.T))
    assert not w.on_strokes(seated)
    np.testing.assert_array_equal(w.position, before)
    # Once the change arrives, the same strokes are the pose it already has.
    w.on_ring_transform(o, quaternion_from_matrix(rr))
    assert w.on_strokes(seated)
    np.testing.assert_allclose(w.position, rr.T @ (before - o), rtol=0, atol=1e-9)


def test_after_strokes_off_a_rigid_pose_the_shield_moves_on_to_the_fit():
    # Strokes off any rigid pose by more than the tolerance (one cylinder 5 mm out): no move.
    w = world()
    end = START + [0.2, 0.0, 0.0]
    target = strokes(MACHINE, end, quaternion_from_matrix(yaw(0.01)))
    halfway = 0.5 * (strokes(MACHINE, START, [0.0, 0.0, 0.0, 1.0]) + target)
    halfway[0] += 0.005
    assert not w.on_strokes(halfway)
    np.testing.assert_array_equal(w.position, START)
    # Rigid again at the end: the shield is there (x from the strokes; its lateral offset
    # along the axis it had, which the strokes do not observe).
    assert w.on_strokes(target) and w.bearing
    assert w.position[0] == pytest.approx(end[0], abs=1e-9)
    np.testing.assert_allclose(w.rotation, yaw(0.01), rtol=0, atol=1e-9)
    # And the shield never backs into its ring: a fit 50 mm behind is not a move.
    behind = strokes(MACHINE, w.position - [0.06, 0.0, 0.0], quaternion_from_matrix(w.rotation))
    assert not w.on_strokes(behind)


def test_the_tunnel_pose_is_continuous_across_a_change_of_reference():
    w = world(rotation=yaw(0.002))
    push(w, 1.55)
    p, r = w.true_pose()
    ring = Ring(width_m=1.5, taper_m=0.04, widest_angle_deg=270.0, outer_diameter_m=6.3)
    o, rr = ring.transform()
    local = w.position.copy()
    w.on_ring_transform(o, quaternion_from_matrix(rr))
    assert w.ring == 2 and w.advanced_m == 0.0
    p2, r2 = w.true_pose()
    np.testing.assert_allclose(p2, p, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.position, rr.T @ (local - o), rtol=0, atol=1e-12)
    # And the true tunnel pose: ring 1's frame composed with B in it, by hand.
    np.testing.assert_allclose(p, FIRST[0] + FIRST[1] @ local, rtol=0, atol=1e-8)


def test_tail_gaps_are_the_cores_at_the_true_pose():
    w = world(Ground(0.0, -20.0, 0.0))    # sinks 20 mm per metre
    push(w, 1.0)
    gaps = w.tail_gaps()
    # The shield sank 20 mm around the ring: its skin closes on the ring's crown (the cylinder
    # nearest 0 deg) by about that, and opens at the invert.
    crown = int(np.argmin(np.abs((MACHINE.clock_angles_deg + 180.0) % 360.0 - 180.0)))
    invert = int(np.argmin(np.abs(MACHINE.clock_angles_deg - 180.0)))
    assert gaps[crown] == pytest.approx(0.07 - 0.02, abs=1e-3)
    assert gaps[invert] == pytest.approx(0.07 + 0.02, abs=1e-3)
    assert np.argmin(gaps) == crown


def test_guidance_noise_has_the_stated_spread_and_zero_is_exact():
    w = world(noise=GuidanceNoise(0.001, 2e-4, seed=3))
    p, r = w.true_pose()
    fixes = [w.guidance_fix() for _ in range(3000)]
    dp = np.array([f[0] - p for f in fixes])
    np.testing.assert_allclose(dp.std(axis=0), 0.001, rtol=0.06)
    angles = np.array([np.arccos(np.clip((np.trace(r.T @ f[1]) - 1) / 2, -1, 1)) for f in fixes])
    # |N(0, s I3)| is Maxwell distributed: mean 2 s sqrt(2 / pi).
    assert angles.mean() == pytest.approx(2 * 2e-4 * np.sqrt(2 / np.pi), rel=0.05)
    exact = world()
    q, s = exact.guidance_fix()
    np.testing.assert_array_equal(q, exact.true_pose()[0])
    np.testing.assert_array_equal(s, exact.true_pose()[1])
