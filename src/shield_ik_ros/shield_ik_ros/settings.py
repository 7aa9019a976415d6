"""The node's settings: one frozen, validated object built from its parameters.

The tick reads fields of :class:`NodeSettings`, never ``get_parameter``; a parameter change builds
a new object (validated first, so a refusal leaves the old one in force). No rclpy.
"""

from dataclasses import dataclass, field, fields, replace

from .parameters import coerce_parameter, NODE_PARAMETERS, validate_node_parameter

__all__ = ['NodeSettings', 'SettingsError']

_NS = 1_000_000_000


class SettingsError(ValueError):
    """A node parameter value that is refused; names the parameter."""

    def __init__(self, parameter, reason):
        self.parameter = parameter
        super().__init__(reason)


@dataclass(frozen=True)
class NodeSettings:
    """Validated node parameters (names and meaning as in docs/node.md) and derived values."""

    rate_hz: float = NODE_PARAMETERS['rate_hz'].default
    input_timeout_s: float = NODE_PARAMETERS['input_timeout_s'].default
    max_extrapolation_s: float = NODE_PARAMETERS['max_extrapolation_s'].default
    max_future_stamp_s: float = NODE_PARAMETERS['max_future_stamp_s'].default
    twist_frame: str = NODE_PARAMETERS['twist_frame'].default
    derive_twist_from_poses: bool = NODE_PARAMETERS['derive_twist_from_poses'].default
    unreachable_policy: str = NODE_PARAMETERS['unreachable_policy'].default
    ring_frame_id: str = NODE_PARAMETERS['ring_frame_id'].default
    diagnostics_period_s: float = NODE_PARAMETERS['diagnostics_period_s'].default
    quaternion_tolerance: float = NODE_PARAMETERS['quaternion_tolerance'].default
    max_target_distance_m: float = NODE_PARAMETERS['max_target_distance_m'].default
    max_target_speed_m_s: float = NODE_PARAMETERS['max_target_speed_m_s'].default
    max_target_angular_speed_rad_s: float = \
        NODE_PARAMETERS['max_target_angular_speed_rad_s'].default
    max_target_accel_m_s2: float = NODE_PARAMETERS['max_target_accel_m_s2'].default
    max_target_angular_accel_rad_s2: float = \
        NODE_PARAMETERS['max_target_angular_accel_rad_s2'].default
    require_feedback: bool = NODE_PARAMETERS['require_feedback'].default
    feedback_timeout_s: float = NODE_PARAMETERS['feedback_timeout_s'].default
    following_error_warn_m: float = NODE_PARAMETERS['following_error_warn_m'].default
    following_error_max_m: float = NODE_PARAMETERS['following_error_max_m'].default
    output: str = NODE_PARAMETERS['output'].default
    trajectory_lead_s: float = NODE_PARAMETERS['trajectory_lead_s'].default
    autostart: bool = NODE_PARAMETERS['autostart'].default
    feedback_stroke_margin_m: float = NODE_PARAMETERS['feedback_stroke_margin_m'].default
    estimate_pose: bool = NODE_PARAMETERS['estimate_pose'].default
    sensor_sigma_m: float = NODE_PARAMETERS['sensor_sigma_m'].default
    sensor_alpha: float = NODE_PARAMETERS['sensor_alpha'].default
    sensor_window: int = NODE_PARAMETERS['sensor_window'].default
    estimate_disagreement_warn_m: float = \
        NODE_PARAMETERS['estimate_disagreement_warn_m'].default
    estimate_disagreement_warn_deg: float = \
        NODE_PARAMETERS['estimate_disagreement_warn_deg'].default
    tick_mode: str = NODE_PARAMETERS['tick_mode'].default
    realtime_priority: int = NODE_PARAMETERS['realtime_priority'].default
    lock_memory: bool = NODE_PARAMETERS['lock_memory'].default
    debug_tick_pause_s: float = NODE_PARAMETERS['debug_tick_pause_s'].default
    debug_tick_pause_every: int = NODE_PARAMETERS['debug_tick_pause_every'].default
    gc_freeze: bool = NODE_PARAMETERS['gc_freeze'].default
    stats_file: str = NODE_PARAMETERS['stats_file'].default
    # Derived (integer nanoseconds, flags), computed once.
    period_ns: int = field(init=False)
    timeout_ns: int = field(init=False)
    max_future_ns: int = field(init=False)
    twist_in_shield: bool = field(init=False)
    scale_speed: bool = field(init=False)
    feedback_timeout_ns: int = field(init=False)
    lead_ns: int = field(init=False)

    def __post_init__(self):
        for f in fields(self):
            if f.init:
                value = coerce_parameter(f.name, getattr(self, f.name))
                reason = validate_node_parameter(f.name, value)
                if reason:
                    raise SettingsError(f.name, reason)
                object.__setattr__(self, f.name, value)
        set_ = object.__setattr__
        set_(self, 'period_ns', int(round(_NS / self.rate_hz)))
        set_(self, 'timeout_ns', int(round(self.input_timeout_s * _NS)))
        set_(self, 'max_future_ns', int(round(self.max_future_stamp_s * _NS)))
        set_(self, 'twist_in_shield', self.twist_frame == 'shield')
        set_(self, 'scale_speed', self.unreachable_policy == 'scale_speed')
        set_(self, 'feedback_timeout_ns', int(round(self.feedback_timeout_s * _NS)))
        set_(self, 'lead_ns', int(round(self.trajectory_lead_s * _NS)))
        if self.following_error_warn_m > self.following_error_max_m:
            raise SettingsError('following_error_warn_m',
                                f'following_error_warn_m = {self.following_error_warn_m!r}: '
                                'expected at most following_error_max_m = '
                                f'{self.following_error_max_m!r}')

    @classmethod
    def from_parameters(cls, values):
        """Settings from ``{name: value}`` (missing names keep their defaults)."""
        return cls(**{name: values[name] for name in NODE_PARAMETERS if name in values})

    def changed(self, values):
        """New settings with ``{name: value}`` applied (raises :class:`SettingsError`)."""
        return replace(self, **{name: v for name, v in values.items() if name in NODE_PARAMETERS})
