"""The batch forms: N samples (messages, or windows of k messages) at once, vectorised.

The same algorithm and results as :func:`.estimator.forward` and a window of
:class:`.estimator.ForwardEstimator`, in numpy over a leading sample dimension.
"""

import math

import numpy as np

from ..kinematics import solve
from ..motion import rotation_exp
from .fit import FINAL_STEP_M, left_jacobian_batch, MIN_REDUNDANCY_SHARE
from .problem import check_pose, check_strokes, decide_dofs, Problem, resolve_settings
from .results import ForwardBatchResult
from .settings import ForwardKinematicsError
from .stats import fault_threshold

__all__ = ['forward_batch']


def forward_batch(machine, strokes, prior_position=None, prior_orientation=None, *, valid=None,
                  settings=None, **options):
    """:func:`forward` for N samples at once (vectorised; the same algorithm and results).

    The samples are independent. A sample is one message (strokes (N, n)), or a window of k
    consecutive messages of one stream (strokes (N, k, n), oldest first, the same valid
    cylinders): each is fitted, and the window's mean residual is tested and isolated as
    :class:`ForwardEstimator` does with ``window`` = k; the pose is the last message's.
    ``settings.window`` must then be 1 or k, and is not used for strokes (N, n) (a sliding
    window over a stream is :class:`ForwardEstimator`'s).

    Parameters
    ----------
    machine : Machine
    strokes : array-like, shape (N, n) or (N, k, n)
        Measured strokes (m); NaN allowed where ``valid`` is False.
    prior_position : array-like, shape (3,), (N, 3) or (N, k, 3), optional
    prior_orientation : array-like, shape (4,), (N, 4), (N, k, 4), (3, 3), (N, 3, 3) or
        (N, k, 3, 3), optional
    valid : array-like of bool, shape (n,) or (N, n), or the strokes' shape, optional
    settings, **options : as in :func:`forward`

    Returns
    -------
    ForwardBatchResult
        A sample that does not converge is flagged (``converged`` False), not raised.

    Raises
    ------
    ForwardKinematicsError
        Bad input (naming the sample and cylinder) or setting.
    """
    settings = resolve_settings(settings, options)
    problem = Problem(machine, settings)
    meas, mask = check_strokes(problem, strokes, valid)
    if meas.ndim not in (2, 3) or 0 in meas.shape:
        raise ForwardKinematicsError(f'strokes has shape {meas.shape}: expected (N, '
                                     f'{machine.cylinder_count}) or (N, k, '
                                     f'{machine.cylinder_count}) with N, k >= 1')
    count = len(meas)
    window = meas.shape[1] if meas.ndim == 3 else None
    if window is not None and settings.window not in (1, window):
        raise ForwardKinematicsError(f'window = {settings.window}: the strokes hold windows of '
                                     f'{window} messages')
    if window is None and settings.window != 1:
        raise ForwardKinematicsError(f'window = {settings.window}: forward_batch tests each row '
                                     'alone; give windows as strokes (N, k, n), or use '
                                     'ForwardEstimator for a stream')
    prior_p, prior_r = check_pose(machine, prior_position, prior_orientation, 'prior', count)
    shape = (count,) if window is None else (count, window)
    if window is not None:
        # One prior per window, or one per message.
        prior_p = prior_p[:, None] if prior_p.ndim == 2 else prior_p
        prior_r = prior_r[:, None] if prior_r.ndim == 3 else prior_r
    try:
        prior_p = np.broadcast_to(prior_p, shape + (3,)).copy()
        prior_r = np.broadcast_to(prior_r, shape + (3, 3)).copy()
    except ValueError:
        raise ForwardKinematicsError(f'prior pose of shape {np.shape(prior_position)} / '
                                     f'{np.shape(prior_orientation)} does not match '
                                     f'{" x ".join(map(str, shape))} samples') from None
    if window is not None and window > 1:
        return _forward_batch_windows(problem, meas, mask, prior_p, prior_r)
    if window is not None:            # windows of one message: the single-message batch
        meas, mask, prior_p, prior_r = meas[:, 0], mask[:, 0], prior_p[:, 0], prior_r[:, 0]
    select = _decide_batch(problem, prior_p, prior_r, mask)
    x, r, gram, jac, steps, converged = _fit_batch(
        problem, meas, mask, prior_p, prior_r, np.zeros((count, 6)), select,
        settings.max_iterations)
    statistic, threshold, redundancy, w = _test_batch(problem, r, mask, gram, jac, select)
    used = mask.copy()
    detection, detected, isolated, cylinder, bias, candidates = _detections(
        settings, statistic, threshold, redundancy, converged)
    if candidates.size:
        a = np.where(np.isnan(w[candidates]), -1.0, np.abs(w[candidates]))
        order = np.argsort(-a, axis=1, kind='stable')
        first, second = order[:, 0], order[:, 1]
        sel = select[candidates]
        refits = []
        for suspect in (first, second):
            keep = mask[candidates].copy()
            keep[np.arange(candidates.size), suspect] = False
            fit = _fit_batch(problem, meas[candidates], keep, prior_p[candidates],
                             prior_r[candidates], x[candidates], sel, settings.max_iterations)
            s2, t2, red2, _ = _test_batch(problem, fit[1], keep, fit[2], fit[3], sel)
            # The refit must still determine every estimated DOF.
            sub = fit[2] * (sel[:, :, None] & sel[:, None, :]) + (~sel)[:, :, None] * np.eye(6)
            full_rank = np.linalg.matrix_rank(sub) == 6
            ok = (s2 <= t2) & fit[5] & full_rank
            refits.append((fit, keep, s2, t2, red2, ok))
            steps[candidates] += fit[4]
        (fit, keep, s2, t2, red2, ok), runner = refits
        win = ok & ~runner[5]
        k = candidates[win]
        x[k], r[k], gram[k], jac[k] = (v[win] for v in fit[:4])
        used[k] = keep[win]
        statistic[k], threshold[k], redundancy[k] = s2[win], t2[win], red2[win]
        isolated[k] = True
        cylinder[k] = first[win] + 1
        bias[k] = r[k, first[win]]
    residuals = np.where(mask, r, np.nan)
    positions = prior_p + x[:, :3]
    rotations = rotation_exp(x[:, 3:]) @ prior_r
    return ForwardBatchResult(positions, rotations, select, residuals, used, redundancy,
                              statistic, threshold, detected, isolated, cylinder, bias,
                              detection, steps, converged, settings.sigma_m, gram,
                              problem.prior_variances, x)


