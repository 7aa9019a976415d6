"""Measured strokes from ``joint_states``, and the shield pose estimated from them. No rclpy.

:class:`StrokeFeedback` matches a JointState's names to the machine's cylinders (other joints are
ignored), validates it with a rejection reason, and holds the latest valid measurement.
:class:`PoseFromStrokes` runs the core's forward kinematics and sensor-fault test
(:class:`shield_ik_core.ForwardEstimator`) on each valid measurement, with the guidance pose as
the prior for the degrees of freedom the strokes do not observe, and compares the two.
"""

from dataclasses import dataclass
import math

import numpy as np
from shield_ik_core import (ForwardEstimator, ForwardKinematicsError, ForwardSettings,
                            rotation_log)
from shield_ik_core.machine import STROKE_TOLERANCE_M

from .inputs import Rejection

__all__ = ['FEEDBACK_REJECT_REASONS', 'FollowingError', 'Measurement', 'PoseFromStrokes',
           'SetpointHistory', 'StrokeFeedback']

#: Why a joint_states message is refused, each counted separately.
FEEDBACK_REJECT_REASONS = ('missing_cylinder', 'malformed', 'non_finite', 'out_of_range',
                           'older_than_held', 'internal_error')


@dataclass(frozen=True)
class Measurement:
    """One valid measurement: strokes (n,) m, velocities (n,) m/s or None, stamp, receive time."""

    strokes: np.ndarray
    velocities: object
    stamp_ns: int
    receive_ns: int


class StrokeFeedback:
    """Validates and holds the measured strokes of the machine's cylinders.

    Parameters
    ----------
    machine : shield_ik_core.Machine
        Joint names (``cylinder_names``) and the stroke range.
    margin_m : float
        A measured stroke more than this outside [stroke_min, stroke_max] is refused.
    """

    def __init__(self, machine, margin_m):
        self._names = machine.cylinder_names
        self.set_margin(machine, margin_m)
        self._index_cache = (None, None)
        self.latest = None
        self.received = 0
        self.rejected = dict.fromkeys(FEEDBACK_REJECT_REASONS, 0)
        self.last_rejection = None
        self.last_reason = None        # the reason of last_rejection (one of its counters)

    def set_margin(self, machine, margin_m):
        """Judge the next measurements by ``machine``'s stroke range and this margin."""
        # From the rounded bounds (+-STROKE_TOLERANCE_M): 2.15 + 0.05 is 2.1999999999999997 in
        # floats, which would refuse a reading of exactly the margin beyond the range.
        bounds = machine.limit_bounds
        self._lo = bounds.stroke_lo - margin_m
        self._hi = bounds.stroke_hi + margin_m
        self.margin_m = margin_m

    @property
    def rejected_total(self):
        """All rejections so far."""
        return sum(self.rejected.values())

    def age_s(self, now_ns):
        """Seconds since the latest valid measurement arrived (None if none)."""
        return None if self.latest is None else (now_ns - self.latest.receive_ns) * 1e-9

    def on_joint_state(self, names, positions, velocities, stamp_ns, now_ns):
        """A JointState (names, positions, velocities as sequences); None or the Rejection.

        ``str()`` of the Rejection is the text logged and kept in :attr:`last_rejection`.
        """
        self.received += 1
        try:
            return self._on_joint_state(names, positions, velocities, stamp_ns, now_ns)
        except Exception as exc:  # noqa: BLE001 - a bad message must not take the node down
            return self._reject('internal_error', f'{type(exc).__name__}: {exc}')

    def _reject(self, reason, detail):
        self.rejected[reason] += 1
        self.last_reason = reason
        rejection = Rejection('joint_states', reason, detail)
        self.last_rejection = str(rejection)
        return rejection

    def _index(self, names):
        key = tuple(names)
        cached_key, index = self._index_cache
        if key != cached_key:
            where = {name: i for i, name in enumerate(key)}
            missing = [n for n in self._names if n not in where]
            index = missing if missing else np.array([where[n] for n in self._names])
            self._index_cache = (key, index)
        return index

    def _on_joint_state(self, names, positions, velocities, stamp_ns, now_ns):
        if len(positions) != len(names):
            return self._reject('malformed', f'{len(names)} names but {len(positions)} '
                                'positions')
        index = self._index(names)
        if isinstance(index, list):
            shown = ', '.join(index[:5]) + (f' and {len(index) - 5} more' if len(index) > 5
                                            else '')
            return self._reject('missing_cylinder', f'no {shown}')
        strokes = np.asarray(positions, dtype=float)[index]
        if not np.all(np.isfinite(strokes)):
            bad = np.flatnonzero(~np.isfinite(strokes))
            return self._reject('non_finite', 'strokes of ' + ', '.join(
                self._names[i] for i in bad[:5]))
        outside = np.flatnonzero((strokes < self._lo) | (strokes > self._hi))
        if len(outside):
            i = outside[0]
            return self._reject('out_of_range', f'{self._names[i]} {strokes[i]:.6g} m is more '
                                f'than {self.margin_m:g} m outside the stroke range')
        held = self.latest
        if held is not None and stamp_ns and stamp_ns < held.stamp_ns:
            return self._reject('older_than_held', f'stamp {(held.stamp_ns - stamp_ns) * 1e-9:.6f}'
                                ' s older than the held measurement')
        v = None
        if len(velocities) == len(names):
            v = np.asarray(velocities, dtype=float)[index]
            if not np.all(np.isfinite(v)):
                v = None        # velocities are optional: ignore non-finite ones
        self.latest = Measurement(strokes, v, stamp_ns, now_ns)
        return None


