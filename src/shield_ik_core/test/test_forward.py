"""Forward kinematics from strokes, and the stroke-sensor fault detector (issue 9).

Reference data come from the inverse kinematics (``strokes``) and, for the stroke equation,
from core_reference's plain per-cylinder loop.
"""

import csv
import json
import math

import numpy as np
import pytest

from core_reference import run_cli as run, stroke_reference
from shield_ik_core import (chi_square_quantile, chi_square_survival, default_machine, DOF_NAMES,
                            forward, forward_batch, ForwardEstimator, ForwardKinematicsError,
                            ForwardSettings, Machine, matrix_from_euler_zyx, paper_trajectory,
                            quaternion_from_matrix, rotation_exp, rotation_log, strokes)
from shield_ik_core.forward.fit import left_jacobian, left_jacobian_batch

SIGMA = 1e-4


def inclined_machine():
    """12 cylinders leaning alternately +-20 deg around the circle and inward: all six DOFs
    are observable from the strokes (a Stewart-like layout)."""
    n = 12
    beta = 2 * np.pi * np.arange(n) / n
    twist = np.where(np.arange(n) % 2 == 0, 0.35, -0.35)
    ring = np.stack([np.zeros(n), 3.0 * np.sin(beta), 3.0 * np.cos(beta)], axis=1)
    shield = np.stack([np.zeros(n), 2.6 * np.sin(beta + twist), 2.6 * np.cos(beta + twist)],
                      axis=1)
    return Machine(ring, shield, 2.6, 0.0, 2.15)


def random_pose(machine, rng, lateral=0.03, angle=0.02):
    position = machine.retracted_position() + [rng.uniform(0.2, 1.9),
                                               *rng.uniform(-lateral, lateral, 2)]
    return position, matrix_from_euler_zyx(*rng.uniform(-angle, angle, 3))


def pose_error(result, position, rotation):
    """Largest position error (m) and rotation error (rad) of an estimate."""
    return (float(np.max(np.abs(result.position - position))),
            float(np.linalg.norm(rotation_log(result.rotation @ rotation.T))))


@pytest.fixture(scope='module')
def machine():
    return default_machine()


# --------------------------------------------------------------------------- round trips
def test_round_trip_default_machine_recovers_pose_to_1e12(machine):
    rng = np.random.default_rng(1)
    for _ in range(50):
        position, rotation = random_pose(machine, rng)
        measured = strokes(machine, position, rotation)
        # The prior holds the true y, z and roll; the start is off by 5 cm and 0.3 deg.
        start_r = rotation_exp([0.0, 0.004, -0.003]) @ rotation
        est = forward(machine, measured, position, rotation,
                      initial_position=position + [0.05, 0.0, 0.0], initial_orientation=start_r)
        assert est.estimated_dofs == ('x', 'pitch', 'yaw')
        dp, dr = pose_error(est, position, rotation)
        assert dp < 1e-12 and dr * 3.0 < 1e-12
        assert est.iterations <= 4
        assert est.fault is None and est.redundancy == 24
        assert np.max(np.abs(est.residuals)) < 1e-12


def test_round_trip_inclined_layout_estimates_all_six_dofs_from_the_retracted_pose():
    m = inclined_machine()
    rng = np.random.default_rng(2)
    for _ in range(30):
        position, rotation = random_pose(m, rng, lateral=0.1, angle=0.05)
        est = forward(m, strokes(m, position, rotation))     # prior: retracted, no attitude
        assert est.estimated_dofs == DOF_NAMES
        assert est.prior_dofs == ()
        dp, dr = pose_error(est, position, rotation)
        assert dp < 1e-12 and dr * 3.0 < 1e-12
        assert est.iterations <= 6
        assert est.singular_values[-1] > 0.05 * est.singular_values[0]


def test_strokes_of_the_estimate_match_an_independent_stroke_equation(machine):
    rng = np.random.default_rng(3)
    position, rotation = random_pose(machine, rng)
    measured = strokes(machine, position, rotation) + SIGMA * rng.standard_normal(27)
    est = forward(machine, measured, position, rotation)
    predicted = stroke_reference(machine.ring_points, machine.shield_points,
                                 machine.closed_lengths, est.position, est.rotation)
    np.testing.assert_allclose(measured - predicted, est.residuals, rtol=0, atol=1e-12)


