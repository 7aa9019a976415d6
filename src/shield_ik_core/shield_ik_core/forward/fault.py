"""The fault test of a fit, and the isolation of a faulty cylinder by refits without it."""

import numpy as np

from .fit import fit_one, normalised
from .results import Fault, make_result
from .settings import ForwardKinematicsError
from .stats import fault_threshold

__all__ = ['fault_test', 'isolate', 'estimate_one']


def fault_test(problem, fit, used, select, need_w=False):
    """Fill the fit's fault test: redundancy, threshold, statistic (and w when needed).

    Parameters
    ----------
    problem : Problem
    fit : Fit
        Its ``redundancy``, ``threshold``, ``statistic`` and ``w`` are set.
    used : ndarray of bool, shape (n,), or None
        The fit's cylinders; None for all.
    select : ndarray of bool, shape (6,)
        The estimated DOFs.
    need_w : bool
        Compute the normalised residuals ``w`` for the chi-square test too.

    Returns
    -------
    Fit
        ``fit``.
    """
    settings = problem.settings
    r = fit.residuals
    m = problem.n if used is None else int(np.count_nonzero(used))
    fit.redundancy = redundancy = m - int(np.count_nonzero(select))
    fit.threshold = fault_threshold(settings.detector, settings.alpha, redundancy, m)
    fit.w = None
    if redundancy < 1:
        fit.statistic = 0.0
        return fit
    if settings.detector == 'chi2' and not need_w:
        ru = r if used is None else r[used]
        fit.statistic = float(ru.dot(ru)) / settings.sigma_m ** 2
        return fit
    fit.w = w = normalised(fit.gram, select, fit.jc, r, used, settings.sigma_m)
    if settings.detector == 'chi2':
        ru = r if used is None else r[used]
        fit.statistic = float(ru.dot(ru)) / settings.sigma_m ** 2
    else:
        tested = np.abs(w[~np.isnan(w)])
        fit.statistic = float(tested.max()) if tested.size else 0.0
    return fit


def isolate(problem, meas, fit, prior_p, prior_r, select):
    """Name the faulty cylinder, or report the fault as not isolated.

    Parameters
    ----------
    problem : Problem
    meas : ndarray, shape (n,)
        The message's strokes (m).
    fit : Fit
        The fit whose test detected the fault.
    prior_p, prior_r : ndarray, shapes (3,) and (3, 3)
        The prior pose of the fit.
    select : ndarray of bool, shape (6,)
        The estimated DOFs.

    Returns
    -------
    fit : Fit
        The fit to report.
    fault : Fault
    steps : int
        Gauss-Newton steps of the refits.
    """
    settings = problem.settings
    statistic, threshold = fit.statistic, fit.threshold
    steps = 0

    def not_isolated(reason):
        return fit, Fault(False, None, None, statistic, threshold, None, reason), steps

    if not settings.isolate:
        return not_isolated('inconsistent strokes (isolation off)')
    if fit.redundancy < 2:
        return not_isolated(f'inconsistent strokes; redundancy {fit.redundancy} is too low to '
                            'isolate a cylinder')
    used = np.ones(problem.n, dtype=bool) if fit.used is None else fit.used
    w = fit.w if fit.w is not None else normalised(fit.gram, select, fit.jc, fit.residuals,
                                                   used, settings.sigma_m)
    a = np.where(np.isnan(w), -1.0, np.abs(w))
    first, second = np.argsort(-a, kind='stable')[:2].tolist()
    refits = []
    for suspect in (first, second):
        keep = used.copy()
        keep[suspect] = False
        try:
            refit = fit_one(problem, meas, keep, prior_p, prior_r, fit.coords, select,
                            settings.max_iterations)
        except ForwardKinematicsError:      # no convergence, or a DOF lost with the cylinder
            refits.append(None)
            if suspect == first:
                return not_isolated(f'inconsistent strokes; the refit without cylinder '
                                    f'{first + 1} fails')
            continue
        steps += refit.steps
        refits.append(fault_test(problem, refit, keep, select))
        if suspect == first and not refit.statistic <= refit.threshold:
            return not_isolated(f'inconsistent strokes, still inconsistent without cylinder '
                                f'{first + 1} (largest normalised residual {a[first]:.3g}): '
                                'more than one fault?')
    best, runner = refits
    if runner is not None and runner.statistic <= runner.threshold:
        return not_isolated(f'inconsistent strokes; removing cylinder {first + 1} or '
                            f'{second + 1} each makes them consistent: not isolated')
    bias = float(best.residuals[first])
    reason = (f'cylinder {first + 1} faulty: reads {1000 * bias:+.3f} mm against the other '
              f'{int(np.count_nonzero(best.used))} (normalised residual {w[first]:+.3g})')
    return best, Fault(True, first + 1, bias, statistic, threshold, float(w[first]),
                       reason), steps


def estimate_one(problem, meas, valid, prior_p, prior_r, coords, select, singular):
    """One message's fit, fault test and isolation.

    Parameters
    ----------
    problem : Problem
    meas : ndarray, shape (n,)
        The message's strokes (m).
    valid : ndarray of bool, shape (n,)
    prior_p, prior_r : ndarray, shapes (3,) and (3, 3)
        The prior pose.
    coords : list of 6 float
        Start coordinates relative to the prior.
    select : ndarray of bool, shape (6,)
        The estimated DOFs.
    singular : ndarray
        Scaled singular values of the DOF decision.

    Returns
    -------
    ForwardResult
    """
    settings = problem.settings
    used = None if (valid is problem.all_valid or valid.all()) else valid
    fit = fault_test(problem, fit_one(problem, meas, used, prior_p, prior_r, coords, select,
                                      settings.max_iterations), used, select)
    steps = fit.steps
    fault = None
    if fit.statistic > fit.threshold:
        fit, fault, more = isolate(problem, meas, fit, prior_p, prior_r, select)
        steps += more
    return make_result(problem, fit, fault, steps, valid, used, select, singular)