class PoseFromStrokes:
    """Forward kinematics and the stroke-sensor test on each valid measurement.

    Parameters
    ----------
    machine : shield_ik_core.Machine
    sigma_m, alpha : float
        Stroke sensor noise (m, one sigma) and false-alarm probability of the fault test.
    stroke_margin_m : float, optional
        Strokes up to this far outside the stroke range are estimated (and tested) rather than
        refused; pass :class:`StrokeFeedback`'s margin so that every measurement it accepts is
        estimated. Default: the core's ``ForwardSettings.stroke_margin_m`` (10 mm).
    """

    def __init__(self, machine, sigma_m, alpha, stroke_margin_m=None, window=1):
        self._window = window
        self.configure(machine, sigma_m, alpha, stroke_margin_m)
        self.result = None
        self.error = None
        self.disagreement = None      # (position m, angle deg) in the observed DOFs
        self.estimates = 0
        self.failures = 0

    def configure(self, machine, sigma_m, alpha, stroke_margin_m=None):
        """New sensor settings (or limits) from the next measurement on.

        The estimator is rebuilt: its fault-test window starts anew, so that no mean mixes
        residuals normalised by two sigmas. The last result stays until the next estimate.
        """
        self._machine = machine
        self._margin = stroke_margin_m
        margin = {} if stroke_margin_m is None else {
            'stroke_margin_m': stroke_margin_m + STROKE_TOLERANCE_M}   # as StrokeFeedback's
        self.sigma_m, self.alpha = sigma_m, alpha
        self._estimator = ForwardEstimator(machine, ForwardSettings(
            sigma_m=sigma_m, alpha=alpha, window=self._window, **margin))

    def update(self, strokes, guidance_pose=None, valid=None, machine=None):
        """Estimate from ``strokes`` (n,); the guidance HeldPose (or None) is the prior.

        ``valid`` (n,) bool: only those cylinders' strokes are used (during a ring build, the
        ones bearing on a ring); ``machine``: the layout with each shoe on its own ring (a new
        one restarts the estimator, in this thread). Returns the
        :class:`shield_ik_core.ForwardResult`, or None after a failure (kept in :attr:`error`;
        the previous estimate stays).
        """
        if machine is not None and machine is not self._machine:
            self.configure(machine, self.sigma_m, self.alpha, self._margin)
        prior_p = prior_r = None
        if guidance_pose is not None:
            prior_p, prior_r = guidance_pose.position, guidance_pose.rotation
        try:
            result = self._estimator.update(strokes, valid=valid, prior_position=prior_p,
                                            prior_orientation=prior_r)
        except (ForwardKinematicsError, ValueError, ArithmeticError) as exc:
            self.failures += 1
            self.error = str(exc)
            return None
        self.estimates += 1
        self.error = None
        self.result = result
        self.disagreement = None if guidance_pose is None else \
            self._disagreement(result, guidance_pose)
        return result

    @staticmethod
    def _disagreement(result, pose):
        """Largest position and angle differences in the DOFs the strokes observe."""
        observed = set(result.estimated_dofs)
        dp = result.position - pose.position
        dtheta = rotation_log(result.rotation @ pose.rotation.T)
        position = max((abs(dp[i]) for i, name in enumerate(('x', 'y', 'z'))
                        if name in observed), default=0.0)
        angle = max((abs(dtheta[i]) for i, name in enumerate(('roll', 'pitch', 'yaw'))
                     if name in observed), default=0.0)
        return float(position), math.degrees(float(angle))


