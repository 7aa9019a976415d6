"""One schema for every parameter: type, default, accepted values, description, run-time flag.

A :class:`ParameterSpec` is the single source of a parameter's accepted values: the core's
configuration, the node's declarations (descriptor ranges), its run-time checks, its settings
and the documentation tables are all made from it, so that the documented range is the range
that is accepted. :class:`ParameterError` is the one error for a refused named parameter.
"""

from dataclasses import dataclass, replace
import math
import re

__all__ = ['ParameterError', 'ParameterSpec', 'frame_id_expectation']

#: Frame ids as tf2 and REP-105 use them: no spaces, no control characters, no leading slash.
_FRAME_ID = re.compile(r'[A-Za-z0-9_]+(?:/[A-Za-z0-9_]+)*')
_MAX_FRAME_ID = 128


class ParameterError(ValueError):
    """A refused parameter value; ``str()`` is the reason, which names the parameter.

    Parameters
    ----------
    parameter : str
        The parameter's name (``rate_hz``, ``limits.max_speed_m_s``).
    reason : str
        One sentence naming the parameter, the value and what was expected, e.g.
        ``rate_hz = 5000.0: expected a number in [1, 2000]``.
    """

    def __init__(self, parameter, reason):
        self.parameter = parameter
        self.reason = reason
        super().__init__(reason)


def _shown(value, limit=40):
    if isinstance(value, str) and len(value) > limit:
        return repr(value[:limit] + f'... ({len(value)} characters)')
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + '...'


def frame_id_expectation(value):
    """None if ``value`` is a frame name (tf2 / REP-105 style), else what was expected.

    Parameters
    ----------
    value : object

    Returns
    -------
    str or None
    """
    if isinstance(value, str) and len(value) <= _MAX_FRAME_ID and _FRAME_ID.fullmatch(value):
        return None
    return (f'a frame name (letters, digits, _ and / separators, at most '
            f'{_MAX_FRAME_ID} characters)')


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its type, default, accepted values and description.

    Attributes
    ----------
    default : object
        bool, int, float, str or list; None for an array that is unset unless given.
    description : str
        What it means, with its unit.
    low, high : float, optional
        Accepted closed interval [low, high] of a number (the descriptor's range).
    off : float, optional
        A value outside [low, high] that is accepted too and disables what the parameter
        limits (0 for the core's limits); a descriptor then carries no range.
    choices : tuple of str, optional
        Accepted strings.
    read_only : bool
        Fixed once configured (geometry, stroke range, the stream's identity).
    idle_only : bool
        Writable, but only while no stream runs (refused while active, with the reason).
    check : callable, optional
        ``check(value) -> 'a ...' (what was expected) or None``, for what a range cannot say.
    array : str, optional
        'double_array' or 'integer_array' for list parameters.
    """

    default: object
    description: str
    low: float = None
    high: float = None
    off: float = None
    choices: tuple = None
    read_only: bool = True
    idle_only: bool = False
    check: object = None
    array: str = None

    @property
    def is_float(self):
        """True for a double parameter (an integer value is accepted and made a float)."""
        return isinstance(self.default, float)

    @property
    def is_integer(self):
        """True for an integer parameter."""
        return isinstance(self.default, int) and not isinstance(self.default, bool)

    @property
    def descriptor_range(self):
        """(low, high) when the accepted numbers are exactly that closed interval, else None."""
        if self.low is None or self.off is not None:
            return None
        return self.low, self.high

    def accepted(self):
        """Human-readable accepted values (the descriptor's additional_constraints)."""
        if self.choices:
            return ' | '.join(repr(c) for c in self.choices)
        if self.low is not None:
            text = f'[{self.low:g}, {self.high:g}]' + (' (integer)' if self.is_integer else '')
            return text if self.off is None else f'{self.off:g} (off) or {text}'
        return ''

    def coerce(self, value):
        """An integer given for a double (or a list of them for a double array) as floats."""
        if self.is_float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if self.array == 'double_array' and isinstance(value, (list, tuple)) and value \
                and all(isinstance(x, int) and not isinstance(x, bool) for x in value):
            return [float(x) for x in value]
        return value

    def expectation(self, value):
        """None if ``value`` (coerced) is accepted, else what was expected (``a number ...``)."""
        if self.choices:
            if value not in self.choices:
                return f'one of {self.accepted()}'
        elif self.low is not None:
            if self.is_integer and (isinstance(value, bool) or not isinstance(value, int)):
                return f'an integer in {self.accepted()}'
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) \
                    or not (self.low <= value <= self.high or value == self.off):
                return f'{"an integer" if self.is_integer else "a number"} in {self.accepted()}'
        elif isinstance(self.default, bool) and not isinstance(value, bool):
            return 'true or false'
        elif self.is_integer and (isinstance(value, bool) or not isinstance(value, int)):
            return 'an integer'
        elif self.is_float and (isinstance(value, bool) or not isinstance(value, (int, float))
                                or not math.isfinite(value)):
            return 'a finite number'
        elif isinstance(self.default, str) and not isinstance(value, str) and self.check is None:
            return 'a string'
        if self.check is not None:
            return self.check(value)
        return None

    def reason(self, name, value):
        """None if ``value`` is accepted for parameter ``name``, else the reason naming it."""
        expected = self.expectation(value)
        return None if expected is None else f'{name} = {_shown(value)}: expected {expected}'

    def checked(self, name, value):
        """``value`` coerced, or :class:`ParameterError` naming it."""
        value = self.coerce(value)
        reason = self.reason(name, value)
        if reason:
            raise ParameterError(name, reason)
        return value

    def narrowed(self, **changes):
        """A copy with other attributes (the node's stricter view of a core parameter)."""
        return replace(self, **changes)
