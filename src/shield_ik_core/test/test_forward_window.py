"""The fault test over a window of consecutive messages (ForwardSettings.window, issue 9).

A persistent sensor bias survives averaging while the noise does not: the mean residual of k
messages has noise sigma / sqrt(k), so a b-sigma bias is tested as b sqrt(k) sigma.
"""

import math

import numpy as np
import pytest

from shield_ik_core import (chi_square_quantile, default_machine, forward, forward_batch,
                            ForwardEstimator, ForwardKinematicsError, ForwardSettings,
                            matrix_from_euler_zyx, paper_trajectory, strokes)

SIGMA = 1e-4
# The paper run's peak stroke speed is about 0.05 m/s: 0.5 mm of advance per 100 Hz message.
STEP_M = 5e-4


@pytest.fixture(scope='module')
def machine():
    return default_machine()


def random_pose(machine, rng):
    position = machine.retracted_position() + [rng.uniform(0.2, 1.9),
                                               *rng.uniform(-0.03, 0.03, 2)]
    return position, matrix_from_euler_zyx(*rng.uniform(-0.01, 0.01, 3))


def windows(machine, rng, count, k, bias_sigma=0.0):
    """``count`` windows of ``k`` noisy messages, each window advancing STEP_M a message.

    Returns strokes (count, k, n), true positions (count, k, 3), rotations (count, 3, 3), the
    biased cylinder of each window (0-based) and its bias (m, random sign).
    """
    positions = np.empty((count, k, 3))
    rotations = np.empty((count, 3, 3))
    for i in range(count):
        p, rotations[i] = random_pose(machine, rng)
        positions[i] = p + np.outer(np.arange(k) * STEP_M, [1.0, 0.0, 0.0])
    exact = strokes(machine, positions, rotations[:, None])
    measured = exact + SIGMA * rng.standard_normal(exact.shape)
    cylinder = rng.integers(0, machine.cylinder_count, count)
    bias = bias_sigma * SIGMA * rng.choice([-1.0, 1.0], count)
    measured[np.arange(count), :, cylinder] += bias[:, None]
    return measured, positions, rotations, cylinder, bias


# --------------------------------------------------------------------------- settings
@pytest.mark.parametrize('value', [0, -1, 1.5, True, '4', None])
def test_window_must_be_an_integer_of_at_least_one(value):
    with pytest.raises(ForwardKinematicsError, match=r'window = .*: expected an integer >= 1'):
        ForwardSettings(window=value)


def test_window_defaults_to_one_and_takes_numpy_integers():
    assert ForwardSettings().window == 1
    k = ForwardSettings(window=np.int64(4)).window
    assert k == 4 and type(k) is int


def test_single_message_calls_refuse_a_window(machine):
    measured = strokes(machine, machine.retracted_position() + [1.0, 0, 0], np.eye(3))
    with pytest.raises(ForwardKinematicsError, match='window = 4: forward tests one message'):
        forward(machine, measured, window=4)
    with pytest.raises(ForwardKinematicsError, match='forward_batch tests each row alone'):
        forward_batch(machine, measured[None], window=4)
    with pytest.raises(ForwardKinematicsError, match='strokes hold windows of 2 messages'):
        forward_batch(machine, np.stack([measured, measured])[None], window=3)


# --------------------------------------------------------------------------- window 1
def test_window_one_is_the_single_message_estimate(machine):
    rng = np.random.default_rng(1)
    times = np.linspace(10.0, 20.0, 60)
    traj = paper_trajectory(times, machine.retracted_position())
    measured = strokes(machine, traj.positions, traj.rotations) \
        + SIGMA * rng.standard_normal((60, 27))
    measured[20:, 6] += 6 * SIGMA
    est = ForwardEstimator(machine, ForwardSettings(window=1))
    for k in range(60):
        start = est.pose
        result = est.update(measured[k], prior_position=traj.positions[k],
                            prior_orientation=traj.rotations[k])
        one = forward(machine, measured[k], traj.positions[k], traj.rotations[k],
                      initial_position=start[0], initial_orientation=start[1])
        assert result.window_messages == 1
        assert result.statistic == one.statistic and result.threshold == one.threshold
        assert np.array_equal(result.position, one.position)
        assert (result.fault is None) == (one.fault is None)
        if one.fault is not None:
            assert result.fault == one.fault and result.fault.window_messages == 1


