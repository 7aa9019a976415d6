"""StrokeFeedback and PoseFromStrokes: every rejection reason, matching by name, the held
measurement; the pose from the strokes against the core's forward(). No rclpy."""

import math

import numpy as np
import pytest
from shield_ik_core import forward, matrix_from_euler_zyx, rotation_exp, rotation_log, solve, \
    strokes

from logic_harness import feasible_position, IDENTITY, MACHINE, MS, N, SEC, T0
from shield_ik_ros.feedback import (FEEDBACK_REJECT_REASONS, Measurement, PoseFromStrokes,
                                    StrokeFeedback)
from shield_ik_ros.inputs import HeldPose
from shield_ik_ros.settings import NodeSettings

NAMES = list(MACHINE.cylinder_names)
S = NodeSettings()


def joint_state(feedback, *args):
    """The handler's Rejection as its logged text (None when held)."""
    rejection = feedback.on_joint_state(*args)
    assert rejection is None or rejection.topic == 'joint_states'
    return None if rejection is None else str(rejection)
MARGIN = S.feedback_stroke_margin_m                  # 0.05 m
STROKE_MAX = float(MACHINE.stroke_max[0])            # 2.15 m, every cylinder
VALID = [0.5 + 0.01 * i for i in range(N)]           # distinct, to see the order
NOW = T0 + 10 * MS


def feedback():
    return StrokeFeedback(MACHINE, MARGIN)


def held_feedback():
    """Feedback holding VALID, stamp T0, received at T0."""
    fb = feedback()
    assert joint_state(fb, NAMES, VALID, [], T0, T0) is None
    return fb


def with_value(i, value, values=VALID):
    out = list(values)
    out[i] = value
    return out


# ---------------------------------------------------------------- StrokeFeedback: rejections
# (names, positions, velocities, stamp, reason, text the detail must contain)
SHORT = NAMES[:6] + NAMES[7:]                         # no cylinder_07
RENAMED = [('cyl_03' if n == 'cylinder_03' else 'cyl_20' if n == 'cylinder_20' else n)
           for n in NAMES]
REJECTIONS = [
    (SHORT, VALID[:N - 1], [], NOW, 'missing_cylinder', 'no cylinder_07'),
    (RENAMED, VALID, [], NOW, 'missing_cylinder', 'no cylinder_03, cylinder_20'),
    ([], [], [], NOW, 'missing_cylinder',
     'no cylinder_01, cylinder_02, cylinder_03, cylinder_04, cylinder_05 and 22 more'),
    (NAMES, VALID[:N - 1], [], NOW, 'malformed', f'{N} names but {N - 1} positions'),
    (NAMES, VALID + [0.5], [], NOW, 'malformed', f'{N} names but {N + 1} positions'),
    (NAMES, with_value(3, math.nan), [], NOW, 'non_finite', 'strokes of cylinder_04'),
    (NAMES, with_value(8, -math.inf, with_value(3, math.inf)), [], NOW, 'non_finite',
     'strokes of cylinder_04, cylinder_09'),
    (NAMES, with_value(4, 2.3), [], NOW, 'out_of_range',
     'cylinder_05 2.3 m is more than 0.05 m outside the stroke range'),
    (NAMES, with_value(26, -0.0501), [], NOW, 'out_of_range', 'cylinder_27 -0.0501 m'),
    (NAMES, with_value(0, 1e300), [], NOW, 'out_of_range', 'cylinder_01 1e+300 m'),
    (NAMES, VALID, [], T0 - 2 * MS, 'older_than_held',
     'stamp 0.002000 s older than the held measurement'),
    (NAMES, VALID, [], T0 - 1, 'older_than_held', 'stamp 0.000000 s older'),
    (NAMES, ['0.5'] + ['x'] * (N - 1), [], NOW, 'internal_error', 'ValueError: could not '
     'convert string'),
    (NAMES, None, [], NOW, 'internal_error', 'TypeError: '),
    (None, VALID, [], NOW, 'internal_error', 'TypeError: '),
]


