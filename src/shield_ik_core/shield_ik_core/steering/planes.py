"""Both planes at once: the 3-D curvature budget split between plan and profile.

The radius limit is on the shield axis's absolute curve in 3-D: with the DTA's plan and
vertical curvatures at most ``c_h`` and ``c_v`` (their largest magnitudes along the horizon)
and corrections ``|h''| <= k_h``, ``|v''| <= k_v``, the curvature is at most (to first order)
``sqrt((c_h + k_h)^2 + (c_v + k_v)^2)``, which must not exceed ``K = 1 / R_min``. So the
budgets lie on that circle: ``k_h = K cos(t) - c_h``, ``k_v = K sin(t) - c_v``. The angle t
is chosen so that both planes finish together (the fewest rings is the longer plane's): a
bisection on t equalising the two planes' lengths under the uniform bound
``min(k, max_trend_change / w)`` (closed form; the staircase plans are never longer). A plane
already on the DTA at zero trend needs no budget and leaves all of it to the other.
"""

from dataclasses import dataclass
import math

from .errors import SteeringError
from .offset import _bang_bang, effective_curvature, MIN_RADIUS, plan_offset

__all__ = ['PlanePlans', 'plan_planes']


@dataclass(frozen=True)
class PlanePlans:
    """The two planes' plans and the budgets they were made with.

    Attributes
    ----------
    horizontal, vertical : OffsetPlan
        Plan offset h (positive right) and profile offset v (positive up), m.
    budget : tuple of float
        (k_h, k_v): curvature budgets relative to the DTA (1/m).
    dta_curvature : tuple of float
        (c_h, c_v): the DTA's largest plan and vertical curvature magnitudes used (1/m).
    """

    horizontal: object
    vertical: object
    budget: tuple
    dta_curvature: tuple

    @property
    def length_m(self):
        """Distance until both planes are on the DTA (m)."""
        return max(self.horizontal.length_m, self.vertical.length_m)

    @property
    def rings(self):
        """Ring widths until both planes are on the DTA."""
        return max(self.horizontal.rings, self.vertical.rings)


def _uniform_length(state, k, settings):
    if state == (0.0, 0.0):
        return 0.0
    if k <= 0.0:
        return math.inf
    a, _ = effective_curvature(k, settings.max_trend_change, settings.ring_width_m)
    return sum(length for length, _ in _bang_bang(state[0], state[1], a))


def plan_planes(horizontal, vertical, settings, dta_curvature=(0.0, 0.0),
                allow_overshoot=False):
    """Plan both planes within the shared 3-D curvature budget (module docstring).

    Parameters
    ----------
    horizontal, vertical : tuple of float
        (offset m, trend m/m) of each plane at the start.
    settings : SteeringSettings
    dta_curvature : tuple of float
        (c_h, c_v) >= 0: the largest magnitudes of the DTA's plan and vertical curvature
        along the horizon (1/m).
    allow_overshoot : bool
        As :func:`~.offset.plan_offset`.

    Returns
    -------
    PlanePlans

    Raises
    ------
    SteeringError
        ``steering.min_radius_m`` when the DTA alone is as tight as the radius limit (no
        budget left), or as :func:`~.offset.plan_offset`.
    """
    h_state = (float(horizontal[0]), float(horizontal[1]))
    v_state = (float(vertical[0]), float(vertical[1]))
    c_h, c_v = (float(c) for c in dta_curvature)
    big_k = settings.max_curvature
    if math.hypot(c_h, c_v) >= big_k * (1.0 - 1e-12):
        radius = 1.0 / math.hypot(c_h, c_v) if (c_h or c_v) else math.inf
        raise SteeringError(
            MIN_RADIUS, f'{MIN_RADIUS} = {settings.min_radius_m:g}: the DTA itself curves with '
            f'radius {radius:.1f} m along the horizon (plan {c_h:.4g} 1/m, profile '
            f'{c_v:.4g} 1/m), leaving no curvature for a correction')
    lo = math.asin(min(c_v / big_k, 1.0))      # k_v = 0
    hi = math.acos(min(c_h / big_k, 1.0))      # k_h = 0

    def budgets(t):
        return max(big_k * math.cos(t) - c_h, 0.0), max(big_k * math.sin(t) - c_v, 0.0)

    if v_state == (0.0, 0.0):
        t = lo
    elif h_state == (0.0, 0.0):
        t = hi
    else:
        # Length difference h - v grows with t (k_h shrinks, k_v grows): bisection.
        a, b = lo, hi
        for _ in range(40):
            t = 0.5 * (a + b)
            k_h, k_v = budgets(t)
            if _uniform_length(h_state, k_h, settings) > _uniform_length(v_state, k_v, settings):
                b = t
            else:
                a = t
        t = 0.5 * (a + b)
    k_h, k_v = budgets(t)
    common = dict(max_trend_change=settings.max_trend_change,
                  ring_width_m=settings.ring_width_m, tolerance_m=settings.tolerance_m,
                  allow_overshoot=allow_overshoot)
    # A plane on the DTA plans nothing; it is given the full budget only as a formality.
    plans = [plan_offset(*state, max_curvature=k if k > 0.0 else big_k - c, **common)
             for state, k, c in ((h_state, k_h, c_h), (v_state, k_v, c_v))]
    return PlanePlans(plans[0], plans[1], (k_h, k_v), (c_h, c_v))
