"""Shared set-up of the ROS-free tests of the node's logic (no rclpy, no DDS).

The default machine, node clock times, poses on it, and the objects built as ``node.py`` builds
them: :class:`~shield_ik_ros.inputs.GuidanceInputs` and a
:class:`~shield_ik_ros.setpoints.SetpointDecider` writing into ``np.zeros(n)`` outputs; a
:class:`StreamRecord` of what a decider publishes, checked with the core's stream rules.
"""

import math

import numpy as np
from shield_ik_core import default_machine, MACHINE_PARAMETERS, machine_from_parameters
from shield_ik_core.stream import stream_violations

from shield_ik_ros.settings import NodeSettings
from shield_ik_ros.setpoints import SetpointDecider

SEC = 1_000_000_000
MS = 1_000_000
#: A node clock in the wall-clock range (1.7e18 ns), so stamps need exact integer arithmetic.
T0 = 1_700_000_000 * SEC
MACHINE = default_machine()
N = MACHINE.cylinder_count
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def feasible_position(advance=0.5, lateral=0.0):
    """Shield origin (x, y, z) m ``advance`` ahead of the retracted pose: every limit holds."""
    return tuple(float(x) for x in MACHINE.retracted_position() + [advance, lateral, 0.0])


def yaw_quaternion(angle_rad):
    """(x, y, z, w) of a rotation by ``angle_rad`` about z."""
    return (0.0, 0.0, math.sin(angle_rad / 2), math.cos(angle_rad / 2))


def machine_with(**limits):
    """The default machine with ``limits.<name>`` changed, e.g. ``max_speed_m_s=0.05``."""
    flat = {name: spec.default for name, spec in MACHINE_PARAMETERS.items()}
    flat.update({f'limits.{name}': value for name, value in limits.items()})
    return machine_from_parameters(flat)


def make_decider(settings=None, machine=MACHINE):
    """A SetpointDecider as the node builds it, with a zeroed (3, n) output block."""
    return SetpointDecider(machine, settings or NodeSettings(),
                           np.zeros((3, machine.cylinder_count)))


def started_decider(settings=None, strokes=None, velocities=None, machine=MACHINE):
    """A decider started (as on the first joint_states) at ``strokes`` (default 0.5 m each)."""
    d = make_decider(settings, machine)
    d.start(np.full(machine.cylinder_count, 0.5) if strokes is None else strokes, velocities)
    return d


class StreamRecord:
    """What a decider published, tick by tick, and the stream rules over every consecutive pair.

    ``rows`` holds one (stamp ns, strokes, velocities, accelerations, state) per published tick
    (copies of the decider's output arrays); ``states`` one state per tick, published or not.
    """

    def __init__(self, decider):
        self.decider = decider
        self.rows = []
        self.states = []

    def tick(self, tick_ns, target, target_stamp_ns, period_ns, stop=None):
        d = self.decider
        published = d.tick(tick_ns, target, target_stamp_ns, period_ns, stop)
        self.states.append(d.state)
        if published:
            self.rows.append((tick_ns, d.strokes.copy(), d.velocities.copy(),
                              d.accelerations.copy(), d.state))
        return published

    def build_tick(self, tick_ns, period_ns, targets, speeds, stop=None):
        """A ring-build tick (:meth:`SetpointDecider.hold_strokes`), recorded as :meth:`tick`."""
        d = self.decider
        published = d.hold_strokes(tick_ns, period_ns, targets, speeds, stop)
        self.states.append(d.state)
        if published:
            self.rows.append((tick_ns, d.strokes.copy(), d.velocities.copy(),
                              d.accelerations.copy(), d.state))
        return published

    def arrays(self, start=0, stop=None):
        """(times s, strokes, velocities, accelerations) of rows[start:stop]: (N,), (N, n)."""
        rows = self.rows[start:stop]
        times = np.array([(r[0] - T0) * 1e-9 for r in rows])
        return (times,) + tuple(np.array([r[k] for r in rows]) for k in (1, 2, 3))

    def violations(self, bounds=None, start=0, stop=None):
        """Every broken stream rule (shield_ik_core.stream.stream_violations) of the rows."""
        b = bounds or self.decider.machine.limit_bounds
        return stream_violations(*self.arrays(start, stop), b.max_speed, b.max_accel,
                                 b.stroke_min, b.stroke_max)

    def where(self, state):
        """Indices of the rows published in ``state``."""
        return [k for k, row in enumerate(self.rows) if row[4] is state]
