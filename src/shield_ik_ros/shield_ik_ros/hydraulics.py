"""A simulated displacement-controlled hydraulic layer, without ROS (the model of fake_hydraulics).

Each cylinder follows its reference stroke r(t) like a displacement-controlled cylinder: the valve
is commanded with the reference velocity (feed-forward) plus a first-order position loop,

    u = rdot + k (r - x),    xdot = u saturated at the physical speed,

so without saturation the tracking error e = r - x decays as e0 exp(-k t) whatever the
reference does (k = ``position_gain_per_s``, time constant 1/k). The integration is exact for a
reference that is linear over a step (e1 = e0 exp(-k h)), so there is no stability limit on k h;
the speed limit bounds the stroke change of every step to ``max_speed_m_s`` x h.

The reference comes from the last setpoint: a point (stroke p, velocity v, acceleration a) due
at time t_due is extrapolated, r(t) = p + v tau + a tau^2 / 2 with tau = t - t_due, for at most
``max_extrapolation_s`` either side; beyond that the reference stays put (zero feed-forward),
so a silent setpoint stream does not run the cylinders away. A strokes-only setpoint (std_msgs
``commands``) has v = a = 0: the cylinders then lag a moving setpoint by v / k in steady state.

Faults act on one cylinder from ``start_s`` on (:class:`FaultKind`): a biased or stuck stroke
sensor, a lagging cylinder (position gain divided by the factor) or a stalled one. Times are
seconds from the start of the simulation.
"""

from dataclasses import dataclass
import enum
import math

import numpy as np
from shield_ik_core.schema import ParameterError

__all__ = ['Fault', 'FaultKind', 'HydraulicCylinders', 'HydraulicsError']


class HydraulicsError(ParameterError):
    """An invalid simulation setting, named: ``parameter = value: expected ...``."""

    def __init__(self, parameter, message):
        super().__init__(parameter, f'{parameter} = {message}')


class FaultKind(enum.Enum):
    """What goes wrong with the faulty cylinder."""

    #: No fault.
    NONE = 'none'
    #: The stroke sensor reads true stroke + ``value`` (m).
    BIAS = 'bias'
    #: The stroke sensor is frozen at its reading at the fault's start (velocity reads 0).
    STUCK = 'stuck'
    #: The position gain is divided by ``value`` (>= 1): the time constant grows by that factor.
    LAG = 'lag'
    #: The cylinder stops moving (a jammed valve or an end stop).
    STALL = 'stall'


@dataclass(frozen=True)
class Fault:
    """One injected fault.

    Attributes
    ----------
    kind : FaultKind
    cylinder : int
        0-based index of the faulty cylinder (ignored for ``FaultKind.NONE``).
    value : float
        Bias (m) for BIAS, time-constant factor (>= 1) for LAG; unused otherwise.
    start_s : float
        Simulation time at which the fault begins, s.
    """

    kind: FaultKind = FaultKind.NONE
    cylinder: int = 0
    value: float = 0.0
    start_s: float = 0.0


def _finite_at_least(parameter, value, low, inclusive=True, allow_inf=False):
    value = float(value)
    ok = (value >= low if inclusive else value > low) and not math.isnan(value)
    if not ok or (not allow_inf and math.isinf(value)):
        bound = f'>= {low:g}' if inclusive else f'> {low:g}'
        finite = '' if allow_inf else 'finite '
        raise HydraulicsError(parameter, f'{value!r}: expected a {finite}value {bound}')
    return value


