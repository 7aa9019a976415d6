"""The node's parameters: machine parameters from the core, node parameters defined here.

Both tables are used to declare the parameters (with descriptors and ranges), to validate run-time
changes and to generate the parameter table of ``docs/node.md`` (``python -m
shield_ik_ros.parameters``).
"""

from dataclasses import dataclass
import math

from shield_ik_core import MACHINE_PARAMETERS

__all__ = ['NodeParameter', 'NODE_PARAMETERS', 'RUNTIME_MACHINE_PARAMETERS',
           'ARRAY_MACHINE_PARAMETERS', 'validate_node_parameter', 'markdown_table']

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
            return f'[{self.low:g}, {self.high:g}]'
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
        'hold', "'hold': an infeasible target holds the last valid strokes; 'scale_speed': "
        'when only speed/acceleration limits break, the velocity and acceleration setpoints '
        'are time-scaled (v*k, a*k^2) to the limits and the strokes advance toward the '
        "target's at most at the speed limit", choices=('hold', 'scale_speed')),
    'ring_frame_id': NodeParameter(
        'ring', 'required header.frame_id of target_pose and frame_id of the outputs'),
    'diagnostics_period_s': NodeParameter(
        1.0, 'period of the /diagnostics reports, s', 0.05, 60.0),
    'quaternion_tolerance': NodeParameter(
        1e-3, 'largest accepted | |q| - 1 | of target_pose orientations (nearly-unit ones are '
        'normalised)', 1e-9, 0.5),
    'gc_freeze': NodeParameter(
        True, 'gc.freeze() after start-up so the garbage collector never scans the '
        'start-up objects during ticks', read_only=True),
    'stats_file': NodeParameter(
        '', 'if set, raw per-tick timing (and GC pauses) are written to this .npz at shutdown '
        '(for bench/bench_node.py)', read_only=True),
}


#: Descriptor ranges (inclusive) of the numeric machine parameters: a coarse first check that
#: rclpy applies; the core's validation (strict bounds, cross-checks) runs after it.
MACHINE_PARAMETER_RANGES = {
    'geometry.cylinder_count': (3, 1000),
    'geometry.ring_radius_m': (0.0, 100.0),
    'geometry.shield_radius_m': (0.0, 100.0),
    'geometry.first_cylinder_angle_deg': (-360.0, 360.0),
    'geometry.closed_length_m': (0.0, 100.0),
    'limits.stroke_min_m': (-100.0, 100.0),
    'limits.stroke_max_m': (-100.0, 100.0),
    'limits.max_speed_m_s': (0.0, 100.0),
    'limits.max_accel_m_s2': (0.0, 1000.0),
    'limits.max_sway_angle_deg': (0.0, 90.0),
    'limits.max_condition_number': (0.0, 1e12),
}


def validate_node_parameter(name, value):
    """Return None if ``value`` is acceptable for node parameter ``name``, else the reason."""
    spec = NODE_PARAMETERS[name]
    if spec.choices:
        if value not in spec.choices:
            return f'{name} = {value!r}: expected one of {spec.constraints()}'
    elif spec.low is not None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not spec.low <= value <= spec.high:
            return f'{name} = {value!r}: expected a number in {spec.constraints()}'
    elif name == 'ring_frame_id' and not value:
        return f'{name} = {value!r}: expected a non-empty frame id'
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
        rows.append(f'| `{name}` | {shown} | {runtime} | {accepted} | {description} |')
    rows.append('| `groups.<name>` | unset | read-only | 1-based cylinder numbers | members of '
                'each zone named in `groups.names` |')
    return '\n'.join(rows)


if __name__ == '__main__':
    print(markdown_table())
