"""Chi-square statistics without scipy: tail probabilities, quantiles, the test thresholds."""

import functools
import math
import statistics

import numpy as np

from .settings import ForwardKinematicsError

__all__ = ['chi_square_survival', 'chi_square_quantile', 'fault_threshold']


def _gamma_lower_series(a, x):
    """Regularised lower incomplete gamma P(a, x) by its power series (x < a + 1)."""
    term = total = 1.0 / a
    ap = a
    for _ in range(10000):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * 1e-17:
            break
    return total * math.exp(a * math.log(x) - x - math.lgamma(a))


def _gamma_upper_fraction(a, x):
    """Regularised upper incomplete gamma Q(a, x) by its continued fraction (x >= a + 1)."""
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return math.exp(a * math.log(x) - x - math.lgamma(a)) * h


def _chi_square_tails(x, dof):
    """(P, Q): lower and upper tail probabilities of the chi-square distribution at x."""
    if not x > 0.0:
        return 0.0, 1.0
    a, half = 0.5 * dof, 0.5 * x
    if half < a + 1.0:
        p = _gamma_lower_series(a, half)
        return p, 1.0 - p
    q = _gamma_upper_fraction(a, half)
    return 1.0 - q, q


def chi_square_survival(x, dof):
    """P(X > x) for X chi-square with ``dof`` degrees of freedom (no scipy needed).

    The regularised upper incomplete gamma Q(dof / 2, x / 2): series or continued fraction
    (Numerical Recipes' gser / gcf), relative accuracy about 1e-14.

    Parameters
    ----------
    x : float
        The statistic (dimensionless); P = 1 for x <= 0.
    dof : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        The upper tail probability, in [0, 1].

    Raises
    ------
    ForwardKinematicsError
        For ``dof`` not an integer >= 1.
    """
    return _chi_square_tails(float(x), _check_dof(dof))[1]


def _check_dof(dof):
    if isinstance(dof, bool) or not isinstance(dof, (int, np.integer)) or dof < 1:
        raise ForwardKinematicsError(f'dof = {dof!r}: expected an integer >= 1')
    return int(dof)


@functools.lru_cache(maxsize=1024)
def _quantile(probability, dof):
    upper = probability > 0.5           # solve in the smaller tail, for relative accuracy
    target = 1.0 - probability if upper else probability
    # Wilson-Hilferty: (X / k)^(1/3) is nearly normal with mean 1 - 2 / (9k), var 2 / (9k).
    z = statistics.NormalDist().inv_cdf(probability)
    v = 2.0 / (9.0 * dof)
    x = dof * max(1.0 - v + z * math.sqrt(v), 0.05) ** 3
    log_norm = 0.5 * dof * math.log(2.0) + math.lgamma(0.5 * dof)
    # Newton on log(tail(x)) - log(target): d/dx log Q = -pdf / Q, d/dx log P = pdf / P.
    for _ in range(100):
        p, q = _chi_square_tails(x, dof)
        tail = q if upper else p
        pdf = math.exp((0.5 * dof - 1.0) * math.log(x) - 0.5 * x - log_norm)
        if tail <= 0.0 or pdf <= 0.0:
            break
        step = (math.log(tail) - math.log(target)) * tail / pdf
        step = step if upper else -step
        new = x + step
        if new <= 0.0:
            new = 0.5 * x
        done = abs(new - x) <= 1e-14 * x
        x = new
        if done:
            break
    return x


def chi_square_quantile(probability, dof):
    """x with P(X <= x) = ``probability`` for X chi-square with ``dof`` degrees of freedom.

    Wilson-Hilferty's normal approximation as the start, then Newton steps on the log of the
    smaller tail probability (the regularised incomplete gamma), to about 1e-13 relative.
    Cached: a node asks for the same few thresholds again and again.

    Parameters
    ----------
    probability : float
        P(X <= x), in (0, 1).
    dof : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        The quantile x (dimensionless), > 0.

    Raises
    ------
    ForwardKinematicsError
        For a probability outside (0, 1) or ``dof`` not an integer >= 1.
    """
    probability = float(probability)
    if not 0.0 < probability < 1.0:
        raise ForwardKinematicsError(f'probability = {probability!r}: expected a value in '
                                     '(0, 1)')
    return _quantile(probability, _check_dof(dof))


@functools.lru_cache(maxsize=4096)
def fault_threshold(detector, alpha, redundancy, used):
    """Threshold of the fault test at false-alarm probability ``alpha``.

    Cached: a stream asks for the same few again and again.

    Parameters
    ----------
    detector : {'chi2', 'max_normalised'}
        The test (:data:`~shield_ik_core.forward.DETECTORS`).
    alpha : float
        False-alarm probability, in (0, 1).
    redundancy : int
        Degrees of freedom of the test: used cylinders less estimated DOFs.
    used : int
        Cylinders in the fit.

    Returns
    -------
    float
        The chi-square quantile at 1 - alpha, or the bound on |w|; inf when the redundancy is
        below 1 (nothing can be tested).
    """
    if redundancy < 1:
        return math.inf
    if detector == 'chi2':
        return chi_square_quantile(1.0 - alpha, redundancy)
    # Bonferroni over the used cylinders, two-sided: |w| > z with P = alpha / used each.
    return math.sqrt(chi_square_quantile(1.0 - alpha / used, 1))
