"""Forward kinematics against the MuJoCo virtual prototype (issue 9, item 6).

The prototype (:mod:`validation.virtual_prototype`) is driven along the steering manoeuvre
(advance with pitch and yaw weaving, 0.2 deg roll, 20 mm lateral drift). Its own slide
positions -- the simulator's strokes, nothing from the core -- go through
``shield_ik_core.forward_batch`` and ``ForwardEstimator``, and the estimate is compared with the
simulator's own shield pose (MuJoCo's body pose):

* exact slides: the observed DOFs (x, pitch, yaw) are recovered to the simulator's closure;
* slides plus noise (sigma 0.1 mm): the errors of the observed DOFs against their predicted
  standard deviations (the normalised errors should have unit spread), and how often the
  fault test raises a false alarm;
* a bias injected on one simulated sensor: it is isolated, and its size estimated;
* the DOFs the strokes do not observe (y, z, roll) come from the prior; with the guidance pose
  off by 10 mm and 0.1 deg as the prior, their error is the prior's, as stated.

Run from the repository root: ``PYTHONPATH=src/shield_ik_core .venv/bin/python -m
validation.forward_validation --out docs/forward_validation.md`` (the page linked from
docs/validation.md).
"""

import argparse
import dataclasses
import math

import numpy as np

from shield_ik_core import (default_machine, DOF_NAMES, forward_batch, ForwardEstimator,
                            ForwardSettings, rotation_exp, rotation_log, steering_manoeuvre)

SIGMA = 1e-4
BIAS_CYLINDER = 11          # 1-based
BIAS_M = 1e-3               # 10 sigma
PRIOR_LATERAL_M = 0.010
PRIOR_ROLL_DEG = 0.1


def simulate(machine, duration_s=10.0, dt=2e-3, start_s=5.0, record_every=10):
    """Run the prototype; returns (times, slide strokes (K, n), shield positions, rotations)."""
    from validation.virtual_prototype import ModelSettings, VirtualPrototype
    prototype = VirtualPrototype(machine, dataclasses.replace(ModelSettings(), timestep_s=dt))
    start = machine.retracted_position()

    def trajectory(times):
        return steering_manoeuvre(times, start)
    times, slides, _, _, closure = prototype.run(trajectory, duration_s, start_s, record_every)
    return times, slides, prototype.shield_positions, prototype.shield_rotations, closure


def pose_errors(positions, rotations, true_positions, true_rotations):
    """Estimate minus truth per DOF (K, 6): position (m), rotation vector e with
    R_estimate = Exp(e) R_true (rad)."""
    return np.concatenate([positions - true_positions,
                           rotation_log(rotations @ np.swapaxes(true_rotations, 1, 2))], axis=1)


def offset_priors(positions, rotations, rng):
    """The guidance pose off by 10 mm laterally (random direction) and 0.1 deg in roll."""
    count = len(positions)
    phi = rng.uniform(0, 2 * np.pi, count)
    offset = PRIOR_LATERAL_M * np.column_stack([np.zeros(count), np.cos(phi), np.sin(phi)])
    roll = math.radians(PRIOR_ROLL_DEG) * rng.choice([-1.0, 1.0], count)
    turn = rotation_exp(np.column_stack([roll, np.zeros(count), np.zeros(count)]))
    return positions + offset, turn @ rotations


