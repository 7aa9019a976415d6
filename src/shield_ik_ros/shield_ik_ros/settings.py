"""The node's settings: one frozen, validated object built from its parameters.

The tick reads fields of :class:`NodeSettings`, never ``get_parameter``; a parameter change builds
a new object (validated first, so a refusal leaves the old one in force). Its fields are the
node parameters of :data:`~.parameters.NODE_PARAMETERS` (one schema), plus derived values. No
rclpy.
"""

import dataclasses

from shield_ik_core.schema import ParameterError

from .parameters import NODE_PARAMETERS

__all__ = ['NodeSettings']

_NS = 1_000_000_000

#: Derived fields (integer nanoseconds, flags), computed once from the parameters.
_DERIVED = (('period_ns', int), ('timeout_ns', int), ('max_future_ns', int),
            ('twist_in_shield', bool), ('scale_speed', bool), ('feedback_timeout_ns', int),
            ('lead_ns', int))


def _post_init(self):
    set_ = object.__setattr__
    for name, spec in NODE_PARAMETERS.items():
        set_(self, name, spec.checked(name, getattr(self, name)))
    set_(self, 'period_ns', int(round(_NS / self.rate_hz)))
    set_(self, 'timeout_ns', int(round(self.input_timeout_s * _NS)))
    set_(self, 'max_future_ns', int(round(self.max_future_stamp_s * _NS)))
    set_(self, 'twist_in_shield', self.twist_frame == 'shield')
    set_(self, 'scale_speed', self.unreachable_policy == 'scale_speed')
    set_(self, 'feedback_timeout_ns', int(round(self.feedback_timeout_s * _NS)))
    set_(self, 'lead_ns', int(round(self.trajectory_lead_s * _NS)))
    if self.following_error_warn_m > self.following_error_max_m:
        raise ParameterError('following_error_warn_m',
                             f'following_error_warn_m = {self.following_error_warn_m!r}: '
                             'expected at most following_error_max_m = '
                             f'{self.following_error_max_m!r}')


@classmethod
def _from_parameters(cls, values):
    """Settings from ``{name: value}`` (missing names keep their defaults, others ignored)."""
    return cls(**{name: values[name] for name in NODE_PARAMETERS if name in values})


def _changed(self, values):
    """New settings with ``{name: value}`` applied (raises :class:`ParameterError`)."""
    return dataclasses.replace(
        self, **{name: v for name, v in values.items() if name in NODE_PARAMETERS})


def _parameters(self):
    """The node parameters as ``{name: value}`` (what get_parameters reports)."""
    return {name: getattr(self, name) for name in NODE_PARAMETERS}


NodeSettings = dataclasses.make_dataclass(
    'NodeSettings',
    [(name, type(spec.default), dataclasses.field(default=spec.default))
     for name, spec in NODE_PARAMETERS.items()]
    + [(name, kind, dataclasses.field(init=False)) for name, kind in _DERIVED],
    frozen=True,
    namespace={'__post_init__': _post_init, 'from_parameters': _from_parameters,
               'changed': _changed, 'parameters': _parameters,
               '__doc__': 'Validated node parameters (names and meaning: docs/node.md, '
                          'made from NODE_PARAMETERS) and derived values.'})
NodeSettings.__module__ = __name__
