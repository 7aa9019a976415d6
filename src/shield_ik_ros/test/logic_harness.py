"""Shared set-up of the ROS-free tests of the node's logic (no rclpy, no DDS).

The default machine, node clock times, poses on it, and the objects built as ``node.py`` builds
them: :class:`~shield_ik_ros.inputs.GuidanceInputs` and a
:class:`~shield_ik_ros.setpoints.SetpointDecider` writing into ``np.zeros(n)`` outputs.
"""

import math

import numpy as np
from shield_ik_core import default_machine, MACHINE_PARAMETERS, machine_from_parameters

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
    flat = {name: default for name, (default, _) in MACHINE_PARAMETERS.items()}
    flat.update({f'limits.{name}': value for name, value in limits.items()})
    return machine_from_parameters(flat)


def make_decider(settings=None, machine=MACHINE):
    """A SetpointDecider as the node builds it, with zeroed (n,) output arrays."""
    n = machine.cylinder_count
    return SetpointDecider(machine, settings or NodeSettings(), np.zeros(n), np.zeros(n),
                           np.zeros(n))
