"""Machine configuration: the default file is Table 1, and every bad value names its parameter."""

import math
import re

import numpy as np
import pytest

from core_reference import uneven_layout
from shield_ik_core import (ConfigError, default_config_path, default_machine, load_machine,
                            load_parameters, Machine, machine_from_parameters)
from shield_ik_core.config import MACHINE_PARAMETERS

R0 = 2.990


def write(tmp_path, text, name='machine.yaml'):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return str(path)


def test_default_file_is_the_papers_machine_table_1():
    m = default_machine()
    assert m.cylinder_count == 27
    np.testing.assert_allclose(np.linalg.norm(m.ring_points[:, 1:], axis=1), R0, rtol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(m.shield_points[:, 1:], axis=1), R0, rtol=1e-15)
    np.testing.assert_allclose(m.ring_points[:, 0], 0.0)
    np.testing.assert_allclose(m.stroke_min, 0.0)
    np.testing.assert_allclose(m.stroke_max, 2.150)
    np.testing.assert_allclose(m.closed_lengths, 2.600)
    np.testing.assert_allclose(m.max_speed, 0.10)
    np.testing.assert_allclose(m.max_accel, 0.02)
    assert m.max_sway_angle_deg == 5.0
    # Cylinder i at (i - 1) 360 / 27 deg counterclockwise seen looking forward (toward +y).
    np.testing.assert_allclose(m.clock_angles_deg, np.arange(27) * 360 / 27, atol=1e-9)
    y, z = m.ring_points[:, 1], m.ring_points[:, 2]
    assert y[3] > 0 and z[3] > 0        # No. 4 top-left
    assert y[10] > 0 and z[10] < 0      # No. 11 bottom-left
    assert y[17] < 0 and z[17] < 0      # No. 18 bottom-right
    assert y[24] < 0 and z[24] > 0      # No. 25 top-right
    assert m.groups == {'A': [1, 2, 3, 4, 25, 26, 27], 'B': list(range(5, 12)),
                        'C': list(range(12, 18)), 'D': list(range(18, 25))}
    assert m.cylinder_names[0] == 'cylinder_01' and m.cylinder_names[-1] == 'cylinder_27'


@pytest.mark.parametrize('key', ['closed_length_m', 'max_speed_m_s', 'max_accel_m_s2',
                                 'max_sway_angle_deg'])
def test_default_file_marks_values_the_paper_does_not_give_as_assumption(key):
    with open(default_config_path(), encoding='utf-8') as f:
        lines = [line for line in f if re.match(rf'\s*{key}\s*:', line)]
    assert len(lines) == 1
    assert 'ASSUMPTION' in lines[0]


def test_default_file_parameters_cover_the_declared_machine_parameters():
    params = load_parameters(default_config_path())
    assert params['geometry.cylinder_count'] == 27
    assert set(params) <= set(MACHINE_PARAMETERS)
    for name, value in params.items():
        assert value == MACHINE_PARAMETERS[name].default, name   # declared defaults match the file


def good_params(**overrides):
    params = {name: spec.default for name, spec in MACHINE_PARAMETERS.items()}
    params.update(overrides)
    return params


