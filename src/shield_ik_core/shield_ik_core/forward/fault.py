"""The fault test of a fit, and the one isolation decision of a message and of a window.

The test: chi-square of the weighted residuals with ``used - estimated DOFs`` degrees of
freedom, or Baarda's max normalised residual. On detection the cylinder with the largest
normalised residual is the suspect; it is isolated when the strokes without it are consistent
and those without the runner-up are not. How "without it" is computed is the caller's: a
Gauss-Newton refit of one message (:func:`check_message`), or the deletion identities on a
window's mean residual (:mod:`.window`).
"""

from typing import Callable, NamedTuple

import numpy as np

from .fit import fit_one, normalised
from .results import Fault
from .settings import ForwardKinematicsError
from .stats import fault_threshold

__all__ = ['fault_test', 'Removal', 'isolate', 'check_message']


def fault_test(problem, fit, used, select):
    """Fill the fit's fault test: redundancy, threshold, statistic (and w for max |w|).

    Parameters
    ----------
    problem : Problem
    fit : Fit
        Its ``redundancy``, ``threshold``, ``statistic`` and ``w`` are set.
    used : ndarray of bool, shape (n,), or None
        The fit's cylinders; None for all.
    select : ndarray of bool, shape (6,)
        The estimated DOFs.

    Returns
    -------
    Fit
        ``fit``; ``w`` None for the chi-square test (computed only when needed).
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
    if settings.detector == 'chi2':
        ru = r if used is None else r[used]
        fit.statistic = float(ru.dot(ru)) / settings.sigma_m ** 2
        return fit
    fit.w = w = normalised(fit.gram, select, fit.jc, r, used, settings.sigma_m)
    tested = np.abs(w[~np.isnan(w)])
    fit.statistic = float(tested.max()) if tested.size else 0.0
    return fit


class Removal(NamedTuple):
    """The test of the strokes without one cylinder: what :func:`isolate` decides on."""

    #: The test without the cylinder (consistent when ``statistic <= threshold``).
    statistic: float
    threshold: float
    #: The cylinder's bias: measured minus predicted from the others (m).
    bias_m: float
    #: ``pose()`` -> the Fit to report without the cylinder (may raise
    #: ForwardKinematicsError); called only for the isolated one.
    pose: Callable


def isolate(problem, fit, w, refit, messages=1):
    """Name the faulty cylinder of a detecting fit, or say why it cannot be named.

    Parameters
    ----------
    problem : Problem
    fit : Fit
        The fit whose test detected the fault (tested: redundancy, statistic, threshold).
    w : ndarray, shape (n,)
        Its normalised residuals (NaN where untested): the suspects' order.
    refit : callable
        ``refit(j)`` -> the :class:`Removal` of cylinder j (0-based), or None when the
        strokes without it cannot be fitted (no convergence, or a DOF only j sees). Called
        for the suspect, then for the runner-up only if the suspect's is consistent.
    messages : int
        Messages the test averaged (1: this message alone), for the reason and the Fault.

    Returns
    -------
    fit : Fit
        The fit to report: the isolated cylinder's refit, else ``fit``.
    fault : Fault
    """
    settings = problem.settings

    def not_isolated(reason):
        suffix = '' if messages == 1 else f' (mean of the last {messages} messages)'
        return fit, Fault(False, None, None, fit.statistic, fit.threshold, None,
                          reason + suffix, messages)

    if not settings.isolate:
        return not_isolated('inconsistent strokes (isolation off)')
    if fit.redundancy < 2:
        return not_isolated(f'inconsistent strokes; redundancy {fit.redundancy} is too low to '
                            'isolate a cylinder')
    a = np.where(np.isnan(w), -1.0, np.abs(w))
    first, second = np.argsort(-a, kind='stable')[:2].tolist()
    fails = f'inconsistent strokes; the refit without cylinder {first + 1} fails'
    best = refit(first)
    if best is None:
        return not_isolated(fails)
    if not best.statistic <= best.threshold:
        return not_isolated(f'inconsistent strokes, still inconsistent without cylinder '
                            f'{first + 1} (largest normalised residual {a[first]:.3g}): '
                            'more than one fault?')
    runner = refit(second)
    if runner is not None and runner.statistic <= runner.threshold:
        return not_isolated(f'inconsistent strokes; removing cylinder {first + 1} or '
                            f'{second + 1} each makes them consistent: not isolated')
    try:
        report = best.pose()
    except ForwardKinematicsError:
        return not_isolated(fails)
    m = problem.n if fit.used is None else int(np.count_nonzero(fit.used))
    over = '' if messages == 1 else f' over the last {messages} messages'
    reason = (f'cylinder {first + 1} faulty: reads {1000 * best.bias_m:+.3f} mm against the '
              f'other {m - 1}{over} (normalised residual {w[first]:+.3g})')
    return report, Fault(True, first + 1, best.bias_m, fit.statistic, fit.threshold,
                         float(w[first]), reason, messages)


def check_message(problem, meas, fit, prior_p, prior_r, select):
    """Test one message's fit; on detection isolate by Gauss-Newton refits without a suspect.

    Parameters
    ----------
    problem : Problem
    meas : ndarray, shape (n,)
        The message's strokes (m).
    fit : Fit
        Its fit on all valid cylinders (not yet tested).
    prior_p, prior_r : ndarray, shapes (3,) and (3, 3)
        The prior pose of the fit.
    select : ndarray of bool, shape (6,)
        The estimated DOFs.

    Returns
    -------
    fit : Fit
        The fit to report.
    fault : Fault or None
    steps : int
        Gauss-Newton steps of the fit and the refits.
    """
    settings = problem.settings
    fault_test(problem, fit, fit.used, select)
    if not fit.statistic > fit.threshold:
        return fit, None, fit.steps
    used = np.ones(problem.n, dtype=bool) if fit.used is None else fit.used
    spent = [fit.steps]

    def refit(j):
        keep = used.copy()
        keep[j] = False
        try:
            other = fit_one(problem, meas, keep, prior_p, prior_r, fit.coords, select,
                            settings.max_iterations)
        except ForwardKinematicsError:
            return None
        spent.append(other.steps)
        fault_test(problem, other, keep, select)
        return Removal(other.statistic, other.threshold, float(other.residuals[j]),
                       lambda: other)

    w = fit.w if fit.w is not None else normalised(fit.gram, select, fit.jc, fit.residuals,
                                                   used, settings.sigma_m)
    report, fault = isolate(problem, fit, w, refit)
    return report, fault, sum(spent)
