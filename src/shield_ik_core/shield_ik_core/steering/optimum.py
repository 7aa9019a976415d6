"""The reference optimum of the 1-D correction: a linear program on a grid (scipy HiGHS).

The planner of :mod:`.offset` keeps one curvature bound everywhere. The true limits are weaker:
``|u| <= max_curvature`` pointwise and ``|g(s + w) - g(s)| <= max_trend_change`` for every
window of one ring width. This module solves that problem on a grid of ``cells_per_ring``
cells per ring width with piecewise constant curvature ``u_j``, exactly integrated
(``g_{j+1} = g_j + u_j h``, ``e_{j+1} = e_j + g_j h + u_j h^2 / 2``):

* ``|u_j| <= max_curvature``;
* ``|g_i - g_j| <= max_trend_change`` for every two grid points at most m cells (one ring
  width) apart (g is linear between grid points, so they hold its extremes); the end has
  ``g = 0``, the rest after it too;
* ``side * e_j >= -tolerance`` at every grid point (no overshoot);
* ``e_N = g_N = 0``.

Feasibility is monotone in N (a feasible plan followed by rest is feasible), so the fewest
cells N is found by bisection of HiGHS feasibility problems. The grid optimum is at least the
continuous optimum minus less than one cell (a continuous plan's switch points fall between
grid points); compare lengths at a fine grid. Used by the tests and bench/bench_steering.py,
never on the planning path.
"""

from dataclasses import dataclass
import math

import numpy as np

from .offset import plan_offset

__all__ = ['GridOptimum', 'grid_optimum']


@dataclass(frozen=True)
class GridOptimum:
    """The fewest-cells plan of the grid problem.

    Attributes
    ----------
    length_m : float
        ``cells * cell_m`` (m).
    cells : int
    cell_m : float
        Grid step h = w / cells_per_ring (m).
    curvatures : ndarray, shape (cells,)
        u_j (1/m) of a feasible plan with that many cells.
    """

    length_m: float
    cells: int
    cell_m: float
    curvatures: np.ndarray


def _feasible(e0, g0, n, h, m, k, dg, tol, side):
    from scipy import sparse
    from scipy.optimize import linprog

    if n == 0:
        return np.zeros(0) if (e0 == 0.0 and g0 == 0.0) else None
    # g_i = g0 + h sum_{j < i} u_j; e_i = e0 + g0 i h + h^2 sum_{j < i} (i - j - 1/2) u_j.
    i = np.arange(n + 1)[:, None]
    j = np.arange(n)[None, :]
    e_rows = h * h * np.where(j < i, i - j - 0.5, 0.0)
    e_const = e0 + g0 * h * np.arange(n + 1)
    a_eq = np.vstack([e_rows[-1], np.full(n, h)])
    b_eq = np.array([-e_const[-1], -g0])
    # Trend change over every pair of grid points at most m cells apart:
    # g_b - g_a = h (u_a + ... + u_{b-1}), a band of the cumulative-sum matrix.
    rows, cols = [], []
    r = 0
    for span in range(1, m + 1):
        for a in range(0, n + 1 - span):
            rows.extend([r] * span)
            cols.extend(range(a, a + span))
            r += 1
    band = sparse.csr_matrix((np.full(len(rows), h), (rows, cols)), shape=(r, n))
    a_ub = sparse.vstack([band, -band, sparse.csr_matrix(-side * e_rows)], format='csr')
    b_ub = np.concatenate([np.full(2 * r, dg), tol + side * e_const])
    res = linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                  bounds=[(-k, k)] * n, method='highs')
    return res.x if res.status == 0 else None


def grid_optimum(offset_m, trend, *, max_curvature, max_trend_change, ring_width_m,
                 tolerance_m, cells_per_ring=10):
    """The fewest grid cells that bring (e0, g0) to (0, 0) under the full limits (LP).

    Parameters
    ----------
    offset_m, trend : float
        Start offset (m) and trend (m/m).
    max_curvature : float
        Pointwise curvature bound relative to the DTA (1/m).
    max_trend_change : float
        Trend change per ring width, every window (m/m).
    ring_width_m, tolerance_m : float
        w (m) and the overshoot tolerance (m).
    cells_per_ring : int
        Grid cells per ring width.

    Returns
    -------
    GridOptimum or None
        None if no plan exists within 4 times the planner's length plus 4 rings (an
        overshoot the limits cannot avoid).
    """
    h = ring_width_m / cells_per_ring
    m = cells_per_ring
    side = math.copysign(1.0, offset_m) if offset_m != 0.0 else -math.copysign(1.0, trend)
    guess = plan_offset(offset_m, trend, max_curvature=max_curvature,
                        max_trend_change=max_trend_change, ring_width_m=ring_width_m,
                        tolerance_m=tolerance_m, allow_overshoot=True).length_m
    args = (offset_m, trend)
    limits = (h, m, max_curvature, max_trend_change, tolerance_m, side)
    hi = int(math.ceil(guess / h)) + m
    cap = 4 * hi + 4 * m
    best = _feasible(*args, hi, *limits)
    while best is None:
        hi *= 2
        if hi > cap:
            return None
        best = _feasible(*args, hi, *limits)
    lo = -1                                   # infeasible below lo + 1 (or lo = -1: unknown)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        x = _feasible(*args, mid, *limits)
        if x is None:
            lo = mid
        else:
            hi, best = mid, x
    return GridOptimum(hi * h, hi, h, best)
