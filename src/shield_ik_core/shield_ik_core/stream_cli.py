"""``shield-ik batch --limited``: the setpoint stream a machine would execute (docs/stream.md).

Registered on the ``batch`` subcommand by :mod:`shield_ik_core.cli`. The exact IK solution of each
trajectory sample is the target of a :class:`~shield_ik_core.stream.SetpointGenerator` with the
machine's limits, stepped from sample to sample (``dt`` the difference of the times):

* the stream starts at rest at the first target's strokes, or at ``--start-strokes``;
* a feasible sample is the target of :meth:`~shield_ik_core.stream.SetpointGenerator.step`
  (tracked exactly while reachable, otherwise approached in a time-synchronised transition);
* an infeasible sample makes a controlled stop (as the node does with an unreachable target).

The output has the columns of ``batch`` plus ``mode`` (tracking, transition, stopping, stopped)
at the end; ``feasible`` is the target's feasibility.
"""

import numpy as np

from .stream import SetpointGenerator, StreamMode


class LimitedStreamError(ValueError):
    """A limited stream that cannot be made (a bad option): one line for the user."""


def add_batch_options(parser, finite_float):
    """Add ``--limited`` and ``--start-strokes`` to the ``batch`` parser."""
    parser.add_argument('--limited', action='store_true',
                        help='write the limited stream a machine would execute: the IK '
                             'setpoints through the setpoint generator (speed and accel '
                             'limits on every step, time-synchronised transitions, controlled '
                             'stops at infeasible samples; docs/stream.md), plus a mode column')
    parser.add_argument('--start-strokes', nargs='+', type=finite_float, metavar='M',
                        help="with --limited: the machine's strokes at the start, at rest (m; "
                             "one value for every cylinder, or one per cylinder); default: the "
                             "first target's strokes")


def limited_table(machine, times, sol, start_strokes=None):
    """The limited stream of a solved trajectory as a CSV table, with a one-line summary.

    Parameters
    ----------
    machine : Machine
        Its limits are the generator's (speed, acceleration, stroke range).
    times : ndarray, shape (N,)
        Sample times (s), strictly increasing.
    sol : IKSolution
        The trajectory's IK solution (batch of N samples): the targets.
    start_strokes : sequence of float, optional
        Strokes at rest at the start (one for all cylinders or n); default ``sol.strokes[0]``.

    Returns
    -------
    header : list of str
    rows : list of list
        One row per sample: t, feasible, strokes, velocities, accelerations, mode.
    summary : str
        How many samples track the target exactly, the largest deviation and when the stream
        first rejoined the target.

    Raises
    ------
    LimitedStreamError
        For a wrong number of start strokes or limits the generator cannot use (infinite).
    """
    n = machine.cylinder_count
    b = machine.limit_bounds
    try:
        gen = SetpointGenerator(b.max_speed, b.max_accel, b.stroke_min, b.stroke_max)
    except ValueError as exc:
        raise LimitedStreamError(f'--limited needs finite speed and acceleration limits: {exc}'
                                 ) from None
    if start_strokes is None:
        start = sol.strokes[0]
    elif len(start_strokes) in (1, n):
        start = np.broadcast_to(np.asarray(start_strokes, dtype=float), (n,))
    else:
        raise LimitedStreamError(f'--start-strokes: {len(start_strokes)} values, expected 1 or '
                                 f'{n} (one per cylinder)')
    times = np.asarray(times, dtype=float)
    samples = [gen.reset(start)]
    for k in range(1, len(times)):
        dt = float(times[k] - times[k - 1])
        if sol.feasible[k]:
            samples.append(gen.step(dt, sol.strokes[k], sol.velocities[k], sol.accelerations[k]))
        else:
            samples.append(gen.stop(dt))
    x = np.array([s.strokes for s in samples])
    v = np.array([s.velocities for s in samples])
    a = np.array([s.accelerations for s in samples])
    modes = [s.mode for s in samples]
    names = [c.replace('cylinder_', '') for c in machine.cylinder_names]
    header = (['t', 'feasible'] + [f'stroke_{c}' for c in names]
              + [f'velocity_{c}' for c in names] + [f'acceleration_{c}' for c in names]
              + ['mode'])
    numbers = np.hstack([times[:, None], np.asarray(sol.feasible, float)[:, None], x, v, a])
    rows = [list(r) + [m.name.lower()] for r, m in zip(numbers.tolist(), modes)]
    tracking = [k for k, m in enumerate(modes) if m is StreamMode.TRACKING]
    deviation = np.abs(x - sol.strokes).max(axis=1)
    k_max = int(np.argmax(deviation))
    summary = (f'limited stream: {len(tracking)} of {len(times)} samples on the exact IK '
               f'target; largest deviation {1000 * deviation[k_max]:.3f} mm at t = '
               f'{times[k_max]:g} s; '
               + (f'first on the target at t = {times[tracking[0]]:g} s' if tracking
                  else 'never on the target'))
    return header, rows, summary