@pytest.mark.parametrize('overrides, parameter, expected', [
    ({'geometry.cylinder_count': 2}, 'geometry.cylinder_count', r'integer in \[3, 1000\]'),
    ({'geometry.cylinder_count': 2.5}, 'geometry.cylinder_count', 'integer'),
    ({'geometry.ring_radius_m': 0.0}, 'geometry.ring_radius_m', r'number in \[0.01, 100\]'),
    ({'geometry.ring_radius_m': -2.0}, 'geometry.ring_radius_m', r'number in \[0.01, 100\]'),
    ({'geometry.shield_radius_m': -1.0}, 'geometry.shield_radius_m', r'number in \[0.01, 100\]'),
    ({'geometry.ring_radius_m': math.nan}, 'geometry.ring_radius_m', 'nan: expected a number in'),
    ({'geometry.closed_length_m': 0.0}, 'geometry.closed_length_m', r'number in \[0.01, 100\]'),
    ({'geometry.closed_length_m': math.nan}, 'geometry.closed_length_m', 'nan: expected a number'),
    ({'limits.stroke_min_m': 2.15}, 'limits.stroke_max_m', 'greater than limits.stroke_min_m'),
    ({'limits.stroke_max_m': -1.0}, 'limits.stroke_max_m', 'greater than limits.stroke_min_m'),
    ({'limits.stroke_min_m': math.nan}, 'limits.stroke_min_m', 'nan: expected a number'),
    ({'limits.max_speed_m_s': -0.1}, 'limits.max_speed_m_s', r'0 \(off\) or \[0.0001, 10\]'),
    ({'limits.max_accel_m_s2': math.inf}, 'limits.max_accel_m_s2',
     r'0 \(off\) or \[0.0001, 100\]'),
    ({'limits.max_sway_angle_deg': 95.0}, 'limits.max_sway_angle_deg', r'\[0, 89\]'),
    ({'limits.max_condition_number': 0.5}, 'limits.max_condition_number',
     r'0 \(off\) or \[1, 1e\+12\]'),
    ({'geometry.layout': 'hexagonal'}, 'geometry.layout', "one of 'uniform' . 'explicit'"),
    ({'geometry.numbering': 'sideways'}, 'geometry.numbering', 'counterclockwise'),
    ({'groups.names': ['A', 'B'], 'groups.A': list(range(1, 15)),
      'groups.B': list(range(15, 29))}, 'groups.B', '28 does not exist'),
    ({'groups.names': ['A', 'B'], 'groups.A': list(range(1, 15)),
      'groups.B': list(range(14, 28))}, 'groups.B', '14 is also in A'),
    ({'groups.names': ['A', 'A', 'B', 'C']}, 'groups.names', 'distinct'),
    ({'groups.names': ['top', 'bottom']}, 'groups.names', 'four names'),
])
def test_bad_parameter_raises_config_error_naming_it(overrides, parameter, expected):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**overrides))
    err = info.value
    assert isinstance(err, ValueError)
    assert err.parameter == parameter
    message = str(err)
    assert message.startswith(parameter + ' = ')
    assert re.search(expected, message), message


def explicit(ring, shield, lengths=None):
    return good_params(**{'geometry.layout': 'explicit', 'geometry.ring_points_m': ring,
                          'geometry.shield_points_m': shield,
                          'geometry.closed_lengths_m': lengths,
                          'groups.names': ['A', 'B'], 'groups.A': [1, 2], 'groups.B': [3, 4]})


SQUARE = [0, 0, 2, 0, 2, 0, 0, 0, -2, 0, -2, 0]


@pytest.mark.parametrize('params, parameter, expected', [
    (explicit(SQUARE[:9] + SQUARE[:3], SQUARE), 'geometry.ring_points_m', 'distinct'),
    (explicit(SQUARE, SQUARE[:9] + [0, 2, 0]), 'geometry.shield_points_m', 'distinct'),
    (explicit(SQUARE, SQUARE[:9]), 'geometry.shield_points_m', '4 points'),
    (explicit(SQUARE[:10], SQUARE), 'geometry.ring_points_m', 'multiple of 3'),
    (explicit(None, SQUARE), 'geometry.ring_points_m', 'flat list'),
    (explicit(SQUARE[:6], SQUARE[:6]), 'geometry.cylinder_count', 'at least 3'),
    (explicit(SQUARE[:-1] + [math.nan], SQUARE), 'geometry.ring_points_m', 'finite'),
    (explicit(SQUARE, SQUARE, [2.0, 2.0, 2.0]), 'geometry.closed_lengths_m', '4 values'),
    (explicit(SQUARE, SQUARE, [2.0, 2.0, -1.0, 2.0]), 'geometry.closed_lengths_m', 'positive'),
])
def test_bad_explicit_layout_raises_config_error_naming_it(params, parameter, expected):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(params)
    assert info.value.parameter == parameter
    assert parameter in str(info.value)
    assert re.search(expected, str(info.value)), str(info.value)


