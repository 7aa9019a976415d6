"""The final output guard: nothing non-finite or beyond a limit is ever published.

Built from the machine's own :class:`~shield_ik_core.machine.LimitBounds` (the one place where the
rounding tolerances are applied). No rclpy.
"""

import numpy as np

__all__ = ['OutputGuard']


class OutputGuard:
    """Checks a setpoint (strokes, velocities, accelerations, each shape (n,)) against limits."""

    def __init__(self, machine):
        self.bounds = b = machine.limit_bounds
        self._lo, self._hi = b.stroke_lo, b.stroke_hi
        # A disabled limit is +inf, and |inf| <= inf: the largest float instead refuses inf too.
        self._vtol, self._atol = (np.minimum(tol, np.finfo(float).max)
                                  for tol in (b.speed_tol, b.accel_tol))
        self._smin, self._smax = b.stroke_min, b.stroke_max
        self._vmax, self._vmin = b.max_speed, -b.max_speed
        self._amax, self._amin = b.max_accel, -b.max_accel
        # Scratch buffers: the check runs every tick and allocates nothing. One row of ``ok``
        # per comparison, counted at once (count_nonzero: a third of ndarray.all's cost).
        n = len(self._lo)
        self._ok, self._abs = np.empty((4, n), bool), np.empty(n)
        self._rows = tuple(self._ok)
        self._size = self._ok.size

    def admits(self, strokes, velocities, accelerations):
        """True if every value is finite and within its limit (NaN fails every comparison)."""
        low, high, speed, accel = self._rows
        absolute = self._abs
        np.greater_equal(strokes, self._lo, out=low)
        np.less_equal(strokes, self._hi, out=high)
        np.less_equal(np.abs(velocities, out=absolute), self._vtol, out=speed)
        np.less_equal(np.abs(accelerations, out=absolute), self._atol, out=accel)
        return np.count_nonzero(self._ok) == self._size

    def clip_into(self, strokes, velocities, accelerations, out_strokes, out_velocities,
                  out_accelerations):
        """Copy an admitted setpoint into the outputs, values within tolerance onto the limit.

        So that no published number lies beyond a limit, not even by 1e-9. (The ufuncs, not
        np.clip, whose Python wrapper costs more than the clipping.)
        """
        np.minimum(np.maximum(strokes, self._smin, out=out_strokes), self._smax, out=out_strokes)
        np.minimum(np.maximum(velocities, self._vmin, out=out_velocities), self._vmax,
                   out=out_velocities)
        np.minimum(np.maximum(accelerations, self._amin, out=out_accelerations), self._amax,
                   out=out_accelerations)

    def refusal(self, strokes, velocities, accelerations, limit=8):
        """Text naming each refused value (the slow path, only after :meth:`admits` failed)."""
        faults = []
        for name, values, ok in (
                ('stroke', strokes, (strokes >= self._lo) & (strokes <= self._hi)),
                ('velocity', velocities, np.abs(velocities) <= self._vtol),
                ('acceleration', accelerations, np.abs(accelerations) <= self._atol)):
            faults += [f'cylinder {i + 1} {name} {values[i]:.6g}' for i in np.flatnonzero(~ok)]
        text = 'output guard refused ' + '; '.join(faults[:limit])
        if len(faults) > limit:
            text += f'; and {len(faults) - limit} more'
        return text
