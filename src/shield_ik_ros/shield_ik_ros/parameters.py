"""The node's parameter schema: machine parameters from the core, node parameters defined here.

One :class:`~shield_ik_core.schema.ParameterSpec` per parameter is the source of its
declaration (descriptor, range, read-only), its run-time check, the :class:`.NodeSettings`
fields and the parameter table of ``docs/node.md`` (``python -m shield_ik_ros.parameters``).
No rclpy.
"""

from shield_ik_core import MACHINE_PARAMETERS
from shield_ik_core.schema import frame_id_expectation, ParameterSpec

__all__ = ['NODE_PARAMETERS', 'NODE_MACHINE_PARAMETERS', 'PARAMETERS', 'BUILD_PARAMETER_PREFIXES',
           'RUNTIME_MACHINE_PARAMETERS', 'CLOCK_PARAMETERS', 'markdown_table', 'node_parameter']


def node_parameter(default, description, low=None, high=None, choices=None, read_only=False,
                  idle_only=False, check=None, off=None):
    """A node parameter's :class:`~shield_ik_core.schema.ParameterSpec` (writable unless
    ``read_only``)."""
    return ParameterSpec(default, description, low, high, off=off, choices=choices,
                         read_only=read_only, idle_only=idle_only, check=check)


NODE_PARAMETERS = {
    'rate_hz': node_parameter(
        100.0, 'tick rate of cylinder_setpoints and cylinder_joint_states, Hz', 1.0, 2000.0),
    'input_timeout_s': node_parameter(
        0.5, 'guidance is stale (hold + ERROR) when the held target_pose stamp is older than '
        'this; target_twist/target_accel older than this count as zero, s', 0.001, 60.0),
    'max_extrapolation_s': node_parameter(
        0.5, 'horizon bound: the held target is extrapolated by at most this, s', 0.0, 60.0),
    'max_future_stamp_s': node_parameter(
        0.5, 'target_pose stamps further ahead of the node clock than this are rejected, s',
        0.0, 60.0),
    'twist_frame': node_parameter(
        'ring', "frame of target_twist and target_accel: 'ring' ({A}) or 'shield' ({B}, "
        'rotated into {A} with the held pose)', choices=('ring', 'shield')),
    'derive_twist_from_poses': node_parameter(
        False, 'derive v and omega from the last two valid poses instead of target_twist'),
    'unreachable_policy': node_parameter(
        'hold', "'hold': an infeasible target brings the cylinders to a controlled stop; "
        "'scale_speed': when only speed/acceleration limits break, the target is time-scaled "
        '(v*k, a*k^2) onto the limits and the stream follows it', choices=('hold', 'scale_speed')),
    # The stream's identity: its frame cannot change under a running stream.
    'ring_frame_id': node_parameter(
        'ring', 'required header.frame_id of target_pose and frame_id of the outputs (a frame '
        'name: letters, digits, _ and / separators, at most 128 characters); writable only '
        'while inactive', idle_only=True, check=frame_id_expectation),
    'diagnostics_period_s': node_parameter(
        1.0, 'period of the /diagnostics reports, s', 0.05, 60.0),
    'markers_period_s': node_parameter(
        1.0, 'period of the machine picture on machine_markers (MarkerArray: rings, shield, '
        'cylinders by state and tail gap), s; 0 disables it', 0.05, 60.0, off=0.0),
    'quaternion_tolerance': node_parameter(
        1e-3, 'largest accepted | |q| - 1 | of target_pose orientations (nearly-unit ones are '
        'normalised)', 1e-9, 0.5),
    # Bounds no real guidance exceeds (a shield advances at about 0.001 m/s; the defaults leave
    # room for time-compressed test runs): a target beyond them is a broken driver, refused as
    # out_of_bounds before it can reach the kinematics (see docs/node.md, bad input).
    'max_target_distance_m': node_parameter(
        50.0, 'target_pose positions farther than this from the ring origin are refused '
        '(out_of_bounds), m', 0.1, 1000.0),
    'max_target_speed_m_s': node_parameter(
        2.0, 'target_twist |v| above this is refused (out_of_bounds), m/s', 1e-3, 100.0),
    'max_target_angular_speed_rad_s': node_parameter(
        0.5, 'target_twist |omega| above this is refused (out_of_bounds), rad/s', 1e-4, 10.0),
    'max_target_accel_m_s2': node_parameter(
        10.0, 'target_accel |a| above this is refused (out_of_bounds), m/s^2', 1e-3, 1000.0),
    'max_target_angular_accel_rad_s2': node_parameter(
        5.0, 'target_accel |alpha| above this is refused (out_of_bounds), rad/s^2', 1e-4, 100.0),
    'require_feedback': node_parameter(
        True, 'publish nothing until joint_states gives the measured strokes; the stream then '
        "starts there (bumpless). false: assume the cylinders rest at the first target's "
        'strokes (WARN)', read_only=True),
    'feedback_timeout_s': node_parameter(
        0.5, 'joint_states older than this (receive time) are stale: no estimate (WARN); with '
        'require_feedback, a controlled stop (ERROR), s', 0.001, 60.0),
    'following_error_warn_m': node_parameter(
        0.005, 'WARN when |setpoint - measured stroke| of a cylinder exceeds this, m',
        1e-6, 1.0),
    'following_error_max_m': node_parameter(
        0.02, 'beyond this |setpoint - measured stroke| the node makes a controlled stop and '
        'reports ERROR naming the cylinders, until re-activated, m', 1e-6, 1.0),
    'output': node_parameter(
        'trajectory', "'trajectory': JointTrajectory on cylinder_setpoints (for a "
        "joint_trajectory_controller); 'commands': Float64MultiArray strokes on commands (for "
        "a forward_command_controller); 'both'", choices=('trajectory', 'commands', 'both'),
        read_only=True),
    'trajectory_lead_s': node_parameter(
        0.02, 'each setpoint is computed for its stamp + this, and cylinder_setpoints carries '
        'it at time_from_start = this, so that a joint_trajectory_controller never finds it '
        "'in the past' on arrival (docs/ros2_control.md); cylinder_joint_states is stamped "
        'with that time, s', 0.0, 1.0, read_only=True),
    'autostart': node_parameter(
        True, 'configure and activate the lifecycle node at start (false: wait for the '
        'lifecycle services)', read_only=True),
    'feedback_stroke_margin_m': node_parameter(
        0.05, 'a measured stroke more than this outside [stroke_min, stroke_max] is refused '
        '(out_of_range), m', 0.0, 1.0),
    'estimate_pose': node_parameter(
        True, 'estimate the shield pose from the measured strokes (forward kinematics, '
        'stroke-sensor fault test) and publish estimated_pose', read_only=True),
    'sensor_sigma_m': node_parameter(
        1e-4, 'stroke sensor noise, one sigma, for the pose covariance and the fault test, m',
        1e-7, 0.1),
    'sensor_alpha': node_parameter(
        1e-3, 'false-alarm probability of the stroke-sensor fault test per measurement',
        1e-9, 0.5),
    'sensor_window': node_parameter(
        4, 'the stroke-sensor fault test runs on the mean residual of this many consecutive '
        'measurements (a bias persists, noise averages: 5 sigma becomes 10 sigma with 4), at a '
        'detection delay of as many messages', 1, 100, read_only=True),
    'estimate_disagreement_warn_m': node_parameter(
        0.01, 'WARN when guidance and the strokes disagree by more than this in an observed '
        'position DOF, m', 1e-6, 10.0),
    'estimate_disagreement_warn_deg': node_parameter(
        0.1, 'WARN when guidance and the strokes disagree by more than this in an observed '
        'angle DOF, deg', 1e-6, 45.0),
    'tick_mode': node_parameter(
        'deadline', "'timer': ticks are rclpy timer callbacks, inputs served by the executor; "
        "'deadline': a tick thread sleeps to absolute deadlines, takes the inputs itself and "
        'publishes without waiting for the executor (which then serves only parameters)',
        choices=('timer', 'deadline'), read_only=True),
    'realtime_priority': node_parameter(
        0, "SCHED_FIFO priority of the tick thread in 'deadline' mode (0: normal scheduling); a "
        'refused permission is a WARN and the node carries on', 0, 99, read_only=True),
    'lock_memory': node_parameter(
        False, "mlockall() the process at start (no page faults on the tick's path); a refused "
        'permission is a WARN and the node carries on', read_only=True),
    # Test only: a pause injected into the tick between the clock read and the publish, where
    # a preemption would hit (tests of the stamp grid under load).
    'debug_tick_pause_s': node_parameter(
        0.0, 'test only: sleep this long inside every debug_tick_pause_every-th tick, s',
        0.0, 1.0, read_only=True),
    'debug_tick_pause_every': node_parameter(
        0, 'test only: tick interval of the injected pause (0: never)', 0, 1_000_000,
        read_only=True),
    'gc_freeze': node_parameter(
        True, 'gc.freeze() after start-up so the garbage collector never scans the '
        'start-up objects during ticks', read_only=True),
    'stats_file': node_parameter(
        '', 'if set, raw per-tick timing (and GC pauses) are written to this .npz at shutdown '
        '(for bench/bench_node.py)', read_only=True),
}