def test_error_found_late_returns_no_machine():
    # Groups are checked after geometry; the constructor still raises instead of returning a
    # machine with half its fields set.
    built = []
    with pytest.raises(ConfigError):
        built.append(Machine.uniform(6, 2.0, 2.0, 0.0, 1.0, groups={'A': [1, 2, 7]}))
    assert built == []
    m = Machine.uniform(6, 2.0, 2.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        m.ring_points[0, 0] = 1.0           # the built machine is read-only
    with pytest.raises(AttributeError):
        m.closed_lengths = np.ones(6)


def test_explicit_layout_from_yaml_file(tmp_path):
    path = write(tmp_path, '''
shield_ik_node:
  ros__parameters:
    geometry:
      layout: explicit
      ring_points_m: [0.0, 0.0, 2.0,  0.0, 2.0, 0.0,  0.0, 0.0, -2.0,  0.1, -2.0, 0.0]
      shield_points_m: [0.0, 0.0, 1.8,  0.0, 1.8, 0.0,  0.0, 0.0, -1.8,  0.0, -1.8, 0.0]
      closed_lengths_m: [2.0, 2.1, 2.2, 2.3]
    limits:
      stroke_min_m: 0.0
      stroke_max_m: 1.5
    groups:
      names: [top, left, bottom, right]
''')
    m = load_machine(path)
    np.testing.assert_allclose(m.ring_points[3], [0.1, -2.0, 0.0])
    np.testing.assert_allclose(m.shield_points[0], [0.0, 0.0, 1.8])
    np.testing.assert_allclose(m.closed_lengths, [2.0, 2.1, 2.2, 2.3])
    assert m.groups == {'top': [1], 'left': [2], 'bottom': [3], 'right': [4]}
    assert m.max_speed.tolist() == [0.10]       # limits not in the file take the defaults


def test_explicit_groups_and_wildcard_node_key_from_yaml(tmp_path):
    path = write(tmp_path, '''
/**:
  ros__parameters:
    geometry: {cylinder_count: 6, ring_radius_m: 2.0, closed_length_m: 1.9}
    groups: {names: [upper, lower], upper: [1, 2, 6], lower: [3, 4, 5]}
''')
    m = load_machine(path)
    assert m.cylinder_count == 6 and m.groups == {'upper': [1, 2, 6], 'lower': [3, 4, 5]}
    np.testing.assert_allclose(m.closed_lengths, 1.9)


@pytest.mark.parametrize('text, expected', [
    ('shield_ik_node: [unclosed\n', 'valid YAML at line'),
    ('other_node:\n  ros__parameters:\n    geometry: {cylinder_count: 6}\n',
     'shield_ik_node: ros__parameters:'),
    ('- just\n- a list\n', 'mapping'),
])
def test_bad_yaml_file_raises_config_error(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match='config file') as info:
        load_machine(path)
    assert expected in str(info.value) and path in str(info.value)


def test_missing_config_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match='readable file'):
        load_machine(str(tmp_path / 'nope.yaml'))


def test_bad_value_in_yaml_names_parameter(tmp_path):
    path = write(tmp_path, 'shield_ik_node:\n  ros__parameters:\n    limits:\n'
                           '      stroke_min_m: 3.0\n')
    with pytest.raises(ConfigError, match=r'limits\.stroke_max_m'):
        load_machine(path)


def test_uniform_layout_numbering_and_first_angle():
    m = Machine.uniform(4, 2.0, 2.0, 0.0, 1.0, first_cylinder_angle_deg=90.0,
                        numbering='clockwise')
    # 90 deg from 12 o'clock toward +y is 9 o'clock (left); clockwise then goes to 12 o'clock.
    np.testing.assert_allclose(m.ring_points[0], [0, 2, 0], atol=1e-12)
    np.testing.assert_allclose(m.ring_points[1], [0, 0, 2], atol=1e-12)
    np.testing.assert_allclose(m.clock_angles_deg, [90, 0, 270, 180], atol=1e-9)


def test_renumbered_machine_keeps_disabled_and_scalar_limits():
    m = Machine.uniform(6, 2.0, 2.0, 0.0, 1.0, max_speed=0.0, max_accel=0.05)
    other = m.renumbered([5, 4, 3, 2, 1, 0])
    assert np.all(np.isinf(other.max_speed)) and np.allclose(other.max_accel, 0.05)
    np.testing.assert_allclose(other.ring_points, m.ring_points[::-1])


SQUARE_PARAMS = {'geometry.layout': 'explicit', 'geometry.ring_points_m': SQUARE,
                 'geometry.shield_points_m': SQUARE, 'groups.names': ['A'],
                 'groups.A': [1, 2, 3, 4]}


@pytest.mark.parametrize('overrides, parameter, expected', [
    ({'groups.names': 5}, 'groups.names', 'list of non-empty group names'),
    ({'groups.names': ['A'], 'groups.A': 5}, 'groups.A', 'list of 1-based cylinder numbers'),
    ({**SQUARE_PARAMS, 'geometry.closed_lengths_m': 5}, 'geometry.closed_lengths_m',
     '4 values'),
    ({**SQUARE_PARAMS, 'geometry.closed_lengths_m': 'abcd'}, 'geometry.closed_lengths_m',
     '4 values'),
    ({**SQUARE_PARAMS, 'geometry.closed_lengths_m': [True] * 4}, 'geometry.closed_lengths_m',
     'numeric'),
    ({**SQUARE_PARAMS, 'geometry.closed_lengths_m': [2.0, 2.0, 0.0, 2.0]},
     'geometry.closed_lengths_m', 'positive'),
    ({'geometry.closed_length_m': [2.6] * 3}, 'geometry.closed_length_m', 'expected a number'),
])
def test_wrongly_typed_parameter_raises_config_error_naming_it(overrides, parameter, expected):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**overrides))
    assert info.value.parameter == parameter
    assert re.search(expected, str(info.value)), str(info.value)


