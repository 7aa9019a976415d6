"""The node's parameters: machine parameters from the core, node parameters defined here.

Both tables are used to declare the parameters (with descriptors and ranges), to validate run-time
changes and to generate the parameter table of ``docs/node.md`` (``python -m
shield_ik_ros.parameters``).
"""

from dataclasses import dataclass
import math
import re

from shield_ik_core import MACHINE_PARAMETERS

__all__ = ['NodeParameter', 'NODE_PARAMETERS', 'RUNTIME_MACHINE_PARAMETERS',
           'ARRAY_MACHINE_PARAMETERS', 'MACHINE_PARAMETER_RANGES', 'FLOAT_PARAMETERS',
           'validate_node_parameter', 'validate_machine_parameter_range', 'coerce_parameter',
           'markdown_table']

#: Machine limits that can change at run time (the Machine is rebuilt and validated). Geometry
#: and the stroke range are read-only: changing them under a running machine would move every
#: setpoint at once.
RUNTIME_MACHINE_PARAMETERS = ('limits.max_speed_m_s', 'limits.max_accel_m_s2',
                              'limits.max_sway_angle_deg', 'limits.max_condition_number')
#: Machine parameters without a default: statically typed arrays, unset unless the file sets them.
ARRAY_MACHINE_PARAMETERS = {'geometry.ring_points_m': 'double_array',
                            'geometry.shield_points_m': 'double_array',
                            'geometry.closed_lengths_m': 'double_array'}


@dataclass(frozen=True)
class NodeParameter:
    """One node parameter: default, description, and its accepted values."""

    default: object
    description: str
    low: float = None            # numeric range [low, high] (inclusive)
    high: float = None
    choices: tuple = None        # accepted strings
    read_only: bool = False

    def constraints(self):
        """Human-readable accepted values (also the descriptor's additional_constraints)."""
        if self.choices:
            return ' | '.join(repr(c) for c in self.choices)
        if self.low is not None:
            return f'[{self.low:g}, {self.high:g}]' + \
                (' (integer)' if isinstance(self.default, int) else '')
        return ''