class SetpointHistory:
    """The last published setpoints, to compare a measurement with the setpoint for its time.

    A measurement is stamped when it was taken; the latest setpoint is for a later time (its
    stamp plus the trajectory lead, and the measurement's own delay), so comparing the two
    would read speed x (lead + delay) as following error.
    """

    def __init__(self, n, capacity=256):
        self._times = np.full(capacity, np.iinfo(np.int64).min, dtype=np.int64)
        self._strokes = np.zeros((capacity, n))
        self._velocities = np.zeros((capacity, n))
        self._k = 0

    def record(self, for_ns, strokes, velocities):
        """A published setpoint: the time it is for (ns), strokes and velocities (n,)."""
        i = self._k % len(self._times)
        self._times[i] = for_ns
        self._strokes[i] = strokes
        self._velocities[i] = velocities
        self._k += 1

    def at(self, time_ns, within_ns):
        """The setpoint stream at ``time_ns`` (the nearest setpoint moved on with its velocity),
        or None if no setpoint lies within ``within_ns`` of it."""
        if not self._k:
            return None
        i = int(np.argmin(np.abs(self._times - time_ns)))
        offset = time_ns - int(self._times[i])
        if abs(offset) > within_ns:
            return None
        return self._strokes[i] + self._velocities[i] * (offset * 1e-9)


class FollowingError:
    """Setpoint minus measured stroke per cylinder, and the latched following-error fault.

    As a CNC controller does: beyond ``max_m`` on any cylinder the fault latches (the node makes
    a controlled stop) until :meth:`clear` (re-activation). Each measurement is compared with
    the setpoint stream at the measurement's own time (:class:`SetpointHistory`).
    """

    def __init__(self, names):
        self._names = names
        self.errors = None            # (n,) m, of the last update
        self.largest = None           # max |error| m
        self.fault = None             # latched text naming the cylinders
        self.warning = None           # text naming the cylinders beyond the warn level

    def update(self, setpoint, measured, warn_m, max_m):
        """Compare the last published strokes with the measured ones; returns the fault or None."""
        errors = setpoint - measured
        self.errors = errors
        size = np.abs(errors)
        self.largest = float(size.max())
        if self.largest > warn_m:
            self.warning = self._text(errors, size > warn_m)
        else:
            self.warning = None
        if self.fault is None and self.largest > max_m:
            self.fault = self._text(errors, size > max_m) + f' (max {max_m:g} m)'
        return self.fault

    def _text(self, errors, mask, limit=8):
        parts = [f'{self._names[i]} {errors[i] * 1e3:+.2f} mm' for i in np.flatnonzero(mask)]
        text = ', '.join(parts[:limit])
        return text + (f' and {len(parts) - limit} more' if len(parts) > limit else '')

    def clear(self):
        """Forget the fault and the errors (re-activation)."""
        self.errors = self.largest = self.fault = self.warning = None