#: rclpy's own parameter: it swaps the node's clock, which a configured node's grid, stamps
#: and held inputs are on; so it is read at configure only (refused afterwards), and the
#: deadline tick, which sleeps on the system clock, refuses it at configure.
CLOCK_PARAMETERS = {'use_sim_time': node_parameter(
    False, 'use the /clock topic as the node clock (declared by rclpy); read at configure '
    "(refused once configured); only with tick_mode 'timer' (the deadline tick sleeps on the "
    'system clock)', read_only=True)}

#: Machine parameters as the node declares them: the core's, read-only, but the limits that can
#: change at run time (the Machine is rebuilt and validated). Geometry and the stroke range stay
#: read-only: changing them under a running machine would move every setpoint at once. The
#: stream needs finite speed and acceleration limits, so the node refuses their 0 ("off"), and
#: a condition-number limit of 0 too (1e12 is as good as none), keeping every range one
#: interval that its descriptor states exactly. Below 0.1 mm/s (6 mm/min, a tenth of the
#: slowest shield advance) no cylinder moves measurably.
NODE_MACHINE_PARAMETERS = dict(MACHINE_PARAMETERS)
for _name in ('limits.max_speed_m_s', 'limits.max_accel_m_s2', 'limits.max_condition_number'):
    NODE_MACHINE_PARAMETERS[_name] = MACHINE_PARAMETERS[_name].narrowed(
        off=None, read_only=False,
        description=MACHINE_PARAMETERS[_name].description.replace(' (0 disables)', ''))