@pytest.mark.parametrize('names, positions, velocities, stamp, reason, text', REJECTIONS)
def test_each_rejection_is_counted_named_and_keeps_the_held_measurement(
        names, positions, velocities, stamp, reason, text):
    fb = held_feedback()
    before = fb.latest
    problem = joint_state(fb, names, positions, velocities, stamp, NOW)
    assert problem is not None and problem.startswith(f'joint_states: {reason}: ')
    assert text in problem
    assert fb.last_rejection == problem
    assert fb.rejected == {r: int(r == reason) for r in FEEDBACK_REJECT_REASONS}
    assert fb.rejected_total == 1 and fb.received == 2
    assert fb.latest is before                      # the held measurement is unchanged
    np.testing.assert_array_equal(before.strokes, VALID)
    assert fb.age_s(NOW) == pytest.approx(0.010, abs=1e-12)


def test_every_reason_is_tested():
    assert {r[4] for r in REJECTIONS} == set(FEEDBACK_REJECT_REASONS)


def test_the_checks_run_in_order_malformed_nonfinite_range_stamp():
    fb = held_feedback()
    # Too few positions and a missing name: the lengths are checked first.
    assert 'malformed' in joint_state(fb, SHORT, VALID, [], NOW, NOW)
    # NaN and out of range: the NaN is named.
    assert 'non_finite' in joint_state(fb, 
        NAMES, with_value(1, math.nan, with_value(0, 9.0)), [], NOW, NOW)
    # Out of range and older than held: out_of_range.
    assert 'out_of_range' in joint_state(fb, NAMES, with_value(0, 9.0), [], T0 - SEC, NOW)
    # Only the first cylinder out of range is named.
    problem = joint_state(fb, NAMES, with_value(9, -1.0, with_value(5, 3.0)), [], NOW, NOW)
    assert 'cylinder_06 3 m' in problem and 'cylinder_10' not in problem
    assert fb.rejected_total == 4 and fb.received == 5


def test_non_numbers_are_an_internal_error_not_an_exception():
    fb = feedback()
    for positions in (object(), [object()] * N, [1j] * N):
        problem = joint_state(fb, NAMES, positions, [], NOW, NOW)
        assert problem.startswith('joint_states: internal_error: ')
    assert fb.rejected['internal_error'] == 3 and fb.latest is None


# ---------------------------------------------------------------- the stroke-range edge
def test_margin_edge_at_the_bound_is_accepted_and_just_beyond_refused():
    bounds = MACHINE.limit_bounds
    hi = float(bounds.stroke_hi[0] + MARGIN)
    lo = float(bounds.stroke_lo[0] - MARGIN)
    for edge, beyond in ((hi, np.nextafter(hi, math.inf)), (lo, np.nextafter(lo, -math.inf))):
        fb = feedback()
        assert joint_state(fb, NAMES, with_value(12, edge), [], NOW, NOW) is None
        assert fb.latest.strokes[12] == edge
        problem = joint_state(fb, NAMES, with_value(12, float(beyond)), [], NOW, NOW)
        assert problem.startswith('joint_states: out_of_range: cylinder_13 ')
        assert fb.latest.strokes[12] == edge


def test_a_stroke_exactly_the_margin_beyond_the_range_in_decimal_is_accepted():
    # 2.15 + 0.05 rounds to 2.1999999999999997: the reading 2.2 m is 0.05 m beyond, not more.
    fb = feedback()
    assert STROKE_MAX + MARGIN < 2.2
    assert joint_state(fb, NAMES, with_value(0, 2.2), [], NOW, NOW) is None
    assert joint_state(fb, NAMES, with_value(0, -0.05), [], NOW, NOW) is None
    # Beyond by more than the machine's rounding tolerance (1e-9 m): refused.
    assert 'out_of_range' in joint_state(fb, NAMES, with_value(0, 2.2 + 2e-9), [], NOW, NOW)
    assert 'out_of_range' in joint_state(fb, NAMES, with_value(0, -0.05 - 2e-9), [], NOW,
                                               NOW)
    zero = StrokeFeedback(MACHINE, 0.0)          # margin 0: the range itself
    assert joint_state(zero, NAMES, with_value(0, STROKE_MAX), [], NOW, NOW) is None
    assert 'more than 0 m outside' in joint_state(zero, NAMES, with_value(0, 2.1501), [],
                                                          NOW, NOW)


