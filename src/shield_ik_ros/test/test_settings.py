"""NodeSettings and the parameter checks: defaults, derived values, every refusal. No rclpy."""

import dataclasses
import math

import pytest

from shield_ik_core import machine_from_parameters
from shield_ik_core.schema import ParameterError
from shield_ik_ros.parameters import NODE_MACHINE_PARAMETERS, NODE_PARAMETERS, PARAMETERS
from shield_ik_ros.settings import NodeSettings

MACHINE_RANGED = sorted(n for n, spec in NODE_MACHINE_PARAMETERS.items()
                        if spec.descriptor_range is not None)
PHYSICAL_MINIMUM = {'limits.max_speed_m_s': 1e-4, 'limits.max_accel_m_s2': 1e-4}


def validate_machine_parameter_range(name, value):
    return NODE_MACHINE_PARAMETERS[name].reason(name, value)


def coerce_parameter(name, value):
    return PARAMETERS[name].coerce(value)

NUMERIC = [name for name, spec in NODE_PARAMETERS.items() if spec.low is not None]
FLOATS = [name for name in NUMERIC if isinstance(NODE_PARAMETERS[name].default, float)]


def test_defaults_are_the_table_defaults_with_their_derived_nanoseconds():
    s = NodeSettings()
    for name, spec in NODE_PARAMETERS.items():
        assert getattr(s, name) == spec.default, name
        assert type(getattr(s, name)) is type(spec.default), name
    assert s.period_ns == 10_000_000          # 100 Hz
    assert s.timeout_ns == 500_000_000
    assert s.max_future_ns == 500_000_000
    assert s.twist_in_shield is False and s.scale_speed is False
    assert s.feedback_timeout_ns == 500_000_000 and s.lead_ns == 20_000_000
    assert s.require_feedback is True and s.autostart is True and s.output == 'trajectory'


def test_derived_values_follow_the_parameters():
    s = NodeSettings(rate_hz=3.0, input_timeout_s=0.0015, max_future_stamp_s=1e-9,
                     twist_frame='shield', unreachable_policy='scale_speed')
    assert s.period_ns == 333_333_333          # round(1e9 / 3)
    assert s.timeout_ns == 1_500_000
    assert s.max_future_ns == 1
    assert s.twist_in_shield is True and s.scale_speed is True
    assert NodeSettings(rate_hz=2000.0).period_ns == 500_000
    s = NodeSettings(feedback_timeout_s=0.0015, trajectory_lead_s=0.0)
    assert (s.feedback_timeout_ns, s.lead_ns) == (1_500_000, 0)
    assert all(isinstance(getattr(s, f), int) for f in ('period_ns', 'timeout_ns',
                                                        'max_future_ns'))


def test_settings_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        NodeSettings().rate_hz = 10.0


def test_from_parameters_keeps_defaults_for_missing_names_and_ignores_others():
    s = NodeSettings.from_parameters({'rate_hz': 250.0, 'limits.max_speed_m_s': 0.2,
                                      'use_sim_time': False})
    assert s.rate_hz == 250.0 and s.input_timeout_s == 0.5


def consistent(name, value):
    """Keyword arguments setting ``name`` to ``value``, the following-error pair kept ordered.

    (NodeSettings refuses following_error_warn_m > following_error_max_m, tested on its own.)
    """
    kwargs = {name: value}
    if name == 'following_error_warn_m':
        kwargs['following_error_max_m'] = max(value,
                                              NODE_PARAMETERS['following_error_max_m'].default)
    elif name == 'following_error_max_m':
        kwargs['following_error_warn_m'] = min(value,
                                               NODE_PARAMETERS['following_error_warn_m'].default)
    return kwargs


def _refused(name, value):
    with pytest.raises(ParameterError) as info:
        NodeSettings(**{name: value})
    assert info.value.parameter == name
    assert str(info.value).startswith(f'{name} = ')
    return str(info.value)


@pytest.mark.parametrize('name', NUMERIC)
def test_numeric_ranges_are_inclusive_and_strict(name):
    spec = NODE_PARAMETERS[name]
    low, high = spec.low, spec.high
    if isinstance(spec.default, int):
        below, above = low - 1, high + 1
    else:
        # The next float beyond a bound is refused: no tolerance (rclpy's is 1e-6 relative).
        below, above = math.nextafter(low, -math.inf), math.nextafter(high, math.inf)
    assert getattr(NodeSettings(**consistent(name, type(spec.default)(low))), name) == low
    assert getattr(NodeSettings(**consistent(name, type(spec.default)(high))), name) == high
    assert repr(below) in _refused(name, below)
    assert repr(above) in _refused(name, above)
    assert spec.accepted() in _refused(name, above)