def _forward_batch_windows(problem, meas, mask, prior_p, prior_r):
    """:func:`forward_batch` of N windows of k > 1 messages: strokes (N, k, n).

    Every message is fitted; each window's mean residual is tested with the last message's
    projector at sigma / sqrt(k), and isolated by the deletion identities, as in
    :func:`.window.estimate_windowed`; the last message is refitted without an isolated
    cylinder.
    """
    settings = problem.settings
    count, k, n = meas.shape
    flat = count * k
    used = mask[:, -1]
    select = _decide_batch(problem, prior_p[:, -1], prior_r[:, -1], used)
    x, r, gram, jac, steps, converged = _fit_batch(
        problem, meas.reshape(flat, n), mask.reshape(flat, n), prior_p.reshape(flat, 3),
        prior_r.reshape(flat, 3, 3), np.zeros((flat, 6)), np.repeat(select, k, axis=0),
        settings.max_iterations)
    mean = r.reshape(count, k, n).mean(axis=1)
    x = x.reshape(count, k, 6)[:, -1].copy()
    r = r.reshape(count, k, n)[:, -1].copy()
    gram = gram.reshape(count, k, 6, 6)[:, -1].copy()
    jac = jac.reshape(count, k, n, 6)[:, -1].copy()
    steps = steps.reshape(count, k).sum(axis=1)
    converged = converged.reshape(count, k).all(axis=1)
    sigma = settings.sigma_m / math.sqrt(k)
    statistic, threshold, redundancy, w = _test_batch(problem, mean, used, gram, jac, select,
                                                      sigma)
    final_used = used.copy()
    detection, detected, isolated, cylinder, bias, candidates = _detections(
        settings, statistic, threshold, redundancy, converged)
    if candidates.size:
        c = candidates
        rows = np.arange(c.size)
        sel_f = select[c].astype(float)
        gp = gram[c] * (sel_f[:, :, None] * sel_f[:, None, :]) \
            + (1.0 - sel_f)[:, :, None] * np.eye(6)
        js = jac[c] * sel_f[:, None, :]
        proj = np.eye(n) - np.einsum('kni,kij,kmj->knm', js, np.linalg.inv(gp), js)
        share = np.diagonal(proj, axis1=1, axis2=2)
        a = np.where(np.isnan(w[c]), -1.0, np.abs(w[c]))
        order = np.argsort(-a, axis=1, kind='stable')
        mc, uc = mean[c], used[c]
        limit = np.array([fault_threshold(settings.detector, settings.alpha, int(red) - 1,
                                          int(m) - 1)
                          for red, m in zip(redundancy[c], np.count_nonzero(uc, axis=1))])
        outcomes = []
        for suspect in (order[:, 0], order[:, 1]):
            pjj = share[rows, suspect]
            removable = (a[rows, suspect] >= 0.0) & (pjj > MIN_REDUNDANCY_SHARE)
            pjj = np.where(removable, pjj, 1.0)
            col = proj[rows, :, suspect]
            rest = mc - col * (mc[rows, suspect] / pjj)[:, None]
            keep = uc.copy()
            keep[rows, suspect] = False
            if settings.detector == 'chi2':
                value = np.sum(np.where(keep, rest, 0.0) ** 2, axis=1) / sigma ** 2
            else:
                share2 = share - col * col / pjj[:, None]
                ok = keep & (share2 > MIN_REDUNDANCY_SHARE)
                value = np.max(np.where(ok, np.abs(rest), 0.0)
                               / (sigma * np.sqrt(np.where(ok, share2, 1.0))), axis=1)
            outcomes.append((keep, value, removable & (value <= limit),
                             mc[rows, suspect] / pjj))
        (keep, value, ok, estimate), runner = outcomes
        win = ok & ~runner[2]
        kk = c[win]
        if kk.size:
            fit = _fit_batch(problem, meas[kk, -1], keep[win], prior_p[kk, -1], prior_r[kk, -1],
                             x[kk], select[kk], settings.max_iterations)
            x[kk], r[kk], gram[kk], jac[kk] = fit[:4]
            steps[kk] += fit[4]
            converged[kk] &= fit[5]
            final_used[kk] = keep[win]
            statistic[kk], threshold[kk] = value[win], limit[win]
            redundancy[kk] -= 1
            isolated[kk] = True
            cylinder[kk] = order[win, 0] + 1
            bias[kk] = estimate[win]
    residuals = np.where(used, r, np.nan)
    positions = prior_p[:, -1] + x[:, :3]
    rotations = rotation_exp(x[:, 3:]) @ prior_r[:, -1]
    return ForwardBatchResult(positions, rotations, select, residuals, final_used, redundancy,
                              statistic, threshold, detected, isolated, cylinder, bias,
                              detection, steps, converged, settings.sigma_m, gram,
                              problem.prior_variances, x, k)


