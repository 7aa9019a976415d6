"""Forward kinematics recovers the MuJoCo virtual prototype's shield pose from its own slides,
and isolates a bias injected on one simulated stroke sensor.

A short run (one simulated second of the steering manoeuvre); the full run is
``python -m validation.forward_validation`` (docs/forward_validation.md).
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip('mujoco', reason='the virtual prototype needs mujoco '
                    '(requirements/dev.txt); not importable here')

# The repository root, for the validation package (appended: it must not shadow anything).
sys.path.append(str(pathlib.Path(__file__).resolve().parents[1]))

from shield_ik_core import default_machine, forward_batch, ForwardSettings  # noqa: E402
from validation.forward_validation import (offset_priors, pose_errors,  # noqa: E402
                                           simulate, SIGMA, validate)

#: The prototype's closure holds to ~1e-9 m; its pose then to about that (measured 2e-13 m and
#: 2e-10 rad), far above rounding and far below any sensor.
EXACT_POSITION_M = 1e-8
EXACT_ANGLE_RAD = 1e-8


@pytest.fixture(scope='module')
def run():
    machine = default_machine()
    times, slides, positions, rotations, closure = simulate(machine, duration_s=1.0,
                                                            record_every=5)
    return machine, times, slides, positions, rotations, closure


def test_simulated_slides_give_back_the_simulators_shield_pose(run):
    machine, times, slides, positions, rotations, closure = run
    assert closure < 1e-8 and len(times) == 101
    # The run really moves: the shield advances and turns.
    assert np.ptp(positions[:, 0]) > 0.015
    est = forward_batch(machine, slides, positions, rotations)
    err = pose_errors(est.positions, est.rotations, positions, rotations)
    assert np.max(np.abs(err[:, :3])) < EXACT_POSITION_M
    assert np.max(np.abs(err[:, 3:])) < EXACT_ANGLE_RAD
    assert not est.detected.any()


def test_noisy_slides_give_the_observed_dofs_within_their_sd_and_a_bias_is_isolated(run):
    machine, times, slides, positions, rotations, _ = run
    result = validate(machine, times, slides, positions, rotations, seed=3)
    assert result['estimated_dofs'] == ['x', 'pitch', 'yaw']
    # Errors / predicted sd with an exact prior: unit spread (101 samples: +-15 %).
    for dof, spread in result['exact_prior_normalised_sd'].items():
        assert 0.7 < spread < 1.3, dof
    assert result['exact_prior_false_alarms'] <= 2
    assert result['stream_max_iterations'] <= 3
    # +1 mm (10 sigma) on cylinder 11, every sample.
    assert result['bias_detected'] == result['samples']
    assert result['bias_isolated_right'] >= 0.97 * result['samples']
    assert result['bias_isolated_wrong'] == 0
    assert abs(result['bias_estimate_mean_m'] - 1e-3) < 5e-5
    # Isolation removes most of the bias' pull on the estimate.
    assert result['bias_shift_refit'][0] < 0.5 * result['bias_shift_unisolated'][0]


def test_a_bias_on_another_simulated_sensor_is_pinned_on_that_one(run):
    machine, _, slides, positions, rotations, _ = run
    rng = np.random.default_rng(4)
    biased = slides + SIGMA * rng.standard_normal(slides.shape)
    biased[:, 19] -= 1.2e-3
    prior_p, prior_r = offset_priors(positions, rotations, rng)
    est = forward_batch(machine, biased, prior_p, prior_r, settings=ForwardSettings())
    assert np.mean(est.isolated & (est.fault_cylinder == 20)) > 0.97
    assert np.all(est.fault_cylinder[est.isolated] == 20)
    assert np.nanmean(est.fault_bias_m) == pytest.approx(-1.2e-3, abs=5e-5)
