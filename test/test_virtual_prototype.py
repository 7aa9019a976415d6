"""The MuJoCo virtual prototype agrees with shield_ik_core, and a wrong model does not.

Short runs (0.5 to 2 simulated seconds each); the full 50 s / 60 s runs live in
``validation/reproduce_paper.py``.
"""

import pathlib
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip('mujoco', reason='the virtual prototype needs mujoco '
                             '(requirements/dev.txt); not importable here')

# The repository root, for the validation package (appended: it must not shadow anything).
sys.path.append(str(pathlib.Path(__file__).resolve().parents[1]))

from shield_ik_core import (default_config_path, default_machine, load_parameters,  # noqa: E402
                            Machine, machine_from_parameters)
from validation.reproduce_paper import (_bias, bias_verdict, ordering_verdict,  # noqa: E402
                                       PICKS)
from validation.virtual_prototype import (ModelSettings, run_comparison,  # noqa: E402
                                          VirtualPrototype)

#: Agreement bounds asserted here, relative to each cylinder's peak over the window. These
#: windows (0.5-2 s started mid-run, dt 2 ms) measure up to about 5e-10 in strokes, 2e-6 in
#: velocities and 1.1e-4 in accelerations; the velocity and acceleration maxima are the
#: start-up transient of the first 0.2 s (the assembly lacks the closure sag that the stroke
#: accelerations at the window's start need; after it, accelerations agree to 1e-6 - 3e-6).
#: The velocity and acceleration bounds are 5-10x above those maxima, the stroke bound far more;
#: the acceleration bound is the paper's 0.1 %. The full runs (docs/validation.md, dt 1 ms, from
#: the start) agree more closely.
STROKE_REL_BOUND = 1e-6
VELOCITY_REL_BOUND = 1e-5
ACCEL_REL_BOUND = 1e-3
CLOSURE_BOUND_M = 1e-8
DT_S = 2e-3


def _machine_with(**overrides):
    parameters = load_parameters(default_config_path())
    parameters.update(overrides)
    return machine_from_parameters(parameters)


@pytest.fixture(scope='module')
def steering_comparison():
    # Mid-manoeuvre, where pitch and yaw rates are large.
    return run_comparison(default_machine(), 'steering', DT_S, 2.0, start_s=6.0)


def test_prototype_strokes_velocities_accelerations_match_core_on_steering(steering_comparison):
    diff = steering_comparison.differences
    assert steering_comparison.closure_error_m < CLOSURE_BOUND_M
    assert diff['strokes'].max_rel < STROKE_REL_BOUND
    assert diff['velocities'].max_rel < VELOCITY_REL_BOUND
    assert diff['accelerations'].max_rel < ACCEL_REL_BOUND
    assert diff['fd_accelerations'].max_rel < ACCEL_REL_BOUND
    # The run really moves every cylinder (the bounds are not met by a frozen model).
    core = steering_comparison.core
    assert np.ptp(core['strokes'], axis=0).min() > 1e-3
    assert np.abs(core['velocities']).max() > 1e-2


def test_prototype_matches_core_on_paper_trajectory():
    comparison = run_comparison(default_machine(), 'paper', DT_S, 2.0, start_s=20.0)
    diff = comparison.differences
    assert comparison.closure_error_m < CLOSURE_BOUND_M
    assert diff['strokes'].max_rel < STROKE_REL_BOUND
    assert diff['velocities'].max_rel < VELOCITY_REL_BOUND
    assert diff['accelerations'].max_rel < ACCEL_REL_BOUND


def test_prototype_of_mirrored_numbering_disagrees_with_core(steering_comparison):
    # Simulating a clockwise-numbered machine and comparing with the counterclockwise core:
    # the yaw moves the strokes the wrong way on every off-axis cylinder.
    mirrored = _machine_with(**{'geometry.numbering': 'clockwise'})
    comparison = run_comparison(default_machine(), 'steering', DT_S, 0.5, start_s=6.0,
                                sim_machine=mirrored)
    assert comparison.differences['strokes'].max_rel > 1e3 * STROKE_REL_BOUND


def test_prototype_with_one_centimetre_larger_shield_radius_disagrees():
    # A 1 cm error in the shield-point circle: small, but far outside the asserted bounds.
    wider = _machine_with(**{'geometry.shield_radius_m': 3.0})
    comparison = run_comparison(default_machine(), 'steering', DT_S, 0.5, start_s=6.0,
                                sim_machine=wider)
    diff = comparison.differences
    assert diff['strokes'].max_rel > 10 * STROKE_REL_BOUND
    assert diff['velocities'].max_rel > 10 * VELOCITY_REL_BOUND


def _irregular_machine():
    rng = np.random.default_rng(7)
    n = 9
    # Unevenly spaced (every 90-degree sector keeps a cylinder), off-plane, unequal lengths.
    angles = 2 * np.pi * np.arange(n) / n + rng.uniform(-0.15, 0.15, n)
    ring = np.stack([rng.uniform(-0.05, 0.05, n), 2.5 * np.sin(angles),
                     2.5 * np.cos(angles)], axis=1)
    shield = np.stack([rng.uniform(-0.05, 0.05, n), 2.4 * np.sin(angles + 0.05),
                       2.4 * np.cos(angles + 0.05)], axis=1)
    return Machine(ring, shield, rng.uniform(2.0, 2.4, n), 0.0, 2.0)


