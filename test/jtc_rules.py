"""The acceptance rules of ros2_control's joint_trajectory_controller (Jazzy), for the tests.

Re-implemented from the controller's source, ros-controls/ros2_controllers, jazzy branch,
``joint_trajectory_controller/src/joint_trajectory_controller.cpp``: ``topic_callback`` passes
every message received on ``~/joint_trajectory`` to ``validate_trajectory_msg`` and drops it,
with an ERROR log line, when that returns false (the same function vets action goals). The rules
below are that function's, in its order (the 4.x releases of 2024-2025; an earlier Jazzy
revision checked the end time before the joint names, with the same rules), each with the
reason text the controller logs. Read the source for the authoritative form; nothing here is
copied from it.

What the function does NOT check, so neither does this module: finiteness of the values (a NaN
position passes), joint limits, duplicate joint names, and consistency between positions,
velocities and accelerations. Those are the node's own stream rules (docs/node.md).

Times are integer nanoseconds, as ``builtin_interfaces`` carries them: the controller compares
``rclcpp::Time`` values, which are int64 nanoseconds, so no floating-point rounding enters.
"""

import numpy as np

__all__ = ['FLOAT_EPSILON', 'jtc_faults', 'jtc_rejection']

#: ``std::numeric_limits<float>::epsilon()``: the controller's threshold for "non-zero" final
#: velocities (|v| > this is non-zero), 1.1920929e-07.
FLOAT_EPSILON = float(np.finfo(np.float32).eps)


def _ns(t):
    """int nanoseconds of a builtin_interfaces Time or Duration (sec + nanosec, as rclcpp)."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _seconds(ns):
    return f'{ns * 1e-9:f}'        # the controller logs seconds with %f


def _size_mismatch(count, values, field, index):
    # validate_trajectory_point_field(): the field's size must equal the joint_names size.
    return (f'Mismatch between joint_names size ({count}) and {field} ({len(values)}) at '
            f'point #{index}.')


def jtc_rejection(msg, now_ns, joint_names, allow_nonzero_velocity_at_trajectory_end=True,
                  allow_partial_joints_goal=False, allow_integration_in_goal_trajectories=False,
                  has_effort_command_interface=False):
    """Why a Jazzy joint_trajectory_controller would drop ``msg``, or None if it accepts it.

    Parameters
    ----------
    msg : trajectory_msgs.msg.JointTrajectory
    now_ns : int
        The controller's clock (``get_node()->now()``) when the message is validated, i.e. on
        arrival, ns.
    joint_names : sequence of str
        The controller's ``joints`` parameter.
    allow_nonzero_velocity_at_trajectory_end, allow_partial_joints_goal, \
