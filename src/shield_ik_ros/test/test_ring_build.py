"""The ring build on the ROS-free controller, on a synthetic clock (no rclpy, no DDS).

A whole build: start, each segment released, retracted, placed and seated, the change of
reference; every refusal; stops during a build; frames after the change. The cylinders follow
their setpoints exactly (a perfect follower feeds joint_states back), and every consecutive
pair of setpoints is checked against the stream rules.
"""

import numpy as np
import pytest
from shield_ik_core import matrix_from_quaternion, solve, strokes as stroke_equation
from shield_ik_core import ring_from_parameters
from shield_ik_core.rings import contact_strokes

from controller_rig import machine_values, Rig
from logic_harness import IDENTITY, MACHINE, N, SEC, yaw_quaternion
from shield_ik_ros.ring_build import (CylinderState, default_segments, parse_segments,
                                      RingBuild)
from shield_ik_ros.setpoints import TickState

ADVANCE = 1.75                 # m ahead of the retracted pose: room to retract for a 1.5 m ring
RATE_HZ = 20.0


def pushed_rig(advance=ADVANCE, quaternion=IDENTITY, **settings):
    """A rig at rest at ``advance``, tracking a still target, feedback perfect."""
    settings = {'rate_hz': RATE_HZ, **settings}
    rig = Rig(**settings)
    position = tuple(float(x) for x in MACHINE.retracted_position() + [advance, 0.0, 0.0])
    rig.position, rig.quaternion = position, quaternion
    held = stroke_equation(MACHINE, position, quaternion)
    rig.joint_state(held)
    rig.pose(position, quaternion)
    follow(rig, 3)
    assert rig.c.decider.state is TickState.TRACKING
    np.testing.assert_allclose(rig.out[0], held, atol=1e-12)
    return rig


def follow(rig, ticks, guidance=True):
    """``ticks`` ticks with a perfect follower (joint_states = the last setpoint) and, with
    ``guidance``, the target pose refreshed each tick."""
    for _ in range(ticks):
        if guidance:
            rig.pose(rig.position, rig.quaternion)
        rig.tick()
        rig.joint_state(rig.out[0])


def until(rig, predicate, limit=5000, guidance=True):
    """Tick until ``predicate()``; fails after ``limit`` ticks."""
    for _ in range(limit):
        if predicate():
            return
        follow(rig, 1, guidance)
    raise AssertionError('condition not reached')


def ok(rig, step):
    success, message = rig.c.ring_command(step, rig.now_ns)
    assert success, message
    return message


def refused(rig, step):
    before = (rig.c.build.phase, tuple(rig.c.build.state_names()), rig.c.build.segment)
    success, message = rig.c.ring_command(step, rig.now_ns)
    assert not success
    after = (rig.c.build.phase, tuple(rig.c.build.state_names()), rig.c.build.segment)
    assert after == before, 'a refusal changed the build'
    return message


def states(rig):
    return rig.c.build.state_names()


def run_build(rig, check_each_tick=None):
    """Every segment of the erection order; returns the held strokes at start."""
    b = rig.c.build
    ok(rig, 'start')
    held = rig.out[0].copy()
    segments = rig.c.build_config[1].segments
    for k, segment in enumerate(segments):
        ok(rig, 'release_next')
        released = [m - 1 for m in segment]
        untouched = [i for i in range(N) if states(rig)[i] == 'engaged']

        def retracted():
            return all(states(rig)[i] == 'retracted' for i in released)
        until(rig, retracted)
        if check_each_tick:
            check_each_tick(rig, untouched)
        # Engaged ones never moved.
        np.testing.assert_array_equal(rig.out[0][untouched], held[untouched])
        ok(rig, 'segment_placed')
        until(rig, lambda: not b.building or all(states(rig)[i] == 'seated' for i in released))
    return held


