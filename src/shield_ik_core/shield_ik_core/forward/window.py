"""The fault test over a window of messages: the mean residual of the last k messages.

For a bias that persists while the noise does not: the mean's noise is sigma / sqrt(k).
"""

import collections
import math

import numpy as np

from .fault import check_message, isolate, Removal
from .fit import fit_one, MIN_REDUNDANCY_SHARE, normalised
from .problem import REDECIDE_M
from .results import make_result
from .stats import fault_threshold

__all__ = ['WINDOW_SPAN_M', 'pose_distance', 'Window', 'estimate_windowed']

# A fault-test window drops messages fitted this far from the newest (m, or rad x length).
# Over 5 cm the residual projector I - H of the paper's machine changes by about 2e-5 (2-norm),
# so the window's mean residual keeps the covariance sigma^2 / k (I - H) to that order.
WINDOW_SPAN_M = REDECIDE_M


def pose_distance(p0, r0, p1, r1, length):
    """How far two poses are apart: max(|dP|, steering length x rotation angle).

    Parameters
    ----------
    p0, r0, p1, r1 : ndarray, shapes (3,) and (3, 3)
        The two poses' positions (m) and rotations.
    length : float
        The machine's steering length (m).

    Returns
    -------
    float
        The distance (m).
    """
    # Angle between the rotations from the trace: cos = (trace(R0^T R1) - 1) / 2.
    cos = 0.5 * (float(r0.ravel().dot(r1.ravel())) - 1.0)
    angle = math.acos(max(-1.0, min(1.0, cos)))
    return max(math.dist(p0.tolist(), p1.tolist()), length * angle)


class Window:
    """Residual vectors of the last messages fitted on the same cylinders and DOFs.

    The sum is kept running (two array operations a message, whatever the length).
    """

    __slots__ = ('length', 'entries', 'total', 'key')

    def __init__(self, length):
        self.length = length
        self.entries = collections.deque()
        self.total = None
        self.key = None

    def add(self, key, residuals, position, rotation, length_m):
        """Add one message's residuals (n,); returns (messages in the window, their sum).

        Restarts on a new ``key`` (valid cylinders and estimated DOFs); keeps at most
        ``length`` messages, none fitted more than ``WINDOW_SPAN_M`` from this one.
        """
        entries = self.entries
        if key != self.key:
            entries.clear()
            self.key = key
        elif entries:
            if len(entries) >= self.length:
                self.total = self.total - entries.popleft()[0]
            while entries and pose_distance(entries[0][1], entries[0][2], position, rotation,
                                            length_m) > WINDOW_SPAN_M:
                self.total = self.total - entries.popleft()[0]
        entries.append((residuals, position, rotation))
        if len(entries) == 1:
            self.total = residuals
        else:
            self.total = self.total + residuals
        return len(entries), self.total