# --------------------------------------------------------------------------- the test itself
@pytest.mark.parametrize('detector', ['chi2', 'max_normalised'])
def test_windowed_statistic_and_threshold_from_the_mean_residual(machine, detector):
    # alpha so small that nothing is detected: every result's residuals are its fit on all 27.
    rng = np.random.default_rng(2)
    alpha = 1e-12
    position, rotation = random_pose(machine, rng)
    est = ForwardEstimator(machine, ForwardSettings(window=4, alpha=alpha, detector=detector),
                           position, rotation)
    history = []
    for k in range(7):
        p = position + [k * STEP_M, 0.0, 0.0]
        measured = strokes(machine, p, rotation) + SIGMA * rng.standard_normal(27)
        result = est.update(measured, prior_position=p, prior_orientation=rotation)
        history.append(result)
        j = min(k + 1, 4)
        assert result.fault is None and result.window_messages == j
        mean = np.mean([r.residuals for r in history[-j:]], axis=0)
        if detector == 'chi2':
            # The sum over 24 degrees of freedom at sigma^2 / j; the threshold does not move.
            assert result.threshold == chi_square_quantile(1 - alpha, 24)
            assert result.statistic == pytest.approx(j * mean @ mean / SIGMA ** 2, rel=1e-12)
        else:
            # |w_i| = sqrt(j) |mean_i| / (sigma sqrt(1 - h_ii)), h_ii from this message's w.
            root_share = result.residuals / (SIGMA * result.normalised_residuals)
            w = math.sqrt(j) * mean / (SIGMA * root_share)
            assert result.threshold == math.sqrt(chi_square_quantile(1 - alpha / 27, 1))
            assert result.statistic == pytest.approx(np.max(np.abs(w)), rel=1e-9)


@pytest.mark.parametrize('detector, low', [('chi2', 0.75), ('max_normalised', 0.6)])
def test_windowed_false_alarm_rate_is_alpha(machine, detector, low):
    rng = np.random.default_rng(3)
    alpha, k = 0.05, 4                   # a large alpha so that 3000 windows measure it
    measured, positions, rotations, _, _ = windows(machine, rng, 3000, k)
    batch = forward_batch(machine, measured, positions, rotations[:, None], alpha=alpha,
                          detector=detector)
    assert batch.window == k and batch.converged.all()
    # Binomial sd 8 % of alpha; the max-w test with Bonferroni is slightly conservative.
    assert low * alpha < batch.detected.mean() < 1.25 * alpha
    if detector == 'chi2':
        # sigma^2 / k is the right scale: the statistic is chi-square with 24 dof (mean 24,
        # variance 48), where a missing or doubled 1 / k would give 6 or 96.
        assert np.mean(batch.detection_statistic) == pytest.approx(24.0, rel=0.02)
        assert np.var(batch.detection_statistic) == pytest.approx(48.0, rel=0.1)


def test_windowed_false_alarm_rate_of_a_moving_stream_is_alpha(machine):
    # Overlapping windows along the paper's run: the per-message rate is still alpha.
    rng = np.random.default_rng(4)
    alpha = 0.05
    times = np.linspace(0.0, 50.0, 1500)
    traj = paper_trajectory(times, machine.retracted_position())
    measured = strokes(machine, traj.positions, traj.rotations) \
        + SIGMA * rng.standard_normal((1500, 27))
    est = ForwardEstimator(machine, ForwardSettings(window=4, alpha=alpha))
    alarms = [est.update(measured[k], prior_position=traj.positions[k],
                         prior_orientation=traj.rotations[k]).fault is not None
              for k in range(1500)]
    assert est.last.window_messages == 4
    assert 0.5 * alpha < np.mean(alarms) < 2.0 * alpha


@pytest.mark.parametrize('detector', ['chi2', 'max_normalised'])
def test_five_sigma_bias_is_detected_far_more_often_with_window_4_than_1(machine, detector):
    rng = np.random.default_rng(5)
    measured, positions, rotations, cylinder, bias = windows(machine, rng, 1000, 4,
                                                             bias_sigma=5.0)
    w4 = forward_batch(machine, measured, positions, rotations[:, None], detector=detector)
    w1 = forward_batch(machine, measured[:, -1], positions[:, -1], rotations,
                       detector=detector)
    right = w4.isolated & (w4.fault_cylinder == cylinder + 1)
    # Theory: 5 sigma x 0.943 alone is 31 % (chi2) / 72 % (w); times sqrt(4), >= 99.8 %.
    assert w1.detected.mean() < (0.45 if detector == 'chi2' else 0.85)
    assert w4.detected.mean() > 0.98 and right.mean() > 0.97
    # The window's bias estimate: the bias with noise sigma / (sqrt(4) sqrt(1 - h)).
    error = w4.fault_bias_m[right] - bias[right]
    assert np.sqrt(np.mean(error ** 2)) == pytest.approx(SIGMA / (2 * 0.943), rel=0.1)


