"""The ``shield-ik`` command-line tool: results match the library, errors are one clear line."""

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from shield_ik_core import (default_machine, matrix_from_euler_zyx, paper_trajectory, solve,
                            tail_gaps)
from core_reference import run_cli as run
from shield_ik_core.trajectory_csv import write_trajectory_csv

CORE_SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_solve_prints_json_equal_to_library_result():
    m = default_machine()
    rot = matrix_from_euler_zyx(0.001, -0.004, 0.006)
    from shield_ik_core import quaternion_from_matrix
    q = quaternion_from_matrix(rot)
    pose = [3.4, 0.01, -0.02, *map(float, q)]
    twist = [0.04, 0.001, 0.0, 0.0, 0.0005, -0.0007]
    accel = [0.001, 0.0, 0.0002, 0.0, 1e-5, 0.0]
    code, out, err = run(['solve', '--pose', *map(repr, pose), '--twist', *map(repr, twist),
                          '--accel', *map(repr, accel), '--paper-accel'])
    assert code == 0, err
    result = json.loads(out)
    expected = solve(m, pose[:3], rot, velocity=twist[:3], angular_velocity=twist[3:],
                     acceleration=accel[:3], angular_acceleration=accel[3:])
    np.testing.assert_allclose(result['strokes'], expected.strokes, atol=1e-12)
    np.testing.assert_allclose(result['velocities'], expected.velocities, atol=1e-12)
    np.testing.assert_allclose(result['accelerations'], expected.accelerations, atol=1e-12)
    np.testing.assert_allclose(result['tail_gaps'], tail_gaps(m, pose[:3], rot), atol=1e-12)
    assert len(result['tail_gaps']) == 27
    assert result['feasible'] is True and result['violations'] == []
    assert len(result['paper_accelerations']) == 27
    assert set(result['groups']) == {'A', 'B', 'C', 'D'}


def test_solve_reports_violations_by_cylinder_and_limit():
    code, out, _ = run(['solve', '--pose', '5.0', '0', '0', '0', '0', '0', '1'])
    assert code == 0
    result = json.loads(out)
    assert result['feasible'] is False
    limits = {(v['cylinder'], v['limit']) for v in result['violations']}
    assert limits == {(i, 'stroke_max') for i in range(1, 28)}
    assert result['violations'][0]['excess'] == pytest.approx(5.0 - 2.6 - 2.15)


@pytest.mark.parametrize('argv, message', [
    (['solve', '--pose', '1', '2'], 'argument --pose: expected 7 arguments'),
    (['solve', '--pose', '3', '0', '0', '0', '0', 'nan', '1'], "'nan' is not finite"),
    (['solve', '--pose', '3', '0', '0', '0', '0', 'x', '1'], "'x' is not a number"),
    (['solve', '--pose', '3', '0', '0', '0', '0', '0', '2'], 'quaternion norm 2 is not 1'),
    (['solve', '--pose', '3', '0', '0', '0', '0', '0', '0'], 'quaternion is zero'),
    (['solve', '--config', '/nonexistent.yaml', '--pose', '3', '0', '0', '0', '0', '0', '1'],
     "config file = '/nonexistent.yaml': expected a readable file"),
    (['frobnicate'], "invalid choice: 'frobnicate'"),
    (['batch', '/nonexistent.csv'], 'cannot read /nonexistent.csv'),
    (['paper', '--step', '0'], '--step 0 must be in (0, --duration 50]'),
])
def test_bad_arguments_give_one_line_error_and_exit_2(argv, message):
    code, out, err = run(argv)
    assert code == 2
    assert out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('shield-ik: error: ')
    assert message in lines[0]


def test_bad_config_value_names_the_parameter(tmp_path):
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('shield_ik_node:\n  ros__parameters:\n    geometry:\n'
                   '      ring_radius_m: -1.0\n')
    code, _, err = run(['solve', '--config', str(cfg), '--pose', '3', '0', '0', '0', '0', '0',
                        '1'])
    assert code == 2
    assert 'geometry.ring_radius_m = -1.0: expected a number in [0.01, 100]' in err


def _write_rows(path, header, rows):
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


