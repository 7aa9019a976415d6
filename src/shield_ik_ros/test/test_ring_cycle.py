"""fake_guidance's ring-cycle mode (shield_ik_ros.ring_cycle): the ring step, the push, the cycle.

The push is checked against independent computations: the ring geometry by where the new face
cuts the ring's outer surface, the twist and acceleration by finite differences of the poses,
the end of a push by the ring step applied to the start pose.
"""

import math

import numpy as np
import pytest
from shield_ik_core import rotation_exp, rotation_log

from shield_ik_ros.ring_cycle import CyclePhase, ring_step, RingCycle, RingPush, speed_profile

WIDTH, TAPER, DIAMETER = 1.5, 0.04, 6.2
START = np.array([2.9, 0.012, -0.008])
START_R = rotation_exp([0.001, -0.002, 0.003])


def face_x(origin, rotation, angle_deg, radius):
    """x in the old ring where the new face plane cuts the old ring's surface line at a clock
    angle (the line x -> (x, r sin b, r cos b))."""
    b = math.radians(angle_deg)
    line = np.array([0.0, radius * math.sin(b), radius * math.cos(b)])
    normal = rotation[:, 0]                 # the new face is x' = 0: normal R x
    # normal . (line + x e_x - origin) = 0
    return float(normal @ (origin - line) / normal[0])


@pytest.mark.parametrize('widest', [0.0, 90.0, 200.0, 270.0])
def test_ring_step_new_face_is_w_plus_half_taper_at_the_widest_side(widest):
    origin, rotation = ring_step(WIDTH, TAPER, widest, DIAMETER)
    np.testing.assert_allclose(origin, [WIDTH, 0.0, 0.0])
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-15)
    r = DIAMETER / 2
    assert face_x(origin, rotation, widest, r) == pytest.approx(WIDTH + TAPER / 2, abs=1e-12)
    assert face_x(origin, rotation, widest + 180.0, r) == pytest.approx(WIDTH - TAPER / 2,
                                                                        abs=1e-12)
    assert face_x(origin, rotation, widest + 90.0, r) == pytest.approx(WIDTH, abs=1e-12)
    assert np.linalg.norm(rotation_log(rotation)) == pytest.approx(math.atan(TAPER / DIAMETER))


def test_rings_widest_on_the_right_turn_the_drive_left():
    _, rotation = ring_step(WIDTH, TAPER, 270.0, DIAMETER)
    # The ring's axis turns toward +y (left, REP-103), about +z.
    assert rotation[1, 0] > 0 and rotation_log(rotation)[2] > 0
    np.testing.assert_allclose(rotation_log(rotation)[:2], 0.0, atol=1e-15)


@pytest.mark.parametrize('value, name', [(0.0, 'width_m'), (-0.01, 'taper_m'),
                                         (math.nan, 'width_m')])
def test_ring_step_refuses_bad_geometry_naming_it(value, name):
    args = dict(width_m=WIDTH, taper_m=TAPER)
    args[name] = value
    with pytest.raises(ValueError, match=name):
        ring_step(**args)


def test_speed_profile_is_rest_to_rest_within_the_limits_without_an_acceleration_step():
    t = np.linspace(-1.0, 22.0, 23001)
    s, v, a = np.array([speed_profile(x, 1.5, 0.2, 0.1) for x in t]).T
    assert s[0] == 0.0 and s[-1] == 1.5 and v[-1] == 0.0 and a[-1] == 0.0
    assert v.max() == pytest.approx(0.2) and np.abs(a).max() == pytest.approx(0.1, rel=1e-6)
    # v and a are the derivatives of s and v (central differences, h = 1 ms).
    np.testing.assert_allclose(np.gradient(s, t), v, atol=1e-6)
    np.testing.assert_allclose(np.gradient(v, t), a, atol=1e-4)
    # No step anywhere: consecutive accelerations 1 ms apart differ by at most jerk * 1 ms.
    jerk = 2 * np.pi * 0.1 / (2 * 0.2 / 0.1)          # peak of d/dt (v_p / T)(1 - cos)
    assert np.max(np.abs(np.diff(a))) <= jerk * 1e-3 * 1.001
    # The duration the push reports: it ends at rest exactly then.
    end = t[np.flatnonzero(s < 1.5)[-1] + 1]
    assert end == pytest.approx(2 * 2 * 0.2 / 0.1 + (1.5 - 0.2 * 4.0) / 0.2, abs=2e-3)
    # A short distance never reaches the speed: peak sqrt(d a / 2).
    s, v, _ = np.array([speed_profile(x, 0.1, 0.2, 0.1) for x in t]).T
    assert s[-1] == 0.1 and v.max() == pytest.approx(math.sqrt(0.1 * 0.1 / 2), rel=1e-4)