NODE_PARAMETERS = {
    'rate_hz': NodeParameter(
        100.0, 'tick rate of cylinder_setpoints and cylinder_joint_states, Hz', 1.0, 2000.0),
    'input_timeout_s': NodeParameter(
        0.5, 'guidance is stale (hold + ERROR) when the held target_pose stamp is older than '
        'this; target_twist/target_accel older than this count as zero, s', 0.001, 60.0),
    'max_extrapolation_s': NodeParameter(
        0.5, 'horizon bound: the held target is extrapolated by at most this, s', 0.0, 60.0),
    'max_future_stamp_s': NodeParameter(
        0.5, 'target_pose stamps further ahead of the node clock than this are rejected, s',
        0.0, 60.0),
    'twist_frame': NodeParameter(
        'ring', "frame of target_twist and target_accel: 'ring' ({A}) or 'shield' ({B}, "
        'rotated into {A} with the held pose)', choices=('ring', 'shield')),
    'derive_twist_from_poses': NodeParameter(
        False, 'derive v and omega from the last two valid poses instead of target_twist'),
    'unreachable_policy': NodeParameter(
        'hold', "'hold': an infeasible target brings the cylinders to a controlled stop; "
        "'scale_speed': when only speed/acceleration limits break, the target is time-scaled "
        '(v*k, a*k^2) onto the limits and the stream follows it', choices=('hold', 'scale_speed')),
    'ring_frame_id': NodeParameter(
        'ring', 'required header.frame_id of target_pose and frame_id of the outputs (a frame '
        'name: letters, digits, _ and / separators, at most 128 characters)'),
    'diagnostics_period_s': NodeParameter(
        1.0, 'period of the /diagnostics reports, s', 0.05, 60.0),
    'quaternion_tolerance': NodeParameter(
        1e-3, 'largest accepted | |q| - 1 | of target_pose orientations (nearly-unit ones are '
        'normalised)', 1e-9, 0.5),
    # Bounds no real guidance exceeds (a shield advances at about 0.001 m/s; the defaults leave
    # room for time-compressed test runs): a target beyond them is a broken driver, refused as
    # out_of_bounds before it can reach the kinematics (see docs/node.md, bad input).
    'max_target_distance_m': NodeParameter(
        50.0, 'target_pose positions farther than this from the ring origin are refused '
        '(out_of_bounds), m', 0.1, 1000.0),
    'max_target_speed_m_s': NodeParameter(
        2.0, 'target_twist |v| above this is refused (out_of_bounds), m/s', 1e-3, 100.0),
    'max_target_angular_speed_rad_s': NodeParameter(
        0.5, 'target_twist |omega| above this is refused (out_of_bounds), rad/s', 1e-4, 10.0),
    'max_target_accel_m_s2': NodeParameter(
        10.0, 'target_accel |a| above this is refused (out_of_bounds), m/s^2', 1e-3, 1000.0),
    'max_target_angular_accel_rad_s2': NodeParameter(
        5.0, 'target_accel |alpha| above this is refused (out_of_bounds), rad/s^2', 1e-4, 100.0),
    'require_feedback': NodeParameter(
        True, 'publish nothing until joint_states gives the measured strokes; the stream then '
        "starts there (bumpless). false: assume the cylinders rest at the first target's "
        'strokes (WARN)', read_only=True),
    'feedback_timeout_s': NodeParameter(
        0.5, 'joint_states older than this (receive time) are stale: no estimate (WARN); with '
        'require_feedback, a controlled stop (ERROR), s', 0.001, 60.0),
    'following_error_warn_m': NodeParameter(
        0.005, 'WARN when |setpoint - measured stroke| of a cylinder exceeds this, m',
        1e-6, 1.0),
    'following_error_max_m': NodeParameter(
        0.02, 'beyond this |setpoint - measured stroke| the node makes a controlled stop and '
        'reports ERROR naming the cylinders, until re-activated, m', 1e-6, 1.0),
    'output': NodeParameter(
        'trajectory', "'trajectory': JointTrajectory on cylinder_setpoints (for a "
        "joint_trajectory_controller); 'commands': Float64MultiArray strokes on commands (for "
        "a forward_command_controller); 'both'", choices=('trajectory', 'commands', 'both'),
        read_only=True),
    'trajectory_lead_s': NodeParameter(
        0.02, 'each setpoint is computed for its stamp + this, and cylinder_setpoints carries '
        'it at time_from_start = this, so that a joint_trajectory_controller never finds it '
        "'in the past' on arrival (docs/ros2_control.md); cylinder_joint_states is stamped "
        'with that time, s', 0.0, 1.0, read_only=True),
    'autostart': NodeParameter(
        True, 'configure and activate the lifecycle node at start (false: wait for the '
        'lifecycle services)', read_only=True),
    'feedback_stroke_margin_m': NodeParameter(
        0.05, 'a measured stroke more than this outside [stroke_min, stroke_max] is refused '
        '(out_of_range), m', 0.0, 1.0),
    'estimate_pose': NodeParameter(
        True, 'estimate the shield pose from the measured strokes (forward kinematics, '
        'stroke-sensor fault test) and publish estimated_pose', read_only=True),
    'sensor_sigma_m': NodeParameter(
        1e-4, 'stroke sensor noise, one sigma, for the pose covariance and the fault test, m',
        1e-7, 0.1),
    'sensor_alpha': NodeParameter(
        1e-3, 'false-alarm probability of the stroke-sensor fault test per measurement',
        1e-9, 0.5),
    'sensor_window': NodeParameter(
        4, 'the stroke-sensor fault test runs on the mean residual of this many consecutive '
        'measurements (a bias persists, noise averages: 5 sigma becomes 10 sigma with 4), at a '
        'detection delay of as many messages', 1, 100, read_only=True),
    'estimate_disagreement_warn_m': NodeParameter(
        0.01, 'WARN when guidance and the strokes disagree by more than this in an observed '
        'position DOF, m', 1e-6, 10.0),
    'estimate_disagreement_warn_deg': NodeParameter(
        0.1, 'WARN when guidance and the strokes disagree by more than this in an observed '
        'angle DOF, deg', 1e-6, 45.0),
    'tick_mode': NodeParameter(
        'deadline', "'timer': ticks are rclpy timer callbacks, inputs served by the executor; "
        "'deadline': a tick thread sleeps to absolute deadlines, takes the inputs itself and "
        'publishes without waiting for the executor (which then serves only parameters)',
        choices=('timer', 'deadline'), read_only=True),
    'realtime_priority': NodeParameter(
        0, "SCHED_FIFO priority of the tick thread in 'deadline' mode (0: normal scheduling); a "
        'refused permission is a WARN and the node carries on', 0, 99, read_only=True),
    'lock_memory': NodeParameter(
        False, "mlockall() the process at start (no page faults on the tick's path); a refused "
        'permission is a WARN and the node carries on', read_only=True),
    # Test only: a pause injected into the tick between the clock read and the publish, where
    # a preemption would hit (tests of the stamp grid under load).
    'debug_tick_pause_s': NodeParameter(
        0.0, 'test only: sleep this long inside every debug_tick_pause_every-th tick, s',
        0.0, 1.0, read_only=True),
    'debug_tick_pause_every': NodeParameter(
        0, 'test only: tick interval of the injected pause (0: never)', 0, 1_000_000,
        read_only=True),
    'gc_freeze': NodeParameter(
        True, 'gc.freeze() after start-up so the garbage collector never scans the '
        'start-up objects during ticks', read_only=True),
    'stats_file': NodeParameter(
        '', 'if set, raw per-tick timing (and GC pauses) are written to this .npz at shutdown '
        '(for bench/bench_node.py)', read_only=True),
}