@pytest.mark.parametrize('header, rows, message', [
    (['t', 'x'], [[0, 1]], "header 't,x' is not one of"),
    (['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'],
     [[0, 3, 0, 0, 0, 0, 0, 1], [0, 3, 0, 0, 0, 0, 0, 1]], ':3: t = 0 does not increase'),
    (['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'], [[0, 3, 0, 'abc', 0, 0, 0, 1]],
     ":2: column z = 'abc' is not a number"),
    (['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'], [[0, 3, 0, 0, 0, 0, 0, 1], [1, 3, 0]],
     ':3: 3 values, expected 8'),
    (['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'], [[0, 3, 0, 0, 0, 0, 0, 1],
                                                    [1, 3, 0, 0, 0, 0, 0, 3]],
     ':3: quaternion norm 3 is not 1'),
])
def test_bad_trajectory_files_name_line_and_column(tmp_path, header, rows, message):
    path = tmp_path / 'traj.csv'
    _write_rows(path, header, rows)
    code, _, err = run(['batch', str(path)])
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert message in err


def _read_setpoints(path):
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    return data[:, 0], data[:, 1], data[:, 2:29], data[:, 29:56], data[:, 56:83]


def _tail_gap_columns(path):
    with open(path, encoding='utf-8') as f:
        header = f.readline().strip().split(',')
    assert header[83:] == [f'tail_gap_{i:02d}' for i in range(1, 28)]
    return np.loadtxt(path, delimiter=',', skiprows=1)[:, 83:]


def test_batch_with_twist_and_accel_equals_library(tmp_path):
    m = default_machine()
    times = np.linspace(0.0, 50.0, 101)
    traj = paper_trajectory(times, m.retracted_position())
    src = tmp_path / 'traj.csv'
    write_trajectory_csv(src, times, traj.positions, traj.rotations, traj.velocities,
                         traj.angular_velocities, traj.accelerations, traj.angular_accelerations)
    dst = tmp_path / 'setpoints.csv'
    code, _, err = run(['batch', str(src), '-o', str(dst)])
    assert code == 0 and err == ''
    t, feasible, l, ldot, lddot = _read_setpoints(dst)
    expected = traj.solve(m)
    np.testing.assert_allclose(t, times)
    assert np.all(feasible == 1.0)
    np.testing.assert_allclose(l, expected.strokes, atol=1e-12)
    np.testing.assert_allclose(ldot, expected.velocities, atol=1e-12)
    np.testing.assert_allclose(lddot, expected.accelerations, atol=1e-12)
    np.testing.assert_allclose(_tail_gap_columns(dst), expected.tail_gaps, atol=1e-12)
    # The run's attitude swings the tail through the gap (docs/rings.md): negative at 50 s.
    assert _tail_gap_columns(dst)[-1].min() < -0.03


def test_tail_gap_limit_in_a_config_file_makes_poses_infeasible(tmp_path):
    cfg = tmp_path / 'gap.yaml'
    cfg.write_text('shield_ik_node:\n  ros__parameters:\n    limits:\n'
                   '      min_tail_gap_m: 0.02\n')
    # Nose up 10 mrad: the tail end 6.2 m behind drops 62 mm into the 70 mm gap at the top.
    q = [0.0, -math.sin(0.005), 0.0, math.cos(0.005)]
    code, out, err = run(['solve', '--config', str(cfg), '--pose', '4.0', '0', '0',
                          *map(repr, q)])
    assert code == 0, err
    result = json.loads(out)
    assert result['feasible'] is False
    (first, *_) = result['violations']
    assert (first['cylinder'], first['limit'], first['bound']) == (1, 'tail_gap', 0.02)
    assert first['value'] == pytest.approx(result['tail_gaps'][0]) and first['value'] < 0.01
    assert first['text'].startswith('cylinder 1: tail_gap ') and ' m beyond 0.02 m' in first['text']


def test_batch_without_twist_derives_it_from_poses_and_says_so(tmp_path):
    m = default_machine()
    times = np.linspace(0.0, 50.0, 501)
    traj = paper_trajectory(times, m.retracted_position())
    src = tmp_path / 'poses.csv'
    write_trajectory_csv(src, times, traj.positions, traj.rotations)
    dst = tmp_path / 'setpoints.csv'
    code, _, err = run(['batch', str(src), '-o', str(dst)])
    assert code == 0
    assert 'has no twist and accel columns: derived by central finite differences' in err
    _, _, l, ldot, lddot = _read_setpoints(dst)
    expected = traj.solve(m)
    np.testing.assert_allclose(l, expected.strokes, atol=1e-12)
    # Second-order differences at 0.1 s on a 50 s sine: errors far below the signal.
    assert np.max(np.abs(ldot - expected.velocities)) < 1e-6
    assert np.max(np.abs(lddot - expected.accelerations)) < 2e-5


