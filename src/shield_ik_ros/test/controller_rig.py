"""A TickController on a synthetic clock, with parameter requests made as the node makes them.

:class:`Rig` drives :meth:`TickController.step` tick by tick (no rclpy, no DDS), sends guidance
and joint_states as plain numbers, and sets parameters through
:class:`~shield_ik_ros.changes.ParameterChanges` exactly as ``node.py`` does with rclpy: each
parameter of a request checked and stored one by one, the complete request handed to the
controller's queue, applied at the next tick. It records every published setpoint for the
stream rules.
"""

import numpy as np
from shield_ik_core import MACHINE_PARAMETERS, machine_from_parameters
from shield_ik_core.stream import stream_violations

from logic_harness import feasible_position, IDENTITY, MACHINE, N, SEC, T0
from shield_ik_ros.changes import ParameterChanges
from shield_ik_ros.controller import TickController
from shield_ik_ros.ring_build import build_config
from shield_ik_ros.parameters import PARAMETERS
from shield_ik_ros.settings import NodeSettings

__all__ = ['Rig', 'machine_values']


def machine_values():
    """Every machine parameter's default, flat (as the node reads them at configure)."""
    return {name: spec.default for name, spec in MACHINE_PARAMETERS.items()}


class Rig:
    """One controller, its parameter state (what rclpy would report) and its output stream."""

    def __init__(self, active=True, **settings):
        self.settings = NodeSettings(**settings)
        values = {**self.settings.parameters(), **machine_values()}
        self.parameters = dict(values)          # what get_parameters would report
        self.changes = ParameterChanges()
        self.changes.reset(self.settings, values)
        self.out = np.zeros((3, N))                 # strokes, velocities, accelerations
        self.c = TickController(MACHINE, self.settings, self.out,
                                build=build_config(values, MACHINE),
                                ring_number=values['ring.number'])
        self.now_ns = T0
        self.stamp_ns = T0
        self.rows = []                          # (time s, strokes, velocities, accels, limits)
        self.results = []
        if active:
            self.c.activate()

    # ------------------------------------------------------------------ parameters
    def set(self, **values):
        """One SetParameters request; returns the refusals {name: reason} (rclpy's order)."""
        refused = {}
        for name, value in values.items():
            value = self.changes.coerced(name, value)
            if PARAMETERS[name].read_only:                # rclpy refuses these itself
                refused[name] = f'{name} is read-only'
                continue
            build = self.c.build
            reason = self.changes.refusal([(name, value)], self.c.lifecycle,
                                          build.number + 1 if build.building else None)
            if reason:
                refused[name] = reason
                continue
            self.changes.stage()
            self.parameters[name] = value
        change = self.changes.take()             # the request is complete
        queued = len(self.c._changes)
        if change is not None:
            self.c.request(change[0], change[1], build=change[3])
        # One request, one change (whatever number of parameters it set), or none.
        assert len(self.c._changes) - queued == (change is not None)
        assert change is None or set(change[2]) == set(values) - set(refused)
        return refused

    def in_force(self):
        """The writable values the controller runs on (settings and machine limits)."""
        return self.c.in_force()

    # ------------------------------------------------------------------ inputs and ticks
    def pose(self, position=None, quaternion=IDENTITY, stamp_ns=None, frame_id=None):
        """A target_pose now (default: 0.5 m advance, level); returns the Rejection or None."""
        return self.c.on_pose(frame_id or self.c.settings.ring_frame_id,
                              self.now_ns if stamp_ns is None else stamp_ns,
                              position or feasible_position(), quaternion, self.now_ns)

    def joint_state(self, strokes, stamp_ns=None):
        """Measured strokes (n,) now; returns the Rejection or None."""
        return self.c.on_joint_state(MACHINE.cylinder_names, list(strokes), [],
                                     self.now_ns if stamp_ns is None else stamp_ns,
                                     self.now_ns)

    def tick(self, n=1, guidance=False):
        """``n`` ticks on the grid of the rate in force (``guidance``: a fresh pose each)."""
        for _ in range(n):
            self.c.apply_requested()
            period = self.c.settings.period_ns
            self.stamp_ns += period
            self.now_ns = self.stamp_ns
            if guidance:
                self.pose()
            result = self.c.step(self.now_ns, self.stamp_ns, period)
            self.results.append(result)
            if result.publish:
                b = self.c.decider.guard.bounds
                self.rows.append(((self.stamp_ns - T0) / SEC, *(a.copy() for a in self.out),
                                  (b.max_speed, b.max_accel)))
        return self.results[-1]

    def violations(self):
        """Broken stream rules over every consecutive published pair, each pair judged by the
        limits the stream was on for its setpoints (a lowered limit is met by braking, on the
        old limits until the stream is within the new ones: the looser of the two)."""
        out = []
        for k in range(1, len(self.rows)):
            a, b = self.rows[k - 1], self.rows[k]
            # The first of a pair may still be on the old limits (braking onto new ones): the
            # pair is judged by the looser of the two.
            speed, accel = np.maximum(a[4][0], b[4][0]), np.maximum(a[4][1], b[4][1])
            out += stream_violations([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], [a[3], b[3]],
                                     speed, accel, MACHINE.stroke_min, MACHINE.stroke_max)
        return out


def rebuilt_machine(**limits):
    """The default machine with machine parameters changed (``limits.max_speed_m_s=...``)."""
    return machine_from_parameters({**machine_values(), **limits})
