"""The reference trajectories start where the machine can be: feasible by default."""

import numpy as np
import pytest

from shield_ik_core import (default_machine, Machine, paper_trajectory, solve,
                            steering_manoeuvre)

MACHINE = default_machine()
RUNS = [(paper_trajectory, np.linspace(0.0, 50.0, 501)),
        (steering_manoeuvre, np.linspace(0.0, 60.0, 601))]


@pytest.mark.parametrize('make, times', RUNS, ids=['paper', 'steering'])
def test_default_start_is_feasible_at_every_sample(make, times):
    traj = make(times)
    sol = traj.solve(MACHINE)
    assert sol.feasible.shape == times.shape and sol.feasible.all(), sol.violations[:3]
    # The default is the default machine's retracted position, the same as passing it.
    explicit = make(times, MACHINE.retracted_position())
    np.testing.assert_array_equal(traj.positions, explicit.positions)
    np.testing.assert_array_equal(make(times, machine=MACHINE).positions, explicit.positions)


@pytest.mark.parametrize('make, times', RUNS, ids=['paper', 'steering'])
def test_machine_argument_starts_at_that_machines_retracted_position(make, times):
    other = Machine.uniform(27, 2.99, 2.4, 0.1, 2.25, max_speed=0.1, max_accel=0.02,
                            max_sway_angle_deg=5.0)
    assert not np.allclose(other.retracted_position(), MACHINE.retracted_position())
    traj = make(times, machine=other)
    offset = traj.positions[0] - other.retracted_position()
    np.testing.assert_allclose(offset, make(times).positions[0] - MACHINE.retracted_position(),
                               atol=1e-15)
    assert traj.solve(other).feasible.all()
    # The old default, the ring origin, is far from any reachable pose.
    assert not paper_trajectory(times[:3], (0.0, 0.0, 0.0)).solve(MACHINE).feasible.any()
    with pytest.raises(TypeError, match='start_position or machine, not both'):
        make(times, MACHINE.retracted_position(), machine=other)


def test_trajectory_target_is_the_sample_solve_sees():
    traj = steering_manoeuvre(np.linspace(0.0, 60.0, 7))
    batch = traj.solve(MACHINE)
    np.testing.assert_allclose(solve(MACHINE, traj.target(4)).accelerations,
                               batch.accelerations[4], rtol=1e-12, atol=1e-15)