def test_prior_dofs_are_exactly_the_priors_whatever_the_start(machine):
    # The weak DOFs are coordinates relative to the prior: position y, z and the roll
    # component of Log(R R_prior^T) stay at zero, however far the estimated ones move.
    rng = np.random.default_rng(4)
    position, rotation = random_pose(machine, rng)
    prior_p = position + [0.3, 0.012, -0.007]
    prior_r = matrix_from_euler_zyx(0.002, 0.01, -0.01)
    est = forward(machine, strokes(machine, position, rotation), prior_p, prior_r)
    theta = rotation_log(est.rotation @ prior_r.T)
    assert abs(est.position[1] - prior_p[1]) < 1e-15 and abs(est.position[2] - prior_p[2]) < 1e-15
    assert abs(theta[0]) < 1e-15
    # ... and the observed ones stay near the truth: the prior's errors (12 mm, 7 mm, and up
    # to 1.3 deg in roll here) leak into them only at second order on this layout.
    assert abs(est.position[0] - position[0]) < 1e-3


def test_left_jacobian_matches_finite_difference_of_the_exponential():
    rng = np.random.default_rng(5)
    for theta in (rng.normal(0, 0.3, 3), np.array([1e-9, -2e-9, 0.0]), rng.normal(0, 2.0, 3)):
        jl = left_jacobian(*theta)
        h = 1e-6
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            # Exp(theta + d) Exp(theta)^T = Exp(J_l d) to first order.
            plus = rotation_log(rotation_exp(theta + d) @ rotation_exp(theta).T)
            minus = rotation_log(rotation_exp(theta - d) @ rotation_exp(theta).T)
            np.testing.assert_allclose((plus - minus) / (2 * h), jl[:, k], atol=1e-8)
    np.testing.assert_allclose(left_jacobian_batch(np.array([theta]))[0], left_jacobian(*theta),
                               atol=1e-15)


def test_stroke_jacobian_in_the_estimators_coordinates_matches_finite_difference(machine):
    # The fit differentiates strokes(P_prior + p, Exp(theta) R_prior) in (p, theta).
    rng = np.random.default_rng(6)
    prior_p, prior_r = random_pose(machine, rng)
    x = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.02, 3)])
    est_p, est_r = prior_p + x[:3], rotation_exp(x[3:]) @ prior_r
    from shield_ik_core import solve
    jt = solve(machine, est_p, est_r).jacobian.T
    jc = np.concatenate((jt[:3], left_jacobian(*x[3:]).T @ jt[3:]))

    def f(y):
        return strokes(machine, prior_p + y[:3], rotation_exp(y[3:]) @ prior_r)
    h = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        np.testing.assert_allclose((f(x + d) - f(x - d)) / (2 * h), jc[k], atol=1e-8)


# --------------------------------------------------------------------------- covariance
def _scatter(machine, position, rotation, prior_error, count, rng, settings):
    """Estimates of noisy strokes with priors drawn from the stated prior uncertainty."""
    exact = strokes(machine, position, rotation)
    measured = exact + SIGMA * rng.standard_normal((count, machine.cylinder_count))
    sd = np.sqrt(settings.prior_variances)
    offsets = prior_error * sd * rng.standard_normal((count, 6))
    prior_p = position + offsets[:, :3]
    prior_r = rotation_exp(offsets[:, 3:]) @ rotation
    batch = forward_batch(machine, measured, prior_p, prior_r, settings=settings)
    # Estimate minus truth: position, and e with R_estimate = Exp(e) R_true.
    errors = np.concatenate([batch.positions - position,
                             rotation_log(batch.rotations @ rotation.T)], axis=1)
    return errors, batch


@pytest.mark.parametrize('layout', ['default', 'inclined'])
def test_covariance_matches_monte_carlo_scatter_within_10_percent(layout):
    rng = np.random.default_rng(7)
    m = default_machine() if layout == 'default' else inclined_machine()
    settings = ForwardSettings(sigma_m=SIGMA, prior_sigma_position_m=0.01,
                               prior_sigma_angle_rad=math.radians(0.1))
    # Off-centre and turned: the lateral prior error then leaks into the advance estimate.
    position = m.retracted_position() + [1.0, 0.04, -0.03]
    rotation = matrix_from_euler_zyx(0.003, -0.015, 0.012)
    errors, batch = _scatter(m, position, rotation, 1.0, 6000, rng, settings)
    predicted = batch.covariances.mean(axis=0)
    sample = np.cov(errors.T)
    sd_pred, sd_sample = np.sqrt(np.diag(predicted)), np.sqrt(np.diag(sample))
    np.testing.assert_allclose(sd_sample, sd_pred, rtol=0.10)
    # Correlations too (normalised off-diagonal terms, absolute).
    corr_pred = predicted / np.outer(sd_pred, sd_pred)
    corr_sample = sample / np.outer(sd_sample, sd_sample)
    assert np.max(np.abs(corr_pred - corr_sample)) < 0.1
    if layout == 'default':
        # The prior's error is really in there: without it the advance would be 10x tighter.
        estimated = batch.estimated[0]
        assert list(np.array(DOF_NAMES)[estimated]) == ['x', 'pitch', 'yaw']
        assert sd_pred[0] > 2 * SIGMA / math.sqrt(27)