# ---------------------------------------------------------------- matching by name
def test_extra_joints_are_ignored_whatever_their_values():
    fb = feedback()
    names = ['wheel_left'] + NAMES[:10] + ['cutterhead', 'gripper'] + NAMES[10:]
    positions = [math.nan] + VALID[:10] + [1e300, -math.inf] + VALID[10:]
    velocities = [math.nan] + [0.001] * 10 + [0.0, 0.0] + [0.002] * (N - 10)
    assert joint_state(fb, names, positions, velocities, NOW, NOW) is None
    np.testing.assert_array_equal(fb.latest.strokes, VALID)
    np.testing.assert_array_equal(fb.latest.velocities, [0.001] * 10 + [0.002] * (N - 10))


def test_any_joint_order_gives_the_strokes_in_cylinder_order():
    rng = np.random.default_rng(3)
    fb = feedback()
    for k in range(5):
        order = rng.permutation(N)
        names = [NAMES[i] for i in order]
        positions = [VALID[i] for i in order]
        velocities = [1e-3 * i for i in order]
        assert joint_state(fb, names, positions, velocities, NOW + k, NOW + k) is None
        np.testing.assert_array_equal(fb.latest.strokes, VALID)
        np.testing.assert_array_equal(fb.latest.velocities, 1e-3 * np.arange(N))


def test_index_cache_is_reused_for_the_same_names_and_rebuilt_when_they_change():
    fb = feedback()
    names = list(reversed(NAMES))
    assert joint_state(fb, names, VALID, [], NOW, NOW) is None
    key, index = fb._index_cache
    assert key == tuple(names)
    # An equal list (a new message, a new list object): the same index array.
    assert joint_state(fb, list(names), VALID, [], NOW + 1, NOW + 1) is None
    assert fb._index_cache[1] is index
    np.testing.assert_array_equal(fb.latest.strokes, VALID[::-1])
    # The same list object changed in place: rebuilt (the key is the names, not the object).
    names[0], names[1] = names[1], names[0]
    assert joint_state(fb, names, VALID, [], NOW + 2, NOW + 2) is None
    assert fb._index_cache[1] is not index
    expected = VALID[::-1]
    expected[-1], expected[-2] = VALID[1], VALID[0]
    np.testing.assert_array_equal(fb.latest.strokes, expected)
    # A missing cylinder is cached too, and a complete list afterwards is used again.
    assert 'missing_cylinder' in joint_state(fb, SHORT, VALID[:N - 1], [], NOW + 3, NOW + 3)
    assert 'missing_cylinder' in joint_state(fb, SHORT, VALID[:N - 1], [], NOW + 4, NOW + 4)
    assert joint_state(fb, NAMES, VALID, [], NOW + 5, NOW + 5) is None
    np.testing.assert_array_equal(fb.latest.strokes, VALID)
    assert fb.rejected_total == 2


# ---------------------------------------------------------------- velocities
@pytest.mark.parametrize('velocities', [
    [], [0.001] * (N - 1), [0.001] * (N + 1), with_value(5, math.nan, [0.001] * N),
    with_value(0, math.inf, [0.001] * N)])
def test_velocities_are_optional_absent_wrong_length_or_non_finite_are_none(velocities):
    fb = feedback()
    assert joint_state(fb, NAMES, VALID, velocities, NOW, NOW) is None
    assert fb.latest.velocities is None
    np.testing.assert_array_equal(fb.latest.strokes, VALID)
    assert fb.rejected_total == 0


def test_finite_velocities_are_held_in_cylinder_order():
    fb = feedback()
    names = NAMES[1:] + NAMES[:1]
    v = [0.01 * (i + 1) for i in range(N)]
    assert joint_state(fb, names, VALID[1:] + VALID[:1], v[1:] + v[:1], NOW, NOW) is None
    np.testing.assert_allclose(fb.latest.velocities, v, rtol=0, atol=0)


# ---------------------------------------------------------------- holding, stamps, age
def test_the_held_measurement_is_a_copy_with_stamp_and_receive_time():
    fb = feedback()
    assert fb.age_s(T0) is None and fb.latest is None
    positions = np.array(VALID)
    assert joint_state(fb, NAMES, positions, [], T0 + 3 * MS, T0 + 5 * MS) is None
    m = fb.latest
    assert isinstance(m, Measurement)
    assert (m.stamp_ns, m.receive_ns) == (T0 + 3 * MS, T0 + 5 * MS)
    positions[:] = 0.0                              # the message's buffer reused
    np.testing.assert_array_equal(m.strokes, VALID)
    # Age from the receive time, not the stamp.
    assert fb.age_s(T0 + 5 * MS) == 0.0
    assert fb.age_s(T0 + 255 * MS) == pytest.approx(0.250, abs=1e-12)
    assert fb.received == 1 and fb.rejected_total == 0 and fb.last_rejection is None