def test_bias_enters_the_window_one_message_at_a_time(machine):
    # Noise-free strokes and a bias from message 4 on: after j biased messages of a window of
    # 4 the mean residual is j / 4 of the bias's, and the statistic (j / 4)^2 x 4 = j^2 / 4
    # times the single-message one: full weight k messages after the onset.
    position = machine.retracted_position() + [1.0, 0.01, 0.0]
    exact = strokes(machine, position, np.eye(3))
    biased = exact.copy()
    biased[8] += 3 * SIGMA
    single = forward(machine, biased, position, alpha=1e-12).statistic
    est = ForwardEstimator(machine, ForwardSettings(window=4, alpha=1e-12), position)
    seen = [est.update(exact if k < 4 else biased, prior_position=position).statistic
            for k in range(10)]
    assert max(seen[:4]) < 1e-12
    np.testing.assert_allclose(seen[4:8], [single * j * j / 4 for j in (1, 2, 3, 4)],
                               rtol=1e-6)
    np.testing.assert_allclose(seen[8:], single * 4, rtol=1e-6)


def test_window_isolation_equals_the_mean_of_refits_without_the_cylinder(machine):
    rng = np.random.default_rng(6)
    position, rotation = random_pose(machine, rng)
    est = ForwardEstimator(machine, ForwardSettings(window=3), position, rotation)
    valid = np.ones(27, dtype=bool)
    valid[13] = False
    refit_residuals, deleted = [], []
    for k in range(3):
        p = position + [k * STEP_M, 0.0, 0.0]
        measured = strokes(machine, p, rotation) + SIGMA * rng.standard_normal(27)
        measured[13] += 4 * SIGMA
        result = est.update(measured, prior_position=p, prior_orientation=rotation)
        refit = forward(machine, measured, p, rotation, valid=valid, alpha=1e-12)
        refit_residuals.append(refit.residuals[valid])
        deleted.append(measured[13] - strokes(machine, refit.position, refit.rotation)[13])
    fault = result.fault
    assert fault.isolated and fault.cylinder == 14 and fault.window_messages == 3
    assert 'cylinder 14 faulty' in fault.reason and 'over the last 3 messages' in fault.reason
    # Linear deletion identities on the mean = the mean of the nonlinear refits.
    assert fault.bias_m == pytest.approx(np.mean(deleted), abs=1e-9)
    mean = np.mean(refit_residuals, axis=0)
    assert result.statistic == pytest.approx(3 * mean @ mean / SIGMA ** 2, rel=1e-6)
    assert result.redundancy == 23 and result.threshold == chi_square_quantile(1 - 1e-3, 23)
    # The reported pose is this message's refit without cylinder 14.
    np.testing.assert_allclose(result.position, refit.position, atol=1e-12)
    assert not result.used[13] and result.used.sum() == 26
    assert fault.to_dict()['window_messages'] == 3


@pytest.mark.parametrize('detector', ['chi2', 'max_normalised'])
def test_windowed_estimator_matches_the_windowed_batch(machine, detector):
    rng = np.random.default_rng(7)
    measured, positions, rotations, _, _ = windows(machine, rng, 40, 4, bias_sigma=4.0)
    measured[:5, :, 20] -= 12 * SIGMA                # two faults in a few windows
    batch = forward_batch(machine, measured, positions, rotations[:, None], detector=detector)
    settings = ForwardSettings(window=4, detector=detector)
    for i in range(40):
        est = ForwardEstimator(machine, settings, positions[i, 0], rotations[i])
        for j in range(4):
            result = est.update(measured[i, j], prior_position=positions[i, j],
                                prior_orientation=rotations[i])
        fault = result.fault
        assert batch.detected[i] == (fault is not None)
        assert batch.isolated[i] == (fault is not None and fault.isolated)
        assert batch.fault_cylinder[i] == ((fault.cylinder or 0) if fault else 0)
        if fault is not None and fault.isolated:
            assert batch.fault_bias_m[i] == pytest.approx(fault.bias_m, abs=1e-12)
        assert batch.statistic[i] == pytest.approx(result.statistic, rel=1e-8)
        assert batch.redundancy[i] == result.redundancy
        np.testing.assert_allclose(batch.positions[i], result.position, atol=1e-12)
        assert np.array_equal(batch.used[i], result.used)
    assert batch.isolated.any() and (batch.detected & ~batch.isolated).any()


