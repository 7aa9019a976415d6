"""Machine configuration: the default file is Table 1, and every bad value names its parameter."""

import math
import re

import numpy as np
import pytest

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
        assert value == MACHINE_PARAMETERS[name][0], name   # declared defaults match the file


def good_params(**overrides):
    params = {name: default for name, (default, _) in MACHINE_PARAMETERS.items()}
    params.update(overrides)
    return params


@pytest.mark.parametrize('overrides, parameter, expected', [
    ({'geometry.cylinder_count': 2}, 'geometry.cylinder_count', 'at least|>= 3'),
    ({'geometry.cylinder_count': 2.5}, 'geometry.cylinder_count', 'integer'),
    ({'geometry.ring_radius_m': 0.0}, 'geometry.ring_radius_m', 'positive'),
    ({'geometry.ring_radius_m': -2.0}, 'geometry.ring_radius_m', 'positive'),
    ({'geometry.shield_radius_m': -1.0}, 'geometry.shield_radius_m', 'positive'),
    ({'geometry.ring_radius_m': math.nan}, 'geometry.ring_radius_m', 'nan: expected a positive'),
    ({'geometry.closed_length_m': 0.0}, 'geometry.closed_length_m', 'positive'),
    ({'geometry.closed_length_m': math.nan}, 'geometry.closed_length_m', 'finite'),
    ({'limits.stroke_min_m': 2.15}, 'limits.stroke_max_m', 'greater than limits.stroke_min_m'),
    ({'limits.stroke_max_m': -1.0}, 'limits.stroke_max_m', 'greater than limits.stroke_min_m'),
    ({'limits.stroke_min_m': math.nan}, 'limits.stroke_min_m', 'finite'),
    ({'limits.max_speed_m_s': -0.1}, 'limits.max_speed_m_s', 'non-negative'),
    ({'limits.max_accel_m_s2': math.inf}, 'limits.max_accel_m_s2', 'non-negative'),
    ({'limits.max_sway_angle_deg': 95.0}, 'limits.max_sway_angle_deg', r'\[0, 90\)'),
    ({'limits.max_condition_number': 0.5}, 'limits.max_condition_number', '>= 1'),
    ({'geometry.layout': 'hexagonal'}, 'geometry.layout', "'uniform' or 'explicit'"),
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
    (explicit(SQUARE, SQUARE, [2.0, 2.0, -1.0, 2.0]), 'geometry.closed_length_m', 'positive'),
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