allow_integration_in_goal_trajectories : bool
        The controller parameters of those names. The Jazzy default of the first is false
        (changed in Jazzy, ros2_controllers #834); streaming setpoints with velocities needs it
        true, hence this default here.
    has_effort_command_interface : bool
        Whether ``command_interfaces`` contains ``effort``.

    Returns
    -------
    str or None
        The controller's log text for the first rule broken, or None.
    """
    names = list(msg.joint_names)
    points = list(msg.points)
    dof = len(joint_names)

    # validate_trajectory_msg, partial joint goals: unless allow_partial_joints_goal, the
    # message must name exactly as many joints as the controller has (the names themselves are
    # checked below).
    if not allow_partial_joints_goal and len(names) != dof:
        return "Joints on incoming trajectory don't match the controller joints."
    # An empty joint_names list is refused.
    if not names:
        return 'Empty joint names on incoming trajectory.'
    # A message without points is refused (Jazzy: "empty trajectory messages are discarded").
    if not points:
        return 'Empty trajectory received.'
    # Every joint name of the message must be one of the controller's joints.
    known = set(joint_names)
    for name in names:
        if name not in known:
            return f"Incoming joint {name} doesn't match the controller's joints."
    # Unless allow_nonzero_velocity_at_trajectory_end, every velocity of the LAST point must be
    # zero to within the float epsilon. The loop runs over the last point's velocities and
    # names the joint by index into joint_names (a longer velocities list would index past
    # joint_names: std::out_of_range, an exception instead of a refusal).
    if not allow_nonzero_velocity_at_trajectory_end:
        for i, v in enumerate(points[-1].velocities):
            if abs(v) > FLOAT_EPSILON:
                if i >= len(names):
                    return (f'velocities of the last point ({len(points[-1].velocities)}) '
                            f'longer than joint_names ({len(names)}): the controller indexes '
                            'past joint_names (std::out_of_range)')
                return (f'Velocity of last trajectory point of joint {names[i]} is not zero: '
                        f'{v:.15f}')
    # The end time: header.stamp is the trajectory's start time. A stamp of exactly zero means
    # "start now" (at the controller's first update after arrival) and skips this check.
    # Otherwise the trajectory ends at stamp + time_from_start of the last point, and it is
    # refused when that end is strictly before the controller's clock on arrival: "ends in the
    # past". (rclcpp::Time cannot hold a negative stamp: its constructor throws.)
    if msg.header.stamp.sec < 0:
        return (f'negative header.stamp.sec ({msg.header.stamp.sec}): rclcpp::Time cannot hold '
                'it (the conversion throws)')
    start_ns = _ns(msg.header.stamp)
    if start_ns != 0:
        end_ns = start_ns + _ns(points[-1].time_from_start)
        if end_ns < now_ns:
            return (f'Received trajectory with non-zero start time ({_seconds(start_ns)}) that '
                    f'ends in the past ({_seconds(end_ns)})')
    count = len(names)
    previous_ns = 0
    for i, point in enumerate(points):
        # time_from_start strictly increasing from point to point (the first point may have
        # any time_from_start, zero included).
        t_ns = _ns(point.time_from_start)
        if i > 0 and t_ns <= previous_ns:
            return (f'Time between points {i - 1} and {i} is not strictly increasing, it is '
                    f'{_seconds(previous_ns)} and {_seconds(t_ns)} respectively')
        previous_ns = t_ns
        positions, velocities = list(point.positions), list(point.velocities)
        accelerations, effort = list(point.accelerations), list(point.effort)
        if allow_integration_in_goal_trajectories:
            # With integration, any of positions/velocities/accelerations may be empty, but not
            # all three; each one given must have one value per joint name.
            if not positions and not velocities and not accelerations:
                return 'The given trajectory has no position, velocity, or acceleration points.'
            for values, field in ((positions, 'positions'), (velocities, 'velocities'),
                                  (accelerations, 'accelerations')):
                if values and len(values) != count:
                    return _size_mismatch(count, values, field, i)
        else:
            # Without: positions are required (one per joint name); velocities and
            # accelerations are optional, but when given, one per joint name.
            if len(positions) != count:
                return _size_mismatch(count, positions, 'positions', i)
            for values, field in ((velocities, 'velocities'), (accelerations, 'accelerations')):
                if values and len(values) != count:
                    return _size_mismatch(count, values, field, i)
        # Efforts only for a controller with an effort command interface (earlier Jazzy
        # releases refused every effort field).
        if effort and not has_effort_command_interface:
            return ("Trajectories with effort fields are only supported for controllers using "
                    "the 'effort' command interface.")
    return None


def jtc_faults(messages, receive_ns, joint_names, **rules):
    """``jtc_rejection`` of each message at its arrival time; the list of refusals.

    Parameters
    ----------
    messages : sequence of JointTrajectory
    receive_ns : sequence of int
        Arrival time of each message on the controller's clock, ns (test_node_stream.py: the
        time it is due, stamp + trajectory_lead_s, the latest a controller accepts it).
    joint_names : sequence of str
    **rules
        Keyword arguments of :func:`jtc_rejection`.

    Returns
    -------
    list of str
        ``'message k: reason'`` for each refused message (k from 0).
    """
    faults = []
    for k, (msg, now_ns) in enumerate(zip(messages, receive_ns, strict=True)):
        reason = jtc_rejection(msg, now_ns, joint_names, **rules)
        if reason is not None:
            faults.append(f'message {k}: {reason}')
    return faults
