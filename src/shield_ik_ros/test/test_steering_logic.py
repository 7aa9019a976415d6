"""SteeringController on a synthetic clock: replans, refusals, ring chain, outages, targets.

No rclpy. The scenario: the demo drive, ring 1 square to the DTA 50 m into the drive and 30 mm
to its right, the shield 0.1 m of stroke out of ring 1 (as the process test).
"""

import numpy as np
import pytest
from shield_ik_core import matrix_from_quaternion, quaternion_from_matrix
from shield_ik_core.alignment import demo_alignment_path, load_alignment
from shield_ik_core.machine import ConfigError
from shield_ik_core.rings import Ring
from shield_ik_core.steering import plan_correction, SteeringSettings

from shield_ik_ros.steering_logic import REFUSAL_REASONS, ring_pose_from, SteeringController

SEC = 1_000_000_000
T0 = 1_000 * SEC
DTA = load_alignment(demo_alignment_path())
C0 = DTA.start + 50.0
RING_R = DTA.frame(C0)
HEADING = float(DTA.state(C0).heading)
RIGHT = np.array([np.sin(HEADING), -np.cos(HEADING), 0.0])
P_RING = np.array([2.7, 0.0, 0.0])          # B in ring 1
RING_O = DTA.position(C0) + 0.03 * RIGHT - RING_R @ P_RING
FIX_P = RING_O + RING_R @ P_RING
FIX_Q = quaternion_from_matrix(RING_R)
#: Time-compressed limits, as the process test (docs/steering_node.md).
PARAMS = {'steering.min_radius_m': 15.0, 'steering.max_trend_change_mm_per_m': 100.0,
          'steering.advance_speed_m_s': 0.05, 'steering.guidance_timeout_s': 1.0,
          'steering.first_ring_pose': [*RING_O, *FIX_Q], 'steering.fix_gain': 1.0}


def homogeneous(origin, rotation):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, origin
    return t


def rotation_log(r):
    """Rotation vector of r (small angles; independent of the code under test)."""
    angle = np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * (0.5 if angle < 1e-12 else angle / (2.0 * np.sin(angle)))


@pytest.fixture
def steering():
    c = SteeringController(DTA, PARAMS)
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    return c


