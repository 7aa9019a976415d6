"""GuidanceInputs: every rejection reason, counting, holding, expiry, target assembly. No rclpy."""

import math

import numpy as np
import pytest
from shield_ik_core import matrix_from_quaternion, ring_from_shield, twist_from_poses

from logic_harness import feasible_position, IDENTITY, MS, SEC, T0, yaw_quaternion
from shield_ik_ros.inputs import GuidanceInputs, REJECT_REASONS, Rejection, TOPICS
from shield_ik_ros.settings import NodeSettings

P0 = feasible_position()
TWIST = (0.01, 0.002, -0.001, 1e-4, -2e-4, 3e-4)
ACCEL = (0.001, -0.002, 0.0005, 1e-5, 2e-5, -3e-5)


@pytest.fixture
def held():
    """Inputs holding a valid pose (stamp T0), twist and accel, received at T0."""
    inputs = GuidanceInputs(NodeSettings())
    assert inputs.on_pose('ring', T0, P0, IDENTITY, T0) is None
    assert inputs.on_twist(TWIST, T0) is None
    assert inputs.on_accel(ACCEL, T0) is None
    return inputs


def snapshot(inputs):
    t = inputs.target
    return (inputs.pose, inputs.twist, inputs.accel, inputs.target_stamp_ns, inputs.expiry_ns,
            tuple(np.concatenate([t.position, t.rotation.ravel(), t.velocity,
                                  t.angular_velocity, t.acceleration, t.angular_acceleration])))