def test_single_covariance_equals_batch_and_is_symmetric_positive(machine):
    rng = np.random.default_rng(8)
    position, rotation = random_pose(machine, rng)
    measured = strokes(machine, position, rotation) + SIGMA * rng.standard_normal(27)
    est = forward(machine, measured, position, rotation)
    batch = forward_batch(machine, measured[None], position, rotation)
    np.testing.assert_allclose(est.covariance, batch.covariances[0], rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(est.covariance, est.covariance.T, atol=0)
    assert np.all(np.linalg.eigvalsh(est.covariance) > 0)
    # Prior DOFs: the stated variance.
    assert est.standard_deviations[1] == pytest.approx(0.01, rel=1e-9)
    assert est.standard_deviations[3] == pytest.approx(math.radians(0.1), rel=1e-6)


# --------------------------------------------------------------------------- chi-square
@pytest.mark.parametrize('dof', [1, 2, 3, 5, 10, 23, 24, 26, 60, 200])
def test_chi_square_quantile_and_survival_match_scipy(dof):
    stats = pytest.importorskip('scipy.stats')
    for p in (1e-9, 1e-6, 1e-3, 0.05, 0.5, 0.9, 0.999, 1 - 1e-6, 1 - 1e-9):
        assert chi_square_quantile(p, dof) == pytest.approx(stats.chi2.ppf(p, dof), rel=1e-9)
    for x in (1e-3, 0.5 * dof, dof, dof + 1.0, 3.0 * dof + 20.0):
        assert chi_square_survival(x, dof) == pytest.approx(stats.chi2.sf(x, dof), rel=1e-9)


def test_chi_square_functions_reject_bad_arguments():
    with pytest.raises(ForwardKinematicsError, match=r'probability = 1\.0: expected a value'):
        chi_square_quantile(1.0, 3)
    with pytest.raises(ForwardKinematicsError, match=r'dof = 0: expected an integer >= 1'):
        chi_square_quantile(0.5, 0)
    with pytest.raises(ForwardKinematicsError, match=r'dof = 2\.5'):
        chi_square_survival(1.0, 2.5)


# --------------------------------------------------------------------------- faults
@pytest.mark.parametrize('detector', ['chi2', 'max_normalised'])
def test_false_alarm_rate_is_alpha_with_an_exact_prior(machine, detector):
    rng = np.random.default_rng(9)
    count, alpha = 5000, 0.05          # a large alpha so that 5000 trials measure it well
    position, rotation = random_pose(machine, rng)
    measured = strokes(machine, position, rotation) + SIGMA * rng.standard_normal((count, 27))
    batch = forward_batch(machine, measured, position, rotation, alpha=alpha, detector=detector)
    rate = batch.detected.mean()
    # Binomial sd 0.3 %; the max-w test with Bonferroni is slightly conservative.
    low = 0.8 * alpha if detector == 'max_normalised' else 0.9 * alpha
    assert low < rate < 1.1 * alpha


def test_single_fault_is_isolated_with_its_bias_and_the_refit_excludes_it(machine):
    rng = np.random.default_rng(10)
    position, rotation = random_pose(machine, rng)
    exact = strokes(machine, position, rotation)
    measured = exact + SIGMA * rng.standard_normal(27)
    measured[11] += 12 * SIGMA
    est = forward(machine, measured, position, rotation)
    fault = est.fault
    assert fault is not None and fault.isolated and fault.cylinder == 12
    assert abs(fault.bias_m - 12 * SIGMA) < 4 * SIGMA
    assert fault.statistic > fault.threshold
    assert 'cylinder 12 faulty' in fault.reason
    assert not est.used[11] and est.used.sum() == 26 and est.redundancy == 23
    assert est.residuals[11] == pytest.approx(fault.bias_m, abs=1e-15)
    assert est.statistic <= est.threshold
    # The reported pose is the fit without cylinder 12.
    valid = np.ones(27, dtype=bool)
    valid[11] = False
    without = forward(machine, measured, position, rotation, valid=valid)
    np.testing.assert_allclose(est.position, without.position, atol=1e-12)
    assert without.fault is None and np.isnan(without.residuals[11])


@pytest.mark.parametrize('detector', ['chi2', 'max_normalised'])
def test_two_faults_are_detected_and_reported_not_isolated(machine, detector):
    rng = np.random.default_rng(11)
    position, rotation = random_pose(machine, rng)
    exact = strokes(machine, position, rotation)
    for first, second in ((2, 17), (5, 6), (0, 26)):
        measured = exact + SIGMA * rng.standard_normal(27)
        measured[first] += 15 * SIGMA
        measured[second] -= 12 * SIGMA
        est = forward(machine, measured, position, rotation, detector=detector)
        assert est.fault is not None and not est.fault.isolated
        assert est.fault.cylinder is None and est.fault.bias_m is None
        assert 'more than one fault' in est.fault.reason
        assert est.used.all()            # the pose stays the fit on all cylinders


def test_fault_without_enough_redundancy_is_detected_not_isolated(machine):
    rng = np.random.default_rng(12)
    position, rotation = random_pose(machine, rng)
    measured = strokes(machine, position, rotation)
    measured[1] += 0.002
    valid = np.zeros(27, dtype=bool)
    valid[[0, 1, 9, 18]] = True           # 4 cylinders, 3 DOFs: redundancy 1
    est = forward(machine, measured, position, rotation, valid=valid)
    assert est.redundancy == 1
    assert est.fault is not None and not est.fault.isolated
    assert 'redundancy 1 is too low' in est.fault.reason
    # Three cylinders: nothing to test; the estimate still exists.
    valid[1] = False
    est = forward(machine, measured, position, rotation, valid=valid)
    assert est.redundancy == 0 and est.fault is None and math.isinf(est.threshold)


def test_isolation_can_be_switched_off(machine):
    position = machine.retracted_position() + [1.0, 0, 0]
    measured = strokes(machine, position, np.eye(3))
    measured[4] += 0.003
    est = forward(machine, measured, position, isolate=False)
    assert est.fault is not None and not est.fault.isolated and 'isolation off' in est.fault.reason


def test_ambiguous_fault_between_two_cylinders_is_not_isolated(machine):
    # Five valid cylinders, three DOFs: with so little redundancy a 2 mm error on cylinder 14
    # is explained as well by cylinder 23 (removing either leaves a consistent set).
    position = machine.retracted_position() + [1.0, 0, 0]
    measured = strokes(machine, position, np.eye(3))
    measured[13] += 0.002
    valid = np.zeros(27, dtype=bool)
    valid[[13, 15, 16, 18, 22]] = True
    est = forward(machine, measured, position, valid=valid)
    assert est.fault is not None and not est.fault.isolated
    assert 'removing cylinder 14 or 23 each makes them consistent' in est.fault.reason
    batch = forward_batch(machine, measured[None], position, valid=valid)
    assert batch.detected[0] and not batch.isolated[0]


def test_one_isolation_decision_for_a_message_and_a_window(machine):
    # isolate() decides on the refits it is given (Gauss-Newton for a message, the deletion
    # identities for a window): the same outcomes and reasons, a window's with its length.
    from shield_ik_core.forward.fault import fault_test, isolate, Removal
    from shield_ik_core.forward.fit import fit_one, normalised
    from shield_ik_core.forward.problem import Problem
    problem = Problem(machine, ForwardSettings())
    position = machine.retracted_position() + [1.0, 0, 0]
    measured = strokes(machine, position, np.eye(3))
    measured[4] += 0.003
    select = np.array([d in ('x', 'pitch', 'yaw') for d in DOF_NAMES])
    fit = fault_test(problem, fit_one(problem, measured, None, position, np.eye(3), [0.0] * 6,
                                      select, 20), None, select)
    w = normalised(fit.gram, select, fit.jc, fit.residuals, None, SIGMA)
    assert fit.statistic > fit.threshold and np.nanargmax(np.abs(w)) == 4

    def raises():
        raise ForwardKinematicsError('no convergence')

    consistent, inconsistent = Removal(1.0, 2.0, 0.003, lambda: fit), Removal(3.0, 2.0, 0, None)
    cases = [  # (suspect's refit, runner-up's, messages, reason, refits asked for)
        (None, consistent, 1, 'inconsistent strokes; the refit without cylinder 5 fails', 1),
        (Removal(1.0, 2.0, 0.003, raises), None, 3, 'inconsistent strokes; the refit without '
         'cylinder 5 fails (mean of the last 3 messages)', 2),
        (inconsistent, consistent, 1, 'still inconsistent without cylinder 5', 1),
        (consistent, consistent, 2, 'removing cylinder 5 or', 2),
        (consistent, inconsistent, 1, 'cylinder 5 faulty: reads +3.000 mm against the other 26 '
         '(normalised', 2),
        (consistent, None, 4, 'cylinder 5 faulty: reads +3.000 mm against the other 26 over '
         'the last 4 messages (normalised', 2)]
    for best, runner, messages, reason, asked in cases:
        calls = []

        def refit(j):
            calls.append(j)
            return best if j == 4 else runner
        report, fault = isolate(problem, fit, w, refit, messages)
        assert reason in fault.reason and fault.window_messages == messages
        assert fault.isolated == ('faulty' in reason) and report is fit
        assert calls[0] == 4 and len(calls) == asked
        assert (fault.statistic, fault.threshold) == (fit.statistic, fit.threshold)
    assert not isolate(Problem(machine, ForwardSettings(isolate=False)), fit, w, None)[1].isolated


def test_batch_matches_single_estimates_faults_and_all(machine):
    rng = np.random.default_rng(13)
    position, rotation = random_pose(machine, rng)
    count = 60
    measured = strokes(machine, position, rotation) + SIGMA * rng.standard_normal((count, 27))
    faulty = rng.integers(0, 27, count)
    measured[np.arange(count), faulty] += rng.choice([3, 6, 10], count) * SIGMA
    measured[:5, (faulty[:5] + 7) % 27] -= 12 * SIGMA
    valid = np.ones((count, 27), dtype=bool)
    valid[40:, 3] = False
    measured[40:, 3] = np.nan
    for detector in ('chi2', 'max_normalised'):
        batch = forward_batch(machine, measured, position, rotation, valid=valid,
                              detector=detector)
        assert batch.converged.all()
        for k in range(count):
            one = forward(machine, measured[k], position, rotation, valid=valid[k],
                          detector=detector)
            np.testing.assert_allclose(batch.positions[k], one.position, atol=1e-12)
            np.testing.assert_allclose(batch.rotations[k], one.rotation, atol=1e-12)
            np.testing.assert_allclose(batch.residuals[k], one.residuals, atol=1e-12)
            assert batch.detected[k] == (one.fault is not None)
            assert batch.isolated[k] == (one.fault is not None and one.fault.isolated)
            assert batch.fault_cylinder[k] == ((one.fault.cylinder or 0) if one.fault else 0)
            assert batch.statistic[k] == pytest.approx(one.statistic, rel=1e-9, abs=1e-9)
            assert batch.redundancy[k] == one.redundancy
            assert np.array_equal(batch.used[k], one.used)
        assert batch.isolated.any() and (batch.detected & ~batch.isolated).any()


def test_normalised_residuals_have_unit_variance(machine):
    rng = np.random.default_rng(14)
    position, rotation = random_pose(machine, rng)
    exact = strokes(machine, position, rotation)
    w = np.array([forward(machine, exact + SIGMA * rng.standard_normal(27), position,
                          rotation).normalised_residuals for _ in range(400)])
    assert np.std(w) == pytest.approx(1.0, rel=0.05)


# --------------------------------------------------------------------------- estimator
def test_estimator_tracks_the_paper_run_warm_started(machine):
    rng = np.random.default_rng(15)
    times = np.linspace(0.0, 50.0, 501)
    traj = paper_trajectory(times, machine.retracted_position())
    exact = strokes(machine, traj.positions, traj.rotations)
    est = ForwardEstimator(machine)
    iterations = []
    for k in range(len(times)):
        noisy = exact[k] + SIGMA * rng.standard_normal(27)
        # The guidance pose as the prior (the weak DOFs), the previous estimate as the start.
        result = est.update(noisy, prior_position=traj.positions[k],
                            prior_orientation=traj.rotations[k])
        iterations.append(result.iterations)
        assert abs(result.position[0] - traj.positions[k, 0]) < 5 * result.standard_deviations[0]
    assert max(iterations[1:]) <= 3 and np.median(iterations) <= 2
    assert est.last is result and est.pose[0] is result.position


def test_estimator_without_prior_keeps_its_previous_weak_dofs_and_survives_errors(machine):
    est = ForwardEstimator(machine, initial_position=machine.retracted_position() + [0, 0.01, 0])
    pose = machine.retracted_position() + [0.5, 0.01, 0.0]
    first = est.update(strokes(machine, pose, np.eye(3)))
    assert first.position[1] == pytest.approx(0.01, abs=1e-15)
    with pytest.raises(ForwardKinematicsError, match='cylinder 3'):
        bad = strokes(machine, pose, np.eye(3))
        bad[2] = np.nan
        est.update(bad)
    assert est.last is first
    second = est.update(strokes(machine, pose + [0.001, 0, 0], np.eye(3)))
    assert second.position[0] == pytest.approx(pose[0] + 0.001, abs=1e-12)
    est.reset()
    assert np.array_equal(est.pose[0], machine.retracted_position()) and est.last is None


def test_estimator_redecides_when_the_valid_set_changes():
    m = inclined_machine()
    est = ForwardEstimator(m)
    pose = m.retracted_position() + [0.5, 0.0, 0.0]
    exact = strokes(m, pose, np.eye(3))
    assert est.update(exact).estimated_dofs == DOF_NAMES
    valid = np.zeros(12, dtype=bool)
    valid[[0, 3, 6, 9]] = True          # four cylinders cannot observe six DOFs
    result = est.update(exact, valid=valid)
    assert len(result.estimated_dofs) <= 4


# --------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize('change, message', [
    (lambda s: s.__setitem__(4, np.nan),
     r'strokes\[4\] \(cylinder 5\) = nan: expected a finite stroke \(m\), or mark the cylinder '
     'invalid'),
    (lambda s: s.__setitem__(6, np.inf), r'strokes\[6\] \(cylinder 7\) = inf'),
    (lambda s: s.__setitem__(2, 2.5),
     r'strokes\[2\] \(cylinder 3\) = 2\.5 m: outside the stroke range \[0, 2\.15\] m by more '
     r'than stroke_margin_m = 0\.01 m'),
    (lambda s: s.__setitem__(0, -0.02), r'strokes\[0\] \(cylinder 1\) = -0\.02 m: outside'),
])
def test_bad_strokes_are_named(machine, change, message):
    measured = strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))
    change(measured)
    with pytest.raises(ForwardKinematicsError, match=message):
        forward(machine, measured)
    with pytest.raises(ForwardKinematicsError, match=message.replace(r'strokes\[', r'strokes\[0, ')
                       .replace(r'\(cylinder', r'\(sample 0, cylinder')):
        forward_batch(machine, measured[None])


