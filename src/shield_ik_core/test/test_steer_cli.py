"""``shield-ik steer``: the CSV, the summary, the plot, the configuration and the exit codes."""

import csv
import io

import numpy as np
import pytest

from shield_ik_core.cli import main
from shield_ik_core.rotations import matrix_from_euler_zyx, matrix_from_quaternion, \
    quaternion_from_matrix

alignment = pytest.importorskip('shield_ik_core.alignment')


@pytest.fixture(scope='module')
def dta():
    return alignment.load_alignment(alignment.demo_alignment_path())


def _pose_args(dta, c=1240.0, h=0.08, v=-0.05):
    p = dta.point_at(c, h, v)
    r = dta.frame(c) @ matrix_from_euler_zyx(0.0, 0.002, 0.003)
    return [repr(float(x)) for x in list(p) + list(quaternion_from_matrix(r))]


def _run(args, capsys):
    out = io.StringIO()
    code = main(args, out)
    return code, out.getvalue(), capsys.readouterr().err


def test_steer_writes_the_plan_csv_from_the_pose_onto_the_dta(dta, tmp_path, capsys):
    path = tmp_path / 'out' / 'plan.csv'
    pose = _pose_args(dta)
    code, out, err = _run(['steer', alignment.demo_alignment_path(), '--pose', *pose,
                           '--rings', '12', '-o', str(path)], capsys)
    assert code == 0, err
    assert 'rings' in out and f'wrote {path}' in out
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    assert rows[0] == ['chainage', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']
    data = np.array(rows[1:], dtype=float)
    assert len(data) == 12 * 10 + 1
    assert np.allclose(np.diff(data[:, 0]), 0.15, atol=1e-9)
    # The first row is the given pose; the last ones are on the DTA.
    assert np.allclose(data[0, 1:4], np.array(pose[:3], dtype=float), atol=1e-8)
    q0 = np.array(pose[3:], dtype=float)
    assert min(np.abs(data[0, 4:] - q0).max(), np.abs(data[0, 4:] + q0).max()) < 1e-9
    for row in data[-3:]:
        c, h, v = dta.deviation(row[1:4])
        assert abs(h) < 1e-7 and abs(v) < 1e-7
        assert c == pytest.approx(row[0], abs=1e-6)
        axis = matrix_from_quaternion(row[4:])[:, 0]
        assert np.allclose(axis, dta.tangent(c), atol=1e-8)


def test_steer_to_standard_output_keeps_the_summary_apart(dta, capsys):
    code, out, err = _run(['steer', alignment.demo_alignment_path(), '--pose', *_pose_args(dta),
                           '--rings', '2', '--samples-per-ring', '20'], capsys)
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0] == 'chainage,x,y,z,qx,qy,qz,qw' and len(lines) == 2 * 20 + 2
    assert 'pushes:' in err


def test_steer_reads_the_steering_parameters_of_the_config(dta, tmp_path, capsys):
    config = tmp_path / 'machine.yaml'
    config.write_text('shield_ik_node:\n  ros__parameters:\n    steering:\n'
                      '      min_radius_m: 2000.0\n', encoding='utf-8')
    args = ['steer', alignment.demo_alignment_path(), '--pose', *_pose_args(dta, c=1100.0),
            '--rings', '30']
    _, _, default_err = _run(args, capsys)
    _, _, slow_err = _run(args + ['--config', str(config)], capsys)

    def rings(text):
        line = [x for x in text.splitlines() if x.startswith('correction:')][0]
        return int(line.split()[1])
    assert rings(slow_err) > rings(default_err)
    config.write_text('shield_ik_node:\n  ros__parameters:\n    steering:\n'
                      '      min_radius: 2000.0\n', encoding='utf-8')
    code, _, err = _run(args + ['--config', str(config)], capsys)
    assert code == 2 and 'steering.min_radius' in err


def test_steer_prefers_the_shield_steering_section(dta, tmp_path, capsys):
    config = tmp_path / 'machine.yaml'
    config.write_text('shield_ik_node:\n  ros__parameters:\n    steering:\n'
                      '      min_radius_m: 250.0\n'
                      'shield_steering:\n  ros__parameters:\n    steering:\n'
                      '      min_radius_m: 2000.0\n', encoding='utf-8')
    args = ['steer', alignment.demo_alignment_path(), '--pose', *_pose_args(dta, c=1100.0),
            '--rings', '30']
    _, _, default_err = _run(args, capsys)
    _, _, slow_err = _run(args + ['--config', str(config)], capsys)
    line = [[x for x in text.splitlines() if x.startswith('correction:')][0]
            for text in (default_err, slow_err)]
    assert int(line[1].split()[1]) > int(line[0].split()[1])


def test_the_shipped_steering_section_is_the_schema_defaults():
    from shield_ik_core.config import default_config_path, load_parameters
    from shield_ik_core.steering import STEERING_PARAMETERS
    steering = load_parameters(default_config_path(), 'shield_steering')
    machine = load_parameters(default_config_path())
    assert {k for k in steering if k.startswith('steering.')} == set(STEERING_PARAMETERS)
    for name, spec in STEERING_PARAMETERS.items():
        assert steering[name] == pytest.approx(spec.default, rel=1e-3), name
    assert steering['ring.width_m'] == machine['ring.width_m']
    assert not any(k.startswith('steering.') for k in machine)    # the IK node refuses them


def test_steer_exit_codes_name_the_problem(dta, tmp_path, capsys):
    demo = alignment.demo_alignment_path()
    code, _, err = _run(['steer', demo, '--pose', *_pose_args(dta, h=1.3), '--rings', '5'],
                        capsys)
    assert code == 1 and 'steering.max_deviation_m' in err
    code, _, err = _run(['steer', demo, '--pose', *_pose_args(dta), '--rings', '0'], capsys)
    assert code == 2 and '--rings' in err
    code, _, err = _run(['steer', str(tmp_path / 'missing.xml'), '--pose', *_pose_args(dta),
                         '--rings', '5'], capsys)
    assert code == 2 and 'missing.xml' in err


def test_steer_plot(dta, tmp_path, capsys):
    pytest.importorskip('matplotlib')
    png = tmp_path / 'plan.png'
    code, out, err = _run(['steer', alignment.demo_alignment_path(), '--pose', *_pose_args(dta),
                           '--rings', '10', '-o', str(tmp_path / 'p.csv'), '--plot', str(png)],
                          capsys)
    assert code == 0, err
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