def estimate_windowed(problem, window, key, meas, valid, prior_p, prior_r, coords, select,
                      singular):
    """One message of :class:`ForwardEstimator` with a fault-test window.

    This message's fit on all valid cylinders joins the window; the test and the isolation
    run on the window's mean residual vector, whose noise is N(0, sigma^2 / j (I - H)) for j
    messages with independent noise and the same residual projector I - H: the same test at
    sigma / sqrt(j), the same thresholds. With j = 1 (a new or restarted window) this is
    exactly the single-message estimate.

    Parameters
    ----------
    problem : Problem
    window : Window
    key : bytes
        The valid cylinders and estimated DOFs (the window restarts when it changes).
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
    fit = fit_one(problem, meas, used, prior_p, prior_r, coords, select,
                  settings.max_iterations)
    count, total = window.add(key, fit.residuals, fit.position, fit.rotation, problem.length)
    if count == 1:
        fit, fault, steps = check_message(problem, meas, fit, prior_p, prior_r, select)
        return make_result(problem, fit, fault, steps, valid, used, select, singular)
    sigma = settings.sigma_m / math.sqrt(count)
    m = problem.n if used is None else int(np.count_nonzero(used))
    fit.redundancy = m - int(np.count_nonzero(select))
    fit.threshold = fault_threshold(settings.detector, settings.alpha, fit.redundancy, m)
    w = mean = None
    if fit.redundancy < 1:
        fit.statistic = 0.0
    elif settings.detector == 'chi2':
        # count |mean|^2 / sigma_m^2 = |sum|^2 / (count sigma_m^2).
        ru = total if used is None else total[used]
        fit.statistic = float(ru.dot(ru)) / (count * settings.sigma_m ** 2)
    else:
        mean = total / count
        w = normalised(fit.gram, select, fit.jc, mean, used, sigma)
        tested = np.abs(w[~np.isnan(w)])
        fit.statistic = float(tested.max()) if tested.size else 0.0
    steps, fault = fit.steps, None
    if fit.statistic > fit.threshold:
        mean = total / count if mean is None else mean
        fit, fault, more = _isolate_window(problem, meas, fit, mean, count, sigma, w, prior_p,
                                           prior_r, select)
        steps += more
    return make_result(problem, fit, fault, steps, valid, used, select, singular, count)


def _isolate_window(problem, meas, fit, mean, count, sigma, w, prior_p, prior_r, select):
    """:func:`.fault.isolate` on a window's mean residual ``mean`` (n,), noise ``sigma`` (m).

    By the deletion identities of linear least squares: with the residual projector
    P = I - H of the used cylinders, removing cylinder j turns residuals r into
    r - P e_j r_j / P_jj and P into P - P e_j e_j^T P / P_jj, and j's deleted residual
    (measured minus predicted from the others) is r_j / P_jj. On the window's mean these are
    the mean of the j-less refits of its messages, to first order (one P for all, see
    WINDOW_SPAN_M), without a Gauss-Newton fit; only the reported pose is refitted (this
    message without the isolated cylinder). Returns (fit to report, Fault, steps).
    """
    settings = problem.settings
    used = np.ones(problem.n, dtype=bool) if fit.used is None else fit.used
    js = fit.jc[select]
    proj = -js.T.dot(np.linalg.inv(fit.gram[np.ix_(select, select)]).dot(js))
    proj[np.diag_indices_from(proj)] += 1.0
    share = np.diagonal(proj)
    if w is None:
        with np.errstate(invalid='ignore', divide='ignore'):
            w = mean / (sigma * np.sqrt(share))
        w[~used | ~(share > MIN_REDUNDANCY_SHARE)] = np.nan
    redundancy = fit.redundancy - 1
    limit = fault_threshold(settings.detector, settings.alpha, redundancy,
                            int(np.count_nonzero(used)) - 1)
    spent = [0]

    def refit(j):
        pjj = float(share[j])
        if np.isnan(w[j]) or not pjj > MIN_REDUNDANCY_SHARE:
            return None                     # untested: the only cylinder that sees a DOF
        col = proj[:, j]
        keep = used.copy()
        keep[j] = False
        rest = mean - col * (mean[j] / pjj)
        if settings.detector == 'chi2':
            ru = rest[keep]
            value = float(ru.dot(ru)) / sigma ** 2
        else:
            share2 = share - col * col / pjj
            ok = keep & (share2 > MIN_REDUNDANCY_SHARE)
            value = float(np.max(np.abs(rest[ok]) / (sigma * np.sqrt(share2[ok])))) \
                if ok.any() else 0.0

        def pose():
            other = fit_one(problem, meas, keep, prior_p, prior_r, fit.coords, select,
                            settings.max_iterations)
            spent.append(other.steps)
            other.redundancy, other.statistic, other.threshold = redundancy, value, limit
            other.w = None
            return other
        return Removal(value, limit, float(mean[j]) / pjj, pose)

    fit, fault = isolate(problem, fit, w, refit, count)
    return fit, fault, sum(spent)