# --------------------------------------------------------------------------- whole build
def test_whole_build_holds_engaged_seats_on_contact_and_changes_reference():
    rig = pushed_rig()
    c = rig.c
    ring, settings, _ = c.build_config
    start_pose = (np.array(rig.position), matrix_from_quaternion(rig.quaternion))
    contact = contact_strokes(MACHINE, ring, *start_pose)
    published = []

    def record(rig_, untouched):
        published.append(rig_.out[0].copy())

    rows_before = len(rig.rows)
    held = run_build(rig, record)
    # The reference changed: ring 2, announced once, and the shield stands on it.
    assert c.build.number == 2 and not c.build.building
    assert c.inputs.frames.number == 2
    changes = [e for e in c.events if type(e).__name__ == 'RingChange']
    assert len(changes) == 1 and changes[0].number == 2
    origin, rotation = ring.transform()
    np.testing.assert_allclose(changes[0].origin, origin, atol=0)
    # Seated strokes are exactly the contact strokes.
    np.testing.assert_allclose(rig.out[0], contact, atol=1e-9)
    # Every setpoint of the build: engaged cylinders held exactly until released.
    assert held.shape == (N,)
    assert not rig.violations()
    assert len(rig.rows) > rows_before + 10
    # The held target is the same physical pose, now in ring 2: tracking it keeps the strokes.
    target = c.inputs.target
    expected_p = rotation.T @ (start_pose[0] - origin)
    np.testing.assert_allclose(target.position, expected_p, atol=1e-12)
    sol = solve(MACHINE, target.position, target.rotation)
    np.testing.assert_allclose(sol.strokes, contact, atol=1e-6)


def test_guidance_does_not_move_the_shield_during_a_build():
    rig = pushed_rig()
    ok(rig, 'start')
    held = rig.out[0].copy()
    # A new target 0.1 m further: ignored while building.
    rig.position = tuple(np.array(rig.position) + [0.1, 0.0, 0.0])
    follow(rig, 40)
    np.testing.assert_array_equal(rig.out[0], held)
    assert rig.c.decider.state is TickState.RING_BUILD


def test_release_retracts_only_its_segment_within_the_retract_speed():
    rig = pushed_rig(**{})
    assert rig.set(**{'ring_build.retract_speed_m_s': 0.03}) == {}
    follow(rig, 1)
    ok(rig, 'start')
    ok(rig, 'release_next')
    segment = [m - 1 for m in rig.c.build_config[1].segments[0]]
    follow(rig, 200)
    v = np.array([row[2] for row in rig.rows[-200:]])
    assert np.max(np.abs(v[:, segment])) <= 0.03 * (1 + 1e-9)
    assert np.max(np.abs(v[:, segment])) > 0.029          # it does run at that speed
    others = [i for i in range(N) if i not in segment]
    assert np.all(v[:, others] == 0.0)


def test_estimate_uses_only_bearing_cylinders_each_on_its_ring():
    rig = pushed_rig()
    ok(rig, 'start')
    ok(rig, 'release_next')
    segment = [m - 1 for m in rig.c.build_config[1].segments[0]]
    follow(rig, 5)
    result = rig.c.estimate_pose()
    assert result is not None
    assert not result.used[segment].any()
    assert result.used.sum() == N - len(segment)
    picture = rig.c.picture()
    assert f'{N - len(segment)} cylinders bearing' in picture.estimate
    # Seated on ring 2: the estimate places those shoes on the new ring and stays exact.
    until(rig, lambda: states(rig)[segment[0]] == 'retracted')
    ok(rig, 'segment_placed')
    until(rig, lambda: states(rig)[segment[0]] == 'seated')
    follow(rig, 2)
    result = rig.c.estimate_pose()
    assert result.used[segment].all()
    np.testing.assert_allclose(result.position[0], rig.position[0], atol=1e-6)


# --------------------------------------------------------------------------- refusals
def test_start_refused_while_moving_and_twice():
    rig = pushed_rig()
    rig.position = tuple(np.array(rig.position) + [0.05, 0.0, 0.0])
    follow(rig, 2)                                       # moving toward it
    assert 'moving' in refused(rig, 'start')
    until(rig, lambda: not np.any(rig.out[1]))
    ok(rig, 'start')
    assert 'already started' in refused(rig, 'start')


def test_steps_out_of_order_are_refused():
    rig = pushed_rig()
    for step in ('release_next', 'segment_placed'):
        assert 'no ring build' in refused(rig, step)
    ok(rig, 'start')
    assert 'release_next first' in refused(rig, 'segment_placed')
    ok(rig, 'release_next')
    assert 'not yet retracted' in refused(rig, 'segment_placed')
    assert 'call segment_placed' in refused(rig, 'release_next')


def test_hold_check_refusal_names_the_largest_force():
    rig = pushed_rig()
    assert rig.set(**{'ring_build.hold_force_n': 3.0e7}) == {}
    follow(rig, 1)
    ok(rig, 'start')
    reason = refused(rig, 'release_next')
    assert 'hold' in reason and 'MN' in reason
    assert rig.c.build.hold is not None and not rig.c.build.hold.feasible