def test_each_fix_replans_from_the_fix(steering):
    first = steering.plan
    assert steering.replans == 1
    assert first.start.horizontal_m == pytest.approx(0.03, abs=1e-9)
    # The shield advanced 5 mm along its axis: a new plan starting there.
    p = FIX_P + RING_R @ [0.005, 0.0, 0.0]
    assert steering.on_guidance('tunnel', T0 + SEC // 10, p, FIX_Q, T0 + SEC // 10) is None
    assert steering.replans == 2 and steering.plan is not first
    c, h, v = DTA.deviation(p)
    assert steering.plan.start_chainage == pytest.approx(c, abs=1e-9)
    assert steering.plan.start.horizontal_m == pytest.approx(h, abs=1e-9)
    assert steering.deviations().front_h == pytest.approx(0.03, abs=1e-6)


@pytest.mark.parametrize('case', ['wrong_frame_id', 'non_finite', 'guidance_jump', 'deviation',
                                  'bad_quaternion'])
def test_refusals_are_named_and_change_nothing(steering, case):
    plan, fix = steering.plan, steering.fix
    frame, p, q = 'tunnel', FIX_P.copy(), np.array(FIX_Q)
    if case == 'wrong_frame_id':
        frame = 'ring_1'
    elif case == 'non_finite':
        p[1] = np.nan
    elif case == 'guidance_jump':
        p = p + RING_R @ [0.0, 0.06, 0.0]          # 60 mm > 50 mm in one step
    elif case == 'bad_quaternion':
        q = q * 0.1
    else:
        # 1.5 m off the DTA, reached in small steps: no jump, but beyond max_deviation_m.
        steering = SteeringController(DTA, PARAMS)
        p = p + RING_R @ [0.0, 1.5, 0.0]
    refusal = steering.on_guidance(frame, T0 + SEC, p, q, T0 + SEC)
    assert refusal is not None and refusal.reason == case, refusal
    assert refusal.topic == 'guidance_pose'
    expected = {'wrong_frame_id': 'steering.frame_id', 'guidance_jump':
                'steering.max_guidance_jump_m', 'deviation': 'steering.max_deviation_m',
                'non_finite': 'nan', 'bad_quaternion': 'norm'}[case]
    assert expected in refusal.detail
    assert steering.refusals[case] == 1
    assert sum(steering.refusals.values()) == 1 and set(steering.refusals) == set(REFUSAL_REASONS)
    if case != 'deviation':
        assert steering.plan is plan and steering.fix is fix


def test_a_jump_is_a_move_beyond_the_advance_since_the_last_fix():
    c = SteeringController(DTA, PARAMS)          # 0.05 m/s, jumps of 50 mm
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    # 2 s later the shield may have advanced 100 mm: 140 mm along its axis is no jump ...
    ahead = FIX_P + RING_R @ [0.14, 0.0, 0.0]
    assert c.on_guidance('tunnel', T0 + 2 * SEC, ahead, FIX_Q, T0 + 2 * SEC) is None
    # ... but 160 mm more 0.1 s later is (5 mm of advance and 50 mm allowed).
    far = ahead + RING_R @ [0.16, 0.0, 0.0]
    refusal = c.on_guidance('tunnel', T0 + 2 * SEC + SEC // 10, far, FIX_Q,
                            T0 + 2 * SEC + SEC // 10)
    assert refusal.reason == 'guidance_jump', refusal
    assert 'steering.max_guidance_jump_m = 0.05' in refusal.detail
    assert '160.0 mm from the last accepted one, 155.0 mm more' in refusal.detail


def test_plan_jump_against_the_running_plan_is_refused():
    """The planner's own check (previous=) is kept: a fix beside the plan, not the last fix."""
    c = SteeringController(DTA, {**PARAMS, 'steering.max_guidance_jump_m': 0.04})
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    c.fix = None                                    # only the plan to compare with
    refusal = c.on_guidance('tunnel', T0 + SEC, FIX_P + RING_R @ [0, 0.045, 0], FIX_Q, T0)
    assert refusal.reason == 'guidance_jump' and 'running plan' in refusal.detail


def test_ring_chain_composition_is_exact(steering):
    rings = [Ring(width_m=1.5, taper_m=0.04, widest_angle_deg=a, outer_diameter_m=6.3) for a in (0.0, 90.0, 200.0)]
    expected = homogeneous(RING_O, RING_R)
    for n, ring in enumerate(rings, start=2):
        origin, rotation = ring.transform()
        assert steering.on_ring_transform(f'ring_{n - 1}', f'ring_{n}', origin,
                                          quaternion_from_matrix(rotation)) is None
        expected = expected @ homogeneous(origin, matrix_from_quaternion(
            quaternion_from_matrix(rotation)))
        assert steering.current_ring == n and steering.ring_frame_id == f'ring_{n}'
        o, r = steering.ring_pose()
        np.testing.assert_allclose(o, expected[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r, expected[:3, :3], rtol=0, atol=1e-14)
    # Backwards from ring 4 gives ring 1 again.
    np.testing.assert_allclose(steering.ring_pose(1)[0], RING_O, rtol=0, atol=1e-9)
    assert steering.on_ring_transform('ring_4', 'ring_6', [1.5, 0, 0], [0, 0, 0, 1]) is not None


def test_ring_pose_remeasured_when_the_parameter_is_unset():
    params = {k: v for k, v in PARAMS.items() if k != 'steering.first_ring_pose'}
    c = SteeringController(DTA, params)
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    assert c.ring_pose() is None and c.step(T0) is None
    assert 'not known' in c.hold_reason
    # The estimate in the ring, stamped within the window: T_tunnel_ring = T_ts T_rs^-1.
    tilt = matrix_from_quaternion([0.0, 0.001, 0.002, 1.0] / np.linalg.norm([0, .001, .002, 1]))
    c.on_estimated_pose(P_RING + [0, 0.002, 0], quaternion_from_matrix(tilt), T0 + SEC // 20)
    expected = homogeneous(FIX_P, RING_R) @ np.linalg.inv(homogeneous(P_RING + [0, 0.002, 0],
                                                                       tilt))
    o, r = c.ring_pose()
    np.testing.assert_allclose(o, expected[:3, 3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r, expected[:3, :3], rtol=0, atol=1e-12)
    assert c.ring_pose_source.startswith('re-measured')
    assert c.status()['ring_pose_source'].startswith('re-measured')


def test_remeasure_ignores_an_estimate_far_in_time(steering):
    steering.on_estimated_pose(P_RING, FIX_Q, T0 + SEC)
    assert steering.remeasured is None
    assert steering.ring_pose_source == 'parameter steering.first_ring_pose'


def test_outage_publishes_nothing(steering):
    assert steering.step(T0 + SEC // 2) is not None
    assert steering.step(T0 + SEC + 1) is None
    assert 'guidance_timeout_s' in steering.hold_reason
    assert SteeringController(DTA, PARAMS).step(T0) is None


def test_targets_start_at_the_fix_and_follow_the_plan(steering):
    target = steering.step(T0)
    np.testing.assert_allclose(target.position, P_RING, rtol=0, atol=1e-8)
    np.testing.assert_allclose(target.rotation, np.eye(3), rtol=0, atol=1e-10)
    # Independently: the planner's curve at the same chainage, re-expressed by hand.
    plan = plan_correction(DTA, FIX_P, RING_R, SteeringSettings.from_parameters(
        {k: v for k, v in PARAMS.items() if k in ('steering.min_radius_m',
         'steering.max_trend_change_mm_per_m', 'steering.advance_speed_m_s')}))
    t = 0.6
    later = steering.step(T0 + int(t * SEC))
    tunnel = RING_O + RING_R @ later.position
    c, h, v = DTA.deviation(tunnel)
    (h_plan, _, _), (v_plan, _, _) = plan.offsets(c)
    assert (h, v) == pytest.approx((float(h_plan), float(v_plan)), abs=1e-9)
    s = plan.sample([c])
    np.testing.assert_allclose(RING_R @ later.rotation, s.rotation[0], rtol=0, atol=1e-9)
    # B advanced V t along the curve: the length of a fine polyline of the plan up to c.
    fine = plan.sample(np.linspace(plan.start_chainage, c, 2001)).position
    length = float(np.sum(np.linalg.norm(np.diff(fine, axis=0), axis=1)))
    assert length == pytest.approx(0.05 * t, rel=1e-8)
    assert np.linalg.norm(later.velocity) == pytest.approx(0.05, rel=1e-9)


def test_twist_and_accel_match_differences_of_the_poses(steering):
    h = 0.02
    for t in (0.3, 0.7, 0.9):
        at = [steering.step(T0 + int(round((t + d) * SEC))) for d in (-h, 0.0, h)]
        velocity = (at[2].position - at[0].position) / (2 * h)
        np.testing.assert_allclose(at[1].velocity, velocity, rtol=0, atol=1e-7)
        omega = rotation_log(at[2].rotation @ at[0].rotation.T) / (2 * h)
        np.testing.assert_allclose(at[1].angular_velocity, omega, rtol=0, atol=1e-7)
        accel = (at[2].velocity - at[0].velocity) / (2 * h)
        np.testing.assert_allclose(at[1].acceleration, accel, rtol=0, atol=1e-6)
    # Not a trivial pass: the correction turns the shield measurably at these instants.
    assert np.linalg.norm(steering.step(T0 + int(0.7 * SEC)).angular_velocity) > 1e-4


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ConfigError, match='steering.first_ring_pose'):
        SteeringController(DTA, {'steering.first_ring_pose': [0.0, 1.0]})
    with pytest.raises(ConfigError, match='steering.min_radius_mm'):
        SteeringController(DTA, {'steering.min_radius_mm': 100.0})
    with pytest.raises(ValueError, match='steering.guidance_timeout_s'):
        SteeringController(DTA, {'steering.guidance_timeout_s': -1.0})


def test_push_ends_at_rest_at_push_end_x_until_the_next_ring():
    end_x = P_RING[0] + 0.02                  # 20 mm of push at 0.05 m/s: 0.4 s
    c = SteeringController(DTA, {**PARAMS, 'steering.push_end_x_m': end_x})
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    moving = c.step(T0 + SEC // 5)
    assert moving.position[0] < end_x and np.linalg.norm(moving.velocity) > 0.04
    assert c.status()['push'] == 'pushing'
    rest = c.step(T0 + SEC // 2)
    # At rest exactly at the end, on the plan (the same pose as the plan's at that x).
    assert rest.position[0] == pytest.approx(end_x, abs=1e-9)
    for v in (rest.velocity, rest.angular_velocity, rest.acceleration, rest.angular_acceleration):
        assert np.all(v == 0.0)
    tunnel = RING_O + RING_R @ rest.position
    ch, h, v = DTA.deviation(tunnel)
    (h_plan, _, _), (v_plan, _, _) = c.plan.offsets(ch)
    assert (h, v) == pytest.approx((float(h_plan), float(v_plan)), abs=1e-9)
    assert c.status()['push'].startswith('ended')
    # A later (noisy) fix replans, but the resting target does not move: the shield stands
    # still for the build.
    fix = RING_O + RING_R @ (rest.position + [0.0, 0.001, -0.001])
    assert c.on_guidance('tunnel', T0 + SEC // 2, fix, FIX_Q, T0 + SEC // 2) is None
    again = c.step(T0 + SEC // 2 + SEC // 10)
    assert again.position.tolist() == rest.position.tolist()
    # The change of reference to ring 2 ends the rest: the targets move on in ring 2.
    ring = Ring(width_m=1.5, taper_m=0.0, widest_angle_deg=0.0, outer_diameter_m=6.3)
    o, r = ring.transform()
    assert c.on_ring_transform('ring_1', 'ring_2', o, quaternion_from_matrix(r)) is None
    fix = RING_O + RING_R @ rest.position
    assert c.on_guidance('tunnel', T0 + SEC, fix, FIX_Q, T0 + SEC) is None
    on = c.step(T0 + SEC + SEC // 10)
    assert on.position[0] == pytest.approx(end_x - 1.5 + 0.005, abs=2e-4)
    assert np.linalg.norm(on.velocity) > 0.04
    assert c.status()['push'] == 'pushing'


def test_push_already_past_its_end_rests_where_the_shield_stands():
    c = SteeringController(DTA, {**PARAMS, 'steering.push_end_x_m': P_RING[0] - 0.01})
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None
    rest = c.step(T0 + SEC // 2)
    np.testing.assert_allclose(rest.position, P_RING, rtol=0, atol=1e-8)   # never back
    assert np.all(rest.velocity == 0.0)


def test_a_fix_moves_the_plan_its_share_of_the_way():
    gain = 0.3
    c = SteeringController(DTA, {**PARAMS, 'steering.fix_gain': gain})
    assert c.on_guidance('tunnel', T0, FIX_P, FIX_Q, T0) is None   # the first: from the fix
    assert c.plan.start.horizontal_m == pytest.approx(0.03, abs=1e-9)
    first = c.plan
    # 0.2 s later, 10 mm along and 4 mm left of where the plan has B, turned 1 mrad left.
    ahead = FIX_P + RING_R @ [0.01, 0.0, 0.0]
    ch = DTA.deviation(ahead)[0]
    s = first.sample([ch])
    planned_p, planned_r = s.position[0] + s.origin, s.rotation[0]
    left = DTA.frame(ch)[:, 1]
    turn = matrix_from_quaternion([0.0, 0.0, np.sin(5e-4), np.cos(5e-4)])
    fix_p, fix_r = planned_p + 0.004 * left, planned_r @ turn
    assert c.on_guidance('tunnel', T0 + SEC // 5, fix_p, quaternion_from_matrix(fix_r),
                         T0 + SEC // 5) is None
    # The new plan starts 30 % of the way: 1.2 mm left of the old plan, turned 0.3 mrad.
    (h_old, _, _), _ = first.offsets(ch)
    assert c.plan.start.horizontal_m == pytest.approx(float(h_old) - gain * 0.004, abs=2e-6)
    start = c.plan.sample([c.plan.start_chainage])
    angle = rotation_log(planned_r.T @ start.rotation[0])
    np.testing.assert_allclose(angle, [0.0, 0.0, gain * 1e-3], rtol=0, atol=2e-6)
    # The refusal checks and the ring re-measurement keep the fix itself.
    np.testing.assert_allclose(c.fix[1], fix_p, rtol=0, atol=0)
