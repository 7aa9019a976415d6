"""Weighted Gauss-Newton on SO(3) over the selected DOFs, and the fit's linear algebra.

Coordinates ``[p; theta]`` relative to the prior: ``P = P_prior + p``, ``R = Exp(theta)
R_prior``. The strokes and their Jacobian come from :func:`~shield_ik_core.solve` (Eq. 8 and
the rows of Eq. 19, 22).
"""

import functools
import math

import numpy as np

from ..kinematics import solve
from ..motion import rotation_exp
from ..rotations import skew
from .settings import DOF_NAMES, ForwardKinematicsError

__all__ = ['FINAL_STEP_M', 'MIN_REDUNDANCY_SHARE', 'left_jacobian', 'left_jacobian_batch',
           'Fit', 'fit_one', 'selection', 'normalised', 'pose_covariance']

# The iteration stops after a step below this (m, rotations times the steering length); the
# residuals are then updated to first order. What that leaves is the quadratic remainder,
# about step^2 / length < 1e-16 m, and the linear convergence of Gauss-Newton with noisy
# residuals (rate about 1e-5 here) times the step, < 1e-13 m: below the 1e-12 m promised.
FINAL_STEP_M = 1e-8
# Cylinders whose residual the fit forces to zero (leverage h_ii ~ 1) are not tested.
MIN_REDUNDANCY_SHARE = 1e-9