def test_slightly_negative_strokes_within_the_margin_are_accepted(machine):
    measured = strokes(machine, machine.retracted_position(), np.eye(3)) - 1e-4
    est = forward(machine, measured)
    assert est.position[0] == pytest.approx(machine.retracted_position()[0] - 1e-4, abs=1e-9)


def test_invalid_cylinders_may_hold_nan_and_too_few_valid_is_an_error(machine):
    measured = strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))
    valid = np.ones(27, dtype=bool)
    valid[[3, 8]] = False
    measured[[3, 8]] = np.nan
    est = forward(machine, measured, valid=valid)
    assert np.isnan(est.residuals[[3, 8]]).all() and est.redundancy == 22
    valid = np.zeros(27, dtype=bool)
    valid[[0, 1]] = True
    with pytest.raises(ForwardKinematicsError,
                       match=r'valid: 2 valid cylinders: at least 3 are needed'):
        forward(machine, measured, valid=valid)
    batch_valid = np.ones((2, 27), dtype=bool)
    batch_valid[1, 2:] = False
    with pytest.raises(ForwardKinematicsError, match=r'2 valid cylinders in sample 1'):
        forward_batch(machine, np.nan_to_num(np.stack([measured, measured])), valid=batch_valid)


@pytest.mark.parametrize('kwargs, message', [
    ({'strokes': [1.0, 2.0]}, r'strokes has shape \(2,\): expected \(27,\)'),
    ({'strokes': 'abc'}, r"strokes = 'abc': expected 27 numbers"),
    ({'valid': [1] * 27}, r'valid = .*: expected booleans'),
    ({'valid': [True] * 26}, r'valid has shape \(26,\)'),
    ({'prior_position': [1.0, 2.0]}, r'prior_position has shape \(2,\): expected \(3,\)'),
    ({'prior_position': [np.nan, 0, 0]}, r'prior_position = \[nan, 0\.0, 0\.0\]: expected finite'),
    ({'prior_orientation': [0, 0, 0, 2]}, r'prior_orientation: .*'),
    ({'initial_position': [3, 0, 0]}, r'give both or neither'),
    ({'sigma_m': 0.0}, r'sigma_m = 0\.0: expected a finite number > 0'),
    ({'sigma_m': math.nan}, r'sigma_m = nan'),
    ({'alpha': 1.0}, r'alpha = 1\.0: expected a finite number > 0 and < 1'),
    ({'detector': 'best'}, r"detector = 'best': expected one of chi2, max_normalised"),
    ({'estimated_dofs': ('x', 'surge')}, r"estimated_dofs = \('x', 'surge'\): expected"),
    ({'max_iterations': 0}, r'max_iterations = 0: expected an integer >= 1'),
    ({'isolate': 'yes'}, r"isolate = 'yes'"),
    ({'settings': {'sigma_m': 1}}, r'settings = .*: expected a ForwardSettings'),
])
def test_bad_arguments_are_named(machine, kwargs, message):
    args = {'strokes': strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))}
    args.update(kwargs)
    measured = args.pop('strokes')
    with pytest.raises(ForwardKinematicsError, match=message):
        forward(machine, measured, **args)