def test_stamps_equal_to_the_held_one_or_zero_are_accepted():
    fb = held_feedback()
    assert joint_state(fb, NAMES, VALID, [], T0, NOW) is None           # equal stamp
    assert joint_state(fb, NAMES, VALID, [], 0, NOW + 1) is None        # unstamped
    assert fb.latest.stamp_ns == 0 and fb.latest.receive_ns == NOW + 1
    assert joint_state(fb, NAMES, VALID, [], T0 + SEC, NOW + 2) is None
    assert 'older_than_held' in joint_state(fb, NAMES, VALID, [], T0, NOW + 3)
    assert fb.latest.stamp_ns == T0 + SEC


def test_a_valid_message_after_rejections_is_held():
    fb = held_feedback()
    joint_state(fb, NAMES, with_value(0, math.nan), [], NOW, NOW)
    joint_state(fb, SHORT, VALID[:N - 1], [], NOW, NOW)
    new = [0.7] * N
    assert joint_state(fb, NAMES, new, [], NOW, NOW + MS) is None
    np.testing.assert_array_equal(fb.latest.strokes, new)
    assert fb.received == 4 and fb.rejected_total == 2
    assert fb.last_rejection.startswith('joint_states: missing_cylinder: ')  # kept


# ---------------------------------------------------------------- PoseFromStrokes
def held_pose(position, rotation):
    return HeldPose(T0, np.asarray(position, dtype=float), np.asarray(rotation, dtype=float), T0)


def estimator(**kwargs):
    return PoseFromStrokes(MACHINE, S.sensor_sigma_m, S.sensor_alpha, **kwargs)


def random_feasible_poses(rng, count):
    """Poses (position (3,), rotation (3, 3)) the solver finds feasible, |y|, |z| < 30 mm."""
    poses = []
    while len(poses) < count:
        p = MACHINE.retracted_position() + [rng.uniform(0.2, 1.9),
                                            *rng.uniform(-0.03, 0.03, 2)]
        r = matrix_from_euler_zyx(*rng.uniform(-0.02, 0.02, 3))
        if solve(MACHINE, p, r).feasible:
            poses.append((p, r))
    return poses


def angle(a, b):
    """Rotation angle (rad) between two rotation matrices."""
    return float(np.linalg.norm(rotation_log(a @ b.T)))


def test_round_trip_matches_the_core_forward_and_the_truth():
    rng = np.random.default_rng(21)
    est = estimator()
    for p, r in random_feasible_poses(rng, 40):
        s = strokes(MACHINE, p, r)
        result = est.update(s, held_pose(p, r))
        core = forward(MACHINE, s, p, r, sigma_m=S.sensor_sigma_m, alpha=S.sensor_alpha)
        assert result is est.result and est.error is None
        assert result.estimated_dofs == core.estimated_dofs == ('x', 'pitch', 'yaw')
        assert np.max(np.abs(result.position - core.position)) < 1e-9
        assert angle(result.rotation, core.rotation) < 1e-9
        assert np.max(np.abs(result.position - p)) < 1e-9 and angle(result.rotation, r) < 1e-9
        assert result.fault is None and core.fault is None
        dp, da = est.disagreement
        assert dp < 1e-9 and da < 1e-7
    assert (est.estimates, est.failures) == (40, 0)


def test_unobserved_dofs_come_from_the_guidance_prior():
    rng = np.random.default_rng(22)
    est = estimator()
    for p, r in random_feasible_poses(rng, 10):
        guide_p = p + [0.0, rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)]
        guide_r = rotation_exp([rng.uniform(-0.004, 0.004), 0.0, 0.0]) @ r
        result = est.update(strokes(MACHINE, p, r), held_pose(guide_p, guide_r))
        assert result.prior_dofs == ('y', 'z', 'roll')
        assert result.position[1] == guide_p[1] and result.position[2] == guide_p[2]
        assert abs(rotation_log(result.rotation @ guide_r.T)[0]) < 1e-15
        # The observed ones stay near the truth (the prior's errors leak in at second order).
        assert abs(result.position[0] - p[0]) < 5e-4
        assert result.fault is None