def test_batch_strict_exits_1_on_unreachable_pose(tmp_path):
    src = tmp_path / 'far.csv'
    header = ['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'vx', 'vy', 'vz', 'wx', 'wy', 'wz',
              'ax', 'ay', 'az', 'bx', 'by', 'bz']
    rest = [0] * 12
    _write_rows(src, header, [[0, 3.0, 0, 0, 0, 0, 0, 1] + rest, [1, 6.0, 0, 0, 0, 0, 0, 1] + rest,
                              [2, 3.0, 0, 0, 0, 0, 0, 1] + rest])
    code, _, err = run(['batch', '--strict', str(src), '-o', str(tmp_path / 'o.csv')])
    assert code == 1
    assert '1 of 3 poses infeasible; first: t = 1 s, cylinder 1: stroke_max' in err
    code, _, _ = run(['batch', str(src), '-o', str(tmp_path / 'o.csv')])
    assert code == 0


def test_paper_command_writes_plot_and_csv_files(tmp_path):
    code, out, err = run(['paper', '--step', '1', '--plot', str(tmp_path / 'p.png'),
                          '--trajectory-csv', str(tmp_path / 't.csv'),
                          '--setpoints-csv', str(tmp_path / 's.csv')])
    assert code == 0, err
    assert 'final mean stroke per group: A' in out
    assert 'feasible: 51 of 51 samples' in out
    assert (tmp_path / 'p.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    _, feasible, l, _, _ = _read_setpoints(tmp_path / 's.csv')
    assert l.shape == (51, 27) and np.all(feasible == 1)


def test_module_runs_as_a_process_without_traceback():
    env = dict(os.environ, PYTHONPATH=CORE_SRC + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.run([sys.executable, '-m', 'shield_ik_core', 'solve', '--pose', '3', '0',
                           '0', '0', '0', '0', '5'], capture_output=True, text=True, env=env,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ('shield-ik: error: quaternion norm 5 is not 1 '
                                   '(|norm - 1| = 4 > tolerance 0.001)')
    assert 'Traceback' not in proc.stderr


def _strict_json(text):
    def refuse(name):
        raise ValueError(f'non-standard JSON constant {name}')
    return json.loads(text, parse_constant=refuse)


def test_solve_json_is_standard_with_null_for_non_finite_numbers():
    code, out, err = run(['solve', '--pose', '1e308', '1e308', '0', '0', '0', '0', '1'])
    assert code == 0, err
    result = _strict_json(out)
    assert result['feasible'] is False
    assert None in result['strokes'] or None in result['lengths']
    assert result['violations'] and all(v['excess'] is None or v['excess'] >= 0
                                        for v in result['violations'])


def test_paper_refuses_too_many_samples_in_one_line():
    code, out, err = run(['paper', '--duration', '1e12', '--step', '1'])
    assert code == 2 and out == ''
    assert err.count('\n') == 1 and 'samples' in err and 'Traceback' not in err


def test_plot_without_matplotlib_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, 'matplotlib', None)      # import raises ImportError
    for argv in (['paper', '--step', '5'], ['workspace', '--advance', '1', '--directions', '8']):
        code, _, err = run(argv + ['--plot', str(tmp_path / 'p.png')])
        assert code == 2, err
        assert err.count('\n') == 1 and 'needs matplotlib' in err


def test_unexpected_exception_is_one_line_internal_error_exit_3(monkeypatch):
    import shield_ik_core.cli as cli

    def broken(*args, **kwargs):
        raise ZeroDivisionError('something\nbroke')
    monkeypatch.setattr(cli, 'solve', broken)
    code, _, err = run(['solve', '--pose', '4', '0', '0', '0', '0', '0', '1'])
    assert code == 3
    assert err == 'shield-ik: internal error: ZeroDivisionError: something broke\n'


def test_output_files_get_their_directories_created(tmp_path):
    out = tmp_path / 'out' / 'deeper'
    code, _, err = run(['paper', '--step', '5', '--setpoints-csv', str(out / 's.csv'),
                        '--trajectory-csv', str(out / 't.csv')])
    assert code == 0, err
    code, _, err = run(['batch', str(out / 't.csv'), '-o', str(tmp_path / 'b' / 's.csv')])
    assert code == 0, err
    code, _, err = run(['workspace', '--advance', '1', '--directions', '8', '--csv',
                        str(tmp_path / 'w' / 'e.csv')])
    assert code == 0, err
    for path in (out / 's.csv', out / 't.csv', tmp_path / 'b' / 's.csv', tmp_path / 'w' / 'e.csv'):
        assert path.stat().st_size > 0


def test_trajectory_csv_with_utf8_byte_order_mark_is_read(tmp_path):
    m = default_machine()
    times = np.linspace(0.0, 5.0, 6)
    traj = paper_trajectory(times, m.retracted_position())
    plain = tmp_path / 'plain.csv'
    write_trajectory_csv(plain, times, traj.positions, traj.rotations, traj.velocities,
                         traj.angular_velocities, traj.accelerations, traj.angular_accelerations)
    bom = tmp_path / 'bom.csv'
    bom.write_bytes(b'\xef\xbb\xbf' + plain.read_bytes())
    code, _, err = run(['batch', str(bom), '-o', str(tmp_path / 'o.csv')])
    assert code == 0, err
    assert (tmp_path / 'o.csv').read_text() == _batch_output(plain, tmp_path)


def _batch_output(src, tmp_path):
    assert run(['batch', str(src), '-o', str(tmp_path / 'o2.csv')])[0] == 0
    return (tmp_path / 'o2.csv').read_text()


POSE = ['3.6', '0', '0', '0', '0', '0', '1']


@pytest.mark.parametrize('text, value', [('-1e-4', -1e-4), ('-.5', -0.5), ('-3E2', -300.0),
                                         ('+2', 2.0), ('-1.', -1.0), ('-2.5e+1', -25.0),
                                         ('-7', -7.0), ('1e-3', 1e-3)])
def test_solve_accepts_any_float_a_user_types(text, value):
    # The example: '--twist 0.04 0 0 0 -1e-4 0' failed with "expected 6 arguments".
    code, out, err = run(['solve', '--pose', *POSE, '--twist', '0.04', '0', '0', '0', text, '0',
                          '--accel', text, '0', '0', '0', '0', text])
    assert code == 0, err
    m = default_machine()
    expected = solve(m, [3.6, 0, 0], np.eye(3), velocity=[0.04, 0, 0],
                     angular_velocity=[0, value, 0], acceleration=[value, 0, 0],
                     angular_acceleration=[0, 0, value])
    result = json.loads(out)
    np.testing.assert_allclose(result['velocities'], expected.velocities, rtol=1e-15)
    np.testing.assert_allclose(result['accelerations'], expected.accelerations, rtol=1e-15)


@pytest.mark.parametrize('text', ['-1e-4', '-.5', '-3E2'])
def test_negative_numbers_work_for_single_value_options_and_the_pose(text):
    code, out, err = run(['solve', '--pose', '3.6', text, '0', '0', '0', '0', '1'])
    assert code == 0, err
    expected = solve(default_machine(), [3.6, float(text), 0], [0, 0, 0, 1])
    np.testing.assert_allclose(json.loads(out)['strokes'], expected.strokes, rtol=1e-15)
    code, out, err = run(['workspace', '--advance', '1.0', '--directions', '3', '--speed',
                          text])
    assert code == 0, err


@pytest.mark.parametrize('text', ['inf', '-inf', 'nan', '-nan', 'Infinity', '-INF', '1e999',
                                  '-1e999'])
@pytest.mark.parametrize('where', ['--twist', '--accel'])
def test_non_finite_numbers_are_refused_naming_the_argument_and_value(text, where):
    code, out, err = run(['solve', '--pose', *POSE, where, '0', '0', '0', '0', text, '0'])
    assert code == 2 and out == ''
    (line,) = err.strip().splitlines()
    assert line == f"shield-ik: error: argument {where}: {text!r} is not finite"


def test_a_negative_number_is_still_not_an_unknown_option_but_a_typo_is():
    code, _, err = run(['solve', '--pose', *POSE, '-x'])
    assert code == 2 and 'unrecognized arguments: -x' in err
    code, _, err = run(['solve', '--pose', *POSE, '--twist', '0', '0', '0', '0', '-1e-4'])
    assert code == 2 and 'argument --twist: expected 6 arguments' in err
