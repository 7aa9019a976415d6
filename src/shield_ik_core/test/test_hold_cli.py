"""``shield-ik hold``: the JSON is the library's hold check, errors are one clear line."""

import json

import numpy as np
import pytest

from shield_ik_core import (default_machine, hold_check, matrix_from_euler_zyx,
                            quaternion_from_matrix)
from core_reference import run_cli as run

MACHINE = default_machine()
F_MAX, HOLD, MIN_ENGAGED = 1.33e6, 6.76e6, 12


def pose_args(advance=1.5, angles=(0.0, 0.0, 0.0)):
    position = MACHINE.retracted_position() + [advance, 0.01, -0.02]
    q = quaternion_from_matrix(matrix_from_euler_zyx(*angles))
    return [*map(repr, map(float, position)), *map(repr, map(float, q))], position, q


def test_hold_prints_the_library_check_with_forces_by_name():
    args, position, q = pose_args(angles=(0.002, -0.003, 0.001))
    code, out, err = run(['hold', '--pose', *args, '--released', '1,2,27'])
    assert code == 0, err
    result = json.loads(out)
    expected = hold_check(MACHINE, position, q, [1, 2, 27], HOLD, F_MAX, MIN_ENGAGED)
    assert result['feasible'] is True and result['reason'] == ''
    assert result['largest_force_n'] == pytest.approx(expected.largest_force_n, rel=1e-12)
    assert result['required_force_n'] == HOLD
    assert result['binding'] == expected.binding
    assert result['engaged'] == list(range(3, 27)) and result['released'] == [1, 2, 27]
    assert list(result['forces']) == MACHINE.cylinder_names
    np.testing.assert_allclose(list(result['forces'].values()), expected.forces, rtol=1e-12)
    assert result['max_force_n'] == F_MAX and result['min_engaged'] == MIN_ENGAGED


def test_hold_without_released_engages_every_cylinder():
    args, _, _ = pose_args()
    code, out, _ = run(['hold', '--pose', *args])
    result = json.loads(out)
    assert code == 0 and result['engaged'] == list(range(1, 28)) and result['released'] == []


def test_force_overrides_the_configuration_and_strict_exits_1_when_refused():
    args, _, _ = pose_args()
    half = ','.join(map(str, range(1, 15)))
    code, out, _ = run(['hold', '--pose', *args, '--released', half, '--force', '2e6'])
    result = json.loads(out)
    assert code == 0 and result['feasible'] is False and result['forces'] is None
    assert result['required_force_n'] == 2e6
    assert 'min_engaged' not in result['reason']            # 13 engaged, 12 needed
    assert 'no moment balance' in result['reason'] and '2 MN required' in result['reason']
    code, out, _ = run(['hold', '--pose', *args, '--released', half, '--strict'])
    assert code == 1 and json.loads(out)['feasible'] is False
    code, _, _ = run(['hold', '--pose', *args, '--released', '1', '--strict'])
    assert code == 0


def test_configuration_settings_are_used(tmp_path):
    cfg = tmp_path / 'm.yaml'
    cfg.write_text('shield_ik_node:\n  ros__parameters:\n    thrust:\n'
                   '      max_cylinder_force_n: 1.0e+6\n    ring_build:\n'
                   '      hold_force_n: 3.0e+6\n      min_engaged: 25\n')
    args, _, _ = pose_args()
    code, out, err = run(['hold', '--config', str(cfg), '--pose', *args, '--released', '1,2,3'])
    assert code == 0, err
    result = json.loads(out)
    assert result['max_force_n'] == 1e6 and result['required_force_n'] == 3e6
    assert result['reason'] == 'hold check: only 24 engaged, ring_build.min_engaged = 25'


@pytest.mark.parametrize('extra, message', [
    (['--released', '1,x'], "--released '1,x': 'x' is not a cylinder number"),
    (['--released', '1,,2'], "--released '1,,2': '' is not a cylinder number"),
    (['--released', '0,28'], 'released: unknown cylinder numbers 0, 28 (the machine has '
                             'cylinders 1..27)'),
    (['--released', '3,3'], 'released: cylinder 3 given more than once'),
    (['--force', '-1'], '--force -1: expected an axial force >= 0 (N)'),
    (['--force', 'inf'], "'inf' is not finite"),
])
def test_bad_arguments_give_one_line_error_and_exit_2(extra, message):
    args, _, _ = pose_args()
    code, out, err = run(['hold', '--pose', *args, *extra])
    assert code == 2 and out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('shield-ik: error: '), err
    assert message in lines[0]


def test_bad_pose_and_bad_config_give_one_line_errors(tmp_path):
    code, _, err = run(['hold', '--pose', '3', '0', '0', '0', '0', '0', '2'])
    assert code == 2 and 'quaternion norm 2 is not 1' in err
    code, _, err = run(['hold', '--pose', '3', '0', '0'])
    assert code == 2 and 'argument --pose: expected 7 arguments' in err
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('shield_ik_node:\n  ros__parameters:\n    thrust:\n'
                   '      max_cylinder_force_n: -1.0\n')
    args, _, _ = pose_args()
    code, _, err = run(['hold', '--config', str(cfg), '--pose', *args])
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert 'thrust.max_cylinder_force_n = -1.0: expected a number in [1000, 1e+09]' in err