#: Descriptor ranges (inclusive) of the numeric machine parameters, checked strictly (rclpy's own
#: range check tolerates 1e-6 relative beyond them); the core's validation (cross-checks) runs
#: after it. The speed and acceleration limits have physical lower bounds: a limit below them
#: would freeze the machine (0 still disables the limit, as in the core).
MACHINE_PARAMETER_RANGES = {
    'geometry.cylinder_count': (3, 1000),
    'geometry.ring_radius_m': (0.0, 100.0),
    'geometry.shield_radius_m': (0.0, 100.0),
    'geometry.first_cylinder_angle_deg': (-360.0, 360.0),
    'geometry.closed_length_m': (0.0, 100.0),
    'limits.stroke_min_m': (-100.0, 100.0),
    'limits.stroke_max_m': (-100.0, 100.0),
    'limits.max_speed_m_s': (0.0, 10.0),
    'limits.max_accel_m_s2': (0.0, 100.0),
    'limits.max_sway_angle_deg': (0.0, 90.0),
    'limits.max_condition_number': (0.0, 1e12),
}


#: Smallest speed and acceleration limits: below these no cylinder moves measurably (0.1 mm/s
#: is 6 mm/min, a tenth of the slowest shield advance). The node's stream needs finite limits,
#: so 0 (the core's "no limit") is refused too.
PHYSICAL_MINIMUM = {'limits.max_speed_m_s': (1e-4, 'm/s'),
                    'limits.max_accel_m_s2': (1e-4, 'm/s^2')}
#: Frame ids as tf2 and REP-105 use them: no spaces, no control characters, no leading slash.
_FRAME_ID = re.compile(r'[A-Za-z0-9_]+(?:/[A-Za-z0-9_]+)*')
_MAX_FRAME_ID = 128
#: Parameters of type double (a YAML or command-line integer is accepted for them).
FLOAT_PARAMETERS = frozenset(
    [n for n, s in NODE_PARAMETERS.items() if isinstance(s.default, float)]
    + [n for n, (d, _) in MACHINE_PARAMETERS.items()
       if isinstance(d, float) and not isinstance(d, bool)])


