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

from .parameters import (BUILD_PARAMETER_PREFIXES, CLOCK_PARAMETERS, NODE_MACHINE_PARAMETERS,
                         NODE_PARAMETERS, PARAMETERS, RUNTIME_MACHINE_PARAMETERS)
from .ring_build import build_config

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

    def refusal(self, parameters, lifecycle, building=None):
        """Why ``[(name, value)]`` cannot be set now (a sentence naming the value), or None.

        ``lifecycle`` is the node's ('active', 'deactivating', 'inactive'): a parameter that
        would change the frame of a running stream is refused unless inactive, and the clock
        (``use_sim_time``) once configured. ``building``: the number of the ring being built,
        or None; the next ring's and the build's parameters are refused during a build.
        An accepted request is kept for :meth:`stage`.
        """
        for name, value in parameters:
            if building is not None and name.startswith(BUILD_PARAMETER_PREFIXES):
                return (f'{name} = {value!r}: refused during the build of ring {building} (the '
                        'build runs on the values in force at ring_build/start)')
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
        machine = build = None
        if machine_changes:
            machine_values = {**machine_values, **machine_changes}
            machine = machine_from_parameters(machine_values)
            build = build_config(machine_values, machine)
        staged = self._staged or (None, None, set(), None)
        names = {n for n, _ in parameters if n in node or n in machine_changes} | staged[2]
        self._candidate = ((new_settings, machine_values), (
            new_settings, machine if machine is not None else staged[1], names,
            build if build is not None else staged[3]))

    def stage(self, parameters=None):
        """rclpy stored the checked parameters: they are accepted (post-set callback)."""
        if self._candidate is None:
            return
        self._accepted, staged = self._candidate
        self._candidate = None
        if staged[2]:
            self._staged = staged

    def take(self):
        """The complete accepted change, ``(settings, machine or None, names, build or
        None)``, or None; ``build`` is the next ring and build settings."""
        staged, self._staged = self._staged, None
        return staged