@pytest.mark.parametrize('members, found', [
    (['12', 2, 3], "'12'"),
    ('12', None),
    ([1.7, 2, 3], '1.7'),
    ([True, 2, 3], 'True'),
    ([1, None, 3], 'None'),
])
def test_group_members_must_be_integers(members, found):
    params = good_params(**{'groups.names': ['A', 'B'], 'groups.A': members,
                            'groups.B': list(range(4, 28))})
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(params)
    assert info.value.parameter == 'groups.A' and 'cylinder numbers' in str(info.value)
    if found:
        assert f'found {found}' in str(info.value)


def test_integral_float_group_members_are_accepted_as_integers():
    m = machine_from_parameters(good_params(**{'groups.names': ['A', 'B'],
                                               'groups.A': [1.0, 2.0, 3.0],
                                               'groups.B': list(range(4, 28))}))
    assert m.groups['A'] == [1, 2, 3] and all(type(x) is int for x in m.groups['A'])


@pytest.mark.parametrize('overrides, parameter', [
    ({'limits.stroke_min_m': [False] * 27}, 'limits.stroke_min_m'),
    ({'limits.stroke_max_m': [True] * 27}, 'limits.stroke_max_m'),
    ({'limits.stroke_max_m': ['2.0'] * 27}, 'limits.stroke_max_m'),
])
def test_bools_and_strings_are_not_numbers_in_arrays(overrides, parameter):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**overrides))
    assert info.value.parameter == parameter


@pytest.mark.parametrize('kwargs, parameter, expected', [
    ({'max_speed': [0.1, 0.2]}, 'limits.max_speed_m_s', 'one number or 6 values'),
    ({'max_speed': 'abc'}, 'limits.max_speed_m_s', 'non-negative limit'),
    ({'max_accel': [True] * 6}, 'limits.max_accel_m_s2', 'non-negative limit'),
    ({'max_speed': [[0.1] * 6]}, 'limits.max_speed_m_s', 'got shape'),
    ({'groups': {'A': 5}}, 'groups.A', 'cylinder numbers'),
    ({'groups': ['A']}, 'groups', 'mapping'),
    ({'closed_lengths': [2.0, 2.0, math.nan, 2.0, 2.0, 2.0]}, 'geometry.closed_lengths_m',
     'finite'),
    ({'closed_lengths': [2.0, 2.0, -1.0, 2.0, 2.0, 2.0]}, 'geometry.closed_lengths_m',
     'positive'),
    ({'closed_lengths': -1.0}, 'geometry.closed_length_m', 'positive'),
])
def test_bad_machine_arguments_raise_config_error(kwargs, parameter, expected):
    points = Machine.uniform(6, 2.0, 2.0, 0.0, 1.0).ring_points
    kwargs = {'closed_lengths': 2.0, **kwargs}
    with pytest.raises(ConfigError) as info:
        Machine(points, points, stroke_min=0.0, stroke_max=1.0, **kwargs)
    assert info.value.parameter == parameter
    assert re.search(expected, str(info.value)), str(info.value)


def test_per_cylinder_speed_limits_in_the_machine():
    points = Machine.uniform(6, 2.0, 2.0, 0.0, 1.0).ring_points
    m = Machine(points, points, 2.0, 0.0, 1.0, max_speed=[0.1, 0.2, 0.0, 0.1, 0.1, 0.1])
    assert m.max_speed.tolist() == [0.1, 0.2, math.inf, 0.1, 0.1, 0.1]


def test_speed_limit_list_in_the_file_is_refused_as_the_node_declares_a_double():
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**{'limits.max_speed_m_s': [0.1] * 27}))
    assert info.value.parameter == 'limits.max_speed_m_s'
    assert 'expected a number in 0 (off) or [0.0001, 10]' in str(info.value)