class HydraulicCylinders:
    """n displacement-controlled cylinders with stroke sensors; see the module docstring.

    Parameters
    ----------
    initial_strokes : array-like, shape (n,)
        True strokes at time 0, m (the cylinders are at rest).
    position_gain_per_s : float
        k of the position loop, 1/s (> 0).
    max_speed_m_s : float
        Physical speed limit of every cylinder, m/s (> 0; inf for none).
    max_step_s : float
        Longest integration step, s (> 0): :meth:`advance` splits longer intervals.
    max_extrapolation_s : float
        How far a setpoint is extrapolated before or after its due time, s (>= 0).
    noise_m : float
        Standard deviation of the Gaussian noise on every stroke reading, m (>= 0).
    seed : int
        Seed of the noise generator (the same seed gives the same readings).
    fault : Fault
    """

    def __init__(self, initial_strokes, position_gain_per_s=10.0, max_speed_m_s=0.15,
                 max_step_s=0.01, max_extrapolation_s=0.1, noise_m=0.0, seed=0,
                 fault=Fault()):
        x = np.array(initial_strokes, dtype=float).reshape(-1)
        if x.size == 0 or not np.all(np.isfinite(x)):
            raise HydraulicsError('initial_strokes_m', f'{x.tolist()}: expected one finite '
                                  'stroke per cylinder')
        self.cylinder_count = x.size
        self.position_gain_per_s = _finite_at_least('position_gain_per_s', position_gain_per_s,
                                                    0.0, inclusive=False)
        self.max_speed_m_s = _finite_at_least('max_speed_m_s', max_speed_m_s, 0.0,
                                              inclusive=False, allow_inf=True)
        self.max_step_s = _finite_at_least('max_step_s', max_step_s, 0.0, inclusive=False)
        self.max_extrapolation_s = _finite_at_least('max_extrapolation_s', max_extrapolation_s,
                                                    0.0)
        self.noise_m = _finite_at_least('noise_m', noise_m, 0.0)
        self.fault = self._checked_fault(fault)
        self._rng = np.random.default_rng(seed)
        self._x = x
        self._u = np.zeros_like(x)
        self._t = 0.0
        # Setpoint: stroke, velocity, acceleration and due time; at rest where the cylinders are.
        self._p = x.copy()
        self._v = np.zeros_like(x)
        self._a = np.zeros_like(x)
        self._due = 0.0
        self._gain = np.full_like(x, self.position_gain_per_s)
        self._stalled = np.zeros(x.size, dtype=bool)
        self._frozen_reading = None     # stuck sensor: reading at the fault's start
        self._fault_active = False
        self._activate_fault_if_due()

    def _checked_fault(self, fault):
        if fault.kind is FaultKind.NONE:
            return fault
        if not 0 <= fault.cylinder < self.cylinder_count:
            raise HydraulicsError('fault_cylinder', f'{fault.cylinder + 1}: expected a cylinder '
                                  f'number in [1, {self.cylinder_count}] for fault '
                                  f'{fault.kind.value!r}')
        _finite_at_least('fault_start_s', fault.start_s, 0.0)
        if fault.kind is FaultKind.BIAS and not math.isfinite(fault.value):
            raise HydraulicsError('fault_value', f'{fault.value!r}: expected a finite bias, m')
        if fault.kind is FaultKind.LAG and not (math.isfinite(fault.value) and fault.value >= 1):
            raise HydraulicsError('fault_value', f'{fault.value!r}: expected a time-constant '
                                  'factor >= 1 for a lag')
        return fault

    # ------------------------------------------------------------------ state
    @property
    def time_s(self):
        """Simulation time, s."""
        return self._t

    @property
    def strokes(self):
        """True strokes, shape (n,), m (a copy)."""
        return self._x.copy()

    @property
    def velocities(self):
        """True stroke velocities at the current time, shape (n,), m/s (a copy)."""
        return self._u.copy()

    @property
    def fault_active(self):
        """True once the injected fault has begun."""
        return self._fault_active

    def reference(self, t):
        """Reference strokes and velocities at time ``t`` from the last setpoint, shape (n,)."""
        tau = t - self._due
        if abs(tau) > self.max_extrapolation_s:
            tau = math.copysign(self.max_extrapolation_s, tau)
            return self._p + self._v * tau + 0.5 * self._a * tau * tau, np.zeros_like(self._p)
        return self._p + self._v * tau + 0.5 * self._a * tau * tau, self._v + self._a * tau

    # ------------------------------------------------------------------ inputs
    def set_setpoint(self, strokes, velocities=None, accelerations=None, due_s=None):
        """Take a new setpoint; returns None, or why it was refused (the old one stays).

        Parameters
        ----------
        strokes : array-like, shape (n,)
            Setpoint strokes, m.
        velocities, accelerations : array-like, shape (n,), optional
            Setpoint stroke velocities (m/s) and accelerations (m/s^2); None = zero.
        due_s : float, optional
            Simulation time at which the point is due (None = now).
        """
        arrays = []
        for name, values in (('positions', strokes), ('velocities', velocities),
                             ('accelerations', accelerations)):
            if values is None:
                arrays.append(np.zeros(self.cylinder_count))
                continue
            a = np.asarray(values, dtype=float).reshape(-1)
            if a.size != self.cylinder_count:
                return f'{a.size} {name} for {self.cylinder_count} cylinders'
            if not np.all(np.isfinite(a)):
                return f'non-finite {name}'
            arrays.append(a)
        due = self._t if due_s is None else float(due_s)
        if not math.isfinite(due):
            return 'non-finite due time'
        self._p, self._v, self._a = arrays
        self._due = due
        return None

    # ------------------------------------------------------------------ dynamics
    def advance(self, to_s):
        """Integrate up to simulation time ``to_s`` (no-op if it is not later), in steps of at
        most ``max_step_s``, the fault's start being a step boundary."""
        while self._t < to_s:
            end = min(to_s, self._t + self.max_step_s)
            if not self._fault_active and self.fault.kind is not FaultKind.NONE \
                    and self._t < self.fault.start_s < end:
                end = self.fault.start_s
            self._step(end)
            self._activate_fault_if_due()

    def _step(self, end):
        h = end - self._t
        r0, _ = self.reference(self._t)
        r1, _ = self.reference(end)
        # Exact for a reference linear over the step: e1 = e0 exp(-k h) (first-order loop with
        # the reference's own velocity as feed-forward).
        decay = np.exp(-self._gain * h)
        linear = r1 - (r0 - self._x) * decay
        limit = self.max_speed_m_s * h
        x1 = self._x + np.clip(linear - self._x, -limit, limit)
        x1[self._stalled] = self._x[self._stalled]
        feed_forward = (r1 - r0) / h
        self._u = np.clip(feed_forward + self._gain * (r1 - x1), -self.max_speed_m_s,
                          self.max_speed_m_s)
        self._u[self._stalled] = 0.0
        self._x = x1
        self._t = end

    def _activate_fault_if_due(self):
        f = self.fault
        if self._fault_active or f.kind is FaultKind.NONE or self._t < f.start_s:
            return
        self._fault_active = True
        i = f.cylinder
        if f.kind is FaultKind.LAG:
            self._gain[i] = self.position_gain_per_s / f.value
        elif f.kind is FaultKind.STALL:
            self._stalled[i] = True
            self._u[i] = 0.0
        elif f.kind is FaultKind.STUCK:
            self._frozen_reading = float(self._x[i])

    # ------------------------------------------------------------------ sensors
    def measure(self):
        """Sensor readings now: (strokes, velocities), each shape (n,), m and m/s.

        Strokes carry the Gaussian noise (a fresh draw per call) and a sensor fault; velocities
        are the true ones, 0 for a stuck sensor.
        """
        positions = self._x.copy()
        if self.noise_m > 0.0:
            positions += self._rng.normal(0.0, self.noise_m, self.cylinder_count)
        velocities = self._u.copy()
        if self._fault_active:
            i = self.fault.cylinder
            if self.fault.kind is FaultKind.BIAS:
                positions[i] += self.fault.value
            elif self.fault.kind is FaultKind.STUCK:
                positions[i] = self._frozen_reading
                velocities[i] = 0.0
        return positions, velocities
