"""The final output guard: nothing non-finite or beyond a limit is ever published.

Built from the machine's own :class:`~shield_ik_core.machine.LimitBounds` (the one place where the
rounding tolerances are applied). A setpoint is one (3, n) block: strokes, velocities and
accelerations as its rows, checked and clipped with one call per comparison. No rclpy.
"""

import numpy as np

__all__ = ['OutputGuard']


class OutputGuard:
    """Checks a setpoint, shape (3, n) (strokes, velocities, accelerations), against limits."""

    def __init__(self, machine):
        self.bounds = b = machine.limit_bounds
        # A disabled limit is +inf, and |inf| <= inf: the largest float instead refuses inf too.
        vtol, atol = (np.minimum(tol, np.finfo(float).max) for tol in (b.speed_tol, b.accel_tol))
        # "lo <= value <= hi" row by row, so that NaN fails; |v| <= tol is -tol <= v <= tol.
        self._lo = np.stack([b.stroke_lo, -vtol, -atol])
        self._hi = np.stack([b.stroke_hi, vtol, atol])
        # What is published lies on the limits at most (the tolerances are for rounding).
        self._clip_lo = np.stack([b.stroke_min, -b.max_speed, -b.max_accel])
        self._clip_hi = np.stack([b.stroke_max, b.max_speed, b.max_accel])
        # Scratch: the check runs every tick and allocates nothing.
        self._ok, self._ok_high = np.empty((2,) + self._lo.shape, bool)
        self._size = self._ok.size

    def admits(self, setpoint):
        """True if every value of ``setpoint`` (3, n) is finite and within its limit."""
        ok = self._ok
        np.greater_equal(setpoint, self._lo, out=ok)
        np.less_equal(setpoint, self._hi, out=self._ok_high)
        np.logical_and(ok, self._ok_high, out=ok)
        return np.count_nonzero(ok) == self._size

    def clip_into(self, setpoint, out):
        """Copy an admitted setpoint (3, n) into ``out`` (3, n), values within tolerance onto
        the limit: no published number lies beyond a limit, not even by 1e-9. (The ufuncs, not
        np.clip, whose Python wrapper costs more than the clipping.)"""
        np.minimum(np.maximum(setpoint, self._clip_lo, out=out), self._clip_hi, out=out)

    def refusal(self, setpoint, limit=8):
        """Text naming each refused value (the slow path, only after :meth:`admits` failed)."""
        ok = (setpoint >= self._lo) & (setpoint <= self._hi)
        faults = []
        for row, name in enumerate(('stroke', 'velocity', 'acceleration')):
            faults += [f'cylinder {i + 1} {name} {setpoint[row][i]:.6g}'
                       for i in np.flatnonzero(~ok[row])]
        text = 'output guard refused ' + '; '.join(faults[:limit])
        if len(faults) > limit:
            text += f'; and {len(faults) - limit} more'
        return text