def test_errors_are_value_errors(machine):
    assert issubclass(ForwardKinematicsError, ValueError)


def test_failure_to_converge_is_an_error_naming_the_iteration_limit(machine):
    measured = strokes(machine, machine.retracted_position() + [2.0, 0, 0], np.eye(3))
    with pytest.raises(ForwardKinematicsError,
                       match=r'no convergence in max_iterations = 1 Gauss-Newton steps'):
        forward(machine, measured, max_iterations=1)
    batch = forward_batch(machine, measured[None], max_iterations=1)
    assert not batch.converged[0]


def test_fixing_unobservable_dofs_is_a_clear_error(machine):
    measured = strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))
    with pytest.raises(ForwardKinematicsError, match=r'the strokes do not determine'):
        forward(machine, measured, estimated_dofs=DOF_NAMES)
    est = forward(machine, measured, estimated_dofs=('x',))
    assert est.estimated_dofs == ('x',) and est.redundancy == 26


def test_to_dict_is_json(machine):
    measured = strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))
    measured[7] += 0.002
    d = forward(machine, measured).to_dict()
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back['fault']['cylinder'] == 8 and back['fault']['isolated'] is True
    assert len(back['residuals']) == 27 and len(back['covariance']) == 6


# --------------------------------------------------------------------------- CLI