def test_not_advanced_far_enough_is_refused():
    rig = pushed_rig(advance=0.8)
    reason = refused(rig, 'start')
    assert 'not advanced far enough' in reason and 'stroke_min' in reason


def test_stale_feedback_and_inactive_are_refused():
    rig = pushed_rig()
    rig.now_ns += 2 * SEC                                 # no joint_states for 2 s
    assert 'joint_states stale' in refused(rig, 'start')
    rig2 = pushed_rig()
    rig2.c.deactivate()
    assert 'activate it first' in refused(rig2, 'start')


def test_build_parameters_refused_during_a_build():
    rig = pushed_rig()
    ok(rig, 'start')
    refusals = rig.set(**{'ring.taper_m': 0.02})
    assert 'during the build of ring 2' in refusals['ring.taper_m']


# --------------------------------------------------------------------------- stops and abort
def test_feedback_loss_stops_the_moving_cylinders_and_keeps_the_held():
    rig = pushed_rig()
    ok(rig, 'start')
    held = rig.out[0].copy()
    ok(rig, 'release_next')
    segment = [m - 1 for m in rig.c.build_config[1].segments[0]]
    others = [i for i in range(N) if i not in segment]
    follow(rig, 60)
    assert np.any(rig.out[1][segment] != 0.0)
    for _ in range(200):                                  # joint_states stop
        rig.tick()
    assert rig.c.decider.state is TickState.HOLD_FEEDBACK
    assert not np.any(rig.out[1])                         # stopped
    np.testing.assert_array_equal(rig.out[0][others], held[others])
    assert not rig.violations()


def test_abort_returns_released_onto_ring_k_and_ends():
    rig = pushed_rig()
    ok(rig, 'start')
    held = rig.out[0].copy()
    ok(rig, 'release_next')
    follow(rig, 60)
    ok(rig, 'abort')
    until(rig, lambda: not rig.c.build.building)
    np.testing.assert_allclose(rig.out[0], held, atol=1e-9)
    assert rig.c.build.number == 1
    assert not rig.violations()
    # Pushing again: the guidance target moves the shield.
    rig.position = tuple(np.array(rig.position) + [0.01, 0.0, 0.0])
    follow(rig, 40)
    assert rig.out[0][0] > held[0] + 0.005


# --------------------------------------------------------------------------- frames
def test_ring_frames_after_the_change_are_converted_exactly():
    rig = pushed_rig(quaternion=yaw_quaternion(0.002))
    run_build(rig)
    c = rig.c
    ring = c.build_config[0]
    origin, rotation = ring.transform()
    p1 = np.array(rig.position) + [0.02, 0.0, 0.0]
    # A target given in ring_1 (the old ring) is the same as its conversion given in ring.
    assert rig.pose(tuple(p1), rig.quaternion, frame_id='ring_1') is None
    in_ring2 = c.inputs.target.position.copy()
    np.testing.assert_allclose(in_ring2, rotation.T @ (p1 - origin), atol=1e-12)
    assert rig.pose(tuple(in_ring2), rig.quaternion, frame_id='ring') is None
    np.testing.assert_allclose(c.inputs.target.position, in_ring2, atol=0)
    # An unknown ring is refused, naming the known ones.
    rejection = rig.pose(tuple(p1), rig.quaternion, frame_id='ring_9')
    assert rejection.reason == 'wrong_frame_id' and 'ring_1 .. ring_2' in rejection.detail


def test_ring_pose_stamped_before_the_change_means_the_old_ring():
    rig = pushed_rig()
    stamp_before = rig.now_ns
    run_build(rig)
    c = rig.c
    origin, rotation = c.build_config[0].transform()
    p = np.array(rig.position)
    c.inputs.pose = None                                  # (allow an older stamp)
    assert c.on_pose('ring', stamp_before, tuple(p), IDENTITY, stamp_before + 1) is None
    np.testing.assert_allclose(c.inputs.target.position, rotation.T @ (p - origin), atol=1e-12)


# --------------------------------------------------------------------------- pieces
@pytest.mark.parametrize('count', range(1, 13))
def test_default_segments_cover_every_cylinder_once(count):
    segments = default_segments(MACHINE, count)
    flat = [m for s in segments for m in s]
    assert sorted(flat) == list(range(1, N + 1))
    assert len(segments) == count