def _fit_batch(problem, meas, used, prior_p, prior_r, coords, select, max_iterations):
    """Vectorised :func:`fit_one` over N samples (arrays with a leading N).

    Returns (coords (N, 6), residuals (N, n), gram (N, 6, 6), coordinate Jacobian (N, n, 6),
    steps (N,), converged (N,)). A sample that reaches the iteration limit is not converged.
    """
    machine = problem.machine
    count = len(meas)
    length = problem.length
    sel_f = select.astype(float)
    pin = sel_f[:, :, None] * sel_f[:, None, :]
    free = (1.0 - sel_f)[:, :, None] * np.eye(6)
    used_f = used.astype(float)
    x = coords.copy()
    r = np.empty_like(meas)
    gram = np.empty((count, 6, 6))
    jac = np.empty((count, problem.n, 6))
    steps = np.zeros(count, dtype=int)
    converged = np.zeros(count, dtype=bool)
    active = np.arange(count)
    while active.size:
        xa = x[active]
        sol = solve(machine, prior_p[active] + xa[:, :3],
                    rotation_exp(xa[:, 3:]) @ prior_r[active])
        j = sol.jacobian.copy()
        j[..., 3:] = j[..., 3:] @ left_jacobian_batch(xa[:, 3:])
        ra = meas[active] - sol.strokes
        jw = j * used_f[active, :, None]
        g = np.matmul(jw.transpose(0, 2, 1), j)
        rhs = np.einsum('kni,kn->ki', jw, ra) * sel_f[active]
        # Coordinates not estimated: identity rows and columns, zero right-hand side.
        step = np.linalg.solve(g * pin[active] + free[active], rhs[..., None])[..., 0]
        steps[active] += 1
        size = np.maximum(np.linalg.norm(step[:, :3], axis=1),
                          length * np.linalg.norm(step[:, 3:], axis=1))
        x[active] = xa + step
        done = size <= FINAL_STEP_M
        stop = done | (steps[active] >= max_iterations)
        finished = active[stop]
        converged[finished] = done[stop]
        r[finished] = ra[stop] - np.einsum('kni,ki->kn', j[stop], step[stop])
        gram[finished] = g[stop]
        jac[finished] = j[stop]
        active = active[~stop]
    return x, r, gram, jac, steps, converged