def _push(taper=TAPER, widest=270.0):
    origin, rotation = ring_step(WIDTH, taper, widest, DIAMETER)
    return RingPush(origin, rotation, 0.25, 0.2), origin, rotation


@pytest.mark.parametrize('taper, widest', [(TAPER, 270.0), (TAPER, 30.0), (0.0, 0.0)])
def test_a_push_ends_on_the_start_pose_relative_to_the_next_ring(taper, widest):
    push, origin, rotation = _push(taper, widest)
    end = push.target(START, START_R, push.duration_s + 1.0)
    np.testing.assert_allclose(end.position, rotation @ START + origin, atol=1e-12)
    np.testing.assert_allclose(end.rotation, rotation @ START_R, atol=1e-15)
    np.testing.assert_allclose(np.concatenate([end.velocity, end.angular_velocity,
                                               end.acceleration]), 0.0, atol=0)
    start = push.target(START, START_R, 0.0)
    np.testing.assert_allclose(start.position, START, atol=1e-15)
    if taper == 0.0:                    # parallel rings: a straight push along the axis
        mid = push.target(START, START_R, push.duration_s / 2)
        np.testing.assert_allclose(mid.position - START, [WIDTH / 2, 0, 0], atol=1e-12)
        np.testing.assert_allclose(mid.rotation, START_R, atol=1e-15)


@pytest.mark.parametrize('taper, widest', [(TAPER, 270.0), (2.0, 120.0), (0.0, 0.0)])
def test_push_twist_and_acceleration_match_finite_differences(taper, widest):
    # A strong taper too (2 m on 6.2 m), where the turn is far from a straight line.
    push, _, _ = _push(taper, widest)
    h = 1e-5
    for t in np.linspace(0.05, push.duration_s - 0.05, 23):
        before, here, after = (push.target(START, START_R, t + d) for d in (-h, 0.0, h))
        np.testing.assert_allclose((after.position - before.position) / (2 * h), here.velocity,
                                   atol=1e-8)
        np.testing.assert_allclose((after.velocity - before.velocity) / (2 * h),
                                   here.acceleration, atol=1e-7)
        omega = rotation_log(after.rotation @ before.rotation.T) / (2 * h)
        np.testing.assert_allclose(omega, here.angular_velocity, atol=1e-8)
        np.testing.assert_allclose((after.angular_velocity - before.angular_velocity) / (2 * h),
                                   here.angular_acceleration, atol=1e-7)


def test_push_speed_is_the_advance_speed_along_the_curve():
    push, _, rotation = _push()
    assert push.length_m == pytest.approx(WIDTH, rel=1e-5)      # a gentle curve
    speeds = [np.linalg.norm(push.target(np.zeros(3), np.eye(3), t).velocity)
              for t in np.linspace(0, push.duration_s, 400)]
    # A point on the curve through the ring origins moves at the profile's speed.
    assert max(speeds) == pytest.approx(0.25, rel=1e-9)
    # The attitude turns in proportion to the advance.
    mid = push.target(np.zeros(3), np.eye(3), push.duration_s / 2)
    np.testing.assert_allclose(rotation_log(mid.rotation), rotation_log(rotation) / 2,
                               atol=1e-15)


def test_a_ring_step_that_is_not_one_is_refused():
    with pytest.raises(ValueError, match='not perpendicular'):
        RingPush([1.5, 0.0, 0.2], rotation_exp([0.0, 0.0, 0.01]), 0.2, 0.1)
    with pytest.raises(ValueError, match='positive'):
        RingPush([1.5, 0.0, 0.0], np.eye(3), 0.0, 0.1)


