"""Run-time parameter changes, in order, each on top of the last accepted one. No rclpy.

rclpy validates a request (``on_set``) and then stores it (``post_set``), one parameter at a
time even for a request with several. :class:`ParameterChanges` checks each against the
settings and machine already accepted (not the ones the tick runs on, which may lag by a
tick), keeps the accepted result, and hands it over in one piece when the request is complete
(:meth:`ParameterChanges.take`): nothing accepted is lost, and a request with several
parameters takes effect as one change.
"""

from shield_ik_core import machine_from_parameters
from shield_ik_core.schema import ParameterError

from .parameters import (CLOCK_PARAMETERS, NODE_MACHINE_PARAMETERS, NODE_PARAMETERS, PARAMETERS,
                         RUNTIME_MACHINE_PARAMETERS)

_SPECS = {**PARAMETERS, **CLOCK_PARAMETERS}

__all__ = ['ParameterChanges']


class ParameterChanges:
    """The accepted parameter state of one node, and the change waiting for the tick."""

    def __init__(self):
        self._accepted = None           # (settings, machine values) accepted so far
        self._candidate = None          # checked, not yet stored by rclpy
        self._staged = None             # (settings, machine or None, names) for the tick

    def reset(self, settings, values):
        """The state at configure: the settings and every parameter value."""
        self._accepted = (settings, {n: values.get(n) for n in values
                                     if n in NODE_MACHINE_PARAMETERS or n.startswith('groups.')})
        self._candidate = self._staged = None

    def refusal(self, parameters, lifecycle):
        """Why ``[(name, value)]`` cannot be set now (a sentence naming the value), or None.

        ``lifecycle`` is the node's ('active', 'deactivating', 'inactive'): a parameter that
        would change the frame of a running stream is refused unless inactive, and the clock
        (``use_sim_time``) once configured.
        An accepted request is kept for :meth:`stage`.
        """
        for name, value in parameters:
            spec = _SPECS.get(name)
            if name in CLOCK_PARAMETERS:
                return (f'{name} = {value!r}: refused, it is read at configure only (the '
                        "node's grid, stamps and held inputs are on the clock it chose)")
            reason = spec and spec.reason(name, value)
            if reason:
                return f'refused: {reason}'
            if spec is not None and spec.idle_only and lifecycle != 'inactive':
                return (f'{name} = {value!r}: refused while the node is {lifecycle}; it is '
                        'writable only while inactive (it would change the frame of a running '
                        'stream)')
        try:
            self.check(parameters)
        except ParameterError as exc:
            return f'refused: {exc}'
        return None

    @staticmethod
    def coerced(name, value):
        """``value`` as the parameter's type takes it (an integer for a double: a float)."""
        spec = _SPECS.get(name)
        return value if spec is None else spec.coerce(value)

    def check(self, parameters):
        """Validate ``[(name, value)]`` on top of the accepted state; raises ParameterError.

        Only what the tick uses is checked here (rclpy refuses read-only ones itself).
        """
        self._candidate = None
        settings, machine_values = self._accepted
        node = {n: v for n, v in parameters if n in NODE_PARAMETERS}
        machine_changes = {n: NODE_MACHINE_PARAMETERS[n].checked(n, v) for n, v in parameters
                           if n in RUNTIME_MACHINE_PARAMETERS}
        new_settings = settings.changed(node) if node else settings
        machine = None
        if machine_changes:
            machine_values = {**machine_values, **machine_changes}
            machine = machine_from_parameters(machine_values)
        staged_machine = machine if machine is not None else (
            self._staged[1] if self._staged else None)
        names = {n for n, _ in parameters if n in node or n in machine_changes}
        if self._staged:
            names |= self._staged[2]
        self._candidate = ((new_settings, machine_values), (new_settings, staged_machine, names))

    def stage(self, parameters=None):
        """rclpy stored the checked parameters: they are accepted (post-set callback)."""
        if self._candidate is None:
            return
        self._accepted, staged = self._candidate
        self._candidate = None
        if staged[2]:
            self._staged = staged

    def take(self):
        """The complete accepted change, ``(settings, machine or None, names)``, or None."""
        staged, self._staged = self._staged, None
        return staged