def validate(machine, times, slides, positions, rotations, seed=1):
    """Every check on one simulated run; returns a dict of results."""
    rng = np.random.default_rng(seed)
    settings = ForwardSettings(sigma_m=SIGMA)
    n = machine.cylinder_count
    out = {'samples': len(times)}
    observed = np.array([d in ('x', 'pitch', 'yaw') for d in DOF_NAMES])
    # 1. Exact slides, exact prior: the observed DOFs to the simulator's precision.
    exact = forward_batch(machine, slides, positions, rotations, settings=settings)
    err = pose_errors(exact.positions, exact.rotations, positions, rotations)
    out['estimated_dofs'] = [d for d, e in zip(DOF_NAMES, exact.estimated[0]) if e]
    out['exact_max_position_m'] = float(np.max(np.abs(err[:, :3])))
    out['exact_max_angle_rad'] = float(np.max(np.abs(err[:, 3:])))
    out['exact_max_residual_m'] = float(np.nanmax(np.abs(exact.residuals)))
    # 2. Noisy slides. With an exact prior (stated as exact): the errors of the observed DOFs
    # against the sensor-noise covariance alone.
    noisy = slides + SIGMA * rng.standard_normal(slides.shape)
    sharp = dataclasses.replace(settings, prior_sigma_position_m=1e-9,
                                prior_sigma_angle_rad=1e-9)
    est = forward_batch(machine, noisy, positions, rotations, settings=sharp)
    err = pose_errors(est.positions, est.rotations, positions, rotations)
    sd = np.sqrt(np.diagonal(est.covariances, axis1=1, axis2=2))
    out['exact_prior_normalised_sd'] = dict(zip(
        np.array(DOF_NAMES)[observed].tolist(),
        np.std(err[:, observed] / sd[:, observed], axis=0).tolist()))
    out['exact_prior_false_alarms'] = int(est.detected.sum())
    # Priors off by 10 mm / 0.1 deg: errors against the predicted sigmas (which assume the
    # stated prior sd of 10 mm per axis, more than this prior's 7 mm rms per axis).
    prior_p, prior_r = offset_priors(positions, rotations, rng)
    est = forward_batch(machine, noisy, prior_p, prior_r, settings=settings)
    err = pose_errors(est.positions, est.rotations, positions, rotations)
    sd = np.sqrt(np.diagonal(est.covariances, axis1=1, axis2=2))
    out['noisy_rms'] = dict(zip(DOF_NAMES, np.sqrt(np.mean(err ** 2, axis=0)).tolist()))
    out['noisy_predicted_sd'] = dict(zip(DOF_NAMES, np.mean(sd, axis=0).tolist()))
    out['normalised_error_sd'] = dict(zip(np.array(DOF_NAMES)[observed].tolist(),
                                          np.std(err[:, observed] / sd[:, observed],
                                                 axis=0).tolist()))
    out['false_alarms'] = int(est.detected.sum())
    # The estimator, as a node would run it: previous estimate as the start, the (offset)
    # guidance pose as the prior.
    estimator = ForwardEstimator(machine, settings, positions[0], rotations[0])
    iterations = []
    stream_err = []
    for k in range(len(times)):
        r = estimator.update(noisy[k], prior_position=prior_p[k], prior_orientation=prior_r[k])
        iterations.append(r.iterations)
        stream_err.append(r.position[0] - positions[k, 0])
    out['stream_max_iterations'] = int(max(iterations))
    out['stream_median_iterations'] = float(np.median(iterations))
    out['stream_rms_x_m'] = float(np.sqrt(np.mean(np.square(stream_err))))
    # 3. A bias on one simulated sensor.
    biased = noisy.copy()
    biased[:, BIAS_CYLINDER - 1] += BIAS_M
    fault = forward_batch(machine, biased, prior_p, prior_r, settings=settings)
    right = fault.isolated & (fault.fault_cylinder == BIAS_CYLINDER)
    out['bias_detected'] = int(fault.detected.sum())
    out['bias_isolated_right'] = int(right.sum())
    out['bias_isolated_wrong'] = int((fault.isolated & ~right).sum())
    out['bias_estimate_mean_m'] = float(np.mean(fault.fault_bias_m[right])) if right.any() \
        else math.nan
    out['bias_estimate_sd_m'] = float(np.std(fault.fault_bias_m[right])) if right.any() \
        else math.nan
    # How far the bias moves the estimate (against the same noisy strokes without it): after
    # the refit on 26 cylinders, and without isolation (the fit on all 27).
    length = machine.derived['steering_length']

    def shift(result):
        d = pose_errors(result.positions, result.rotations, est.positions, est.rotations)
        return (float(np.median(np.abs(d[:, 0]))),
                float(length * np.median(np.max(np.abs(d[:, 4:]), axis=1))))
    out['bias_shift_refit'] = shift(fault)
    out['bias_shift_unisolated'] = shift(forward_batch(machine, biased, prior_p, prior_r,
                                                       settings=settings, isolate=False))
    out['n'] = n
    return out


