"""``shield-ik batch --limited``: the limited stream a machine would execute, from a trajectory."""

import csv
import io
import sys

import numpy as np
import pytest

from shield_ik_core import default_machine, paper_trajectory, stream_violations
from shield_ik_core.cli import main
from shield_ik_core.trajectory_csv import write_trajectory_csv

MACHINE = default_machine()
N = MACHINE.cylinder_count


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    old = sys.stderr
    sys.stderr = err
    try:
        code = main(argv, out=out)
    finally:
        sys.stderr = old
    return code, out.getvalue(), err.getvalue()


def read_limited(path):
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[-1] == 'mode' and header[2] == 'stroke_01' and header[2 + 3 * N] == 'mode'
    numbers = np.array([[float(c) for c in r[:-1]] for r in body])
    return dict(t=numbers[:, 0], feasible=numbers[:, 1], x=numbers[:, 2:2 + N],
                v=numbers[:, 2 + N:2 + 2 * N], a=numbers[:, 2 + 2 * N:2 + 3 * N],
                mode=[r[-1] for r in body])


def violations(table):
    b = MACHINE.limit_bounds
    return stream_violations(table['t'], table['x'], table['v'], table['a'], b.max_speed,
                             b.max_accel, b.stroke_min, b.stroke_max)


def paper_csv(tmp_path, times, jump_at=None, jump_m=0.05):
    traj = paper_trajectory(times, MACHINE.retracted_position())
    positions = traj.positions.copy()
    if jump_at is not None:
        positions[times >= jump_at, 0] += jump_m        # the guidance re-initialised: 50 mm
    path = tmp_path / 'traj.csv'
    write_trajectory_csv(path, times, positions, traj.rotations, traj.velocities,
                         traj.angular_velocities, traj.accelerations, traj.angular_accelerations)
    return path, traj.solve(MACHINE) if jump_at is None else None


def test_limited_stream_starts_at_rest_catches_up_then_is_the_exact_ik(tmp_path):
    times = np.arange(0.0, 50.0 + 1e-9, 0.05)
    src, sol = paper_csv(tmp_path, times)
    dst = tmp_path / 'limited.csv'
    code, _, err = run(['batch', '--limited', str(src), '-o', str(dst)])
    assert code == 0
    assert 'limited stream:' in err and 'first on the target at t = ' in err
    table = read_limited(dst)
    assert violations(table) == []
    np.testing.assert_array_equal(table['x'][0], sol.strokes[0])      # the first target, at rest
    np.testing.assert_array_equal(table['v'][0], 0.0)
    assert table['mode'][0] == 'stopped' and table['mode'][1] == 'transition'
    # Eq. 37 starts at 47 mm/s: catching up from rest at 0.02 m/s^2 takes about 6 s.
    k = table['mode'].index('tracking')
    assert 4.0 < table['t'][k] < 8.0
    assert set(table['mode'][k:]) == {'tracking'}
    np.testing.assert_allclose(table['x'][k:], sol.strokes[k:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(table['v'][k:], sol.velocities[k:], rtol=0, atol=1e-12)
    # The plain batch of the same file starts moving at once: that is what --limited repairs.
    plain = tmp_path / 'plain.csv'
    assert run(['batch', str(src), '-o', str(plain)])[0] == 0
    data = np.loadtxt(plain, delimiter=',', skiprows=1)
    np.testing.assert_allclose(data[0, 2 + N:2 + 2 * N], sol.velocities[0])
    assert np.all(np.abs(data[0, 2 + N:2 + 2 * N]) > 0.04)


def test_a_jump_in_the_trajectory_becomes_a_limited_transition(tmp_path):
    times = np.arange(0.0, 40.0 + 1e-9, 0.05)
    src, _ = paper_csv(tmp_path, times, jump_at=20.0)
    plain, limited = tmp_path / 'plain.csv', tmp_path / 'limited.csv'
    assert run(['batch', str(src), '-o', str(plain)])[0] == 0
    data = np.loadtxt(plain, delimiter=',', skiprows=1)
    ik = dict(t=data[:, 0], x=data[:, 2:2 + N], v=data[:, 2 + N:2 + 2 * N],
              a=data[:, 2 + 2 * N:2 + 3 * N])
    assert any('stroke step beyond' in f for f in violations(ik))     # the raw jump
    code, _, _ = run(['batch', '--limited', str(src), '-o', str(limited)])
    assert code == 0
    table = read_limited(limited)
    assert violations(table) == []
    jumped = int(np.searchsorted(times, 20.0))
    assert table['mode'][jumped - 1] == 'tracking' and table['mode'][jumped] == 'transition'
    assert table['mode'][-1] == 'tracking'
    np.testing.assert_allclose(table['x'][-1], ik['x'][-1], rtol=0, atol=1e-9)


def test_start_strokes_one_for_all_or_one_per_cylinder(tmp_path):
    times = np.arange(0.0, 20.0 + 1e-9, 0.1)
    src, sol = paper_csv(tmp_path, times)
    for start in (['0.3'], [str(0.3 + 0.001 * i) for i in range(N)]):
        dst = tmp_path / 'limited.csv'
        code, _, _ = run(['batch', str(src), '-o', str(dst), '--limited', '--start-strokes',
                          *start])
        assert code == 0
        table = read_limited(dst)
        np.testing.assert_allclose(table['x'][0], np.broadcast_to(np.array(start, float), (N,)))
        assert violations(table) == []
        assert table['mode'][-1] == 'tracking'          # 0.3 m back to the trajectory in 20 s


@pytest.mark.parametrize('argv, message', [
    (['--limited', '--start-strokes', '0.1', '0.2'], '--start-strokes: 2 values, expected 1 or'),
    (['--start-strokes', '0.1'], '--start-strokes needs --limited'),
    (['--limited', '--start-strokes', 'nan'], "'nan' is not finite"),
])
def test_bad_limited_options_are_one_line_errors(tmp_path, argv, message):
    src, _ = paper_csv(tmp_path, np.arange(0.0, 1.0, 0.1))
    code, out, err = run(['batch', str(src), *argv])
    assert code == 2 and out == ''
    assert len(err.strip().splitlines()) == 1 and message in err