def _in_first(chain, target):
    """The pose of a target in ring N, in the first ring: chain = (R, p) of ring N in ring 1."""
    r, p = chain
    return r @ target.position + p, r @ target.rotation


def test_the_cycle_pushes_waits_follows_the_change_and_ends():
    push, origin, rotation = _push()
    cycle = RingCycle(START, START_R, push, ring_number=4, cycles=2, pause_s=0.5)
    cycle.begin(10.0)
    assert cycle.frame_id() == 'ring_4'
    target, _ = cycle.sample(10.2)
    assert cycle.phase == CyclePhase.RESTING
    np.testing.assert_allclose(target.position, START)
    assert not np.any(target.velocity)
    events = []
    t = 10.2
    while cycle.phase != CyclePhase.WAITING:
        t += 0.05
        target, event = cycle.sample(t)
        events += [event] if event else []
    assert events[0].startswith('push 1 from ring 4') and 'waiting' in events[1]
    assert t == pytest.approx(10.5 + push.duration_s, abs=0.051)
    end, _ = cycle.sample(t + 5.0)                  # waits at rest as long as the build takes
    assert cycle.phase == CyclePhase.WAITING and not np.any(end.velocity)
    # History and a change it cannot follow.
    assert cycle.on_ring_transform(3, 4, origin, rotation, t) is None
    with pytest.raises(ValueError, match='missed'):
        cycle.on_ring_transform(5, 6, origin, rotation, t)
    # The node's ring differs a little from the guidance's: its transform is what counts.
    node_origin = origin + [0.003, 0.0, 0.0]
    event = cycle.on_ring_transform(4, 5, node_origin, rotation, t + 5.0)
    assert 'ring 5 built' in event and cycle.frame_id() == 'ring_5'
    after, _ = cycle.sample(t + 5.1)
    assert cycle.phase == CyclePhase.RESTING
    # P' = R^T (P - o), R' = R^T R, computed here from the pose before the change.
    np.testing.assert_allclose(after.position, rotation.T @ (end.position - node_origin),
                               atol=1e-12)
    np.testing.assert_allclose(after.rotation, rotation.T @ end.rotation, atol=1e-15)
    # The same place in the first ring's frame: continuous across the change.
    np.testing.assert_allclose(_in_first((rotation, node_origin), after)[0], end.position,
                               atol=1e-12)
    # The second push, then the second change ends the cycle.
    t += 5.1
    while cycle.phase != CyclePhase.WAITING:
        t += 0.05
        cycle.sample(t)
    assert cycle.pushes == 2
    waiting, _ = cycle.sample(t)
    assert 'cycles done' in cycle.on_ring_transform(5, 6, origin, rotation, t)
    assert cycle.phase == CyclePhase.DONE and cycle.frame_id() == 'ring_6'
    last, _ = cycle.sample(t + 30.0)
    assert cycle.phase == CyclePhase.DONE and not np.any(last.velocity)
    # It stays where the last push ended, now in ring 6.
    np.testing.assert_allclose(rotation @ last.position + origin, waiting.position, atol=1e-12)


def test_a_change_during_a_push_keeps_the_motion_continuous_in_the_first_ring():
    push, origin, rotation = _push()
    cycle = RingCycle(START, START_R, push, ring_number=1, cycles=0, pause_s=0.0)
    cycle.begin(0.0)
    t = push.duration_s / 3
    before, _ = cycle.sample(t)
    cycle.on_ring_transform(1, 2, origin, rotation, t)
    assert cycle.phase == CyclePhase.PUSHING
    after, _ = cycle.sample(t)
    chain = (rotation, origin)
    np.testing.assert_allclose(_in_first(chain, after)[0], before.position, atol=1e-12)
    np.testing.assert_allclose(_in_first(chain, after)[1], before.rotation, atol=1e-15)
    np.testing.assert_allclose(rotation @ after.velocity, before.velocity, atol=1e-15)
