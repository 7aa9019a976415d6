"""The re-implemented joint_trajectory_controller acceptance rules (jtc_rules.py), rule by rule."""

import math

import pytest
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jtc_rules import FLOAT_EPSILON, jtc_faults, jtc_rejection

JOINTS = ['cylinder_01', 'cylinder_02', 'cylinder_03']
NOW = 1_700_000_000_123_456_789            # the controller's clock on arrival, ns
PERIOD = 10_000_000                        # 100 Hz


def point(positions=(0.1, 0.2, 0.3), velocities=(0.01, 0.0, -0.01), accelerations=(),
          effort=(), tfs_ns=0):
    p = JointTrajectoryPoint()
    p.positions = [float(x) for x in positions]
    p.velocities = [float(x) for x in velocities]
    p.accelerations = [float(x) for x in accelerations]
    p.effort = [float(x) for x in effort]
    p.time_from_start.sec, p.time_from_start.nanosec = divmod(int(tfs_ns), 1_000_000_000)
    return p


def trajectory(points=None, names=JOINTS, stamp_ns=0):
    msg = JointTrajectory()
    msg.joint_names = list(names)
    msg.points = [point()] if points is None else list(points)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return msg


def rejection(msg, now_ns=NOW, **rules):
    return jtc_rejection(msg, now_ns, JOINTS, **rules)


# ---------------------------------------------------------------- the stamp and the end time
def test_zero_stamp_starts_now_and_is_never_in_the_past():
    assert rejection(trajectory(stamp_ns=0)) is None
    assert rejection(trajectory([point(tfs_ns=PERIOD)], stamp_ns=0)) is None


def test_tick_stamp_with_time_from_start_zero_ends_in_the_past_after_any_latency():
    # The node's output before issue 8: stamp = tick time, one point at time_from_start 0.
    tick = NOW - 1_500_000          # delivered 1.5 ms later
    reason = rejection(trajectory(stamp_ns=tick))
    assert reason == ('Received trajectory with non-zero start time (1700000000.121957) that '
                      'ends in the past (1700000000.121957)')
    # Delivered within the same nanosecond it would pass: the comparison is strict.
    assert rejection(trajectory(stamp_ns=NOW)) is None
    assert 'ends in the past' in rejection(trajectory(stamp_ns=NOW - 1))


def test_tick_stamp_with_one_period_ahead_passes_while_latency_is_below_the_period():
    msg = trajectory([point(tfs_ns=PERIOD)], stamp_ns=NOW - 2_000_000)      # 2 ms latency
    assert rejection(msg) is None
    assert rejection(msg, now_ns=NOW - 2_000_000 + PERIOD) is None           # end == now
    assert 'ends in the past' in rejection(msg, now_ns=NOW - 2_000_000 + PERIOD + 1)


def test_end_time_is_the_stamp_plus_the_last_points_time_from_start():
    # Not the sum of the points' times (fixed before Jazzy, ros2_controllers #1090).
    stamp = NOW - 25_000_000
    msg = trajectory([point(tfs_ns=10_000_000), point(tfs_ns=20_000_000)], stamp_ns=stamp)
    assert 'ends in the past' in rejection(msg)                  # ends 5 ms ago
    msg.points[1].time_from_start.nanosec = 30_000_000
    assert rejection(msg) is None                                # ends 5 ms ahead


def test_one_nanosecond_stamp_is_not_zero():
    assert 'ends in the past' in rejection(trajectory(stamp_ns=1))


def test_negative_stamp_cannot_be_converted():
    msg = trajectory()
    msg.header.stamp.sec = -1
    assert 'negative header.stamp.sec' in rejection(msg)


# ---------------------------------------------------------------- joints
def test_joint_names_must_match_in_number_unless_partial_goals_are_allowed():
    msg = trajectory([point(positions=(0.1, 0.2), velocities=())], names=JOINTS[:2])
    assert rejection(msg) == "Joints on incoming trajectory don't match the controller joints."
    assert rejection(msg, allow_partial_joints_goal=True) is None


def test_empty_joint_names_are_refused():
    msg = trajectory([point(positions=(), velocities=())], names=[])
    # With the default, the count check comes first; with partial goals, the emptiness check.
    assert rejection(msg) == "Joints on incoming trajectory don't match the controller joints."
    assert rejection(msg, allow_partial_joints_goal=True) == \
        'Empty joint names on incoming trajectory.'


def test_unknown_joint_is_refused_in_any_order_of_known_ones():
    assert rejection(trajectory(names=[JOINTS[2], JOINTS[0], JOINTS[1]])) is None
    msg = trajectory(names=['cylinder_01', 'cylinder_02', 'cylinder_04'])
    assert rejection(msg) == "Incoming joint cylinder_04 doesn't match the controller's joints."


def test_trajectory_without_points_is_refused():
    assert rejection(trajectory(points=[])) == 'Empty trajectory received.'