def test_without_guidance_the_previous_estimate_is_the_prior():
    p = np.array(feasible_position(0.8, lateral=0.01))
    s = strokes(MACHINE, p, np.eye(3))
    est = estimator()
    first = est.update(s, held_pose(p, np.eye(3)))
    assert est.disagreement is not None
    second = est.update(s + 0.001, None)              # advanced by 1 mm, no guidance
    assert second is est.result and est.disagreement is None
    assert second.position[1] == first.position[1] == 0.01
    # Every cylinder 1 mm longer at the held 10 mm lateral offset: the advance follows.
    length = float(MACHINE.closed_lengths[0]) + 0.8 + 0.001
    axial = math.sqrt(length ** 2 - 0.01 ** 2)
    assert second.position[0] - first.position[0] == pytest.approx(
        axial - math.sqrt((length - 0.001) ** 2 - 0.01 ** 2), abs=1e-12)
    assert second.position[0] - first.position[0] > 0.001 + 4e-9


POSE_P = np.array(feasible_position(0.8))
ADVANCE_LENGTH = float(MACHINE.closed_lengths[0]) + 0.8     # 3.4 m: every cylinder's length


@pytest.mark.parametrize('offset_p, offset_theta, expected_m, expected_deg', [
    ((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 0.02, 0.0),
    ((-0.005, 0.0, 0.0), (0.0, 0.0, 0.0), 0.005, 0.0),
    ((0.0, 0.0, 0.0), (0.0, math.radians(0.2), 0.0), 0.0, 0.2),
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(-0.3)), 0.0, 0.3),
    ((0.01, 0.0, 0.0), (0.0, math.radians(0.05), 0.0), 0.01, 0.05)])
def test_disagreement_of_a_known_offset_in_an_observed_dof(offset_p, offset_theta, expected_m,
                                                           expected_deg):
    est = estimator()
    guide_r = rotation_exp(offset_theta)
    est.update(strokes(MACHINE, POSE_P, IDENTITY), held_pose(POSE_P + offset_p, guide_r))
    dp, da = est.disagreement
    assert dp == pytest.approx(expected_m, abs=1e-12)
    assert da == pytest.approx(expected_deg, abs=1e-10)


@pytest.mark.parametrize('offset_p, offset_theta, lateral', [
    ((0.0, 0.01, 0.0), (0.0, 0.0, 0.0), 0.01),
    ((0.0, 0.0, -0.02), (0.0, 0.0, 0.0), 0.02),
    ((0.0, 0.0, 0.0), (math.radians(0.2), 0.0, 0.0), 2 * 2.99 * math.sin(math.radians(0.1)))])
def test_disagreement_of_an_offset_only_in_unobserved_dofs_is_zero_to_first_order(
        offset_p, offset_theta, lateral):
    # A lateral shift (or a roll, which moves every shield point sideways by the same chord)
    # tilts every cylinder alike: the strokes then fit an advance shorter by
    # L - sqrt(L^2 - lateral^2), second order; no angle.
    est = estimator()
    est.update(strokes(MACHINE, POSE_P, IDENTITY),
               held_pose(POSE_P + offset_p, rotation_exp(offset_theta)))
    dp, da = est.disagreement
    radius = np.linalg.norm(MACHINE.shield_points[:, 1:], axis=1)
    assert np.ptp(radius) < 1e-9 and radius[0] == pytest.approx(2.99, abs=1e-12)
    expected = ADVANCE_LENGTH - math.sqrt(ADVANCE_LENGTH ** 2 - lateral ** 2)
    assert dp == pytest.approx(expected, rel=1e-6, abs=1e-13)
    assert dp < 1e-4 and da < 1e-10
    assert est.result.fault is None