# --------------------------------------------------------------------------- restarts
def test_window_restarts_when_the_valid_cylinders_change(machine):
    rng = np.random.default_rng(8)
    position, rotation = random_pose(machine, rng)
    est = ForwardEstimator(machine, ForwardSettings(window=4), position, rotation)

    def message(k):
        p = position + [k * STEP_M, 0.0, 0.0]
        measured = strokes(machine, p, rotation) + SIGMA * rng.standard_normal(27)
        measured[2] += 5 * SIGMA
        return p, measured

    counts = [est.update(message(k)[1], prior_position=message(k)[0],
                         prior_orientation=rotation).window_messages for k in range(6)]
    assert counts == [1, 2, 3, 4, 4, 4]
    valid = np.ones(27, dtype=bool)
    valid[20] = False
    p, measured = message(6)
    start = est.pose
    result = est.update(measured, valid=valid, prior_position=p, prior_orientation=rotation)
    assert result.window_messages == 1
    # A restarted window tests its one message alone, exactly as forward does.
    one = forward(machine, measured, p, rotation, valid=valid, initial_position=start[0],
                  initial_orientation=start[1])
    assert result.statistic == one.statistic and result.fault == one.fault
    p, measured = message(7)
    assert est.update(measured, valid=valid, prior_position=p,
                      prior_orientation=rotation).window_messages == 2
    # Back to all cylinders: another restart.
    assert est.update(measured, prior_position=p, prior_orientation=rotation) \
        .window_messages == 1
    est.reset(p, rotation)
    assert est.update(measured, prior_position=p, prior_orientation=rotation) \
        .window_messages == 1


def test_window_drops_messages_fitted_more_than_5_cm_away(machine):
    position = machine.retracted_position() + [0.5, 0.0, 0.0]
    est = ForwardEstimator(machine, ForwardSettings(window=10), position)
    counts = []
    for k in range(8):                  # 2 cm a message: at most 0, 2, 4 cm within 5 cm
        p = position + [0.02 * k, 0.0, 0.0]
        counts.append(est.update(strokes(machine, p, np.eye(3)), prior_position=p)
                      .window_messages)
    assert counts == [1, 2, 3, 3, 3, 3, 3, 3]
    p = p + [0.1, 0.0, 0.0]            # a jump: a new window
    assert est.update(strokes(machine, p, np.eye(3)), prior_position=p).window_messages == 1


def test_an_error_leaves_the_window_as_it_was(machine):
    position = machine.retracted_position() + [0.5, 0.0, 0.0]
    est = ForwardEstimator(machine, ForwardSettings(window=4), position)
    measured = strokes(machine, position, np.eye(3))
    est.update(measured, prior_position=position)
    bad = measured.copy()
    bad[0] = np.nan
    with pytest.raises(ForwardKinematicsError, match='cylinder 1'):
        est.update(bad, prior_position=position)
    assert est.update(measured, prior_position=position).window_messages == 2


# --------------------------------------------------------------------------- batch input
def test_windowed_batch_inputs_and_their_errors(machine):
    rng = np.random.default_rng(9)
    measured, positions, rotations, _, _ = windows(machine, rng, 6, 3)
    valid = np.ones((6, 27), dtype=bool)
    valid[2, 5] = False
    measured[2, :, 5] = np.nan
    per_window = forward_batch(machine, measured, positions[:, -1], rotations, valid=valid)
    per_message = forward_batch(machine, measured, positions, rotations[:, None], valid=valid)
    assert per_window.converged.all() and per_message.converged.all()
    assert not per_message.used[2, 5] and np.isnan(per_message.residuals[2, 5])
    assert per_message.redundancy[2] == 23 and per_message.redundancy[0] == 24
    # Windows of one message are the single-message batch.
    one = forward_batch(machine, measured[:, -1:], positions[:, -1:], rotations[:, None],
                        valid=valid)
    flat = forward_batch(machine, measured[:, -1], positions[:, -1], rotations, valid=valid)
    assert np.array_equal(one.statistic, flat.statistic) and one.window == 1
    with pytest.raises(ForwardKinematicsError, match='does not match 6 x 3 samples'):
        forward_batch(machine, measured, positions[:, :2], rotations[:, None], valid=valid)
    measured[4, 1, 7] = 3.0
    where = r'strokes\[4, 1, 7\] \(sample 4, message 1, cylinder 8\) = 3\.0'
    with pytest.raises(ForwardKinematicsError, match=where):
        forward_batch(machine, measured, positions, rotations[:, None], valid=valid)
    measured[4, 1, 7] = 1.0
    valid[3, :25] = False
    with pytest.raises(ForwardKinematicsError, match='2 valid cylinders in sample 3, message 0'):
        forward_batch(machine, measured, positions, rotations[:, None], valid=valid)
