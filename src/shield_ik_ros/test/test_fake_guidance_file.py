"""fake_guidance plays a trajectory file with exactly the twist and accel ``shield-ik batch`` uses.

Both tools read the file with the core's ``load_trajectory_csv``: what the file lacks is derived
from its poses by one rule. Checked without DDS, by calling the functions the tools call.
"""

import csv

import numpy as np
import pytest

from shield_ik_core import default_machine, steering_manoeuvre
from shield_ik_core.cli import main
from shield_ik_core.trajectory_csv import load_trajectory_csv, write_trajectory_csv
from shield_ik_ros.fake_guidance import load_file

MACHINE = default_machine()


def _setpoint_accelerations(path):
    with open(path, newline='', encoding='utf-8') as f:
        rows = list(csv.reader(f))
    columns = [j for j, name in enumerate(rows[0]) if name.startswith('acceleration_')]
    return np.array([[float(row[j]) for j in columns] for row in rows[1:]])


@pytest.mark.parametrize('columns', ['poses only', 'poses and twist'])
def test_fake_guidance_and_cli_batch_use_the_same_accelerations(tmp_path, columns):
    # Uneven sampling from t = 2 s: the derivation must not assume a grid or a zero start.
    times = 2.0 + np.cumsum(np.r_[0.0, np.random.default_rng(5).uniform(0.08, 0.12, 60)])
    traj = steering_manoeuvre(times)
    path = tmp_path / 'trajectory.csv'
    twist = {} if columns == 'poses only' else {
        'velocities': traj.velocities, 'angular_velocities': traj.angular_velocities}
    write_trajectory_csv(path, times, traj.positions, traj.rotations, **twist)

    played = load_file(str(path))
    core, derived = load_trajectory_csv(path)
    assert derived == ('twist and accel' if columns == 'poses only' else 'accel')
    np.testing.assert_array_equal(played.times, core.times - times[0])
    for name in ('positions', 'rotations', 'velocities', 'angular_velocities', 'accelerations',
                 'angular_accelerations'):
        np.testing.assert_array_equal(getattr(played, name), getattr(core, name), err_msg=name)

    # The CLI's setpoints for the file are the core's solution of what fake_guidance plays.
    out = tmp_path / 'setpoints.csv'
    assert main(['batch', str(path), '-o', str(out)]) == 0
    np.testing.assert_array_equal(_setpoint_accelerations(out),
                                  played.solve(MACHINE).accelerations)

    # Derived accelerations are close to the analytic ones (second-order differences), and
    # they are not the differences of the file's twist, which fake_guidance once used.
    inner = slice(2, -2)
    np.testing.assert_allclose(played.accelerations[inner], traj.accelerations[inner],
                               rtol=0, atol=2e-5)
    if columns == 'poses and twist':
        np.testing.assert_array_equal(played.velocities, traj.velocities)
        gradient = np.gradient(traj.velocities, times, axis=0)
        assert np.max(np.abs(gradient - played.accelerations)) > 1e-9