NOW = T0 + 10 * MS
BIG = 1e308
# (topic, call arguments after the handler's name, reason, text expected in the detail)
POSE = ('ring', NOW, P0, IDENTITY, NOW)
BAD_INPUTS = [
    ('pose', ('ring', NOW, (math.nan, 0.0, 0.0), IDENTITY, NOW), 'non_finite', 'nan'),
    ('pose', ('ring', NOW, (3.0, math.inf, 0.0), IDENTITY, NOW), 'non_finite', 'inf'),
    ('pose', ('ring', NOW, P0, (0.0, 0.0, -math.inf, 1.0), NOW), 'non_finite', '-inf'),
    ('twist', ((0.0, math.nan, 0.0, 0.0, 0.0, 0.0), NOW), 'non_finite', 'nan'),
    ('twist', ((0.0, 0.0, 0.0, 0.0, 0.0, -math.inf), NOW), 'non_finite', '-inf'),
    ('accel', ((math.inf, 0.0, 0.0, 0.0, 0.0, 0.0), NOW), 'non_finite', 'inf'),
    ('accel', ((0.0, 0.0, 0.0, math.nan, 0.0, 0.0), NOW), 'non_finite', 'nan'),
    # Beyond the physical bounds (defaults 50 m, 2 m/s, 0.5 rad/s, 10 m/s^2, 5 rad/s^2).
    ('pose', ('ring', NOW, (50.000001, 0.0, 0.0), IDENTITY, NOW), 'out_of_bounds', '50 m'),
    ('pose', ('ring', NOW, (-30.0, 30.0, 30.0), IDENTITY, NOW), 'out_of_bounds', '51.9615 m'),
    ('pose', ('ring', NOW, (1e160, 0.0, 0.0), IDENTITY, NOW), 'out_of_bounds', '1e+160'),
    ('pose', ('ring', NOW, (BIG, BIG, BIG), IDENTITY, NOW), 'out_of_bounds', '1e+308'),
    ('twist', ((2.0000001, 0.0, 0.0, 0.0, 0.0, 0.0), NOW), 'out_of_bounds', '|linear| 2'),
    ('twist', ((1.5, 1.5, 0.0, 0.0, 0.0, 0.0), NOW), 'out_of_bounds', '|linear| 2.12132'),
    ('twist', ((0.0, 0.0, 0.0, 0.3, 0.3, 0.3), NOW), 'out_of_bounds', '|angular| 0.519615'),
    ('twist', ((0.0, 0.0, 0.0, 0.0, 0.0, 1e160), NOW), 'out_of_bounds', '|angular| 1e+160'),
    ('twist', ((0.0, 0.0, 0.0, BIG, BIG, BIG), NOW), 'out_of_bounds', '|angular| 1.73205e+308'),
    ('twist', ((BIG, 0.0, 0.0, 0.0, 0.0, 0.0), NOW), 'out_of_bounds', '|linear| 1e+308'),
    ('accel', ((10.000001, 0.0, 0.0, 0.0, 0.0, 0.0), NOW), 'out_of_bounds', '(max 10)'),
    ('accel', ((0.0, 0.0, 0.0, 5.000001, 0.0, 0.0), NOW), 'out_of_bounds', '(max 5)'),
    ('accel', ((0.0, 0.0, 0.0, BIG, 0.0, 0.0), NOW), 'out_of_bounds', '|angular| 1e+308'),
    ('accel', ((0.0, 0.0, 0.0, 0.0, 1e160, 0.0), NOW), 'out_of_bounds', 'rad/s^2'),
    ('accel', ((0.0, -BIG, 0.0, 0.0, 0.0, 0.0), NOW), 'out_of_bounds', 'm/s^2'),
    ('pose', ('ring', NOW, P0, (0.0, 0.0, 0.0, 0.0), NOW), 'bad_quaternion', ''),
    ('pose', ('ring', NOW, P0, (0.0, 0.0, 0.0, 1.0011), NOW), 'bad_quaternion', ''),
    ('pose', ('ring', NOW, P0, (0.5, 0.5, 0.5, 0.5 * 0.99), NOW), 'bad_quaternion', ''),
    ('pose', ('ring', NOW, P0, (BIG, BIG, 0.0, 1.0), NOW), 'bad_quaternion', ''),
    ('pose', ('', NOW, P0, IDENTITY, NOW), 'wrong_frame_id', "frame_id ''"),
    ('pose', ('map', NOW, P0, IDENTITY, NOW), 'wrong_frame_id', "expected 'ring'"),
    ('pose', ('/ring', NOW, P0, IDENTITY, NOW), 'wrong_frame_id', "'/ring'"),
    ('pose', ('ring ', NOW, P0, IDENTITY, NOW), 'wrong_frame_id', "'ring '"),
    ('pose', ('r' * 100_000, NOW, P0, IDENTITY, NOW), 'wrong_frame_id', "'" + 'r' * 40 + "...'"),
    ('pose', ('ring', 0, P0, IDENTITY, NOW), 'zero_stamp', 'header.stamp is 0'),
    ('pose', ('ring', NOW + 500 * MS + 1, P0, IDENTITY, NOW), 'future_stamp', '0.500 s ahead'),
    ('pose', ('ring', NOW + 1000 * SEC, P0, IDENTITY, NOW), 'future_stamp', '1000.000 s ahead'),
    ('pose', ('ring', T0 - 1, P0, IDENTITY, NOW), 'older_than_held', 'older than the held'),
    ('pose', ('ring', T0 - 2 * MS, P0, IDENTITY, NOW), 'older_than_held', '0.002000 s older'),
    # Too old on arrival is checked before the held stamp: a far-past stamp is too_old.
    ('pose', ('ring', NOW - 500 * MS - 1, P0, IDENTITY, NOW), 'too_old', '0.500 s old'),
    ('pose', ('ring', 1, P0, IDENTITY, NOW), 'too_old', '(input_timeout_s 0.5)'),
    # Wrong lengths and non-numbers are a caller's bug: refused, never held.
    ('pose', ('ring', NOW, (3.0, 0.0), IDENTITY, NOW), 'internal_error', 'ValueError'),
    ('pose', ('ring', NOW, (3.0, 0.0, 0.0, 0.0), IDENTITY, NOW), 'internal_error', 'ValueError'),
    ('pose', ('ring', NOW, P0, (0.0, 0.0, 1.0), NOW), 'internal_error', 'ValueError'),
    ('pose', ('ring', NOW, (3.0, 'x', 0.0), IDENTITY, NOW), 'internal_error', 'TypeError'),
    ('pose', (None, NOW, P0, IDENTITY, NOW), 'internal_error', 'TypeError'),
    ('twist', ((0.01, 0.0, 0.0, 0.0, 0.0), NOW), 'internal_error', 'needs 6 values, got 5'),
    ('twist', (None, NOW), 'internal_error', 'TypeError'),
    ('accel', ((0.0,) * 7, NOW), 'internal_error', 'needs 6 values, got 7'),
    ('accel', ((0.0, 0.0, 0.0, 0.0, 0.0, 'x'), NOW), 'internal_error', 'TypeError'),
]
TOPIC_OF = {'pose': 'target_pose', 'twist': 'target_twist', 'accel': 'target_accel'}
# The core's quaternion norm overflows (a RuntimeWarning) for 1e308 entries, then refuses it.
OVERFLOW = pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')