def left_jacobian(x, y, z):
    """SO(3) left Jacobian J_l(theta): Exp(theta + d) = Exp(J_l d) Exp(theta).

    In Python floats: the fit calls it once a Gauss-Newton step.

    Parameters
    ----------
    x, y, z : float
        The rotation vector theta (rad).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    a2 = x * x + y * y + z * z
    if a2 < 1e-8:
        b, c = 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    else:
        a = math.sqrt(a2)
        b, c = (1.0 - math.cos(a)) / a2, (a - math.sin(a)) / (a2 * a)
    # I + b [t]x + c [t]x^2, with [t]x^2 = t t^T - |t|^2 I.
    return np.array([[1.0 + c * (x * x - a2), c * x * y - b * z, c * x * z + b * y],
                     [c * x * y + b * z, 1.0 + c * (y * y - a2), c * y * z - b * x],
                     [c * x * z - b * y, c * y * z + b * x, 1.0 + c * (z * z - a2)]])


def left_jacobian_batch(theta):
    """:func:`left_jacobian` of N rotation vectors.

    Parameters
    ----------
    theta : ndarray, shape (N, 3)
        Rotation vectors (rad).

    Returns
    -------
    ndarray, shape (N, 3, 3)
    """
    a2 = np.sum(theta * theta, axis=1)[:, None, None]
    small = a2 < 1e-8
    a = np.sqrt(np.where(small, 1.0, a2))
    b = np.where(small, 0.5 - a2 / 24.0, (1.0 - np.cos(a)) / np.where(small, 1.0, a2))
    c = np.where(small, 1.0 / 6.0 - a2 / 120.0, (a - np.sin(a)) / (a * a * a))
    k = skew(theta)
    return np.eye(3) + b * k + c * (k @ k)


class Fit:
    """One converged fit: pose, its coordinates relative to the prior, residuals, test.

    ``gram`` is J^T W J in the coordinates (6, 6) and ``jc`` the coordinate Jacobian
    transposed (6, n); ``used`` the mask of the fit's cylinders, None for all. The test's
    fields (``redundancy``, ``statistic``, ``threshold``, ``w``) are filled by
    :func:`.fault.fault_test` or the window.
    """

    __slots__ = ('position', 'rotation', 'coords', 'residuals', 'gram', 'jc', 'used', 'steps',
                 'redundancy', 'statistic', 'threshold', 'w')


def fit_one(problem, meas, used, prior_p, prior_r, coords, select, max_iterations):
    """Gauss-Newton over the selected coordinates; the others stay at the prior's.

    The pose is ``P = P_prior + p``, ``R = Exp(theta) R_prior`` with coordinates
    ``[p; theta]``. The rotation rows of the Jacobian are those of Eq. 19, 22 times the left
    Jacobian of SO(3), so that the coordinates not estimated stay exactly at the prior's
    whatever the path.

    Parameters
    ----------
    problem : Problem
    meas : ndarray, shape (n,)
        Measured strokes (m), 0 where invalid.
    used : ndarray of bool, shape (n,), or None
        The cylinders used; None for all.
    prior_p, prior_r : ndarray, shapes (3,) and (3, 3)
        The prior pose.
    coords : sequence of 6 float
        Start coordinates ``[p; theta]``.
    select : ndarray of bool, shape (6,)
        The estimated coordinates.
    max_iterations : int
        Steps before giving up.

    Returns
    -------
    Fit
        Converged (last step below :data:`FINAL_STEP_M`); the test's fields not filled.

    Raises
    ------
    ForwardKinematicsError
        No convergence within ``max_iterations``, or singular normal equations.
    """
    machine = problem.machine
    idx = selection(select.tobytes())[1]
    used_f = None if used is None else used.astype(float)
    length = problem.length
    x = list(coords)
    steps = 0
    while True:
        turned = x[3] != 0.0 or x[4] != 0.0 or x[5] != 0.0
        rotation = rotation_exp(x[3:]).dot(prior_r) if turned else prior_r
        sol = solve(machine, [prior_p[0] + x[0], prior_p[1] + x[1], prior_p[2] + x[2]],
                    rotation)
        jt = sol.jacobian.T                # (6, n): rows [u_i, R B_i x u_i] (Eq. 19, 22)
        r = meas - sol.strokes
        # Rows [J^T in the coordinates; r]: d stroke / d theta = (R B_i x u_i)^T J_l(theta).
        if turned:
            rows = np.concatenate((jt[:3], left_jacobian(*x[3:]).T.dot(jt[3:]), r[None]))
        else:
            rows = np.concatenate((jt, r[None]))
        # One product gives the Gram matrix J^T W J, the right-hand side J^T W r and r^T W r.
        gram_rhs = (rows if used_f is None else rows * used_f).dot(rows.T)
        g = gram_rhs.tolist()
        # Normal equations of the selected coordinates only; the others keep a zero step.
        step = _solve_selected(g, [row[6] for row in g], idx)
        steps += 1
        dp0, dp1, dp2, dt0, dt1, dt2 = step
        size = max(math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2),
                   length * math.sqrt(dt0 * dt0 + dt1 * dt1 + dt2 * dt2))
        x = [a + b for a, b in zip(x, step)]
        if size <= FINAL_STEP_M:
            fit = Fit()
            fit.coords = x
            fit.position = prior_p + x[:3]
            fit.rotation = rotation_exp(x[3:]).dot(prior_r)
            jc = rows[:6]
            fit.residuals = r - np.dot(step, jc)    # first order; remainder below 1e-16 m
            fit.gram, fit.jc, fit.steps = gram_rhs[:6, :6], jc, steps
            fit.used = used
            return fit
        if steps >= max_iterations:
            raise ForwardKinematicsError(
                f'no convergence in max_iterations = {max_iterations} Gauss-Newton steps: last '
                f'step {size:.3g} m > {FINAL_STEP_M:g} m (strokes inconsistent with the '
                'machine, or a start pose too far away)')


@functools.lru_cache(maxsize=64)
def selection(key):
    """DOF names and indices of a selection mask, cached by its bytes.

    Parameters
    ----------
    key : bytes
        ``select.tobytes()`` of a bool mask (6,).

    Returns
    -------
    names : tuple of str
    indices : list of int
    """
    select = np.frombuffer(key, dtype=bool)
    return tuple(d for d, s in zip(DOF_NAMES, select) if s), np.flatnonzero(select).tolist()


def _solve_selected(gram, rhs, idx):
    """Solve the normal equations of the DOFs ``idx`` by Cholesky in Python floats.

    For at most six unknowns this is cheaper than a numpy call. Returns six step entries,
    zero outside ``idx``; ForwardKinematicsError if the selected Gram matrix is singular.
    """
    k = len(idx)
    if k == 3:
        return _solve_three(gram, rhs, idx)
    low = []
    for i in range(k):
        row = gram[idx[i]]
        li = []
        for j in range(i):
            lj = low[j]
            s = row[idx[j]]
            for t in range(j):
                s -= li[t] * lj[t]
            li.append(s / lj[j])
        s = row[idx[i]]
        for t in range(i):
            s -= li[t] * li[t]
        if not s > 1e-300:
            raise _singular(idx[i])
        li.append(math.sqrt(s))
        low.append(li)
    y = []
    for i in range(k):
        s = rhs[idx[i]]
        li = low[i]
        for t in range(i):
            s -= li[t] * y[t]
        y.append(s / li[i])
    x = [0.0] * k
    for i in range(k - 1, -1, -1):
        s = y[i]
        for t in range(i + 1, k):
            s -= low[t][i] * x[t]
        x[i] = s / low[i][i]
    out = [0.0] * 6
    for i, j in enumerate(idx):
        out[j] = x[i]
    return out


def _solve_three(gram, rhs, idx):
    """:func:`_solve_selected` for three unknowns, unrolled (the paper's layout)."""
    i, j, k = idx
    gi, gj, gk = gram[i], gram[j], gram[k]
    a = gi[i]
    if not a > 1e-300:
        raise _singular(i)
    l00 = math.sqrt(a)
    l10, l20 = gj[i] / l00, gk[i] / l00
    a = gj[j] - l10 * l10
    if not a > 1e-300:
        raise _singular(j)
    l11 = math.sqrt(a)
    l21 = (gk[j] - l20 * l10) / l11
    a = gk[k] - l20 * l20 - l21 * l21
    if not a > 1e-300:
        raise _singular(k)
    l22 = math.sqrt(a)
    y0 = rhs[i] / l00
    y1 = (rhs[j] - l10 * y0) / l11
    y2 = (rhs[k] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    out = [0.0] * 6
    out[i], out[j], out[k] = x0, x1, x2
    return out


def _singular(i):
    return ForwardKinematicsError(
        f'the strokes do not determine {DOF_NAMES[i]} (singular normal equations): fix '
        'estimated_dofs or check the valid cylinders')


def normalised(gram, select, jacobian_t, residuals, used, sigma):
    """Normalised residuals w_i = r_i / (sigma sqrt(1 - h_ii)), h = J_s (J_s^T J_s)^-1 J_s^T.

    Parameters
    ----------
    gram : ndarray, shape (6, 6)
        J^T W J of the fit, over the used rows.
    select : ndarray of bool, shape (6,)
        The estimated coordinates (J_s their columns).
    jacobian_t : ndarray, shape (6, n)
        The coordinate Jacobian, transposed.
    residuals : ndarray, shape (n,)
        Measured minus predicted (m), or a window's mean of them.
    used : ndarray of bool, shape (n,), or None
        The fit's cylinders; None for all.
    sigma : float
        Noise of ``residuals`` (m).

    Returns
    -------
    ndarray, shape (n,)
        NaN for unused cylinders and those the fit forces to zero (h_ii ~ 1).
    """
    js = jacobian_t[select]                                # (k, n)
    inv = np.linalg.inv(gram[np.ix_(select, select)])
    h = np.sum(js * (inv @ js), axis=0)
    share = 1.0 - h
    with np.errstate(invalid='ignore', divide='ignore'):
        w = residuals / (sigma * np.sqrt(share))
    untested = ~(share > MIN_REDUNDANCY_SHARE)
    w[untested if used is None else (untested | ~used)] = np.nan
    return w


def pose_covariance(gram, select, noise_var, prior_var, left):
    """Covariance of the estimate's coordinates, turned into one of a perturbation at the
    estimate (position, and rotation vector ``e`` with ``R_true = Exp(e) R``: ``e = J_l d``).

    Parameters
    ----------
    gram : ndarray, shape (6, 6)
        J^T W J of the fit.
    select : ndarray of bool, shape (6,)
        The estimated coordinates; the others are the prior's.
    noise_var : float
        Sensor noise variance (m^2).
    prior_var : ndarray, shape (6,)
        The prior's variances (m^2, rad^2).
    left : ndarray, shape (3, 3)
        :func:`left_jacobian` at the estimate's rotation coordinates.

    Returns
    -------
    ndarray, shape (6, 6)
        Symmetric, :data:`~shield_ik_core.forward.DOF_NAMES` order (m^2, m rad, rad^2).
    """
    s = select
    p = ~s
    cov = np.zeros((6, 6))
    inv = np.linalg.inv(gram[np.ix_(s, s)])
    k = inv @ gram[np.ix_(s, p)]                      # estimated error per prior error
    cpp = np.diag(prior_var[p])
    css = noise_var * inv + k @ cpp @ k.T
    cov[np.ix_(s, s)] = css
    cov[np.ix_(s, p)] = -k @ cpp
    cov[np.ix_(p, s)] = (-k @ cpp).T
    cov[np.ix_(p, p)] = cpp
    t = np.eye(6)
    t[3:, 3:] = left
    cov = t @ cov @ t.T
    return 0.5 * (cov + cov.T)
