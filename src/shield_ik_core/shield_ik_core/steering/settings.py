"""Steering parameters (``steering.*``): their schema and the validated settings object.

:data:`STEERING_PARAMETERS` is a name -> :class:`~shield_ik_core.schema.ParameterSpec` table in
the form of ``MACHINE_PARAMETERS`` (config.py), to be merged into the configuration;
:data:`STEERING_ASSUMPTIONS` gives the reason for each default. :class:`SteeringSettings` is
the one frozen object the planner reads.
"""

from dataclasses import dataclass, fields

from ..config import MACHINE_PARAMETERS
from ..machine import ConfigError
from ..schema import ParameterSpec

__all__ = ['STEERING_PARAMETERS', 'STEERING_ASSUMPTIONS', 'SteeringSettings',
           'DEFAULT_RING_WIDTH_M', 'RING_WIDTH_PARAMETER', 'STEERING_NODE_NAME']

#: The steering node's name: its section of a parameters file holds the steering limits.
STEERING_NODE_NAME = 'shield_steering'

#: The ring width the planner splits pushes by: ``ring.width_m`` of the ring geometry
#: (docs/rings.md; its default and accepted values are the machine configuration's).
RING_WIDTH_PARAMETER = 'ring.width_m'
DEFAULT_RING_WIDTH_M = MACHINE_PARAMETERS[RING_WIDTH_PARAMETER].default

STEERING_PARAMETERS = {
    'steering.min_radius_m': ParameterSpec(
        250.0, 'smallest radius of the shield axis curve in 3-D, the DTA\'s own curvature '
        'included (ASSUMPTION), m', 10.0, 1e6),
    'steering.max_trend_change_mm_per_m': ParameterSpec(
        5.0, 'largest change of the trend (plan and profile each, relative to the DTA) over '
        'any distance of one ring width advanced (ASSUMPTION), mm/m', 0.01, 100.0),
    'steering.tolerance_m': ParameterSpec(
        0.01, 'offset from the DTA that counts as on it; the correction never swings past the '
        'DTA by more, m', 1e-4, 1.0),
    'steering.advance_speed_m_s': ParameterSpec(
        50.0 / 60000.0, 'advance speed of the shield along the correction curve (50 mm/min), '
        'm/s', 1e-6, 1.0),
    'steering.max_deviation_m': ParameterSpec(
        1.0, 'largest offset from the DTA (plan or profile) the planner accepts (ASSUMPTION), m',
        1e-3, 100.0),
    'steering.max_guidance_jump_m': ParameterSpec(
        0.05, 'largest difference between a new guidance fix and the running plan (plan or '
        'profile offset) accepted as a replan (ASSUMPTION), m', 1e-4, 100.0),
}

#: Why each default is what it is (docs/steering.md shows them).
STEERING_ASSUMPTIONS = {
    'steering.min_radius_m': 'a 6.5 m shield typically manages radii of 150-250 m (articulated '
    'machines less); 250 m is the cautious end, a machine\'s datasheet gives the real value',
    'steering.max_trend_change_mm_per_m': 'guidance practice corrects a few mm/m per ring; 5 '
    'mm/m over a 1.5 m ring is a curvature of 1/300 m, the same order as the radius limit',
    'steering.tolerance_m': 'guidance displays count +-10 mm as on line; the built tunnel\'s '
    'tolerance is wider (typically +-50 mm)',
    'steering.advance_speed_m_s': 'real drives advance 20-80 mm/min; 50 mm/min is a mid value',
    'steering.max_deviation_m': 'beyond 1 m off the DTA a shield has a problem a correction '
    'curve should not hide; the deviation computation refuses it too',
    'steering.max_guidance_jump_m': 'guidance fixes move a few mm between readings; 50 mm in '
    'one step is a survey error or a re-set station, not shield motion',
}


def _get(params, name):
    spec = STEERING_PARAMETERS[name]
    value = params.get(name)
    if value is None:
        return spec.default
    value = spec.coerce(value)
    expected = spec.expectation(value)
    if expected:
        raise ConfigError(name, value, expected)
    return float(value)


@dataclass(frozen=True)
class SteeringSettings:
    """The steering limits, validated (SI units; the trend change in mm/m as its name says).

    Attributes
    ----------
    min_radius_m : float
        Smallest radius of the absolute 3-D curve of the shield axis (m).
    max_trend_change_mm_per_m : float
        Largest trend change, per plane and relative to the DTA, over one ring width (mm/m).
    tolerance_m : float
        Offset that counts as on the DTA; the overshoot bound (m).
    advance_speed_m_s : float
        Speed of the shield's origin along the curve (m/s).
    max_deviation_m : float
        Largest accepted start offset (m), per plane.
    max_guidance_jump_m : float
        Largest accepted jump of a guidance fix against the running plan (m), per plane.
    ring_width_m : float
        Ring width w (m): the trend-change window and the push length.
    """

    min_radius_m: float = STEERING_PARAMETERS['steering.min_radius_m'].default
    max_trend_change_mm_per_m: float = \
        STEERING_PARAMETERS['steering.max_trend_change_mm_per_m'].default
    tolerance_m: float = STEERING_PARAMETERS['steering.tolerance_m'].default
    advance_speed_m_s: float = STEERING_PARAMETERS['steering.advance_speed_m_s'].default
    max_deviation_m: float = STEERING_PARAMETERS['steering.max_deviation_m'].default
    max_guidance_jump_m: float = STEERING_PARAMETERS['steering.max_guidance_jump_m'].default
    ring_width_m: float = DEFAULT_RING_WIDTH_M

    def __post_init__(self):
        for f in fields(self):
            name = (RING_WIDTH_PARAMETER if f.name == 'ring_width_m'
                    else f'steering.{f.name}')
            value = getattr(self, f.name)
            spec = (MACHINE_PARAMETERS if f.name == 'ring_width_m' else STEERING_PARAMETERS)[name]
            expected = spec.expectation(spec.coerce(value))
            if expected:
                raise ConfigError(name, value, expected)
            object.__setattr__(self, f.name, float(value))

    @property
    def max_curvature(self):
        """``1 / min_radius_m`` (1/m)."""
        return 1.0 / self.min_radius_m

    @property
    def max_trend_change(self):
        """The trend change limit as a slope change (m/m)."""
        return self.max_trend_change_mm_per_m / 1000.0

    @classmethod
    def from_parameters(cls, params):
        """Settings from flat parameters (dotted names); missing ones take their defaults.

        Parameters
        ----------
        params : dict
            ``{'steering.min_radius_m': 250.0, 'ring.width_m': 1.5, ...}`` as
            :func:`~shield_ik_core.load_parameters` returns them; other names are ignored.

        Returns
        -------
        SteeringSettings

        Raises
        ------
        ConfigError
            Naming the parameter, the value and what was expected; also for an unknown
            ``steering.*`` name (a typo must not leave a default in force).
        """
        for name in params:
            if name.startswith('steering.') and name not in STEERING_PARAMETERS:
                known = ', '.join(n.split('.', 1)[1] for n in STEERING_PARAMETERS)
                raise ConfigError(name, params[name],
                                  f'a known steering parameter, one of {known}')
        if 'steering' in params:
            raise ConfigError('steering', params['steering'], 'a mapping of steering.* parameters')
        values = {name.split('.', 1)[1]: _get(params, name) for name in STEERING_PARAMETERS}
        width = params.get(RING_WIDTH_PARAMETER)
        return cls(**values, ring_width_m=DEFAULT_RING_WIDTH_M if width is None else width)