@pytest.mark.parametrize('name, section', [
    ('geometry.ring_radius', 'geometry'),
    ('geometry.cylinders', 'geometry'),
    ('limits.max_speed', 'limits'),
    ('limits.stroke_max_m.x', 'limits'),
])
def test_unknown_geometry_or_limits_key_is_refused_naming_the_known_ones(name, section):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**{name: 1.0}))
    assert info.value.parameter == name
    message = str(info.value)
    assert f'a known {section} parameter' in message
    known = [k.split('.', 1)[1] for k in MACHINE_PARAMETERS if k.startswith(section + '.')]
    assert all(k in message for k in known)


def test_node_parameters_outside_the_machine_sections_are_not_refused(tmp_path):
    path = write(tmp_path, '''
shield_ik_node:
  ros__parameters:
    rate_hz: 200.0
    unreachable_policy: hold
    geometry: {cylinder_count: 6, ring_radius_m: 2.0}
''')
    assert load_machine(path).cylinder_count == 6


def test_group_not_in_names_is_refused():
    params = good_params(**{'groups.names': ['A', 'B'], 'groups.A': list(range(1, 15)),
                            'groups.B': list(range(15, 28)), 'groups.C': [1]})
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(params)
    assert info.value.parameter == 'groups.C' and 'groups.names' in str(info.value)


@pytest.mark.parametrize('name', ['geometry.ring_points_m', 'geometry.shield_points_m',
                                  'geometry.closed_lengths_m'])
def test_explicit_layout_key_with_uniform_layout_is_refused(name):
    with pytest.raises(ConfigError) as info:
        machine_from_parameters(good_params(**{name: [0.0, 0.0, 2.0]}))
    assert info.value.parameter == name
    assert "layout 'uniform'" in str(info.value)


def test_section_given_as_a_scalar_is_refused(tmp_path):
    path = write(tmp_path, 'shield_ik_node:\n  ros__parameters:\n    limits: 5\n')
    with pytest.raises(ConfigError, match='limits = 5: expected a mapping'):
        load_machine(path)


def test_wildcard_then_node_sections_are_merged_later_wins(tmp_path):
    path = write(tmp_path, '''
/**:
  ros__parameters:
    limits: {stroke_max_m: 1.0, stroke_min_m: 0.1}
    geometry: {cylinder_count: 9}
/shield_ik_node:
  ros__parameters:
    limits: {stroke_max_m: 1.5}
shield_ik_node:
  ros__parameters:
    geometry: {cylinder_count: 12}
''')
    params = load_parameters(path)
    assert params['limits.stroke_max_m'] == 1.5          # /node over /**
    assert params['limits.stroke_min_m'] == 0.1          # only in /**
    assert params['geometry.cylinder_count'] == 12       # node over /**
    m = load_machine(path)
    assert m.cylinder_count == 12 and m.stroke_max[0] == 1.5 and m.stroke_min[0] == 0.1


def test_retracted_position_of_staggered_explicit_layout_has_no_negative_stroke():
    ring, shield, closed = uneven_layout()
    smin = np.random.default_rng(8).uniform(0.0, 0.2, len(closed))
    m = Machine(ring, shield, closed, smin, 2.0)
    p = m.retracted_position()
    from shield_ik_core import strokes
    s = strokes(m, p, np.eye(3))
    assert np.all(s >= smin - 1e-9)
    assert np.min(np.abs(s - smin)) < 1e-9


@pytest.mark.parametrize('text, parameter', [
    ('groups: {names: 5}', 'groups.names'),
    ('groups: {names: [A], A: 5}', 'groups.A'),
    ('geometry: {layout: explicit, ring_points_m: [0, 0, 2, 0, 2, 0, 0, 0, -2], '
     'shield_points_m: [0, 0, 2, 0, 2, 0, 0, 0, -2], closed_lengths_m: 5}',
     'geometry.closed_lengths_m'),
    ('limits: {max_speed_m_s: [0.1, 0.2]}', 'limits.max_speed_m_s'),
    ('limits: {max_speed_m_s: abc}', 'limits.max_speed_m_s'),
    ('geometry: {ring_radius: 2.0}', 'geometry.ring_radius'),
])
def test_bad_file_is_one_line_on_stderr_from_the_cli(tmp_path, text, parameter, capsys):
    from shield_ik_core.cli import main
    path = write(tmp_path, 'shield_ik_node:\n  ros__parameters:\n    ' + text + '\n')
    code = main(['solve', '--config', path, '--pose', '4', '0', '0', '0', '0', '0', '1'])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and 'Traceback' not in err and parameter + ' = ' in err