def failing_inputs():
    p = POSE_P
    good = strokes(MACHINE, p, IDENTITY)
    return [
        # The strokes of an advance with the guidance 5 m to the side: no convergence.
        (good, held_pose(p + [0.0, 5.0, 0.0], np.eye(3)), 'no convergence'),
        # Guidance upside down: no convergence.
        (good, held_pose(p, rotation_exp([math.pi, 0.0, 0.0])), 'no convergence'),
        (with_value(3, math.nan, good), held_pose(p, np.eye(3)), 'expected a finite stroke'),
        (good[:N - 1], held_pose(p, np.eye(3)), 'expected (27,)'),
        (['x'] * N, held_pose(p, np.eye(3)), 'expected 27 numbers'),
        (np.full(N, 3.0), held_pose(p, np.eye(3)), 'outside the stroke range')]


@pytest.mark.parametrize('case', range(6))
def test_a_failure_is_kept_in_error_with_the_previous_result(case):
    s, guidance, text = failing_inputs()[case]
    est = estimator()
    good = est.update(strokes(MACHINE, POSE_P, IDENTITY), held_pose(POSE_P, np.eye(3)))
    disagreement = est.disagreement
    assert est.update(s, guidance) is None
    assert text in est.error
    assert est.result is good and est.disagreement == disagreement
    assert (est.estimates, est.failures) == (1, 1)
    # The next valid measurement is estimated again, and clears the error.
    p = POSE_P + [0.1, 0.0, 0.0]
    again = est.update(strokes(MACHINE, p, IDENTITY), held_pose(p, np.eye(3)))
    assert again is est.result and est.error is None
    assert np.max(np.abs(again.position - p)) < 1e-9
    assert (est.estimates, est.failures) == (2, 1)


def test_a_failure_before_any_estimate_leaves_no_result():
    est = estimator()
    assert est.update(np.full(N, math.inf)) is None
    assert est.result is None and est.disagreement is None and est.error


def test_every_measurement_feedback_accepts_is_estimated_with_the_feedback_margin():
    # A sensor reading beyond its stroke end, within the feedback margin: StrokeFeedback holds
    # it, so the estimator must take it too (and the fault test names it).
    p = np.array(feasible_position(STROKE_MAX))
    s = strokes(MACHINE, p, IDENTITY)
    np.testing.assert_allclose(s, STROKE_MAX, atol=1e-12)
    for reading in (STROKE_MAX + 0.03, 2.2, float(MACHINE.limit_bounds.stroke_hi[0] + MARGIN)):
        fb = feedback()
        assert joint_state(fb, NAMES, with_value(4, reading, s), [], NOW, NOW) is None
        est = estimator(stroke_margin_m=MARGIN)
        result = est.update(fb.latest.strokes, held_pose(p, np.eye(3)))
        assert est.error is None, est.error
        assert result.fault.isolated and result.fault.cylinder == 5
        assert result.fault.bias_m == pytest.approx(reading - s[4], abs=1e-9)
    # With the core's own 10 mm margin the same reading is no estimate.
    est = estimator()
    assert est.update(with_value(4, STROKE_MAX + 0.03, s)) is None
    assert 'stroke_margin_m = 0.01 m' in est.error


def test_an_isolated_fault_names_the_cylinder_and_its_bias_and_the_pose_excludes_it():
    p, r = POSE_P, matrix_from_euler_zyx(0.004, -0.003, 0.0)
    s = strokes(MACHINE, p, r)
    s[5] += 0.003
    est = estimator()
    result = est.update(s, held_pose(p, r))
    fault = result.fault
    assert fault.isolated and fault.cylinder == 6
    assert fault.bias_m == pytest.approx(0.003, abs=1e-9)
    assert not result.used[5] and result.used.sum() == N - 1
    assert np.max(np.abs(result.position - p)) < 1e-9 and angle(result.rotation, r) < 1e-9
    dp, da = est.disagreement
    assert dp < 1e-9 and da < 1e-7


def test_two_faults_are_not_isolated_and_the_pose_uses_every_cylinder():
    s = strokes(MACHINE, POSE_P, IDENTITY)
    s[2] += 0.003
    s[17] -= 0.002
    est = estimator()
    result = est.update(s, held_pose(POSE_P, np.eye(3)))
    fault = result.fault
    assert fault is not None and not fault.isolated
    assert fault.cylinder is None and fault.bias_m is None
    assert 'more than one fault' in fault.reason
    assert result.used.all() and est.error is None
    assert fault.statistic > fault.threshold