def call(inputs, kind, args):
    return getattr(inputs, f'on_{kind}')(*args)


@OVERFLOW
@pytest.mark.parametrize('kind, args, reason, detail', BAD_INPUTS)
def test_each_bad_input_is_rejected_with_its_reason_counted_and_changes_nothing(
        held, kind, args, reason, detail):
    before = snapshot(held)
    received = dict(held.received)
    rejection = call(held, kind, args)
    assert isinstance(rejection, Rejection)
    assert (rejection.topic, rejection.reason) == (TOPIC_OF[kind], reason)
    assert detail in rejection.detail
    assert len(rejection.detail) < 400          # a 100,000-character frame id is cut
    assert str(rejection) == f'{TOPIC_OF[kind]}: {reason}: {rejection.detail}'
    assert held.rejected == {r: int(r == reason) for r in REJECT_REASONS}
    assert held.rejected_total == 1 and held.last_rejection is rejection
    assert held.received == {t: received[t] + (t == TOPIC_OF[kind]) for t in TOPICS}
    # The held target stays in force: same objects and the same numbers.
    assert snapshot(held) == before


def test_every_reason_has_a_case():
    assert {case[2] for case in BAD_INPUTS} == set(REJECT_REASONS)


def test_too_old_on_arrival_and_the_first_pose_has_no_older_than_held():
    inputs = GuidanceInputs(NodeSettings())
    # A far-past stamp with nothing held yet is too old, not older than a held one.
    r = inputs.on_pose('ring', T0 - 500 * MS - 1, P0, IDENTITY, T0)
    assert (r.reason, inputs.target) == ('too_old', None)
    assert '0.500 s old (input_timeout_s 0.5)' in r.detail
    assert inputs.on_pose('ring', 1, P0, IDENTITY, T0).reason == 'too_old'
    assert inputs.on_pose('ring', T0 - 500 * MS, P0, IDENTITY, T0) is None      # exactly on it
    # Held at T0 - 0.5 s: a later stamp that is still too old.
    r = inputs.on_pose('ring', T0 - 400 * MS, P0, IDENTITY, T0 + 100 * MS + 1)
    assert r.reason == 'too_old'
    assert inputs.rejected['too_old'] == 3 and inputs.rejected_total == 3


def test_boundary_values_are_accepted():
    inputs = GuidanceInputs(NodeSettings())
    assert inputs.on_pose('ring', T0 + 500 * MS, (50.0, 0.0, 0.0), IDENTITY, T0) is None
    assert inputs.on_pose('ring', T0 + 500 * MS, P0, (0.0, 0.0, 0.0, 1.0009), T0) is None
    np.testing.assert_allclose(inputs.target.rotation, np.eye(3), atol=1e-15)  # normalised
    assert inputs.on_twist((2.0, 0.0, 0.0, 0.0, 0.0, 0.5), T0) is None
    assert inputs.on_accel((0.0, 0.0, -10.0, 0.0, -5.0, 0.0), T0) is None
    assert inputs.rejected_total == 0


def test_an_equal_stamp_replaces_the_held_pose(held):
    moved = (P0[0] + 0.01, P0[1], P0[2])
    assert held.on_pose('ring', T0, moved, IDENTITY, T0 + MS) is None
    np.testing.assert_array_equal(held.target.position, moved)