def coerce_parameter(name, value):
    """An integer given for a double parameter as that float (start-up and run time alike)."""
    if name in FLOAT_PARAMETERS and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if name in ARRAY_MACHINE_PARAMETERS and isinstance(value, (list, tuple)) \
            and value and all(isinstance(x, int) and not isinstance(x, bool) for x in value):
        return [float(x) for x in value]
    return value


def validate_machine_parameter_range(name, value):
    """None if ``value`` is within the strict range of machine parameter ``name``, else why."""
    bounds = MACHINE_PARAMETER_RANGES.get(name)
    if bounds is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return None          # not a ranged number: the core's validation names the problem
    low, high = bounds
    if not (math.isfinite(value) and low <= value <= high):
        return f'{name} = {value!r}: expected a number in [{low:g}, {high:g}]'
    minimum = PHYSICAL_MINIMUM.get(name)
    if minimum is not None and value == 0.0:
        return (f'{name} = 0: expected a limit of at least {minimum[0]:g} {minimum[1]}; the '
                "node's setpoint stream needs a finite limit (0 means none)")
    if minimum is not None and value < minimum[0]:
        return (f'{name} = {value!r}: expected at least {minimum[0]:g} {minimum[1]}; a smaller '
                'limit stops every cylinder')
    return None


def validate_node_parameter(name, value):
    """Return None if ``value`` is acceptable for node parameter ``name``, else the reason."""
    spec = NODE_PARAMETERS[name]
    if spec.choices:
        if value not in spec.choices:
            return f'{name} = {value!r}: expected one of {spec.constraints()}'
    elif spec.low is not None:
        if isinstance(spec.default, int) and not isinstance(value, int):
            return f'{name} = {value!r}: expected an integer in {spec.constraints()}'
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not spec.low <= value <= spec.high:
            return f'{name} = {value!r}: expected a number in {spec.constraints()}'
    elif name == 'ring_frame_id':
        if not isinstance(value, str) or len(value) > _MAX_FRAME_ID \
                or not _FRAME_ID.fullmatch(value):
            shown = value if not isinstance(value, str) or len(value) <= 40 \
                else value[:40] + f'... ({len(value)} characters)'
            return (f'{name} = {shown!r}: expected a frame name (letters, digits, _ and / '
                    f'separators, at most {_MAX_FRAME_ID} characters)')
    elif isinstance(spec.default, bool) and not isinstance(value, bool):
        return f'{name} = {value!r}: expected true or false'
    elif isinstance(spec.default, str) and not isinstance(value, str):
        return f'{name} = {value!r}: expected a string'
    return None


def markdown_table():
    """The parameter table of docs/node.md."""
    rows = ['| parameter | default | run time | accepted | description |',
            '|---|---|---|---|---|']
    for name, spec in NODE_PARAMETERS.items():
        rows.append(f'| `{name}` | `{spec.default!r}` | {"read-only" if spec.read_only else "yes"}'
                    f' | {spec.constraints()} | {spec.description} |')
    for name, (default, description) in MACHINE_PARAMETERS.items():
        runtime = 'yes' if name in RUNTIME_MACHINE_PARAMETERS else 'read-only'
        shown = 'unset' if default is None else f'`{default!r}`'
        bounds = MACHINE_PARAMETER_RANGES.get(name)
        accepted = 'validated by the core' if bounds is None else \
            f'[{bounds[0]:g}, {bounds[1]:g}], then validated by the core'
        if name in PHYSICAL_MINIMUM:
            accepted += f'; >= {PHYSICAL_MINIMUM[name][0]:g} (0 refused)'
        rows.append(f'| `{name}` | {shown} | {runtime} | {accepted} | {description} |')
    rows.append('| `groups.<name>` | unset | read-only | 1-based cylinder numbers | members of '
                'each zone named in `groups.names` |')
    return '\n'.join(rows)


if __name__ == '__main__':
    print(markdown_table())