def test_prototype_is_built_from_the_machine_geometry():
    machine = _irregular_machine()
    prototype = VirtualPrototype(machine, ModelSettings(timestep_s=DT_S))
    model = prototype.model
    for i, name in enumerate(machine.cylinder_names):
        k = name[len('cylinder_'):]
        np.testing.assert_allclose(model.body(f'sleeve_{k}').pos, machine.ring_points[i],
                                   atol=1e-12)
        np.testing.assert_allclose(model.site(f'shield_point_{k}').pos,
                                   machine.shield_points[i], atol=1e-12)
        # Rod tip at the closed length from the ball joint: the slide position is the stroke.
        np.testing.assert_allclose(model.site(f'rod_tip_{k}').pos,
                                   [0, 0, machine.closed_lengths[i]], atol=1e-12)


def test_prototype_of_irregular_explicit_layout_matches_core():
    machine = _irregular_machine()
    comparison = run_comparison(machine, 'steering', DT_S, 1.0, start_s=6.0)
    diff = comparison.differences
    assert diff['strokes'].max_rel < STROKE_REL_BOUND
    assert diff['velocities'].max_rel < VELOCITY_REL_BOUND
    assert diff['accelerations'].max_rel < ACCEL_REL_BOUND


def _pick_values(order_low_to_high, sign=1.0, samples=20):
    # Values (samples, 27) in which the picks rank as given; the other cylinders sit between.
    values = np.full((samples, 27), 2.5)
    ramp = np.linspace(1.0, 2.0, samples)[:, None]
    for rank, k in enumerate(order_low_to_high):
        values[:, k - 1] = 1.0 + rank
    return sign * values * ramp


def test_ordering_verdict_tells_claimed_reversed_and_magnitude_orders():
    # The paper's Fig. 10 claim: No. 4 maximal, No. 18 minimal.
    assert ordering_verdict(_pick_values([18, 11, 25, 4]), PICKS, 18, 4)[0] is True
    verdict, _, count, reversed_all = ordering_verdict(_pick_values([4, 11, 25, 18]), PICKS,
                                                       18, 4)
    assert verdict is False and reversed_all and count == 20
    # Fig. 12: No. 4 minimal, No. 18 maximal -- negative values hold only in magnitude.
    negative = _pick_values([4, 11, 25, 18], sign=-1.0)
    assert ordering_verdict(negative, PICKS, 4, 18)[0] == 'holds in magnitude'
    verdict, _, _, reversed_all = ordering_verdict(_pick_values([11, 4, 18, 25]), PICKS, 18, 4)
    assert verdict is False and not reversed_all


def test_ordering_verdict_ignores_samples_where_the_values_vanish():
    values = _pick_values([18, 11, 25, 4])
    values[0] = 0.0                         # e.g. every acceleration at t = 0
    values[1, [3, 17]] = values[1, [17, 3]]  # a reversed sample, but still active: counts
    assert ordering_verdict(values, PICKS, 18, 4)[0] is False
    values[1] = 1e-6 * values[1]            # now below the activity threshold: ignored
    verdict, _, count, _ = ordering_verdict(values, PICKS, 18, 4)
    assert verdict is True and count == 18


@pytest.mark.parametrize('factor, expected', [
    (1 + 1e-3, True),                               # one-signed and as large as the paper's
    (1 + 1e-9, 'reproduced in sign, not in size'),  # one-signed but far too small to see
    (1 - 1e-6, False),                              # one-signed the other way
])
def test_bias_verdict_follows_a_planted_bias(factor, expected):
    times = np.linspace(0.0, 50.0, 501)
    core = {'velocities': np.cos(np.pi * times / 100)[:, None] * np.linspace(1, 2, 27),
            'accelerations': -np.sin(np.pi * times / 100)[:, None] * np.linspace(1, 2, 27)}
    comparison = type('FakeComparison', (), {})()
    comparison.core = core
    comparison.sim = {q: factor * v for q, v in core.items()}
    fraction, relative = {}, {}
    for q in core:
        fraction[q], relative[q] = _bias(comparison, q)
    assert bias_verdict(fraction, relative) == expected


def test_bias_verdict_of_unsigned_noise_is_not_reproduced():
    rng = np.random.default_rng(3)
    core = {'velocities': np.ones((400, 27)), 'accelerations': -np.ones((400, 27))}
    comparison = type('FakeComparison', (), {})()
    comparison.core = core
    comparison.sim = {q: v + 1e-3 * rng.standard_normal(v.shape) for q, v in core.items()}
    fraction, relative = {}, {}
    for q in core:
        fraction[q], relative[q] = _bias(comparison, q)
    assert 0.3 < fraction['velocities'] < 0.7
    assert bias_verdict(fraction, relative) == 'not reproduced'