@pytest.mark.parametrize('name', FLOATS)
@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, '1.0', None, [1.0]])
def test_non_numbers_and_non_finite_numbers_are_refused(name, value):
    _refused(name, value)


def test_rate_upper_bound_is_strict():
    assert '2000.000001' in _refused('rate_hz', 2000.000001)
    assert '0.999' in _refused('rate_hz', 0.999)


@pytest.mark.parametrize('name', NUMERIC)
@pytest.mark.parametrize('value', [True, False])
def test_bools_are_refused_for_numbers(name, value):
    # bool is an int subclass: neither a float (coerced) nor an integer count.
    assert repr(value) in _refused(name, value)


@pytest.mark.parametrize('name', [n for n in FLOATS  # those whose range holds an integer
                                  if math.ceil(NODE_PARAMETERS[n].low) <= NODE_PARAMETERS[n].high])
def test_integers_for_floats_are_coerced_to_float(name):
    value = math.ceil(NODE_PARAMETERS[name].low)
    s = NodeSettings(**consistent(name, value))
    assert getattr(s, name) == value and type(getattr(s, name)) is float
    changed = NodeSettings().changed(consistent(name, value))
    assert type(getattr(changed, name)) is float


def test_following_error_warn_level_above_the_maximum_is_refused_naming_it():
    with pytest.raises(ParameterError) as info:
        NodeSettings(following_error_warn_m=0.03, following_error_max_m=0.02)
    assert info.value.parameter == 'following_error_warn_m'
    assert str(info.value) == ('following_error_warn_m = 0.03: expected at most '
                               'following_error_max_m = 0.02')
    with pytest.raises(ParameterError):
        NodeSettings().changed({'following_error_max_m': 0.001})     # below the warn default
    s = NodeSettings(following_error_warn_m=0.02, following_error_max_m=0.02)    # equal: fine
    assert s.following_error_warn_m == s.following_error_max_m == 0.02


def test_integer_parameter_refuses_floats_and_keeps_ints():
    assert 'expected an integer' in _refused('debug_tick_pause_every', 3.0)
    assert NodeSettings(debug_tick_pause_every=3).debug_tick_pause_every == 3


@pytest.mark.parametrize('name, value', [
    ('twist_frame', 'body'), ('twist_frame', 'Ring'), ('twist_frame', ''),
    ('twist_frame', 'ring '), ('unreachable_policy', 'stop'), ('unreachable_policy', None),
])
def test_choices_are_exact(name, value):
    message = _refused(name, value)
    for choice in NODE_PARAMETERS[name].choices:
        assert repr(choice) in message


@pytest.mark.parametrize('frame_id', ['ring', 'map', 'tbm_1/ring', 'a/b/c', 'R2_d2', 'x' * 128])
def test_frame_names_accepted(frame_id):
    assert NodeSettings(ring_frame_id=frame_id).ring_frame_id == frame_id


@pytest.mark.parametrize('frame_id', [
    '', ' ', 'ring ', ' ring', 'ri ng', 'ring\n', 'ri\tng', 'ring\x00', '\x1b[31mring', 'ring\x7f',
    '/ring', 'ring/', 'a//b', 'r\u00efng', 'ring.frame', 'x' * 129, 'x' * 100_000, None, 7,
])
def test_bad_frame_names_refused(frame_id):
    message = _refused('ring_frame_id', frame_id)
    assert 'expected a frame name' in message
    # A huge value is shown shortened, with its length.
    assert len(message) < 300
    if frame_id == 'x' * 100_000:
        assert '(100000 characters)' in message


def test_changed_returns_new_settings_and_leaves_the_old_ones():
    old = NodeSettings()
    new = old.changed({'rate_hz': 500, 'twist_frame': 'shield', 'limits.max_speed_m_s': 0.2})
    assert (new.rate_hz, new.period_ns, new.twist_in_shield) == (500.0, 2_000_000, True)
    assert (old.rate_hz, old.period_ns, old.twist_in_shield) == (100.0, 10_000_000, False)
    assert new.input_timeout_s == old.input_timeout_s


def test_changed_with_one_bad_value_refuses_all_and_keeps_the_old_object():
    old = NodeSettings(rate_hz=200.0)
    snapshot = dataclasses.asdict(old)
    with pytest.raises(ParameterError) as info:
        old.changed({'input_timeout_s': 2.0, 'ring_frame_id': '/ring'})
    assert info.value.parameter == 'ring_frame_id'
    assert dataclasses.asdict(old) == snapshot