@OVERFLOW
def test_rejections_accumulate_per_reason_and_received_counts_every_message(held):
    for kind, args, _, _ in BAD_INPUTS:
        call(held, kind, args)
    expected = {r: sum(case[2] == r for case in BAD_INPUTS) for r in REJECT_REASONS}
    assert held.rejected == expected
    assert held.rejected_total == len(BAD_INPUTS)
    for kind, topic in TOPIC_OF.items():
        assert held.received[topic] == 1 + sum(case[0] == kind for case in BAD_INPUTS)
    assert held.last_rejection.reason == BAD_INPUTS[-1][2]


@OVERFLOW
def test_held_target_stays_in_force_through_a_stream_of_bad_inputs_then_updates(held):
    before = snapshot(held)
    for kind, args, _, _ in BAD_INPUTS * 3:
        call(held, kind, args)
    assert snapshot(held) == before
    later = (P0[0] + 0.002, P0[1], P0[2])
    assert held.on_pose('ring', T0 + 20 * MS, later, IDENTITY, T0 + 20 * MS) is None
    np.testing.assert_array_equal(held.target.position, later)
    assert held.target_stamp_ns == T0 + 20 * MS


def test_target_assembles_pose_twist_and_accel_in_the_ring_frame():
    inputs = GuidanceInputs(NodeSettings())
    assert inputs.target is None and inputs.expiry_ns is None
    # A twist and accel that arrive before the first pose are held and used once it comes.
    assert inputs.on_twist(TWIST, T0) is None and inputs.target is None
    assert inputs.on_accel(ACCEL, T0 + MS) is None
    q = (0.01, -0.02, 0.03, math.sqrt(1 - 0.01 ** 2 - 0.02 ** 2 - 0.03 ** 2))
    assert inputs.on_pose('ring', T0 + 2 * MS, P0, q, T0 + 3 * MS) is None
    t = inputs.target
    np.testing.assert_array_equal(t.position, P0)
    np.testing.assert_allclose(t.rotation, matrix_from_quaternion(q), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.r_[t.velocity, t.angular_velocity], TWIST)
    np.testing.assert_array_equal(np.r_[t.acceleration, t.angular_acceleration], ACCEL)
    assert inputs.target_stamp_ns == T0 + 2 * MS
    assert inputs.pose.receive_ns == T0 + 3 * MS
    assert inputs.expiry_ns == T0 + 500 * MS        # the twist's, received first


def test_twist_and_accel_expire_after_the_timeout_and_count_as_zero():
    inputs = GuidanceInputs(NodeSettings())
    inputs.on_pose('ring', T0, P0, IDENTITY, T0)
    inputs.on_twist(TWIST, T0 + 100 * MS)
    inputs.on_accel(ACCEL, T0 + 200 * MS)
    assert inputs.expiry_ns == T0 + 600 * MS
    assert inputs.expire(T0 + 600 * MS) == []                  # not older than the timeout yet
    np.testing.assert_array_equal(inputs.target.velocity, TWIST[:3])
    assert inputs.expire(T0 + 600 * MS + 1) == ['target_twist']
    t = inputs.target
    assert not t.velocity.any() and not t.angular_velocity.any()
    np.testing.assert_array_equal(t.acceleration, ACCEL[:3])
    assert inputs.expiry_ns == T0 + 700 * MS
    assert inputs.twist is None and inputs.twist_receive_ns == T0 + 100 * MS   # kept for diag
    assert inputs.expire(T0 + 800 * MS) == ['target_accel']
    assert not inputs.target.acceleration.any() and not inputs.target.angular_acceleration.any()
    assert inputs.expiry_ns is None
    # A fresh twist applies again.
    inputs.on_twist(TWIST, T0 + 900 * MS)
    np.testing.assert_array_equal(inputs.target.angular_velocity, TWIST[3:])