def _test_batch(problem, r, used, gram, jac, select, sigma=None):
    """Vectorised :func:`fault_test`: (statistic, threshold, redundancy, w (N, n)).

    ``sigma``: the noise of ``r`` (m), default the sensors' (a window's mean has less).
    """
    settings = problem.settings
    sigma = settings.sigma_m if sigma is None else sigma
    m = np.count_nonzero(used, axis=1)
    redundancy = m - np.count_nonzero(select, axis=1)
    threshold = np.array([fault_threshold(settings.detector, settings.alpha, int(k), int(c))
                          for k, c in zip(redundancy, m)]) if len(r) else np.empty(0)
    w = _normalised_batch(gram, select, jac, r, used, sigma)
    if settings.detector == 'chi2':
        statistic = np.sum(np.where(used, r, 0.0) ** 2, axis=1) / sigma ** 2
    else:
        statistic = np.max(np.where(np.isnan(w), 0.0, np.abs(w)), axis=1)
    statistic = np.where(redundancy >= 1, statistic, 0.0)
    return statistic, threshold, redundancy, w


def _normalised_batch(gram, select, jac, r, used, sigma):
    sel_f = select.astype(float)
    gp = gram * (sel_f[:, :, None] * sel_f[:, None, :]) + (1.0 - sel_f)[:, :, None] * np.eye(6)
    js = jac * sel_f[:, None, :]                          # (N, n, 6)
    inv = np.linalg.inv(gp)
    h = np.einsum('kni,kij,knj->kn', js, inv, js)
    share = 1.0 - h
    with np.errstate(invalid='ignore', divide='ignore'):
        w = r / (sigma * np.sqrt(share))
    w[~used | ~(share > MIN_REDUNDANCY_SHARE)] = np.nan
    return w


def _detections(settings, statistic, threshold, redundancy, converged):
    """(detection statistic, detected, isolated, cylinder, bias, samples to isolate) (N,)."""
    count = len(statistic)
    detected = statistic > threshold
    candidates = np.flatnonzero(detected & (redundancy >= 2) & converged) \
        if settings.isolate else np.empty(0, dtype=int)
    return (statistic.copy(), detected, np.zeros(count, dtype=bool),
            np.zeros(count, dtype=int), np.full(count, np.nan), candidates)


def _decide_batch(problem, prior_p, prior_r, mask):
    """Vectorised :func:`decide_dofs` at the priors (select (N, 6)), for the valid ``mask``
    (N, n); the exact routine where DOFs mix."""
    settings = problem.settings
    if settings.estimated_dofs is not None:
        return np.broadcast_to(decide_dofs(None, None, settings)[0], (len(mask), 6)).copy()
    sol = solve(problem.machine, prior_p, prior_r)
    jw = sol.jacobian * mask[..., None]
    grams = np.matmul(jw.transpose(0, 2, 1), jw)
    inv = 1.0 / problem.scale
    values, vectors = np.linalg.eigh(grams * np.outer(inv, inv))
    singular = np.sqrt(np.maximum(values, 0.0))
    strong = singular >= settings.min_singular_ratio * singular[:, -1:]
    k = np.count_nonzero(strong, axis=1)
    leverage = np.sum(vectors ** 2 * strong[:, None, :], axis=2)
    order = np.argsort(-leverage, axis=1, kind='stable')
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(6)[None, :], axis=1)
    select = rank < k[:, None]
    lowest = np.min(np.where(select, leverage, np.inf), axis=1)
    for i in np.flatnonzero((k < 6) & (lowest < 0.99)):
        select[i] = decide_dofs(grams[i], problem.scale, settings)[0]
    return select
