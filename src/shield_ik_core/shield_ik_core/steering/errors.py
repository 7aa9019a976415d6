"""The one error of the steering planner: a plan the limits do not allow, naming the limit."""

__all__ = ['SteeringError']


class SteeringError(ValueError):
    """A correction curve that the limits make impossible (never a silently clipped plan).

    ``str()`` is one sentence that names the limit, the values and what was expected.

    Parameters
    ----------
    limit : str
        What makes it impossible: a parameter name (``steering.min_radius_m``,
        ``steering.max_trend_change_mm_per_m``, ``steering.tolerance_m``,
        ``steering.max_deviation_m``, ``steering.max_guidance_jump_m``) or, for the machine, a
        feasibility limit of :data:`shield_ik_core.kinematics.LIMITS` (``stroke_max``,
        ``ring_sway``, ``tail_gap``, ...).
    reason : str
        The sentence.
    ring : int, optional
        0-based index of the push (ring) where the plan fails, when it is one push.
    chainage : float, optional
        Chainage (m) of the first failing sample, when there is one.
    """

    def __init__(self, limit, reason, ring=None, chainage=None):
        self.limit = limit
        self.reason = reason
        self.ring = ring
        self.chainage = chainage
        super().__init__(reason)