def _pose_args(position, rotation):
    return [repr(float(v)) for v in position] + [repr(float(v))
                                                 for v in quaternion_from_matrix(rotation)]


def test_cli_forward_prints_the_library_result(machine):
    rng = np.random.default_rng(16)
    position, rotation = random_pose(machine, rng)
    measured = strokes(machine, position, rotation) + SIGMA * rng.standard_normal(27)
    code, out, err = run(['forward', '--strokes', *map(repr, measured.tolist()), '--prior-pose',
                          *_pose_args(position, rotation)])
    assert code == 0, err
    d = json.loads(out)
    est = forward(machine, measured, position, rotation)
    np.testing.assert_allclose(d['position'], est.position, atol=1e-15)
    np.testing.assert_allclose(d['quaternion'], est.quaternion, atol=1e-15)
    np.testing.assert_allclose(d['covariance'], est.covariance, rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(d['residuals'], est.residuals, atol=1e-15)
    assert d['estimated_dofs'] == ['x', 'pitch', 'yaw'] and d['fault'] is None
    assert d['iterations'] == est.iterations


def test_cli_forward_parses_negative_numbers_and_reports_faults(machine):
    position = machine.retracted_position() + [0.0, -1e-4, 0.0]
    measured = strokes(machine, position, np.eye(3)) - 2e-4     # strokes like -2e-4 m
    measured[5] += 0.003
    argv = ['forward', '--strokes', *map(repr, measured.tolist()), '--prior-pose',
            *_pose_args(position, np.eye(3)), '--sigma', '1e-4', '--alpha', '1e-4']
    code, out, err = run(argv)
    assert code == 0, err
    fault = json.loads(out)['fault']
    assert fault['cylinder'] == 6 and fault['bias_m'] == pytest.approx(0.003, abs=5e-4)
    assert run(argv + ['--strict'])[0] == 1
    measured[9] -= 0.004
    code, out, _ = run(['forward', '--strokes', *map(repr, measured.tolist()), '--strict'])
    assert code == 1 and json.loads(out)['fault']['isolated'] is False


@pytest.mark.parametrize('argv, message', [
    (['forward', '--strokes', '1', '2'], '--strokes: 2 values, expected 27'),
    (['forward', '--strokes'] + ['1.0'] * 26 + ['nan'], "'nan' is not finite"),
    (['forward', '--strokes'] + ['1.0'] * 26 + ['3.0'], 'strokes[26] (cylinder 27) = 3.0 m'),
    (['forward', '--strokes'] + ['1.0'] * 27 + ['--sigma', '-1'], 'sigma_m = -1.0'),
    (['forward', '--strokes'] + ['1.0'] * 27 + ['--invalid', '28'], '--invalid 28: expected'),
    (['forward', '--strokes'] + ['1.0'] * 27 + ['--prior-pose', '0', '0', '0', '0', '0', '0',
                                                '0'], 'prior_orientation'),
])
def test_cli_forward_bad_input_exits_2_with_one_line(argv, message):
    code, out, err = run(argv)
    assert code == 2 and out == ''
    assert len(err.strip().splitlines()) == 1 and 'shield-ik: error:' in err
    assert message in err


def test_cli_forward_batch_round_trip(machine, tmp_path):
    rng = np.random.default_rng(17)
    times = np.linspace(0.0, 50.0, 41)
    traj = paper_trajectory(times, machine.retracted_position())
    measured = strokes(machine, traj.positions, traj.rotations) \
        + SIGMA * rng.standard_normal((41, 27))
    measured[10, 4] += 0.002
    names = [f'stroke_{i + 1:02d}' for i in range(27)]
    path = tmp_path / 'strokes.csv'
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['t'] + names + ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'])
        for k in range(41):
            cells = [repr(float(v)) for v in measured[k]]
            if k == 20:
                cells[7] = ''                           # cylinder 8 invalid in this row
            w.writerow([repr(float(times[k]))] + cells
                       + _pose_args(traj.positions[k], traj.rotations[k]))
    out_path = tmp_path / 'out' / 'poses.csv'
    code, out, err = run(['forward-batch', str(path), '-o', str(out_path)])
    assert code == 0, err
    assert '1 of 41 rows inconsistent (1 isolated: cylinders 5)' in err
    with open(out_path) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 41 and rows[10]['fault_cylinder'] == '5' and rows[10]['isolated'] == '1'
    assert rows[0]['estimated_dofs'] == 'x pitch yaw' and rows[20]['redundancy'] == '23'
    xs = np.array([float(r['x']) for r in rows])
    np.testing.assert_allclose(xs, traj.positions[:, 0], atol=1e-4)
    assert run(['forward-batch', str(path), '--strict'])[0] == 1


def test_cli_forward_batch_bad_files_name_the_line(tmp_path):
    path = tmp_path / 'bad.csv'
    path.write_text('stroke_01,stroke_02\n1,2\n')
    code, _, err = run(['forward-batch', str(path)])
    assert code == 2 and 'is not [t,]stroke_01,stroke_02,...,stroke_27' in err
    names = ','.join(f'stroke_{i + 1:02d}' for i in range(27))
    path.write_text(names + '\n' + ','.join(['1.0'] * 27) + '\n' + ','.join(['1.0'] * 26 + ['x'])
                    + '\n')
    code, _, err = run(['forward-batch', str(path)])
    assert code == 2 and ":3: column stroke_27 = 'x' is not a number" in err
    rows = [names, ','.join(['1.0'] * 27), ','.join(['1.0'] * 26 + ['2.9'])]
    path.write_text('\n'.join(rows) + '\n')
    code, _, err = run(['forward-batch', str(path)])
    assert code == 2 and 'line 3' in err and 'cylinder 27' in err