# ---------------------------------------------------------------- machine parameter ranges
@pytest.mark.parametrize('name', MACHINE_RANGED)
def test_machine_ranges_are_inclusive_and_strict(name):
    low, high = NODE_MACHINE_PARAMETERS[name].descriptor_range
    if NODE_MACHINE_PARAMETERS[name].is_integer:
        below, above = low - 1, high + 1
    else:
        below, above = math.nextafter(low, -math.inf), math.nextafter(high, math.inf)
    assert validate_machine_parameter_range(name, low) is None
    assert validate_machine_parameter_range(name, high) is None
    for value in (below, above, math.nan, math.inf, -math.inf):
        reason = validate_machine_parameter_range(name, value)
        assert reason is not None and name in reason and repr(value) in reason


# Partners that keep a cross-check satisfied while one end of a range is tried.
_PARTNERS = {('limits.stroke_min_m', 99.0): {'limits.stroke_max_m': 100.0},
             ('limits.stroke_min_m', -50.0): {'geometry.closed_length_m': 60.0},
             ('limits.stroke_max_m', -49.0): {'limits.stroke_min_m': -50.0,
                                              'geometry.closed_length_m': 60.0},
             ('geometry.cylinder_count', 3): {'groups.names': ['A'], 'groups.A': [1, 2, 3]},
             # The ring must enclose the shoes and fit inside the shield skin.
             ('geometry.ring_radius_m', 100.0): {'ring.outer_diameter_m': 201.0,
                                                 'geometry.shield_diameter_m': 210.0},
             ('geometry.shield_diameter_m', 0.2): {'geometry.shell_thickness_m': 0.0,
                                                   'ring.outer_diameter_m': 0.1,
                                                   'geometry.ring_radius_m': 0.01},
             ('geometry.shell_thickness_m', 10.0): {'geometry.shield_diameter_m': 30.0},
             ('ring.outer_diameter_m', 0.1): {'geometry.ring_radius_m': 0.01},
             ('ring.outer_diameter_m', 299.0): {'geometry.shield_diameter_m': 300.0}}


@pytest.mark.parametrize('name', MACHINE_RANGED)
def test_the_documented_range_is_the_range_the_core_accepts(name):
    """Both ends of every descriptor range build a machine; just beyond them nothing does."""
    low, high = NODE_MACHINE_PARAMETERS[name].descriptor_range
    for value in (low, high):
        machine_from_parameters({name: value, **_PARTNERS.get((name, value), {})})
    beyond = high + 1 if NODE_MACHINE_PARAMETERS[name].is_integer else high * 1.5 + 1.0
    with pytest.raises(ParameterError):
        machine_from_parameters({name: beyond})


@pytest.mark.parametrize('name', sorted(PHYSICAL_MINIMUM))
def test_physical_lower_bounds_refuse_zero_and_tiny_limits(name):
    minimum = PHYSICAL_MINIMUM[name]
    # 0 is the core's "no limit": the node's setpoint stream needs a finite one.
    for value in (0.0, -0.0, 5e-324, 1e-300, 1e-6, math.nextafter(minimum, 0.0)):
        reason = validate_machine_parameter_range(name, value)
        assert reason is not None and f'[{minimum:g}, ' in reason and repr(value) in reason
    assert validate_machine_parameter_range(name, minimum) is None


def test_the_node_refuses_what_the_core_would_take_as_off():
    assert validate_machine_parameter_range('limits.max_condition_number', 0.0) is not None
    assert validate_machine_parameter_range('limits.max_condition_number', 0.5) is not None
    assert validate_machine_parameter_range('limits.max_sway_angle_deg', 90.0) is not None
    assert validate_machine_parameter_range('limits.max_sway_angle_deg', 89.0) is None


def test_coerce_parameter_turns_integers_into_floats_only_for_float_parameters():
    assert type(coerce_parameter('rate_hz', 100)) is float
    assert type(coerce_parameter('limits.max_speed_m_s', 0)) is float
    assert coerce_parameter('rate_hz', True) is True
    assert type(coerce_parameter('debug_tick_pause_every', 3)) is int
    assert type(coerce_parameter('geometry.cylinder_count', 27)) is int
    for name in ('geometry.ring_points_m', 'geometry.shield_points_m',
                 'geometry.closed_lengths_m'):
        assert coerce_parameter(name, [1, 2, 3]) == [1.0, 2.0, 3.0]
        assert all(type(x) is float for x in coerce_parameter(name, [1, 2, 3]))
        assert coerce_parameter(name, [1, True]) == [1, True]      # left to the type check


@pytest.mark.parametrize('name, value, needle', [
    ('derive_twist_from_poses', 'yes', 'expected true or false'),
    ('gc_freeze', 1, 'expected true or false'),
    ('stats_file', 5, 'expected a string'),
])
def test_flags_and_strings_of_the_wrong_type_are_refused(name, value, needle):
    with pytest.raises(ParameterError) as info:
        NodeSettings(**{name: value})
    assert info.value.parameter == name and needle in str(info.value)