def report(result, closure, duration, times, machine_length):
    lines = ['## Forward kinematics and stroke-sensor faults on the virtual prototype', '']
    lines.append(f'Produced by `python -m validation.forward_validation --duration {duration:g}`: '
                 f'the steering manoeuvre from t = {times[0]:g} s for {duration:g} s, '
                 f'{result["samples"]} recorded states (closure error {closure:.1e} m). The '
                 'simulator\'s own slide positions are the measured strokes; its shield body pose '
                 'is the truth. Estimated from the strokes: '
                 + ', '.join(result['estimated_dofs']) + '; the rest from the prior.')
    lines.append('')
    lines.append('| check | result |')
    lines.append('|---|---|')
    lines.append(f'| exact slides, exact prior: largest error of the pose | '
                 f'{result["exact_max_position_m"]:.1e} m, '
                 f'{result["exact_max_angle_rad"]:.1e} rad (largest residual '
                 f'{result["exact_max_residual_m"]:.1e} m) |')
    rms, sd = result['noisy_rms'], result['noisy_predicted_sd']
    lines.append('| noise 0.1 mm, prior off by 10 mm and 0.1 deg: rms error (predicted sd) | '
                 + ', '.join(f'{d} {1e6 * rms[d]:.1f} ({1e6 * sd[d]:.1f})'
                             + (' um' if d in 'xyz' else ' urad') for d in DOF_NAMES) + ' |')
    lines.append('| noise 0.1 mm, exact prior: spread of error / predicted sd, observed DOFs '
                 '(1 is right); false alarms | '
                 + ', '.join(f'{d} {v:.2f}' for d, v in
                             result['exact_prior_normalised_sd'].items())
                 + f'; {result["exact_prior_false_alarms"]} of {result["samples"]} |')
    lines.append('| prior off: spread of error / predicted sd (below 1: this prior is better '
                 'than the stated 10 mm per axis) | '
                 + ', '.join(f'{d} {v:.2f}' for d, v in result['normalised_error_sd'].items())
                 + ' |')
    lines.append(f'| same: false alarms at alpha = 1e-3 | {result["false_alarms"]} of '
                 f'{result["samples"]} |')
    lines.append(f'| ForwardEstimator on the stream (guidance prior, warm start): Gauss-Newton '
                 f'steps (median, most, refits included), rms error of x | '
                 f'{result["stream_median_iterations"]:g}, {result["stream_max_iterations"]}, '
                 f'{1e6 * result["stream_rms_x_m"]:.1f} um |')
    lines.append(f'| +{1000 * BIAS_M:g} mm (10 sigma) on cylinder {BIAS_CYLINDER}: detected, '
                 f'isolated as {BIAS_CYLINDER}, as another | {result["bias_detected"]}, '
                 f'{result["bias_isolated_right"]}, {result["bias_isolated_wrong"]} of '
                 f'{result["samples"]} |')
    lines.append(f'| same: estimated bias | {1000 * result["bias_estimate_mean_m"]:.3f} mm '
                 f'(sd {1000 * result["bias_estimate_sd_m"]:.3f} mm) |')
    (rx, ra), (ux, ua) = result['bias_shift_refit'], result['bias_shift_unisolated']
    lines.append(f'| same: median shift of the estimate by the bias (x; pitch, yaw x '
                 f'{machine_length:.2f} m): after the refit, without isolation | '
                 f'{1e6 * rx:.1f} um, {1e6 * ra:.1f} um; {1e6 * ux:.1f} um, {1e6 * ua:.1f} um |')
    lines.append('')
    lines.append('y, z and roll are the prior\'s (their rms error is the prior\'s offset: 10 mm '
                 'split between y and z, 0.1 deg); the lateral prior error also leaks into x '
                 'where the shield is off-centre, which the predicted sd includes. See '
                 '[forward_kinematics.md](forward_kinematics.md).')
    return '\n'.join(lines) + '\n'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=50.0, help='simulated seconds')
    parser.add_argument('--out', help='write the Markdown section here')
    args = parser.parse_args(argv)
    machine = default_machine()
    times, slides, positions, rotations, closure = simulate(machine, args.duration)
    result = validate(machine, times, slides, positions, rotations)
    text = report(result, closure, args.duration, times, machine.derived['steering_length'])
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(text)


if __name__ == '__main__':
    main()