def test_default_segments_invert_first_key_last():
    segments = default_segments(MACHINE, 6)
    angles = MACHINE.clock_angles_deg
    first = np.array([angles[m - 1] for m in segments[0]])
    last = np.array([angles[m - 1] for m in segments[-1]])
    assert np.all(np.abs(first - 180.0) <= 30.0)          # the invert, at the bottom
    assert np.all((last <= 30.0) | (last >= 330.0))       # the key, at the top


@pytest.mark.parametrize('entries, expected', [
    (['1,2', '2,3'], 'named twice'),
    (['1,2'], 'behind no segment'),
    (['1,x'], 'comma-separated'),
    (['1,99'], 'does not exist'),
    (['', '1,2,3'], 'at least one'),
])
def test_parse_segments_refusals(entries, expected):
    with pytest.raises(ValueError, match=expected):
        parse_segments(entries, 3)


def test_too_few_engaged_in_the_segments_is_refused_at_configure():
    from shield_ik_core.schema import ParameterError
    from shield_ik_ros.ring_build import build_config
    values = machine_values()
    values['ring.segment_cylinders'] = [','.join(str(i) for i in range(1, 20)),
                                        ','.join(str(i) for i in range(20, 28))]
    with pytest.raises(ParameterError, match='min_engaged'):
        build_config(values, MACHINE)


def test_ring_build_update_moves_states_only_at_rest_on_target():
    ring = ring_from_parameters(machine_values(), MACHINE)
    b = RingBuild(MACHINE, 1)
    from shield_ik_ros.ring_build import build_config
    settings = build_config(machine_values(), MACHINE).settings
    position = MACHINE.retracted_position() + [ADVANCE, 0, 0]
    held = stroke_equation(MACHINE, position, IDENTITY)
    assert b.start(held, position, np.eye(3), ring, settings) is None
    assert b.release_next() is None
    i = b.released[0]
    x = b.targets.copy()
    v = np.zeros(N)
    v[i] = 1e-6                                           # still moving: not retracted
    b.update(x, v)
    assert b.states[i] is CylinderState.RETRACTING
    b.update(x, np.zeros(N))
    assert b.states[i] is CylinderState.RETRACTED


def test_ring_build_report_levels_follow_the_tail_gap():
    from dataclasses import replace
    from shield_ik_ros.diagnostics import DiagnosticsReporter, Level
    rig = pushed_rig()
    picture = rig.c.picture()
    gaps = np.full(N, 0.07)
    levels = {}
    for name, limit, smallest in (('room', 0.02, 0.05), ('near', 0.02, 0.025),
                                  ('below', 0.02, 0.01), ('off', None, 0.01),
                                  ('off, touching', None, -0.001)):
        gaps[13] = smallest
        report = DiagnosticsReporter.ring_build(replace(picture, tail_gaps=gaps.copy(),
                                                        min_tail_gap_m=limit))
        levels[name] = report.level
        assert dict(report.values)['min_tail_gap_cylinder'] == '14'
    assert levels == {'room': Level.OK, 'near': Level.WARN, 'below': Level.ERROR,
                      'off': Level.OK, 'off, touching': Level.ERROR}


def test_a_step_given_up_by_its_service_is_never_taken():
    from shield_ik_ros.controller import PendingStep
    rig = pushed_rig()
    late = PendingStep()
    rig.c.request(command=('start', late))
    assert late.wait(0.01)[0] is False                    # the service gave up first
    rig.c.apply_requested()
    assert not rig.c.build.building                       # so the tick thread did not take it
    on_time = PendingStep()
    rig.c.request(command=('start', on_time))
    rig.c.apply_requested()
    assert on_time.wait(0.01) == (True, 'ring build of ring 2 started')
    assert rig.c.build.building


def test_the_attached_machine_is_built_once_per_attachment():
    rig = pushed_rig()
    ok(rig, 'start')
    ok(rig, 'release_next')
    segment = [m - 1 for m in rig.c.build_config.settings.segments[0]]
    until(rig, lambda: states(rig)[segment[0]] == 'retracted')
    ok(rig, 'segment_placed')
    follow(rig, 2)
    first = rig.c.build.attachment()
    assert first is not MACHINE
    follow(rig, 5)
    assert rig.c.build.attachment() is first and rig.c._estimate_on[0] is first