# ---------------------------------------------------------------- final velocity
def test_nonzero_final_velocity_needs_the_parameter():
    msg = trajectory()
    assert rejection(msg) is None                    # allow_... = True here (recommended)
    assert rejection(msg, allow_nonzero_velocity_at_trajectory_end=False) == \
        'Velocity of last trajectory point of joint cylinder_01 is not zero: 0.010000000000000'
    # Only the last point counts; a velocity at the float epsilon is zero, just above it is not.
    stop = point(velocities=(0.0, FLOAT_EPSILON, -FLOAT_EPSILON), tfs_ns=PERIOD)
    assert rejection(trajectory([point(), stop]),
                     allow_nonzero_velocity_at_trajectory_end=False) is None
    stop.velocities[1] = math.nextafter(FLOAT_EPSILON, 1.0)
    assert 'joint cylinder_02 is not zero' in rejection(
        trajectory([point(), stop]), allow_nonzero_velocity_at_trajectory_end=False)
    # No velocities at all: nothing to check.
    assert rejection(trajectory([point(velocities=())]),
                     allow_nonzero_velocity_at_trajectory_end=False) is None


def test_final_velocity_list_longer_than_the_joint_names_would_throw():
    msg = trajectory([point(velocities=(0.0, 0.0, 0.0, 0.5))])
    assert 'std::out_of_range' in rejection(msg, allow_nonzero_velocity_at_trajectory_end=False)
    # With the parameter true, the size check refuses it instead.
    assert rejection(msg) == ('Mismatch between joint_names size (3) and velocities (4) at '
                              'point #0.')


# ---------------------------------------------------------------- points
def test_time_from_start_must_increase_strictly():
    a, b = point(tfs_ns=PERIOD), point(tfs_ns=PERIOD)
    assert rejection(trajectory([a, b])) == ('Time between points 0 and 1 is not strictly '
                                             'increasing, it is 0.010000 and 0.010000 '
                                             'respectively')
    b.time_from_start.nanosec = PERIOD + 1
    assert rejection(trajectory([a, b])) is None
    assert 'points 1 and 2' in rejection(trajectory([a, b, point(tfs_ns=5_000_000)]))


def test_positions_required_one_per_joint():
    assert rejection(trajectory([point(positions=(0.1, 0.2))])) == \
        'Mismatch between joint_names size (3) and positions (2) at point #0.'
    assert rejection(trajectory([point(positions=())])) == \
        'Mismatch between joint_names size (3) and positions (0) at point #0.'


def test_velocities_and_accelerations_optional_but_one_per_joint():
    assert rejection(trajectory([point(velocities=(), accelerations=())])) is None
    assert rejection(trajectory([point(accelerations=(0.0, 0.0, 0.0))])) is None
    assert rejection(trajectory([point(velocities=(0.1,))])) == \
        'Mismatch between joint_names size (3) and velocities (1) at point #0.'
    assert rejection(trajectory([point(), point(accelerations=(0.0, 0.0), tfs_ns=PERIOD)])) == \
        'Mismatch between joint_names size (3) and accelerations (2) at point #1.'


def test_with_integration_any_field_may_be_missing_but_not_all():
    rules = {'allow_integration_in_goal_trajectories': True}
    assert rejection(trajectory([point(positions=())]), **rules) is None
    assert rejection(trajectory([point(positions=(), velocities=())]), **rules) == \
        'The given trajectory has no position, velocity, or acceleration points.'
    assert rejection(trajectory([point(positions=(), velocities=(1.0, 2.0))]), **rules) == \
        'Mismatch between joint_names size (3) and velocities (2) at point #0.'


def test_effort_only_with_an_effort_command_interface():
    msg = trajectory([point(effort=(1.0, 2.0, 3.0))])
    assert rejection(msg) == ("Trajectories with effort fields are only supported for "
                              "controllers using the 'effort' command interface.")
    assert rejection(msg, has_effort_command_interface=True) is None


def test_values_themselves_are_not_checked():
    # The controller validates structure and time only: a NaN passes (the node's guard must
    # never send one).
    assert rejection(trajectory([point(positions=(math.nan, 0.0, 0.0))])) is None


def test_first_rule_broken_is_reported_in_the_source_order():
    # Unknown joint, non-zero final velocity and an end in the past: the joint comes first.
    msg = trajectory(names=['x', 'cylinder_02', 'cylinder_03'], stamp_ns=NOW - PERIOD)
    assert "Incoming joint x doesn't match" in rejection(
        msg, allow_nonzero_velocity_at_trajectory_end=False)
    msg.joint_names = JOINTS
    assert 'is not zero' in rejection(msg, allow_nonzero_velocity_at_trajectory_end=False)
    assert 'ends in the past' in rejection(msg)


def test_faults_of_a_stream_name_the_messages():
    stamps = [NOW + k * PERIOD for k in range(5)]
    stream = [trajectory([point(tfs_ns=PERIOD)], stamp_ns=s) for s in stamps]
    on_time = [s + 2_000_000 for s in stamps]
    assert jtc_faults(stream, on_time, JOINTS) == []
    late = list(on_time)
    late[3] = stamps[3] + PERIOD + 1
    faults = jtc_faults(stream, late, JOINTS)
    assert len(faults) == 1 and faults[0].startswith('message 3: ') \
        and 'ends in the past' in faults[0]
    with pytest.raises(ValueError):
        jtc_faults(stream, on_time[:4], JOINTS)