def test_body_frame_twist_and_accel_are_rotated_into_the_ring_frame_with_the_held_attitude():
    inputs = GuidanceInputs(NodeSettings(twist_frame='shield'))
    q = yaw_quaternion(math.pi / 2)                 # {B} x axis is {A} y axis
    inputs.on_pose('ring', T0, P0, q, T0)
    inputs.on_twist((0.01, 0.0, 0.0, 0.0, 1e-3, 0.0), T0)
    inputs.on_accel((0.0, 0.002, 0.0, 1e-4, 0.0, 0.0), T0)
    t = inputs.target
    np.testing.assert_allclose(t.velocity, [0.0, 0.01, 0.0], atol=1e-17)
    np.testing.assert_allclose(t.angular_velocity, [-1e-3, 0.0, 0.0], atol=1e-18)
    np.testing.assert_allclose(t.acceleration, [-0.002, 0.0, 0.0], atol=1e-18)
    np.testing.assert_allclose(t.angular_acceleration, [0.0, 1e-4, 0.0], atol=1e-19)
    # A general attitude: exactly ring_from_shield(R, vector) of each vector.
    q = (0.1, -0.2, 0.3, math.sqrt(1 - 0.14))
    inputs.on_pose('ring', T0 + MS, P0, q, T0 + MS)
    inputs.on_twist(TWIST, T0 + MS)
    inputs.on_accel(ACCEL, T0 + MS)
    t, rot = inputs.target, inputs.pose.rotation
    for got, sent in ((t.velocity, TWIST[:3]), (t.angular_velocity, TWIST[3:]),
                      (t.acceleration, ACCEL[:3]), (t.angular_acceleration, ACCEL[3:])):
        np.testing.assert_array_equal(got, ring_from_shield(rot, sent))
    # Back to twist_frame 'ring' at run time: the same held vectors, unrotated.
    inputs.settings = inputs.settings.changed({'twist_frame': 'ring'})
    np.testing.assert_array_equal(inputs.target.velocity, TWIST[:3])
    np.testing.assert_array_equal(inputs.target.angular_acceleration, ACCEL[3:])


def test_derived_twist_is_the_backward_difference_of_the_last_two_valid_poses():
    s = NodeSettings(derive_twist_from_poses=True, twist_frame='shield')
    inputs = GuidanceInputs(s)
    inputs.on_twist((0.05, 0.0, 0.0, 0.0, 0.0, 0.1), T0)       # counted, not used
    inputs.on_accel(ACCEL, T0)
    inputs.on_pose('ring', T0, P0, yaw_quaternion(0.1), T0)
    assert not inputs.target.velocity.any() and not inputs.target.angular_velocity.any()
    assert inputs.received['target_twist'] == 1
    p1 = (P0[0] + 0.01, P0[1] - 0.002, P0[2])
    inputs.on_pose('ring', T0 + 100 * MS, p1, yaw_quaternion(0.1 + 0.001), T0 + 100 * MS)
    t = inputs.target
    np.testing.assert_allclose(t.velocity, [0.1, -0.02, 0.0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(t.angular_velocity, [0.0, 0.0, 0.01], rtol=1e-6, atol=1e-15)
    v, w = twist_from_poses(P0, matrix_from_quaternion(yaw_quaternion(0.1)), p1,
                            matrix_from_quaternion(yaw_quaternion(0.101)), 0.1)
    np.testing.assert_array_equal(t.velocity, v)
    np.testing.assert_array_equal(t.angular_velocity, w)
    # Differences of ring-frame poses stay in {A}; the accel is still read in {B} and rotated.
    np.testing.assert_array_equal(t.acceleration, ring_from_shield(inputs.pose.rotation,
                                                                   ACCEL[:3]))
    # A rejected pose leaves the derivation's pair alone.
    inputs.on_pose('ring', T0 + 50 * MS, P0, IDENTITY, T0 + 120 * MS)
    np.testing.assert_array_equal(inputs.target.velocity, v)
    # Switching derivation off at run time brings target_twist back (rotated into {A}).
    inputs.settings = s.changed({'derive_twist_from_poses': False})
    np.testing.assert_allclose(inputs.target.angular_velocity, [0.0, 0.0, 0.1], atol=1e-17)