NODE_MACHINE_PARAMETERS['limits.max_sway_angle_deg'] = \
    MACHINE_PARAMETERS['limits.max_sway_angle_deg'].narrowed(read_only=False)
#: The next ring and its build can be set at run time, except during a build (refused then:
#: the build runs on what was in force at ring_build/start); the ring number only at configure.
BUILD_PARAMETER_PREFIXES = ('ring.', 'ring_build.', 'thrust.')
for _name, _spec in MACHINE_PARAMETERS.items():  # noqa: B007 - module-level loop
    if (_name.startswith(BUILD_PARAMETER_PREFIXES) and _name != 'ring.number') \
            or _name == 'limits.min_tail_gap_m':
        NODE_MACHINE_PARAMETERS[_name] = _spec.narrowed(read_only=False)

#: Every parameter of shield_ik_node (node and machine), in declaration order.
PARAMETERS = {**NODE_PARAMETERS, **NODE_MACHINE_PARAMETERS}
#: What the docs table lists: the node's parameters and rclpy's clock switch.
_DOCUMENTED = {**PARAMETERS, **CLOCK_PARAMETERS}
#: The machine parameters that can change at run time.
RUNTIME_MACHINE_PARAMETERS = tuple(n for n, spec in NODE_MACHINE_PARAMETERS.items()
                                   if not spec.read_only)


def _runtime(spec):
    if spec.read_only:
        return 'read-only'
    return 'while inactive' if spec.idle_only else 'yes'


def markdown_table():
    """The parameter table of docs/node.md (made from the schema the node declares)."""
    rows = ['| parameter | default | run time | accepted | description |',
            '|---|---|---|---|---|']
    for name, spec in _DOCUMENTED.items():
        shown = 'unset' if spec.default is None else f'`{spec.default!r}`'
        accepted = spec.accepted() or ('frame name' if spec.check is frame_id_expectation
                                       else '')
        rows.append(f'| `{name}` | {shown} | {_runtime(spec)} | {accepted} | '
                    f'{spec.description} |')
    rows.append('| `groups.<name>` | unset | read-only | 1-based cylinder numbers | members of '
                'each zone named in `groups.names` |')
    return '\n'.join(rows)


if __name__ == '__main__':
    print(markdown_table())
